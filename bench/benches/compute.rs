//! Compute time of one controller step per (method, model) and of one plant
//! period, each beside its heap-allocating baseline (`ctc_bench::baseline`)
//! in the same criterion group: the chain and the crane, and the N-mass
//! chain for N = 3, 6, 12, 24, 48 (`ctc_bench::controller_cases`,
//! `plant_cases`). Inputs are the states reached by an actual in-process
//! run (`ctc_bench::WARM_PERIODS` periods).
//!
//! `cargo bench -p ctc-bench --bench compute -- --warm-up-time 1 --measurement-time 2`

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use ctc_bench::baseline::BaselinePlant;
use ctc_bench::{controller_cases, plant_cases, run_to, ControllerBench, WARM_PERIODS};
use ctc_controller::Controller;

fn controllers(c: &mut Criterion) {
    let cases = controller_cases().unwrap_or_else(|e| panic!("benchmark scenarios: {e}"));
    for case in cases {
        let mut bench = ControllerBench::new(&case);
        let states = bench.states.clone();
        let mut group = c.benchmark_group(case.name.as_str());
        // Alternating between the states of two consecutive periods, as a
        // running loop sees a new state at every call (`ControllerBench`).
        let mut call = 0_usize;
        group.bench_function("optimized", |b| {
            b.iter(|| {
                call += 1;
                let s = &states[call % 2];
                bench
                    .optimized
                    .step(black_box(&s.q), black_box(&s.qd), black_box(s.t))
            })
        });
        group.bench_function("baseline", |b| {
            b.iter(|| {
                call += 1;
                let s = &states[call % 2];
                bench
                    .baseline
                    .step(black_box(&s.q), black_box(&s.qd), black_box(s.t))
            })
        });
        group.finish();
    }
}

fn plants(c: &mut Criterion) {
    let cases = plant_cases().unwrap_or_else(|e| panic!("benchmark scenarios: {e}"));
    for case in cases {
        let (_, mut plant, reached) = run_to(&case, WARM_PERIODS);
        let (q0, qd0) = (reached.q.clone(), reached.qd.clone());
        let mut baseline = BaselinePlant::new(&case.scenario, &q0, &qd0);
        let u = reached.u.clone();
        let mut group = c.benchmark_group(case.name.as_str());
        // Each call first puts the plant back at the reached state (outside
        // the timing), so every timed period starts from the same state.
        group.bench_function("optimized", |b| {
            b.iter_custom(|iterations| {
                let mut total = std::time::Duration::ZERO;
                for _ in 0..iterations {
                    plant.set_descriptor_state(&q0, &qd0);
                    let start = std::time::Instant::now();
                    plant.advance(black_box(&u));
                    total += start.elapsed();
                }
                total
            })
        });
        group.bench_function("baseline", |b| {
            b.iter_custom(|iterations| {
                let mut total = std::time::Duration::ZERO;
                for _ in 0..iterations {
                    baseline.q.copy_from_slice(&q0);
                    baseline.qd.copy_from_slice(&qd0);
                    let start = std::time::Instant::now();
                    baseline.advance(black_box(&u));
                    total += start.elapsed();
                }
                total
            })
        });
        group.finish();
    }
}

/// Criterion draws its reports with the workspace's plotters, whose
/// `ab_glyph` backend has no system fonts: the embedded font is registered
/// first, and the plots are left out if that fails.
fn configured() -> Criterion {
    match ctc_bench::scaling::register_font() {
        Ok(()) => Criterion::default(),
        Err(e) => {
            eprintln!("compute bench: {e}; no plots");
            Criterion::default().without_plots()
        }
    }
}

criterion_group! {
    name = benches;
    config = configured();
    targets = controllers, plants
}
criterion_main!(benches);
