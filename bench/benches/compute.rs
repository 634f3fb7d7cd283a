//! Compute time of one controller step per (method, model) and of one plant
//! period, each beside its heap-allocating baseline (`ctc_bench::baseline`)
//! in the same criterion group. Inputs are the states reached by an actual
//! in-process run (`ctc_bench::WARM_PERIODS` periods).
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
        let (q, qd, t) = (bench.q, bench.qd, bench.t);
        let mut group = c.benchmark_group(case.name);
        group.bench_function("optimized", |b| {
            b.iter(|| {
                bench
                    .optimized
                    .step(black_box(&q), black_box(&qd), black_box(t))
            })
        });
        group.bench_function("baseline", |b| {
            b.iter(|| {
                bench
                    .baseline
                    .step(black_box(&q), black_box(&qd), black_box(t))
            })
        });
        group.finish();
    }
}

fn plants(c: &mut Criterion) {
    let cases = plant_cases().unwrap_or_else(|e| panic!("benchmark scenarios: {e}"));
    for case in cases {
        let (_, plant, reached) = run_to(&case.scenario, WARM_PERIODS);
        let (x, v) = plant.physical_state();
        let baseline = BaselinePlant::new(&case.scenario, &x, &v);
        let u = reached.u;
        let mut group = c.benchmark_group(case.name);
        // Each call advances a copy of the reached state, so every timed
        // period starts from the same realistic state.
        group.bench_function("optimized", |b| {
            b.iter_batched_ref(
                || plant.clone(),
                |p| p.advance(black_box(&u)),
                criterion::BatchSize::SmallInput,
            )
        });
        group.bench_function("baseline", |b| {
            b.iter_batched_ref(
                || baseline.clone(),
                |p| p.advance(black_box(&u)),
                criterion::BatchSize::SmallInput,
            )
        });
        group.finish();
    }
}

criterion_group!(benches, controllers, plants);
criterion_main!(benches);
