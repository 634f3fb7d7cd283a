//! A test-only fault layer on the receiving side of a zenoh link: a fixed
//! delay and random loss, for kernels without netem (`tc qdisc ... netem`).
//! It is built with the `net-faults` feature only and is an explicit input
//! of the link (`NetLinkBuilder::faults`, `TransportArgs::faults`): nothing
//! here reads the environment, and the plant and controller binaries never
//! set it. The tests' own wrappers of them do (tests/src/bin/), from their
//! environment; a process that has it says so at start. A partition is real
//! (the veth link taken down), not simulated.

use std::sync::Mutex;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Faults {
    /// Added to every sample's arrival (ns).
    pub delay_ns: u64,
    /// Probability that a sample is dropped.
    pub loss: f64,
    /// Seed of the drop decisions (the same seed drops the same samples).
    pub seed: u64,
}

#[derive(Debug, thiserror::Error)]
#[error("`{entry}`: {reason} (expected delay_ms=<ms>,loss=<0..1>,seed=<integer>)")]
pub struct FaultsError {
    entry: String,
    reason: &'static str,
}

impl Faults {
    /// `delay_ms=2,loss=0.01,seed=7` (each part optional).
    pub fn parse(text: &str) -> Result<Self, FaultsError> {
        let mut faults = Faults {
            delay_ns: 0,
            loss: 0.0,
            seed: 1,
        };
        for entry in text.split(',').map(str::trim).filter(|e| !e.is_empty()) {
            let bad = |reason| FaultsError {
                entry: entry.to_string(),
                reason,
            };
            let (key, value) = entry.split_once('=').ok_or_else(|| bad("no `=`"))?;
            match key.trim() {
                "delay_ms" => {
                    let ms: f64 = value.trim().parse().map_err(|_| bad("not a number"))?;
                    if !(0.0..=10_000.0).contains(&ms) {
                        return Err(bad("out of 0..=10000 ms"));
                    }
                    faults.delay_ns = (ms * 1e6).round() as u64;
                }
                "loss" => {
                    let p: f64 = value.trim().parse().map_err(|_| bad("not a number"))?;
                    if !(0.0..=1.0).contains(&p) {
                        return Err(bad("out of 0..=1"));
                    }
                    faults.loss = p;
                }
                "seed" => faults.seed = value.trim().parse().map_err(|_| bad("not an integer"))?,
                _ => return Err(bad("unknown key")),
            }
        }
        Ok(faults)
    }

    pub fn describe(&self) -> String {
        format!(
            "test fault layer on: every received sample delayed {} ms, {} % dropped",
            self.delay_ns as f64 / 1e6,
            self.loss * 100.0
        )
    }
}

/// The drop decisions: xorshift64*, so that a seed repeats a run's losses.
#[derive(Clone, Debug)]
pub struct Dropper {
    state: u64,
    loss: f64,
}

impl Dropper {
    pub fn new(faults: &Faults) -> Self {
        Dropper {
            state: faults.seed.max(1),
            loss: faults.loss,
        }
    }

    /// Whether the next sample is lost.
    pub fn drops(&mut self) -> bool {
        if self.loss <= 0.0 {
            return false;
        }
        self.state ^= self.state >> 12;
        self.state ^= self.state << 25;
        self.state ^= self.state >> 27;
        let x = self.state.wrapping_mul(0x2545_f491_4f6c_dd1d);
        ((x >> 11) as f64 / (1u64 << 53) as f64) < self.loss
    }
}

/// What the receiving callback asks: when a sample is released, if at all.
pub(super) struct FaultLayer {
    delay_ns: u64,
    dropper: Mutex<Dropper>,
}

impl FaultLayer {
    pub(super) fn new(faults: &Faults) -> Self {
        FaultLayer {
            delay_ns: faults.delay_ns,
            dropper: Mutex::new(Dropper::new(faults)),
        }
    }

    /// The release time of a sample that arrived at `now_ns`; None: lost.
    pub(super) fn admit(&self, now_ns: u64) -> Option<u64> {
        let lost = self.dropper.lock().is_ok_and(|mut d| d.drops());
        (!lost).then_some(now_ns + self.delay_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn faults_parse_and_drop_about_their_share() {
        let f = Faults::parse("delay_ms=2, loss=0.01,seed=7").expect("parses");
        assert_eq!(f.delay_ns, 2_000_000);
        let mut d = Dropper::new(&f);
        let dropped = (0..100_000).filter(|_| d.drops()).count();
        assert!((800..1200).contains(&dropped), "{dropped}");
        let e = Faults::parse("loss=2").expect_err("out of range");
        assert!(e.to_string().contains("`loss=2`: out of 0..=1"), "{e}");
        assert!(Faults::parse("jitter=1").is_err());
        assert!(!Dropper::new(&Faults::parse("").expect("empty")).drops());
    }
}
