//! Compute-time report for BENCHMARKS.md, without criterion: each controller
//! step (and one plant period), optimized and heap-allocating baseline,
//! timed in the same run after a warm-up, on the state an actual run
//! reaches. The batches of the two implementations alternate, so slow drift
//! of the machine affects both alike. Printed: the median over batches of
//! the per-batch mean time per call, and the ratio baseline / optimized.
//!
//! `cargo run --release -p ctc-bench --bin compute_report [-- CALLS]`

use std::hint::black_box;
use std::process::ExitCode;
use std::time::Instant;

use ctc_bench::baseline::BaselinePlant;
use ctc_bench::{controller_cases, plant_cases, run_to, ControllerBench, WARM_PERIODS};
use ctc_controller::Controller;

const BATCHES: usize = 100;

/// Median over batches of the mean ns per call, `calls / BATCHES` calls a batch.
struct Timing {
    optimized: f64,
    baseline: f64,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Times `optimized` and `baseline` (each a batch of `per_batch` calls) in
/// alternating batches after a warm-up of 10 batches each.
fn time_pair(
    per_batch: usize,
    mut optimized: impl FnMut(usize),
    mut baseline: impl FnMut(usize),
) -> Timing {
    for _ in 0..10 {
        optimized(per_batch);
        baseline(per_batch);
    }
    let (mut o, mut b) = (Vec::with_capacity(BATCHES), Vec::with_capacity(BATCHES));
    for _ in 0..BATCHES {
        let start = Instant::now();
        optimized(per_batch);
        o.push(start.elapsed().as_nanos() as f64 / per_batch as f64);
        let start = Instant::now();
        baseline(per_batch);
        b.push(start.elapsed().as_nanos() as f64 / per_batch as f64);
    }
    Timing {
        optimized: median(o),
        baseline: median(b),
    }
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("compute_report: error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run() -> Result<(), String> {
    let mut args = std::env::args().skip(1);
    let calls: usize = match args.next() {
        None => 200_000,
        Some(s) => s
            .parse()
            .ok()
            .filter(|&n: &usize| n > 0)
            .ok_or_else(|| format!("`{s}`: CALLS must be a positive number of calls"))?,
    };
    if let Some(extra) = args.next() {
        return Err(format!(
            "unexpected argument `{extra}` (usage: compute_report [CALLS])"
        ));
    }
    let controller_cases = controller_cases().map_err(|e| e.to_string())?;
    let plant_cases = plant_cases().map_err(|e| e.to_string())?;
    let per_batch = (calls / BATCHES).max(1);
    println!(
        "compute_report: {BATCHES} batches x {per_batch} calls per implementation, \
         state after {WARM_PERIODS} periods of an in-process run"
    );
    println!("median of per-batch mean time per call\n");
    println!(
        "| case | Newton iterations | u: relative difference | optimized (ns) | baseline (ns) | baseline / optimized |"
    );
    println!("|---|---|---|---|---|---|");

    for case in controller_cases {
        let mut bench = ControllerBench::new(&case);
        let (q, qd, t) = (bench.q, bench.qd, bench.t);
        let opt = bench
            .optimized
            .step(&q, &qd, t)
            .map_err(|e| format!("{}: optimized step: {e}", case.name))?;
        let base = bench
            .baseline
            .step(&q, &qd, t)
            .map_err(|e| format!("{}: baseline step: {e}", case.name))?;
        let iterations = opt.diagnostics.iterations;
        if iterations != base.iterations || base.u.len() != opt.u.len() {
            return Err(format!(
                "{}: the baseline does not compute the same step ({} vs {} Newton iterations)",
                case.name, iterations, base.iterations
            ));
        }
        let u_difference = opt
            .u
            .iter()
            .zip(base.u.iter())
            .map(|(o, b)| (o - b).abs() / o.abs().max(b.abs()).max(f64::MIN_POSITIVE))
            .fold(0.0, f64::max);
        let ControllerBench {
            optimized,
            baseline,
            ..
        } = &mut bench;
        let timing = time_pair(
            per_batch,
            |n| {
                for _ in 0..n {
                    let _ = black_box(optimized.step(black_box(&q), black_box(&qd), black_box(t)));
                }
            },
            |n| {
                for _ in 0..n {
                    let _ = black_box(baseline.step(black_box(&q), black_box(&qd), black_box(t)));
                }
            },
        );
        row(
            case.name,
            &iterations.to_string(),
            &if u_difference == 0.0 {
                "0 (bit-identical)".to_string()
            } else {
                format!("{u_difference:.0e}")
            },
            &timing,
        );
    }

    // One plant period: every batch restarts from a copy of the reached state.
    let plant_per_batch = (per_batch / 4).max(1);
    for case in plant_cases {
        let (_, plant, reached) = run_to(&case.scenario, WARM_PERIODS);
        let (x, v) = plant.physical_state();
        let baseline = BaselinePlant::new(&case.scenario, &x, &v);
        let u = reached.u;
        let timing = time_pair(
            plant_per_batch,
            |n| {
                let mut p = plant.clone();
                for _ in 0..n {
                    p.advance(black_box(&u));
                }
                black_box(p.physical_state());
            },
            |n| {
                let mut p = baseline.clone();
                for _ in 0..n {
                    p.advance(black_box(&u));
                }
                black_box(&p.x);
            },
        );
        row(case.name, "-", "-", &timing);
    }
    Ok(())
}

fn row(name: &str, iterations: &str, u_difference: &str, t: &Timing) {
    println!(
        "| {name} | {iterations} | {u_difference} | {:.1} | {:.1} | {:.1} |",
        t.optimized,
        t.baseline,
        t.baseline / t.optimized
    );
}
