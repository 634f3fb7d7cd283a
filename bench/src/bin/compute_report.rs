//! Compute-time report for BENCHMARKS.md, without criterion: each controller
//! step (and one plant period), optimized and heap-allocating baseline,
//! timed in the same run after a warm-up, on the state an actual run
//! reaches. The batches of the two implementations alternate, so slow drift
//! of the machine affects both alike. Printed: the median over batches of
//! the per-batch mean time per call, and the ratio baseline / optimized.
//!
//! `cargo run --release -p ctc-bench --bin compute_report [-- CALLS]`

use std::hint::black_box;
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

fn main() {
    let calls: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse().expect("CALLS: a number of calls"))
        .unwrap_or(200_000);
    let per_batch = (calls / BATCHES).max(1);
    println!(
        "compute_report: {BATCHES} batches x {per_batch} calls per implementation, \
         state after {WARM_PERIODS} periods of an in-process run"
    );
    println!("median of per-batch mean time per call\n");
    println!(
        "| case | Newton iterations | optimized (ns) | baseline (ns) | baseline / optimized |"
    );
    println!("|---|---|---|---|---|");

    for case in controller_cases() {
        let mut bench = ControllerBench::new(&case);
        let (q, qd, t) = (bench.q, bench.qd, bench.t);
        let iterations = bench
            .optimized
            .step(&q, &qd, t)
            .expect("optimized step")
            .diagnostics
            .iterations;
        let base_iterations = bench.baseline.step(&q, &qd, t).expect("baseline step").iterations;
        assert_eq!(iterations, base_iterations, "{}", case.name);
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
        row(case.name, &iterations.to_string(), &timing);
    }

    // One plant period: every batch restarts from a copy of the reached state.
    let plant_per_batch = (per_batch / 4).max(1);
    for case in plant_cases() {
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
        row(case.name, "-", &timing);
    }
}

fn row(name: &str, iterations: &str, t: &Timing) {
    println!(
        "| {name} | {iterations} | {:.1} | {:.1} | {:.1} |",
        t.optimized,
        t.baseline,
        t.baseline / t.optimized
    );
}
