//! Compute-time report for BENCHMARKS.md, without criterion: each controller
//! step (and one plant period), optimized and heap-allocating baseline,
//! timed in the same run after a warm-up, on the state an actual run
//! reaches. The batches of the two implementations alternate, so slow drift
//! of the machine affects both alike. Printed: the median over batches of
//! the per-batch mean time per call, the ratio baseline / optimized, and
//! the scaling table of the N-mass chain with the fitted log-log exponents.
//!
//! `cargo run --release -p ctc-bench --bin compute_report [-- [CALLS] [--out DIR] [--only TEXT]]`
//!
//! CALLS (default 200 000) caps the calls per implementation and case; a
//! batch holds at most CALLS / 100 calls and about 2 ms of optimized work,
//! so that the large models do not take minutes. `--out DIR` writes
//! `DIR/scaling.csv` (the N-mass chain cases) and the picture `DIR/scaling.png`/`.svg`.
//! `--only TEXT` keeps the cases whose name contains TEXT. `--plot CSV
//! --out DIR` only redraws the picture from such a CSV, timing nothing.

use std::hint::black_box;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use ctc_bench::baseline::BaselinePlant;
use ctc_bench::scaling::{self, Timed};
use ctc_bench::{
    controller_cases, plant_cases, relative_difference, run_to, ControllerBench, Family, State,
    WARM_PERIODS,
};
use ctc_controller::Controller;
use ctc_shared::scenario::Method;

const BATCHES: usize = 100;
/// Optimized work per batch the calibration aims at.
const BATCH_NS: f64 = 2.0e6;

/// Median over batches of the mean ns per call.
struct Timing {
    optimized: f64,
    baseline: f64,
    per_batch: usize,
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

/// Calls per batch: about [`BATCH_NS`] of optimized work, at most `cap`.
fn calibrate(cap: usize, mut optimized: impl FnMut(usize) -> f64) -> usize {
    // Warm caches and branch predictors first: a cold first call can take
    // as long as a thousand warm ones.
    optimized(cap.min(16));
    let mut calls = cap.min(16);
    loop {
        // The least of three, so that one preemption does not shrink the batches.
        let per_call = (0..3)
            .map(|_| optimized(calls))
            .fold(f64::INFINITY, f64::min);
        let total = per_call * calls as f64;
        if total > 2.0e5 || calls >= cap {
            return ((BATCH_NS / per_call.max(1.0)) as usize).clamp(1, cap);
        }
        calls *= 4;
    }
}

/// Times `optimized` and `baseline` (each runs a batch of the given number
/// of calls and returns its mean ns per call) in alternating batches after
/// a warm-up of 10 batches each.
fn time_pair(
    cap: usize,
    mut optimized: impl FnMut(usize) -> f64,
    mut baseline: impl FnMut(usize) -> f64,
) -> Timing {
    let per_batch = calibrate(cap, &mut optimized);
    for _ in 0..10 {
        optimized(per_batch);
        baseline(per_batch);
    }
    let (mut o, mut b) = (Vec::with_capacity(BATCHES), Vec::with_capacity(BATCHES));
    for _ in 0..BATCHES {
        o.push(optimized(per_batch));
        b.push(baseline(per_batch));
    }
    Timing {
        optimized: median(o),
        baseline: median(b),
        per_batch,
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

const USAGE: &str =
    "usage: compute_report [CALLS] [--out DIR] [--only TEXT] | compute_report --plot CSV --out DIR";

struct Options {
    calls: usize,
    out: Option<PathBuf>,
    only: Option<String>,
    plot: Option<PathBuf>,
}

fn options() -> Result<Options, String> {
    let mut o = Options {
        calls: 200_000,
        out: None,
        only: None,
        plot: None,
    };
    let mut args = std::env::args().skip(1);
    let mut positional = false;
    while let Some(arg) = args.next() {
        match arg.as_str() {
            "--out" => {
                let dir = args
                    .next()
                    .ok_or(format!("--out needs a folder ({USAGE})"))?;
                o.out = Some(PathBuf::from(dir));
            }
            "--only" => {
                o.only = Some(
                    args.next()
                        .ok_or(format!("--only needs a text ({USAGE})"))?,
                );
            }
            "--plot" => {
                let csv = args
                    .next()
                    .ok_or(format!("--plot needs a CSV file ({USAGE})"))?;
                o.plot = Some(PathBuf::from(csv));
            }
            "-h" | "--help" => return Err(USAGE.to_string()),
            s if !positional && !s.starts_with('-') => {
                positional = true;
                o.calls =
                    s.parse().ok().filter(|&n: &usize| n > 0).ok_or_else(|| {
                        format!("`{s}`: CALLS must be a positive number of calls")
                    })?;
            }
            s => return Err(format!("unexpected argument `{s}` ({USAGE})")),
        }
    }
    if let Some(dir) = &o.out {
        if !dir.is_dir() {
            return Err(format!("--out {}: no such folder", dir.display()));
        }
    }
    Ok(o)
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| {
            let f: Vec<&str> = s.split_whitespace().take(3).collect();
            (f.len() == 3).then(|| f.join(" "))
        })
        .unwrap_or_else(|| "unknown".to_string())
}

/// The scaling series of an N-mass chain case (None: not in the figure).
fn series_of(method: Method, name: &str) -> Option<&'static str> {
    let rod_top = name.ends_with("/rod-top");
    match (method, rod_top) {
        (Method::BackwardEuler, false) => Some("BE"),
        (Method::TwoStepMlm, false) => Some("2-step"),
        (Method::OneStepMlm, false) => Some("1-step"),
        (Method::TwoStepMlm, true) => Some("2-step rod-top"),
        _ => None,
    }
}

fn run() -> Result<(), String> {
    let o = options()?;
    if let Some(csv) = &o.plot {
        let dir = o
            .out
            .as_ref()
            .ok_or(format!("--plot needs --out DIR ({USAGE})"))?;
        let text = std::fs::read_to_string(csv)
            .map_err(|e| format!("{}: cannot read: {e}", csv.display()))?;
        let rows = scaling::parse_csv(&text).map_err(|e| format!("{}: {e}", csv.display()))?;
        let stem = dir.join("scaling");
        scaling::write_picture(&rows, &stem)?;
        print!("{}", scaling::markdown(&rows));
        println!(
            "wrote {} and {}",
            stem.with_extension("png").display(),
            stem.with_extension("svg").display()
        );
        return Ok(());
    }
    let keep = |name: &str| o.only.as_deref().is_none_or(|t| name.contains(t));
    let controller_cases: Vec<_> = controller_cases()
        .map_err(|e| e.to_string())?
        .into_iter()
        .filter(|c| keep(&c.name))
        .collect();
    let plant_cases: Vec<_> = plant_cases()
        .map_err(|e| e.to_string())?
        .into_iter()
        .filter(|c| keep(&c.name))
        .collect();
    let cap = (o.calls / BATCHES).max(1);
    println!(
        "compute_report: {BATCHES} batches per implementation, up to {cap} calls (about 2 ms of \
         optimized work) per batch, state after {WARM_PERIODS} periods of an in-process run; \
         load average at start {}",
        load_average()
    );
    println!("median of per-batch mean time per call\n");
    println!(
        "| case | n | Newton iterations | u: relative difference | calls per batch | optimized (ns) | baseline (ns) | baseline / optimized |"
    );
    println!("|---|---|---|---|---|---|---|---|");

    let mut rows: Vec<Timed> = Vec::new();
    for case in &controller_cases {
        let mut bench = ControllerBench::new(case);
        // Both implementations on both input states, in the timed order.
        let (mut iterations, mut u_difference) = (0, 0.0_f64);
        for call in 0..4 {
            let State { q, qd, t } = &bench.states[call % 2];
            let opt = bench
                .optimized
                .step(q, qd, *t)
                .map_err(|e| format!("{}: optimized step: {e}", case.name))?;
            let base = bench
                .baseline
                .step(q, qd, *t)
                .map_err(|e| format!("{}: baseline step: {e}", case.name))?;
            if opt.diagnostics.iterations != base.iterations || base.u.len() != opt.u.len() {
                return Err(format!(
                    "{}: the baseline does not compute the same step ({} vs {} Newton iterations)",
                    case.name, opt.diagnostics.iterations, base.iterations
                ));
            }
            iterations = iterations.max(opt.diagnostics.iterations);
            u_difference = u_difference.max(relative_difference(&opt.u, base.u.as_slice()));
        }
        if u_difference > case.u_tolerance() {
            return Err(format!(
                "{}: the baseline's u differs from the optimized one by {u_difference:.1e} (relative)",
                case.name
            ));
        }
        let ControllerBench {
            optimized,
            baseline,
            states,
            ..
        } = &mut bench;
        let states = &*states;
        let timing = time_pair(
            cap,
            |n| {
                let start = Instant::now();
                for i in 0..n {
                    let s = &states[i % 2];
                    let _ = black_box(optimized.step(
                        black_box(&s.q),
                        black_box(&s.qd),
                        black_box(s.t),
                    ));
                }
                start.elapsed().as_nanos() as f64 / n as f64
            },
            |n| {
                let start = Instant::now();
                for i in 0..n {
                    let s = &states[i % 2];
                    let _ =
                        black_box(baseline.step(black_box(&s.q), black_box(&s.qd), black_box(s.t)));
                }
                start.elapsed().as_nanos() as f64 / n as f64
            },
        );
        let difference = if u_difference == 0.0 {
            "0 (bit-identical)".to_string()
        } else {
            format!("{u_difference:.0e}")
        };
        row(
            &case.name,
            case.n(),
            &iterations.to_string(),
            &difference,
            &timing,
        );
        let series = series_of(case.method(), &case.name);
        if let (Family::NChain, Some(series)) = (case.family, series) {
            rows.push(Timed {
                case: case.name.clone(),
                series,
                n: case.n(),
                optimized_ns: timing.optimized,
                baseline_ns: timing.baseline,
                iterations: Some(iterations),
                u_difference: Some(u_difference),
            });
        }
    }

    // One plant period: every batch restarts from the reached state.
    for case in &plant_cases {
        let (_, mut plant, reached) = run_to(case, WARM_PERIODS);
        let (q0, qd0) = (reached.q.clone(), reached.qd.clone());
        let mut baseline = BaselinePlant::new(&case.scenario, &q0, &qd0);
        let u = reached.u.clone();
        let timing = time_pair(
            cap,
            |n| {
                plant.set_descriptor_state(&q0, &qd0);
                let start = Instant::now();
                for _ in 0..n {
                    plant.advance(black_box(&u));
                }
                let ns = start.elapsed().as_nanos() as f64 / n as f64;
                black_box(plant.state());
                ns
            },
            |n| {
                baseline.q.copy_from_slice(&q0);
                baseline.qd.copy_from_slice(&qd0);
                let start = Instant::now();
                for _ in 0..n {
                    baseline.advance(black_box(&u));
                }
                let ns = start.elapsed().as_nanos() as f64 / n as f64;
                black_box(&baseline.q);
                ns
            },
        );
        row(&case.name, case.n(), "-", "-", &timing);
        if case.family == Family::NChain {
            rows.push(Timed {
                case: case.name.clone(),
                series: "plant",
                n: case.n(),
                optimized_ns: timing.optimized,
                baseline_ns: timing.baseline,
                iterations: None,
                u_difference: None,
            });
        }
    }
    println!("\nload average at end {}", load_average());

    if !rows.is_empty() {
        println!(
            "\nN-mass chain, collocated task s = z1 (the rod-top task is singular for the 1-step \
             MLM and stalls backward Euler's Newton iteration from N = 5), and the 2-step MLM on \
             the rod-top task: median time per call in µs, optimized (baseline), and the \
             least-squares slope of log t on log n\n"
        );
        print!("{}", scaling::markdown(&rows));
    }
    if let Some(dir) = &o.out {
        let csv = dir.join("scaling.csv");
        std::fs::write(&csv, scaling::csv(&rows))
            .map_err(|e| format!("{}: cannot write: {e}", csv.display()))?;
        let stem = dir.join("scaling");
        scaling::write_picture(&rows, &stem)?;
        println!(
            "\nwrote {}, {} and {}",
            csv.display(),
            stem.with_extension("png").display(),
            stem.with_extension("svg").display()
        );
    }
    Ok(())
}

fn row(name: &str, n: usize, iterations: &str, u_difference: &str, t: &Timing) {
    println!(
        "| {name} | {n} | {iterations} | {u_difference} | {} | {:.1} | {:.1} | {:.1} |",
        t.per_batch,
        t.optimized,
        t.baseline,
        t.baseline / t.optimized
    );
}
