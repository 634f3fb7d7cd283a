//! `ctc`: run scenarios through the two processes, and the paper's tables.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use ctc::launch::{Binaries, LaunchBuilder, LaunchTransport};
use ctc::ScenarioDocument;
use ctc_shared::scenario::{Letter, LoopMode, Scenario};
use ctc_shared::transport::{TransportKind, Wait};

/// `ctc table --model-files` without a folder: `models/` of the working
/// folder when it has one, else the built-in model files.
const MODELS: &str = "models";

#[derive(Parser)]
#[command(
    version,
    about = "Computed torque control of constrained underactuated systems"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run one scenario through the plant and controller processes and print one summary.
    Run {
        /// Scenario file, or the name of a shipped one (`ctc scenarios`; default: canonical).
        scenario: Option<PathBuf>,
        /// Change a field first, e.g. `--set controller.kp=100` (repeatable).
        #[arg(long = "set", value_name = "FIELD=VALUE")]
        set: Vec<String>,
        /// Timing mode, lockstep or realtime (default: the scenario's loop.mode).
        #[arg(long)]
        mode: Option<LoopMode>,
        /// How the controller waits for states: hybrid (sleep until shortly
        /// before the next state is due, then spin; the event when late), spin or event.
        #[arg(long, default_value = "hybrid")]
        wait: Wait,
        /// How the plant waits for its tick and the commands: hybrid, spin or event.
        #[arg(long, default_value = "hybrid")]
        plant_wait: Wait,
        /// Loop name (default: unique, from the scenario's name).
        #[arg(long)]
        loop_name: Option<String>,
        /// Pin the plant and the controller: `--cores 0,1`.
        #[arg(long, value_delimiter = ',')]
        cores: Option<Vec<usize>>,
        /// SCHED_FIFO priority for both processes (with mlockall; idle CPUs kept polling: /dev/cpu_dma_latency held at 0).
        #[arg(long)]
        rt_priority: Option<i32>,
        /// Write the trajectory as CSV.
        #[arg(long)]
        csv: Option<PathBuf>,
        /// Write the run as MCAP (for Foxglove, `ctc plot --mcap`, `ctc replay`).
        #[arg(long)]
        mcap: Option<PathBuf>,
        /// Write the latency histograms (.hgrm) into this folder.
        #[arg(long)]
        hgrm_dir: Option<PathBuf>,
        /// Realtime: write the plant's per-period deadline timeline (CSV) for `ctc plot --timeline`.
        #[arg(long)]
        timeline: Option<PathBuf>,
        /// Write both processes' full reports (plant.toml, controller.toml:
        /// every itemised deadline miss and time off the CPU) into this folder.
        #[arg(long, value_name = "DIR")]
        reports: Option<PathBuf>,
        /// iceoryx2 (shared memory) or zenoh (on loopback here, as across
        /// machines; needs a build with `--features zenoh`).
        #[arg(long, value_enum, default_value = "iceoryx2")]
        transport: TransportKind,
        /// zenoh: mutual TLS with the certificates in this folder (ca.pem,
        /// plant.pem, plant-key.pem, controller.pem, controller-key.pem; see docs/zenoh.md).
        #[arg(long, value_name = "DIR")]
        tls_dir: Option<PathBuf>,
        /// zenoh: run without TLS (anyone who reaches the port could command the plant).
        #[arg(long)]
        insecure: bool,
    },
    /// Watch a running loop, read-only: sigma, u, the latency percentiles and
    /// the deadline misses in a terminal UI, refreshed 5 times a second
    /// (q quits). `--list` lists the loops running on this machine.
    Monitor {
        /// The loop's name (`ctc run` prints it; `ctc monitor --list` lists them).
        #[arg(required_unless_present = "list")]
        loop_name: Option<String>,
        /// List the running loops with their scenario and mode, and exit.
        #[arg(long, conflicts_with = "loop_name")]
        list: bool,
        /// One line of values per refresh on stdout instead of the terminal
        /// UI (for a pipe or a log); ends when the loop ends (its last line
        /// says how: the letter, or the plant left or died without one).
        #[arg(long)]
        text: bool,
        /// Leave after this many seconds.
        #[arg(long)]
        seconds: Option<f64>,
    },
    /// Run one scenario in-process (no IPC): the reference the processes must match.
    Simulate {
        /// Scenario file, or the name of a shipped one (`ctc scenarios`; default: canonical).
        scenario: Option<PathBuf>,
        #[arg(long = "set", value_name = "FIELD=VALUE")]
        set: Vec<String>,
        /// Write the trajectory as CSV.
        #[arg(long)]
        csv: Option<PathBuf>,
        /// Write the run as MCAP (for Foxglove, `ctc plot --mcap`, `ctc replay`).
        #[arg(long)]
        mcap: Option<PathBuf>,
    },
    /// The shipped scenarios (compiled in): `ctc run NAME` runs one from any folder.
    Scenarios,
    /// Feed a recording's states (`--mcap`) to a fresh controller offline and
    /// check that its answers equal the recorded ones bit for bit; with
    /// `--set`, show how other settings would have answered the same states
    /// (CSV and a picture of both).
    Replay {
        /// The recording (from `ctc run --mcap`, `ctc simulate --mcap` or `plant --mcap`).
        file: PathBuf,
        /// Change a setting of the recorded scenario first, e.g. `--set controller.kp=25` (repeatable).
        #[arg(long = "set", value_name = "FIELD=VALUE")]
        set: Vec<String>,
        /// Write the recorded and the replayed answers as CSV (with `--set`: default STEM.csv).
        #[arg(long)]
        csv: Option<PathBuf>,
        /// With `--set`: writes STEM.csv, STEM.png and STEM.svg (default: the recording's name + `-replay`).
        #[arg(long, value_name = "STEM")]
        out: Option<PathBuf>,
        /// Replay a recording cut short up to the cut, with a warning (without it such a file is refused).
        #[arg(long)]
        intact: bool,
    },
    /// Predict each method's letter from the structure of its equations, before any run.
    Check {
        /// Scenario file, or the name of a shipped one (`ctc scenarios`; default: canonical).
        scenario: Option<PathBuf>,
        #[arg(long = "set", value_name = "FIELD=VALUE")]
        set: Vec<String>,
        /// Predict all 24 cells of the paper's tables and compare with the paper and with runs.
        #[arg(long)]
        tables: bool,
    },
    /// The paper's Tables 1 and 2, every cell run through the two processes in lockstep.
    Table {
        /// Table file (default: scenarios/paper_tables.toml).
        #[arg(long)]
        tables: Option<PathBuf>,
        /// Run the cells in-process instead (no IPC).
        #[arg(long)]
        in_process: bool,
        /// The chain described by the model files `chain-absolute.toml` and
        /// `chain-relative.toml` in this folder (default: models/, or the
        /// built-in model files where there is no such folder) instead of the built-in model.
        #[arg(long, value_name = "FOLDER", num_args = 0..=1, default_missing_value = MODELS)]
        model_files: Option<PathBuf>,
    },
    /// The library of machines (scenarios/machines/*.toml, each naming a model
    /// file; built in): every task with all three methods, the letters, and
    /// `check`'s prediction with its reason.
    Machines {
        /// A folder of machine scenarios (default: the built-in scenarios/machines).
        #[arg(long)]
        dir: Option<PathBuf>,
    },
    /// Writes a model file of the N-mass chain (issue 9's machine) to stdout.
    Nchain {
        /// N, the number of masses (3 to 32).
        #[arg(long, default_value_t = 5)]
        masses: usize,
    },
    /// Writes `ctc_samples.h`, the samples for C and C++ drivers as this build
    /// lays them out, to stdout (`ctc header > include/ctc_samples.h`).
    Header,
    /// Pictures (PNG and SVG) of a run in the paper's Fig. 2 layout, of Fig. 2
    /// itself (`--fig2`), or of latency distributions (`--hgrm`).
    Plot(PlotArgs),
    /// Letters A/B/C over a grid of two scenario fields (default K_P and K_D), in
    /// parallel, written as CSV and a heat map.
    Sweep(SweepArgs),
    /// Is this machine ready for a real-time run? Kernel, RT throttling,
    /// governor, isolated cores, SMT siblings, limits, timer slack,
    /// clocksource, each with what to change; then timer wake-up lateness on
    /// the chosen cores (the floor the plant's tick can reach). Exit code 0
    /// when it could measure, whatever it found.
    Doctor {
        /// The cores to check and measure on (plant, controller).
        #[arg(long, value_delimiter = ',', default_value = "0,1")]
        cores: Vec<usize>,
        /// How long to measure (s).
        #[arg(long, default_value_t = 5.0)]
        seconds: f64,
        /// Wake-up interval of the measurement (us).
        #[arg(long, default_value_t = 1000)]
        interval_us: u64,
        /// Measure under SCHED_FIFO at this priority, idle CPUs kept polling (as the loop with `--rt-priority`).
        #[arg(long)]
        rt_priority: Option<i32>,
        /// Also run the reference loop at this rate (Hz): the thinnest loop of the
        /// plant and controller's shape, hybrid waits, on the first two cores.
        #[arg(long)]
        rate: Option<u32>,
    },
}

fn main() -> ExitCode {
    match Cli::parse().command {
        Command::Run {
            scenario,
            set,
            mode,
            wait,
            plant_wait,
            loop_name,
            cores,
            rt_priority,
            csv,
            mcap,
            hgrm_dir,
            timeline,
            reports,
            transport,
            tls_dir,
            insecure,
        } => {
            let transport = match (transport, tls_dir, insecure) {
                (TransportKind::Iceoryx2, None, false) => LaunchTransport::Iceoryx2,
                (TransportKind::Iceoryx2, _, _) => {
                    return fail(
                        "--tls-dir and --insecure are zenoh options: add --transport zenoh",
                        2,
                    )
                }
                (TransportKind::Zenoh, _, _) if !ctc_shared::transport::ZENOH_BUILT => {
                    return fail(
                        "--transport zenoh: this build has no zenoh transport; \
                         build with `cargo build --release --features zenoh`",
                        2,
                    )
                }
                (TransportKind::Zenoh, Some(dir), false) => {
                    LaunchTransport::Zenoh { tls_dir: Some(dir) }
                }
                (TransportKind::Zenoh, None, true) => {
                    eprintln!("ctc: warning: --insecure: the loop runs over zenoh without TLS");
                    LaunchTransport::Zenoh { tls_dir: None }
                }
                (TransportKind::Zenoh, None, false) => {
                    return fail(
                        "--transport zenoh needs --tls-dir DIR (mutual TLS) or --insecure",
                        2,
                    )
                }
                (TransportKind::Zenoh, Some(_), true) => {
                    return fail("--tls-dir and --insecure exclude each other", 2)
                }
            };
            let document = match document(scenario, &set) {
                Ok(d) => d,
                Err(code) => return code,
            };
            let binaries = match Binaries::locate() {
                Ok(b) => b,
                Err(e) => return fail(e, 2),
            };
            let loop_name = loop_name
                .unwrap_or_else(|| ctc::launch::unique_loop_name(&document.scenario().name));
            eprintln!("ctc: loop `{loop_name}` (watch it with `ctc monitor {loop_name}`)");
            let mut launch = LaunchBuilder::new(binaries, document)
                .controller_wait(wait)
                .plant_wait(plant_wait)
                .transport(transport);
            if let Some(mode) = mode {
                launch = launch.mode(mode);
            }
            launch = launch.loop_name(loop_name);
            match cores.as_deref() {
                None => {}
                Some([p, c]) => launch = launch.cores(*p, *c),
                Some(other) => {
                    return fail(
                        format!("--cores {other:?}: expected two cores, plant then controller, e.g. `--cores 0,1`"),
                        2,
                    )
                }
            }
            if let Some(priority) = rt_priority {
                launch = launch.rt_priority(priority);
            }
            if let Some(csv) = &csv {
                launch = launch.csv(csv);
            }
            if let Some(mcap) = &mcap {
                launch = launch.mcap(mcap);
            }
            if let Some(dir) = &hgrm_dir {
                launch = launch.hgrm_dir(dir);
            }
            if let Some(path) = &timeline {
                launch = launch.timeline(path);
            }
            match launch.run() {
                Ok(run) => {
                    print!("{run}");
                    if let Some(csv) = csv {
                        println!("  trajectory written to {}", csv.display());
                    }
                    if let Some(mcap) = mcap {
                        println!("  recording written to {}", mcap.display());
                    }
                    if let Some(dir) = hgrm_dir {
                        println!("  histograms written to {}", dir.display());
                    }
                    if let Some(path) = timeline {
                        match run.mark_timeline(&path) {
                            Ok(()) => println!(
                                "  deadline timeline written to {} (controller stalls marked)",
                                path.display()
                            ),
                            Err(e) => {
                                println!("  deadline timeline written to {}", path.display());
                                eprintln!("ctc: warning: controller stalls not marked: {e}");
                            }
                        }
                    }
                    if let Some(dir) = reports {
                        match run.write_reports(&dir) {
                            Ok(()) => println!("  reports written to {}", dir.display()),
                            Err(e) => return fail(e, 1),
                        }
                    }
                    ExitCode::SUCCESS
                }
                Err(e) => fail(e, 1),
            }
        }
        Command::Simulate {
            scenario,
            set,
            csv,
            mcap,
        } => {
            let document = match document(scenario, &set) {
                Ok(d) => d,
                Err(code) => return code,
            };
            let scenario = document.scenario();
            let report = ctc::run(scenario);
            println!("{}", summary(scenario, &report));
            if let Some(csv) = csv {
                if let Err(e) = report.trace.write_csv(&csv) {
                    eprintln!("error: {}: cannot write CSV: {e}", csv.display());
                    return ExitCode::FAILURE;
                }
                println!("trajectory written to {}", csv.display());
            }
            if let Some(mcap) = mcap {
                let text = document.text();
                let info = ctc_record::RunInfo {
                    recorder: "ctc simulate",
                    mode: "in-process",
                    scenario_text: &text,
                };
                if let Err(e) =
                    ctc_record::write(&mcap, scenario, &info, &report.trace, &report.periods)
                {
                    return fail(e, 1);
                }
                println!("recording written to {}", mcap.display());
            }
            ExitCode::SUCCESS
        }
        Command::Monitor {
            loop_name,
            list,
            text,
            seconds,
        } => monitor_command(loop_name, list, text, seconds),
        Command::Scenarios => {
            let names = ctc::shipped::scenario_names();
            let width = names.iter().map(|n| n.len()).max().unwrap_or(0);
            for name in names {
                match ctc::shipped::document(Some(std::path::Path::new(name))) {
                    Ok(d) => {
                        let s = d.scenario();
                        let n = s.sizes().n;
                        let model = match &s.model {
                            ctc_shared::scenario::ModelSpec::File { model } => {
                                format!("file {}", model.path.display())
                            }
                            _ => s.model_kind().to_string(),
                        };
                        println!(
                            "{name:<width$} {model} ({} coordinates, n = {n}), task {}, {}, {} at h = {} s for {} s",
                            s.coordinate_set().key(),
                            s.task_key(),
                            s.controller.method.key(),
                            s.control_loop.mode.key(),
                            s.h,
                            s.horizon
                        );
                    }
                    Err(e) => return fail(e, 1),
                }
            }
            println!(
                "(and the tables file {}, for `ctc table`; the model files {}, for `ctc plot --model NAME`; \
                 `ctc run NAME` runs a scenario by name, a machine also by its last part, a path still works)",
                ctc::shipped::TABLES,
                ctc::shipped::model_names().join(", ")
            );
            ExitCode::SUCCESS
        }
        Command::Replay {
            file,
            set,
            csv,
            out,
            intact,
        } => replay_command(&file, &set, csv, out, intact),
        Command::Check {
            scenario,
            set,
            tables,
        } => {
            if tables {
                return check_tables();
            }
            match document(scenario, &set) {
                Ok(d) => {
                    print!("{}", ctc::check::check(d.scenario()));
                    ExitCode::SUCCESS
                }
                Err(code) => code,
            }
        }
        Command::Plot(args) => plot_command(args),
        Command::Sweep(args) => sweep_command(args),
        Command::Doctor {
            cores,
            seconds,
            interval_us,
            rt_priority,
            rate,
        } => {
            if rate == Some(0) {
                return fail("--rate 0: must be at least 1 Hz", 2);
            }
            if !(seconds.is_finite() && seconds > 0.0) {
                return fail(
                    format!("--seconds {seconds}: must be a positive number of seconds"),
                    2,
                );
            }
            if interval_us == 0 {
                return fail("--interval-us 0: must be at least 1 us", 2);
            }
            let options = ctc::doctor::FloorOptions {
                interval: std::time::Duration::from_micros(interval_us),
                duration: std::time::Duration::from_secs_f64(seconds),
                rt_priority,
            };
            let diagnosis = ctc::doctor::diagnose(&cores, options, rate);
            print!("{diagnosis}");
            let reference_ok = diagnosis.reference.as_ref().is_none_or(|(_, r)| r.is_ok());
            if diagnosis.floors.is_ok() && reference_ok {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            }
        }
        Command::Machines { dir } => {
            let scenarios = match dir {
                Some(dir) => ctc::machines::load(&dir),
                None => ctc::shipped::machines(),
            };
            let scenarios = match scenarios {
                Ok(s) => s,
                Err(e) => return fail(e, 2),
            };
            let cells: Vec<_> = scenarios.iter().flat_map(ctc::machines::evaluate).collect();
            print!("{}", ctc::machines::format(&cells));
            ExitCode::SUCCESS
        }
        Command::Nchain { masses } => {
            match ctc_shared::model::file::nchain::model_file(
                &ctc_shared::model::nchain::NChainParameters::canonical(masses),
            ) {
                Ok(text) => {
                    print!("{text}");
                    ExitCode::SUCCESS
                }
                Err(e) => fail(e, 2),
            }
        }
        Command::Header => {
            print!("{}", ctc_shared::sample::C_HEADER);
            ExitCode::SUCCESS
        }
        Command::Table {
            tables,
            in_process,
            model_files,
        } => {
            let spec = match ctc::shipped::tables(tables.as_deref()) {
                Ok(s) => s,
                Err(e) => return fail(e, 2),
            };
            // A folder on disk by its absolute path, as the in-process cells
            // read it (the processes' cells name it in a scenario elsewhere);
            // one that is not there names the built-in model files.
            let model_files = model_files.map(|f| std::fs::canonicalize(&f).unwrap_or(f));
            let results = match (in_process, &model_files) {
                (true, Some(folder)) => ctc::table::evaluate_files(&spec, folder, in_process_cell)
                    .map_err(|e| ctc::LaunchError::from(ctc::DocumentError::from(e))),
                (true, None) => ctc::table::evaluate(&spec, |s| Ok(in_process_cell(s))),
                (false, _) => match Binaries::locate() {
                    Ok(binaries) => ctc::table::evaluate_through_processes(
                        &spec,
                        &binaries,
                        model_files.as_deref(),
                    ),
                    Err(e) => Err(e),
                },
            };
            let results = match results {
                Ok(r) => r,
                Err(e) => return fail(e, 1),
            };
            let how = if in_process {
                "in-process"
            } else {
                "two processes, lockstep"
            };
            println!("({how})");
            print!("{}", ctc::table::format(&results));
            if results.iter().all(|r| r.matches()) {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            }
        }
    }
}

/// Predicted letters of the 24 cells beside the paper's and the in-process runs'.
fn check_tables() -> ExitCode {
    let spec = match ctc::shipped::tables(None) {
        Ok(s) => s,
        Err(e) => return fail(e, 2),
    };
    let mut agree = 0;
    for cell in &spec.cells {
        let scenario = spec
            .base
            .with_cell(cell.coordinates, cell.task, cell.method);
        let report = ctc::check::check(&scenario);
        let Some(prediction) = report.methods.iter().find(|m| m.method == cell.method) else {
            continue;
        };
        let ran = ctc::run(&scenario).letter;
        let ok = prediction.predicted == Some(cell.expected) && prediction.predicted == Some(ran);
        agree += ok as usize;
        println!(
            "{:<40} predicted {} paper {} run {} {}\n    {}",
            scenario.name,
            ctc::check::verdict(prediction.predicted),
            cell.expected,
            ran,
            if ok { "" } else { "MISMATCH" },
            prediction.reason
        );
    }
    println!(
        "{agree} of {} predictions agree with the paper and the runs",
        spec.cells.len()
    );
    if agree == spec.cells.len() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}

/// The scenario file or shipped name (default: canonical) with the `--set` assignments applied.
fn document(path: Option<PathBuf>, set: &[String]) -> Result<ScenarioDocument, ExitCode> {
    let mut document = ctc::shipped::document(path.as_deref()).map_err(|e| fail(e, 2))?;
    for assignment in set {
        document.assign(assignment).map_err(|e| fail(e, 2))?;
    }
    Ok(document)
}

/// `ctc monitor`: exit 0 done, 1 a runtime failure, 2 bad arguments,
/// 3 refused (the loop has its monitors), 4 no such loop running (or it has
/// ended: its monitor service is left over).
fn monitor_command(
    loop_name: Option<String>,
    list: bool,
    text: bool,
    seconds: Option<f64>,
) -> ExitCode {
    use ctc_shared::monitor::{list_loops, MonitorError, MonitorLink};
    use std::io::IsTerminal;
    if list {
        return match list_loops() {
            Ok(loops) => {
                print!("{}", ctc::monitor::list_table(&loops));
                ExitCode::SUCCESS
            }
            Err(e) => fail(e, 1),
        };
    }
    let Some(loop_name) = loop_name else {
        return fail("ctc monitor: name a loop, or --list the running ones", 2);
    };
    if let Some(s) = seconds.filter(|s| !(s.is_finite() && *s > 0.0)) {
        return fail(
            format!("--seconds {s}: expected a positive number of seconds"),
            2,
        );
    }
    if !text && !std::io::stdout().is_terminal() {
        return fail(
            "ctc monitor: the terminal UI needs a terminal; use --text for a pipe or a log",
            2,
        );
    }
    let link = match MonitorLink::attach(&loop_name) {
        Ok(link) => link,
        Err(
            e @ (MonitorError::NoSuchLoop(_) | MonitorError::NoMirror(_) | MonitorError::Ended(_)),
        ) => return fail(e, 4),
        Err(e @ MonitorError::TooManyMonitors(_)) => return fail(e, 3),
        Err(e) => return fail(e, 1),
    };
    let result = if text {
        ctc::monitor::run_text(&link, seconds, &mut std::io::stdout().lock())
    } else {
        ctc::monitor::run_tui(&link, seconds)
    };
    match result {
        Ok(view) => {
            if !text {
                println!("{}", ctc::monitor::text_line(&view));
            }
            ExitCode::SUCCESS
        }
        Err(e) => fail(format!("ctc monitor: {e}"), 1),
    }
}

fn fail(e: impl std::fmt::Display, code: u8) -> ExitCode {
    eprintln!("error: {e}");
    ExitCode::from(code)
}

fn in_process_cell(s: &Scenario) -> (Letter, String) {
    let r = ctc::run(s);
    (r.letter, detail(&r))
}

fn detail(r: &ctc::RunReport) -> String {
    ctc::runner::describe(r)
}

fn summary(s: &Scenario, r: &ctc::RunReport) -> String {
    format!(
        "{}: {} {} {} {} (in-process)\n  letter {}  ({})\n  steps {}  final |sigma| {:.3e} m  max plant drift {:.1e}  max Newton iterations {}",
        s.name,
        s.model_kind(),
        s.coordinate_set().key(),
        s.task_key(),
        s.controller.method.key(),
        r.letter,
        detail(r),
        r.steps,
        r.final_sigma.abs(),
        r.max_drift,
        r.max_iterations
    )
}

/// `ctc plot`: a run in the paper's Fig. 2 layout, Fig. 2 itself, or latency distributions.
#[derive(clap::Args)]
struct PlotArgs {
    /// Scenario file or shipped name (default: canonical); run in-process unless --csv or --mcap is given.
    scenario: Option<PathBuf>,
    /// Change a field first, e.g. `--set controller.kp=100` (repeatable).
    #[arg(long = "set", value_name = "FIELD=VALUE")]
    set: Vec<String>,
    /// Plot this trajectory CSV (from `ctc run --csv` or `ctc simulate --csv`) instead of
    /// running; a scenario given too only names the coordinates.
    #[arg(long, conflicts_with_all = ["fig2", "hgrm", "mcap"])]
    csv: Option<PathBuf>,
    /// Plot this recording (from `--mcap`) as a CSV is plotted.
    #[arg(long, conflicts_with_all = ["fig2", "hgrm"])]
    mcap: Option<PathBuf>,
    /// The paper's Fig. 2: non-collocated type 1, 2-step MLM; left relative
    /// coordinates (an A), right absolute coordinates (a B).
    #[arg(long, conflicts_with = "hgrm")]
    fig2: bool,
    /// Latency percentile distribution (.hgrm) to overlay, `FILE` or `LABEL=FILE` (repeatable).
    #[arg(long, value_name = "[LABEL=]FILE", conflicts_with_all = ["scenario", "set"])]
    hgrm: Vec<String>,
    /// Title of the latency picture.
    #[arg(long, requires = "hgrm")]
    title: Option<String>,
    /// A realtime run's deadline timeline (`ctc run --timeline FILE`):
    /// tick lateness, round trip and every missed deadline over time.
    #[arg(long, conflicts_with_all = ["fig2", "hgrm", "csv", "mcap"])]
    timeline: Option<PathBuf>,
    /// A sketch of a model file's machine in its reference configuration.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["fig2", "hgrm", "csv", "timeline", "scenario", "set"])]
    model: Option<PathBuf>,
    /// Writes STEM.png and STEM.svg (default: fig2, latency, the model's or the scenario's name).
    #[arg(long, value_name = "STEM")]
    out: Option<PathBuf>,
}

/// `ctc sweep`: letters over a grid of two scenario fields.
#[derive(clap::Args)]
struct SweepArgs {
    /// Scenario file, or the name of a shipped one (default: canonical).
    scenario: Option<PathBuf>,
    /// Change a field first, e.g. `--set controller.method=two-step-mlm` (repeatable).
    #[arg(long = "set", value_name = "FIELD=VALUE")]
    set: Vec<String>,
    /// The x axis: a dotted scenario field and its values.
    #[arg(long, value_name = "FIELD=FROM:TO:COUNT[:lin|:log]", default_value = SWEEP_X)]
    x: ctc::sweep::Axis,
    /// The y axis.
    #[arg(long, value_name = "FIELD=FROM:TO:COUNT[:lin|:log]", default_value = SWEEP_Y)]
    y: ctc::sweep::Axis,
    /// Horizon of every cell in seconds (default: the scenario's).
    #[arg(long)]
    horizon: Option<f64>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// Writes STEM.csv, STEM.png and STEM.svg.
    #[arg(long, value_name = "STEM", default_value = "sweep")]
    out: PathBuf,
}

/// The default grid: 17 x 15 cells in steps of sqrt(2), through the canonical
/// K_P = K_D = 4; a few seconds on 2 cores at the 15 s horizon.
const SWEEP_X: &str = "controller.kp=1:256:17:log";
const SWEEP_Y: &str = "controller.kd=0.5:64:15:log";

fn plot_command(args: PlotArgs) -> ExitCode {
    use ctc::plot::{coordinate_names, RunColumn};

    if let Some(path) = &args.model {
        let model = match ctc::shipped::model_file(path) {
            Ok(m) => m,
            Err(e) => return fail(e, 2),
        };
        let stem = args
            .out
            .unwrap_or_else(|| PathBuf::from(path.file_stem().unwrap_or_default()));
        return match ctc::sketch::write_sketch(&model, &stem) {
            Ok(written) => {
                println!("{}: sketch written to {written}", model.name);
                ExitCode::SUCCESS
            }
            Err(e) => fail(e, 1),
        };
    }
    if let Some(path) = &args.timeline {
        let timeline = match ctc::timeline_plot::Timeline::load(path) {
            Ok(t) => t,
            Err(e) => return fail(e, 2),
        };
        // The deadline line needs the scenario's h: the given scenario, else the canonical one.
        let document = match document(args.scenario.clone(), &args.set) {
            Ok(d) => d,
            Err(code) => return code,
        };
        let deadline_us = document.scenario().h * ctc_plant::serve::DEADLINE_FRACTION * 1e6;
        let stem = args
            .out
            .unwrap_or_else(|| path.with_extension("").to_path_buf());
        return match ctc::timeline_plot::write_timeline(&timeline, Some(deadline_us), &stem) {
            Ok(written) => {
                println!(
                    "{} periods, {} missed ({} machine stalls); timeline written to {written}",
                    timeline.points.len(),
                    timeline.misses(),
                    timeline.stalls()
                );
                ExitCode::SUCCESS
            }
            Err(e) => fail(e, 1),
        };
    }
    if !args.hgrm.is_empty() {
        let mut histograms = Vec::with_capacity(args.hgrm.len());
        for argument in &args.hgrm {
            match ctc::latency_plot::Hgrm::load_labelled(argument) {
                Ok(h) => histograms.push(h),
                Err(e) => return fail(e, 2),
            }
        }
        let stem = args.out.unwrap_or_else(|| PathBuf::from("latency"));
        let title = args
            .title
            .unwrap_or_else(|| "latency percentile distribution".to_string());
        return match ctc::latency_plot::write_latency(&histograms, &title, &stem) {
            Ok(written) => {
                println!("latency distributions written to {written}");
                ExitCode::SUCCESS
            }
            Err(e) => fail(e, 1),
        };
    }
    let given = args.scenario.is_some() || !args.set.is_empty();
    let document = match document(args.scenario, &args.set) {
        Ok(d) => d,
        Err(code) => return code,
    };
    let scenario = document.scenario();
    let (columns, default_stem) = if args.fig2 {
        let columns = ctc::plot::fig2_columns(scenario);
        for c in &columns {
            println!("{}", c.title);
        }
        (columns, "fig2".to_string())
    } else if let Some(csv) = args.csv.as_ref().or(args.mcap.as_ref()) {
        let trace = if args.mcap.is_some() {
            ctc_record::read(csv)
                .map(|r| r.trace())
                .map_err(|e| e.to_string())
        } else {
            ctc::plot::read_trace_csv(csv).map_err(|e| e.to_string())
        };
        let trace = match trace {
            Ok(t) => t,
            Err(e) => return fail(e, 2),
        };
        let title = csv.file_name().map_or_else(
            || csv.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        );
        let n = trace.row(0).map_or(0, |r| r.q.len());
        let coordinates = if given && scenario.sizes().n == n {
            coordinate_names(scenario)
        } else {
            (0..n).map(|i| format!("q{i}")).collect()
        };
        let stem = csv.with_extension("").display().to_string();
        (
            vec![RunColumn {
                title,
                coordinates,
                trace,
            }],
            stem,
        )
    } else {
        let report = ctc::run(scenario);
        println!("{}", summary(scenario, &report));
        (
            vec![RunColumn::from_run(scenario, &report)],
            scenario.name.clone(),
        )
    };
    let stem = args.out.unwrap_or_else(|| PathBuf::from(default_stem));
    match ctc::plot::write_runs(&columns, &stem) {
        Ok(written) => {
            println!("written to {written}");
            ExitCode::SUCCESS
        }
        Err(e) => fail(e, 1),
    }
}

fn sweep_command(args: SweepArgs) -> ExitCode {
    use std::io::{IsTerminal, Write};

    let mut document = match document(args.scenario, &args.set) {
        Ok(d) => d,
        Err(code) => return code,
    };
    if let Some(horizon) = args.horizon {
        if let Err(e) = document.set("timing.horizon", &format!("{horizon:e}")) {
            return fail(e, 2);
        }
    }
    let pool = match rayon::ThreadPoolBuilder::new()
        .num_threads(args.jobs.unwrap_or(0))
        .build()
    {
        Ok(p) => p,
        Err(e) => return fail(e, 2),
    };
    let cells = args.x.count * args.y.count;
    eprintln!(
        "sweep: {} cells ({} x {}) of {} on {} threads",
        cells,
        args.x,
        args.y,
        document.scenario().name,
        pool.current_num_threads()
    );
    let start = std::time::Instant::now();
    let terminal = std::io::stderr().is_terminal();
    let every = (cells / 10).max(1);
    let progress = |done: usize, total: usize| {
        if terminal {
            eprint!(
                "\r  {done}/{total} cells  {:.1} s",
                start.elapsed().as_secs_f64()
            );
            let _ = std::io::stderr().flush();
        } else if done.is_multiple_of(every) || done == total {
            eprintln!(
                "  {done}/{total} cells  {:.1} s",
                start.elapsed().as_secs_f64()
            );
        }
    };
    let result = pool.install(|| ctc::sweep::sweep(&document, &args.x, &args.y, &progress));
    if terminal {
        eprintln!();
    }
    let sweep = match result {
        Ok(s) => s,
        Err(e) => return fail(e, 2),
    };
    let seconds = start.elapsed().as_secs_f64();
    let csv = ctc::picture::with_suffix(&args.out, "csv");
    if let Err(e) = sweep.write_csv(&csv) {
        return fail(e, 1);
    }
    let written = match sweep.write_picture(&args.out) {
        Ok(w) => w,
        Err(e) => return fail(e, 1),
    };
    let [a, b, c] = sweep.counts();
    println!("{}", sweep.title());
    println!(
        "  {cells} cells in {seconds:.1} s: {a} A, {b} B, {c} C\n  cells written to {}\n  heat map written to {written}",
        csv.display()
    );
    ExitCode::SUCCESS
}

fn replay_command(
    file: &std::path::Path,
    set: &[String],
    csv: Option<PathBuf>,
    out: Option<PathBuf>,
    intact: bool,
) -> ExitCode {
    let replayed = if intact {
        ctc::replay::replay_intact(file, set)
    } else {
        ctc::replay::replay(file, set)
    };
    let replay = match replayed {
        Ok(r) => r,
        Err(e @ ctc::replay::ReplayError::Record(ctc_record::RecordError::Truncated(_))) => {
            eprintln!("error: {e}\n  (`ctc replay --intact` replays what is before the cut)");
            return ExitCode::from(2);
        }
        Err(e) => return fail(e, 2),
    };
    if let Some(cut) = replay.truncated() {
        eprintln!("ctc: warning: {cut}; replaying what is before the cut");
    }
    print!("{replay}");
    let stem = out.unwrap_or_else(|| {
        let name = file
            .file_stem()
            .map_or("replay".into(), |n| n.to_string_lossy().into_owned());
        file.with_file_name(format!("{name}-replay"))
    });
    let csv = csv.or_else(|| (!set.is_empty()).then(|| ctc::picture::with_suffix(&stem, "csv")));
    if let Some(csv) = &csv {
        if let Err(e) = replay.write_csv(csv) {
            return fail(e, 1);
        }
        println!(
            "  recorded and replayed answers written to {}",
            csv.display()
        );
    }
    if !set.is_empty() {
        match ctc::plot::write_runs(&replay.columns(), &stem) {
            Ok(written) => println!("  both written to {written}"),
            Err(e) => return fail(e, 1),
        }
        return ExitCode::SUCCESS;
    }
    if replay.reproduces() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}
