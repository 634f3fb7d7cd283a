//! Latency histograms (hdrhistogram), sized at start so recording never allocates.

use std::io::Write;
use std::path::Path;

use hdrhistogram::Histogram;

/// Highest recordable value: 10 s in nanoseconds (larger values saturate).
const MAX_NS: u64 = 10_000_000_000;

/// A named latency histogram in nanoseconds.
pub struct Latency {
    pub name: &'static str,
    histogram: Histogram<u64>,
}

/// The percentiles printed at exit.
pub const PERCENTILES: [f64; 5] = [50.0, 90.0, 99.0, 99.9, 99.99];

/// Percentiles of one histogram in microseconds.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LatencySummary {
    pub name: String,
    pub count: u64,
    pub p50_us: f64,
    pub p90_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub p9999_us: f64,
    pub max_us: f64,
}

impl Latency {
    pub fn new(name: &'static str) -> Self {
        // 3 significant digits; all buckets allocated here, none later.
        let histogram =
            Histogram::new_with_bounds(1, MAX_NS, 3).expect("constant histogram bounds are valid");
        Latency { name, histogram }
    }

    /// Records one value (ns); never allocates (values past the range saturate).
    #[inline]
    pub fn record(&mut self, ns: u64) {
        self.histogram.saturating_record(ns.max(1));
    }

    pub fn count(&self) -> u64 {
        self.histogram.len()
    }

    /// The smallest value recorded (ns; 0 when empty).
    pub fn min_ns(&self) -> u64 {
        if self.histogram.is_empty() {
            0
        } else {
            self.histogram.min()
        }
    }

    /// The mean of the values recorded (ns).
    pub fn mean_ns(&self) -> f64 {
        self.histogram.mean()
    }

    /// `PERCENTILES` and the maximum (ns) in one pass over the buckets,
    /// into `out`; zeros when nothing was recorded. Never allocates.
    pub fn percentiles_ns(&self, out: &mut [u64; 6]) {
        *out = [0; 6];
        if self.histogram.is_empty() {
            return;
        }
        let quantiles = PERCENTILES.map(|p| p / 100.0);
        for (slot, value) in out
            .iter_mut()
            .zip(self.histogram.value_at_quantiles(quantiles))
        {
            *slot = value;
        }
        out[5] = self.histogram.max();
    }

    pub fn summary(&self) -> LatencySummary {
        let us = |p: f64| self.histogram.value_at_percentile(p) as f64 / 1000.0;
        LatencySummary {
            name: self.name.to_string(),
            count: self.histogram.len(),
            p50_us: us(50.0),
            p90_us: us(90.0),
            p99_us: us(99.0),
            p999_us: us(99.9),
            p9999_us: us(99.99),
            max_us: self.histogram.max() as f64 / 1000.0,
        }
    }

    /// Writes the HdrHistogram percentile-distribution text format (.hgrm),
    /// values in microseconds, as `HistogramLogProcessor` does.
    pub fn write_hgrm(&self, path: &Path) -> std::io::Result<()> {
        let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
        let h = &self.histogram;
        writeln!(
            w,
            "{:>12} {:>14} {:>10} {:>14}\n",
            "Value", "Percentile", "TotalCount", "1/(1-Percentile)"
        )?;
        let mut total = 0;
        for v in h.iter_quantiles(5) {
            total += v.count_since_last_iteration();
            let q = v.quantile_iterated_to();
            let value = v.value_iterated_to() as f64 / 1000.0;
            if q < 1.0 {
                writeln!(
                    w,
                    "{value:>12.3} {q:>14.12} {total:>10} {:>14.2}",
                    1.0 / (1.0 - q)
                )?;
            } else {
                writeln!(w, "{value:>12.3} {q:>14.12} {total:>10}")?;
            }
        }
        writeln!(
            w,
            "#[Mean    = {:>12.3}, StdDeviation   = {:>12.3}]",
            h.mean() / 1000.0,
            h.stdev() / 1000.0
        )?;
        writeln!(
            w,
            "#[Max     = {:>12.3}, Total count    = {:>12}]",
            h.max() as f64 / 1000.0,
            h.len()
        )?;
        writeln!(
            w,
            "#[Buckets = {:>12}, SubBuckets     = {:>12}]",
            h.buckets(),
            h.distinct_values()
        )?;
        w.flush()
    }
}

impl std::fmt::Display for LatencySummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{:<22} p50 {:>8.2}  p90 {:>8.2}  p99 {:>8.2}  p99.9 {:>8.2}  p99.99 {:>8.2}  max {:>9.2} us  (n = {})",
            self.name, self.p50_us, self.p90_us, self.p99_us, self.p999_us, self.p9999_us, self.max_us, self.count
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_in_one_pass_equal_the_summary() {
        let mut l = Latency::new("test");
        let mut out = [7; 6];
        l.percentiles_ns(&mut out);
        assert_eq!(out, [0; 6]);
        for v in 1..=100_000u64 {
            l.record(v * 10);
        }
        l.percentiles_ns(&mut out);
        let s = l.summary();
        let us = out.map(|ns| ns as f64 / 1000.0);
        assert_eq!(
            us,
            [s.p50_us, s.p90_us, s.p99_us, s.p999_us, s.p9999_us, s.max_us]
        );
        assert!(out.windows(2).all(|w| w[0] <= w[1]), "{out:?}");
        assert!((out[0] as f64 - 500_000.0).abs() < 500.0, "{out:?}");
    }
}
