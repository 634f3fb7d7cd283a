//! Deadline benchmark: realtime runs of the real `plant` and `controller`
//! binaries (pinned to two cores) at 1 kHz and 5 kHz, for event, spin and
//! hybrid waits, with and without `--rt-priority`, on an idle machine and
//! under a CPU load this benchmark starts itself (`stress-ng --cpu N` if it
//! is installed, else its own busy threads); beside them, in the same
//! report, the cyclictest-style timer floor of `ctc doctor` on the same
//! cores, idle and loaded, with and without SCHED_FIFO, and right after
//! each run the floor at that run's period, load and scheduling (the VM's
//! wake-ups drift over minutes, so each tick is compared with its own).
//! Right before each run it runs the reference loop (the `reference`
//! binary beside this one: the thinnest loop of the same shape, rate, wait,
//! priority and cores, written without this project's code) for as long,
//! and reports the run's misses beside the reference's and their ratio.
//!
//! `cargo build --release --workspace && cargo run --release -p ctc-bench --bin deadlines -- [--seconds 60] [--out FILE]`

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::{Child, Command, ExitCode, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use clap::Parser;
use ctc::doctor::reference::ReferenceRun;
use ctc::doctor::{measure_floor, Floor, FloorOptions};
use ctc::launch::{unique_loop_name, Binaries, LaunchBuilder, LoopRun};
use ctc::ScenarioDocument;
use ctc_shared::scenario::LoopMode;
use ctc_shared::steal::StealSnapshot;
use ctc_shared::transport::Wait;

#[derive(Parser)]
#[command(
    about = "Deadline misses, tick lateness, CPU use and round trip of the realtime loop per wait, rate, priority and load, beside the timer floor"
)]
struct Args {
    /// Length of each run (s).
    #[arg(long, default_value_t = 60.0)]
    seconds: f64,
    /// Length of each floor measurement (s).
    #[arg(long, default_value_t = 10.0)]
    floor_seconds: f64,
    /// Length of the floor measured right after each run, at its period (s; 0: none).
    #[arg(long, default_value_t = 5.0)]
    row_floor_seconds: f64,
    /// Plant core, controller core.
    #[arg(long, default_value = "0,1", value_delimiter = ',')]
    cores: Vec<usize>,
    /// Loop rates (Hz).
    #[arg(long, default_value = "1000,5000", value_delimiter = ',')]
    rates: Vec<u32>,
    /// Waits to compare (both processes wait the same way).
    #[arg(long, default_value = "event,spin,hybrid", value_delimiter = ',')]
    waits: Vec<Wait>,
    /// The SCHED_FIFO priority of the `--rt-priority` rows.
    #[arg(long, default_value_t = 80)]
    rt_priority: i32,
    /// Loads: `idle` and/or `load`.
    #[arg(long, default_value = "idle,load", value_delimiter = ',')]
    loads: Vec<String>,
    /// Scenario (default: scenarios/canonical.toml), made realtime with the
    /// rate's h and the run's horizon.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Do not run the reference loop beside each row.
    #[arg(long)]
    no_reference: bool,
    /// Also write the markdown report here.
    #[arg(long)]
    out: Option<PathBuf>,
}

const SCENARIOS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios");

/// One row of the table.
struct Row {
    load: &'static str,
    rate: u32,
    wait: Wait,
    rt: bool,
    loadavg_before: String,
    loadavg_after: String,
    /// The host's steal on the plant's and the controller's core during the run (ms).
    steal_ms: (Option<f64>, Option<f64>),
    result: Result<LoopRun, String>,
    /// The timer floor right after the run, at the run's period (None: not asked for).
    floor: Option<Result<Vec<Floor>, String>>,
    /// The reference loop right before the run (None: `--no-reference`).
    reference: Option<Result<ReferenceRun, String>>,
}

/// A steal figure, or `-` where /proc/stat did not give one.
fn ms(v: Option<f64>) -> String {
    v.map_or("-".into(), |v| format!("{v:.0}"))
}

/// Runs the `reference` binary beside this one with a row's settings.
fn run_reference(args: &Args, rate: u32, wait: Wait, rt: bool) -> Result<ReferenceRun, String> {
    let exe = std::env::current_exe().map_err(|e| format!("this binary's path: {e}"))?;
    let reference = exe.with_file_name("reference");
    let mut command = Command::new(&reference);
    command.args([
        "--rate".to_string(),
        rate.to_string(),
        "--seconds".to_string(),
        args.seconds.to_string(),
        "--wait".to_string(),
        wait.to_string(),
        "--cores".to_string(),
        format!("{},{}", args.cores[0], args.cores[1]),
    ]);
    if rt {
        command.args(["--rt-priority".to_string(), args.rt_priority.to_string()]);
    }
    let output = command
        .stdin(Stdio::null())
        .stderr(Stdio::inherit())
        .output()
        .map_err(|e| {
            format!(
                "{}: {e} (build it: cargo build --release -p ctc-bench --bins)",
                reference.display()
            )
        })?;
    if !output.status.success() {
        return Err(format!(
            "{} failed ({})",
            reference.display(),
            output.status
        ));
    }
    let text = String::from_utf8_lossy(&output.stdout);
    toml::from_str(&text).map_err(|e| format!("{}: its result: {e}", reference.display()))
}

/// One floor measurement: load, SCHED_FIFO or not, the result, the load average before.
type FloorRow = (&'static str, bool, Result<Vec<Floor>, String>, String);

/// A CPU load on every core, stopped when dropped.
enum Load {
    StressNg(Child),
    Threads(Arc<AtomicBool>, Vec<std::thread::JoinHandle<()>>),
}

impl Load {
    fn start(cpus: usize) -> (Load, String) {
        let stress = Command::new("stress-ng")
            .args(["--cpu", &cpus.to_string(), "--quiet"])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn();
        match stress {
            Ok(child) => (
                Load::StressNg(child),
                format!("`stress-ng --cpu {cpus}` (normal priority)"),
            ),
            Err(_) => {
                let stop = Arc::new(AtomicBool::new(false));
                let threads = (0..cpus)
                    .map(|_| {
                        let stop = stop.clone();
                        std::thread::spawn(move || {
                            let mut x = 1u64;
                            while !stop.load(Ordering::Relaxed) {
                                for _ in 0..10_000 {
                                    x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
                                }
                                std::hint::black_box(x);
                            }
                        })
                    })
                    .collect();
                (
                    Load::Threads(stop, threads),
                    format!("{cpus} busy threads of this benchmark (stress-ng not found)"),
                )
            }
        }
    }
}

impl Drop for Load {
    fn drop(&mut self) {
        match self {
            Load::StressNg(child) => {
                if let Ok(pid) = i32::try_from(child.id()) {
                    // SAFETY: kill(2) on our own child; stress-ng stops its workers on SIGTERM.
                    unsafe { libc::kill(pid, libc::SIGTERM) };
                }
                let _ = child.wait();
            }
            Load::Threads(stop, threads) => {
                stop.store(true, Ordering::Relaxed);
                for t in threads.drain(..) {
                    let _ = t.join();
                }
            }
        }
    }
}

fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|e| format!("(unreadable: {e})"))
}

fn document(args: &Args, rate: u32) -> Result<ScenarioDocument, String> {
    let path = args
        .scenario
        .clone()
        .unwrap_or_else(|| PathBuf::from(SCENARIOS).join("canonical.toml"));
    let mut doc = ScenarioDocument::load(&path).map_err(|e| e.to_string())?;
    for assignment in [
        format!("timing.h={:e}", 1.0 / rate as f64),
        format!("timing.horizon={:e}", args.seconds),
        "loop.mode=realtime".to_string(),
    ] {
        doc.assign(&assignment).map_err(|e| e.to_string())?;
    }
    Ok(doc)
}

fn main() -> ExitCode {
    let args = Args::parse();
    if !(args.seconds.is_finite() && args.seconds > 0.0) {
        eprintln!("error: --seconds {}: must be positive", args.seconds);
        return ExitCode::from(2);
    }
    if !(args.row_floor_seconds.is_finite() && args.row_floor_seconds >= 0.0) {
        eprintln!(
            "error: --row-floor-seconds {}: must be zero or positive",
            args.row_floor_seconds
        );
        return ExitCode::from(2);
    }
    if let Some(bad) = args.rates.iter().find(|r| **r == 0) {
        eprintln!("error: --rates: {bad} Hz: a rate must be positive");
        return ExitCode::from(2);
    }
    let [plant_core, controller_core] = args.cores[..] else {
        eprintln!(
            "error: --cores {:?}: expected two cores, plant then controller",
            args.cores
        );
        return ExitCode::from(2);
    };
    if let Some(bad) = args.loads.iter().find(|l| *l != "idle" && *l != "load") {
        eprintln!("error: --loads: `{bad}` is neither `idle` nor `load`");
        return ExitCode::from(2);
    }
    let binaries = match Binaries::locate() {
        Ok(b) => b,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let cpus = std::thread::available_parallelism().map_or(2, |n| n.get());
    let floor_options = |rt: bool| FloorOptions {
        interval: Duration::from_millis(1),
        duration: Duration::from_secs_f64(args.floor_seconds),
        rt_priority: rt.then_some(args.rt_priority),
    };
    let cores = [plant_core, controller_core];
    let mut rows = Vec::new();
    let mut floors: Vec<FloorRow> = Vec::new();
    let mut load_description = String::from("none");
    for load in ["idle", "load"]
        .into_iter()
        .filter(|k| args.loads.iter().any(|l| l == k))
    {
        let _load = (load == "load").then(|| {
            let (l, what) = Load::start(cpus);
            load_description = what;
            std::thread::sleep(Duration::from_secs(2));
            l
        });
        for rt in [false, true] {
            let before = loadavg();
            eprintln!("deadlines: floor, {load}, rt {rt} (load average {before})");
            let floor = measure_floor(&cores, floor_options(rt));
            floors.push((load, rt, floor, before));
        }
        for &rate in &args.rates {
            let doc = match document(&args, rate) {
                Ok(d) => d,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(2);
                }
            };
            for &wait in &args.waits {
                for rt in [false, true] {
                    let reference = (!args.no_reference).then(|| {
                        eprintln!(
                            "deadlines: {load}, {rate} Hz, {wait}, rt {rt}: the reference loop"
                        );
                        let r = run_reference(&args, rate, wait, rt);
                        match &r {
                            Ok(run) => eprintln!("  reference: {run}"),
                            Err(e) => eprintln!("  reference failed: {e}"),
                        }
                        r
                    });
                    let loadavg_before = loadavg();
                    eprintln!(
                        "deadlines: {load}, {rate} Hz, {wait}, rt {rt}, {} s (load average {loadavg_before})",
                        args.seconds
                    );
                    let mut launch = LaunchBuilder::new(binaries.clone(), doc.clone())
                        .loop_name(unique_loop_name("deadlines"))
                        .mode(LoopMode::Realtime)
                        .plant_wait(wait)
                        .controller_wait(wait)
                        .cores(plant_core, controller_core);
                    if rt {
                        launch = launch.rt_priority(args.rt_priority);
                    }
                    let steal_before = StealSnapshot::now();
                    let result = launch.run().map_err(|e| e.to_string());
                    let steal_after = StealSnapshot::now();
                    let steal_ms = (
                        steal_after.ms_since(&steal_before, plant_core),
                        steal_after.ms_since(&steal_before, controller_core),
                    );
                    if let Err(e) = &result {
                        eprintln!("  failed: {e}");
                    }
                    let loadavg_after = loadavg();
                    let floor = (args.row_floor_seconds > 0.0).then(|| {
                        let options = FloorOptions {
                            interval: Duration::from_nanos(1_000_000_000 / rate as u64),
                            duration: Duration::from_secs_f64(args.row_floor_seconds),
                            rt_priority: rt.then_some(args.rt_priority),
                        };
                        measure_floor(&cores, options)
                    });
                    rows.push(Row {
                        load,
                        rate,
                        wait,
                        rt,
                        loadavg_before,
                        loadavg_after,
                        steal_ms,
                        result,
                        floor,
                        reference,
                    });
                }
            }
        }
    }
    let report = format_report(&args, &load_description, &floors, &rows);
    print!("{report}");
    if let Some(path) = &args.out {
        if let Err(e) = std::fs::write(path, &report) {
            eprintln!("error: {}: {e}", path.display());
            return ExitCode::FAILURE;
        }
    }
    ExitCode::SUCCESS
}

/// The floor p99 of `core` in a measurement.
fn core_p99(floor: &Result<Vec<Floor>, String>, core: usize) -> Option<f64> {
    floor
        .as_ref()
        .ok()
        .and_then(|f| f.iter().find(|x| x.core == core))
        .map(|x| x.p99_us)
}

/// The floor p99 of the plant's core for a row: the one measured right
/// after it, else the load's and scheduling's at 1 ms.
fn floor_p99(floors: &[FloorRow], row: &Row, core: usize) -> Option<f64> {
    if let Some(own) = &row.floor {
        return core_p99(own, core);
    }
    floors
        .iter()
        .find(|(l, r, _, _)| *l == row.load && *r == row.rt)
        .and_then(|(_, _, f, _)| core_p99(f, core))
}

fn format_report(args: &Args, load_description: &str, floors: &[FloorRow], rows: &[Row]) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "# Deadline benchmark\n\n{} s per run, plant on core {}, controller on core {}, realtime, \
         canonical scenario (backward Euler), both processes waiting the same way; \
         load: {load_description}.\n",
        args.seconds, args.cores[0], args.cores[1]
    );
    let _ = writeln!(
        out,
        "## Timer floor (clock_nanosleep absolute every 1 ms, {} s per core, both cores at once)\n",
        args.floor_seconds
    );
    let _ = writeln!(
        out,
        "| load | scheduling | core | min us | avg us | p99 us | p99.9 us | max us | load average before |\n|---|---|---|---|---|---|---|---|---|"
    );
    for (load, rt, result, before) in floors {
        let sched = if *rt {
            format!("SCHED_FIFO {}", args.rt_priority)
        } else {
            "normal".into()
        };
        match result {
            Ok(fs) => {
                for f in fs {
                    let granted = if *rt && !f.rt_scheduled {
                        " (refused)"
                    } else {
                        ""
                    };
                    let _ = writeln!(
                        out,
                        "| {load} | {sched}{granted} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {before} |",
                        f.core, f.min_us, f.avg_us, f.p99_us, f.p999_us, f.max_us
                    );
                }
            }
            Err(e) => {
                let _ = writeln!(
                    out,
                    "| {load} | {sched} | - | not measured: {e} |||||| {before} |"
                );
            }
        }
    }
    let _ = writeln!(
        out,
        "\n## Runs\n\nmisses: periods without a timely command, all of them; kernel plant / controller: \
         misses in periods the plant's loop thread, or the controller's (a stretch of its log overlapping the \
         state's publication to the deadline), waited more than 20 us on a run queue (schedstat: the kernel's \
         evidence that the machine held it up); loop %: misses without that evidence over periods (the loop's own); \
         rules plant / controller (a diagnostic, not an excuse): the loop's own clocks' stall rules, misses in periods where the plant's own wake-up or publish was already past the deadline \
         (or closer to it than the run's fastest round trip) or the plant was off its CPU across it (plant), \
         or where the controller was off its CPU across the deadline or until less than the fastest round trip before it, \
         or slept in an event wait from before the state's publication until after the deadline (controller: \
         see `ctc_shared::offcpu` and `DeadlineSummary::peer_stall`); \
         tick p99: the plant's wake-up after its tick, \
         over all ticks / over the ticks it waited for (cyclictest's count: not the ticks owed after a stall, \
         run back to back and already late); \
         floor p99: the timer floor's p99 on the plant's core, measured right after the run at its period \
         (--row-floor-seconds; with 0, the table above at 1 ms) under the same load and scheduling; \
         CPU: CPU time over wall time per process; guard: the spin guard's sleeps (plant + controller); \
         steal: the host's steal time on the plant's / the controller's core during the run (/proc/stat, 10 ms ticks: \
         what no run queue shows).\n"
    );
    let _ = writeln!(
        out,
        "| load | rate | wait | rt | misses | kernel plant / controller | miss % | loop % | rules plant / controller | misses/s | longest run | outages | worst tick us | tick p99 all / waited for us | floor p99 us | round trip p50 / p99 us | CPU plant / controller % | guard | steal ms plant / controller | load average before -> after |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    for r in rows {
        let rt = if r.rt { "yes" } else { "no" };
        match &r.result {
            Ok(run) => {
                let p = &run.plant;
                let c = &run.controller;
                let rt = if r.rt && !(p.waiting.rt_scheduled && c.waiting.rt_scheduled) {
                    "refused"
                } else {
                    rt
                };
                let Some(d) = &p.deadlines else {
                    let _ = writeln!(
                        out,
                        "| {} | {} Hz | {} | {rt} | no deadline record |",
                        r.load, r.rate, r.wait
                    );
                    continue;
                };
                let peer = d.peer_stalls(&c.waiting);
                let evidence = d.kernel_evidence(&c.run_queue);
                // A run that did not reach its horizon says so in its first cell.
                let ended = if p.ending == "completed" {
                    String::new()
                } else {
                    format!(
                        " (ended after {} steps: {}, letter {})",
                        p.steps, p.ending, p.letter
                    )
                };
                let tick_p99 = p.tick_jitter.as_ref().map_or(f64::NAN, |t| t.p99_us);
                let wake_up_p99 = p.tick_wake_up.as_ref().map_or(f64::NAN, |t| t.p99_us);
                let floor = floor_p99(floors, r, args.cores[0])
                    .map_or("-".to_string(), |v| format!("{v:.1}"));
                let _ = writeln!(
                    out,
                    "| {}{ended} | {} Hz | {} | {rt} | {} | {} / {} | {:.4} | {:.4} | {} / {} | {:.2} | {} | {} | {:.0} | {:.1} / {:.1} | {floor} | {:.2} / {:.1} | {:.1} / {:.1} | {} | {} / {} | {} -> {} |",
                    r.load,
                    r.rate,
                    r.wait,
                    d.misses,
                    evidence.plant,
                    evidence.controller,
                    d.miss_percent,
                    d.loop_own_percent(evidence),
                    d.machine_stalls,
                    peer.stalls,
                    d.misses_per_second,
                    d.longest_miss_run,
                    p.outages.len() as u64 + p.outages_not_itemised,
                    d.worst_tick_lateness_us,
                    tick_p99,
                    wake_up_p99,
                    p.round_trip.p50_us,
                    p.round_trip.p99_us,
                    p.waiting.cpu_percent,
                    c.waiting.cpu_percent,
                    p.waiting.guard_sleeps + c.waiting.guard_sleeps,
                    ms(r.steal_ms.0),
                    ms(r.steal_ms.1),
                    r.loadavg_before,
                    r.loadavg_after
                );
            }
            Err(e) => {
                let first = e.lines().next().unwrap_or_default();
                let _ = writeln!(
                    out,
                    "| {} | {} Hz | {} | {rt} | failed: {first} ||||||||||||||| {} -> {} |",
                    r.load, r.rate, r.wait, r.loadavg_before, r.loadavg_after
                );
            }
        }
    }
    if rows.iter().any(|r| r.reference.is_some()) {
        let _ = writeln!(
            out,
            "\n## Against the reference loop\n\n\
             reference: the `reference` binary (`ctc::doctor::reference`: std, libc and iceoryx2 only), \
             run for as long right before each row with its rate, wait, cores and priority \
             (two threads: the plant sleeps to its tick, publishes 160 B and polls or waits for the 80 B \
             answer until tick + 0.8 h; the controller answers at once; hybrid: it sleeps to 100 us before the tick); \
             misses: all of them, stalls included; ratio: the run's over the reference's; \
             target: at most 1.25 x the reference's plus one per minute.\n\n\
             | load | rate | wait | rt | misses | of them after the plant's own overrun | reference misses | ratio | target | round trip p50 us: run / reference | reference tick p99 / max us |\n|---|---|---|---|---|---|---|---|---|---|---|"
        );
        for r in rows {
            let rt = if r.rt { "yes" } else { "no" };
            let Some(reference) = &r.reference else {
                continue;
            };
            let run = match (&r.result, reference) {
                (Ok(run), Ok(reference)) => (run, reference),
                (Err(e), _) | (_, Err(e)) => {
                    let first = e.lines().next().unwrap_or_default();
                    let _ = writeln!(
                        out,
                        "| {} | {} Hz | {} | {rt} | failed: {first} |||||||",
                        r.load, r.rate, r.wait
                    );
                    continue;
                }
            };
            let (run, reference) = run;
            let (misses, miss_percent, overrun) =
                run.plant.deadlines.as_ref().map_or((0, f64::NAN, 0), |d| {
                    (d.misses, d.miss_percent, d.plant_overrun_misses)
                });
            let ratio = reference
                .ratio_of(misses)
                .map_or("- (reference 0)".to_string(), |x| format!("{x:.2}"));
            let bound = 1.25 * reference.misses as f64 + args.seconds / 60.0;
            let met = if (misses as f64) <= bound {
                "met"
            } else {
                "missed"
            };
            let rt = if r.rt && !reference.rt_scheduled {
                "refused"
            } else {
                rt
            };
            let _ = writeln!(
                out,
                "| {} | {} Hz | {} | {rt} | {misses} ({:.4} %) | {overrun} | {} ({:.4} %) | {ratio} | {met} | {:.2} / {:.2} | {:.1} / {:.1} |",
                r.load,
                r.rate,
                r.wait,
                miss_percent,
                reference.misses,
                reference.miss_percent(),
                run.plant.round_trip.p50_us,
                reference.round_trip_p50_us,
                reference.tick_p99_us,
                reference.tick_max_us
            );
        }
    }
    if rows.iter().any(|r| r.floor.is_some()) {
        let _ = writeln!(
            out,
            "\n## Timer floor right after each run (at its period, {} s, both cores at once)\n\n\
             | load | rate | wait | rt | core | min us | avg us | p99 us | p99.9 us | max us |\n|---|---|---|---|---|---|---|---|---|---|",
            args.row_floor_seconds
        );
        for r in rows {
            let rt = if r.rt { "yes" } else { "no" };
            match &r.floor {
                None => {}
                Some(Ok(fs)) => {
                    for f in fs {
                        let rt = if r.rt && !f.rt_scheduled {
                            "refused"
                        } else {
                            rt
                        };
                        let _ = writeln!(
                            out,
                            "| {} | {} Hz | {} | {rt} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} |",
                            r.load, r.rate, r.wait, f.core, f.min_us, f.avg_us, f.p99_us, f.p999_us, f.max_us
                        );
                    }
                }
                Some(Err(e)) => {
                    let _ = writeln!(
                        out,
                        "| {} | {} Hz | {} | {rt} | - | not measured: {e} |||||",
                        r.load, r.rate, r.wait
                    );
                }
            }
        }
    }
    out
}
