//! `ctc run`: one scenario through the plant and controller processes, one summary.

use std::path::PathBuf;
use std::process::ExitCode;

use super::{document, fail};
use crate::doctor::reference::{run_reference, ReferenceOptions, ReferenceRun, ReferenceWait};
use crate::launch::{Binaries, LaunchBuilder, LaunchTransport, PlantKind};
use ctc_shared::scenario::LoopMode;
use ctc_shared::steal::StealSnapshot;
use ctc_shared::transport::{TransportKind, Wait};

#[derive(clap::Args)]
pub struct Args {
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
    /// How the plant waits for its tick and the commands: hybrid, spin or event
    /// (the MuJoCo plant: spin, else the event).
    #[arg(long, default_value = "hybrid")]
    plant_wait: Wait,
    /// Loop name (default: unique, from the scenario's name).
    #[arg(long)]
    loop_name: Option<String>,
    /// Pin the plant and the controller: `--cores 0,1` (default: the first
    /// two cores this process may use, when it may use two).
    #[arg(long, value_delimiter = ',')]
    cores: Option<Vec<usize>>,
    /// SCHED_FIFO priority for both processes (with mlockall; idle CPUs kept
    /// polling: /dev/cpu_dma_latency held at 0). Default: 80 when the machine
    /// grants SCHED_FIFO.
    #[arg(long)]
    rt_priority: Option<i32>,
    /// Do not pin the two processes (the default pins them to two cores).
    #[arg(long, conflicts_with = "cores")]
    no_pin: bool,
    /// Do not use SCHED_FIFO even when granted.
    #[arg(long, conflicts_with = "rt_priority")]
    no_rt: bool,
    /// Do not hold /dev/cpu_dma_latency at 0 for the run (idle CPUs may
    /// then halt, and a halted vCPU wakes late for its timer).
    #[arg(long)]
    no_latency_hold: bool,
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
    /// The plant: the project's (`rust`), or MuJoCo through the Python
    /// package `ctc_plant` (`mujoco`; URDF scenarios; needs
    /// `python3 -m pip install ./python mujoco`, or CTC_PYTHON naming a
    /// Python that has it).
    #[arg(long, value_enum, default_value = "rust")]
    plant: PlantKind,
    /// Realtime: right after the run, run the reference loop (the thinnest
    /// loop of the same shape, no project code in its timing path) for as
    /// long, at the same rate, waits, cores and priority, and hold the
    /// run's misses against its.
    #[arg(long)]
    reference: bool,
}

pub fn run(args: Args) -> ExitCode {
    let Args {
        scenario,
        set,
        mode,
        wait,
        plant_wait,
        loop_name,
        cores,
        rt_priority,
        no_pin,
        no_rt,
        no_latency_hold,
        csv,
        mcap,
        hgrm_dir,
        timeline,
        reports,
        transport,
        tls_dir,
        insecure,
        plant,
        reference,
    } = args;
    let transport = match LaunchTransport::from_flags(transport, tls_dir, insecure) {
        Ok(t) => t,
        Err(e) => return fail(e, 2),
    };
    if transport == (LaunchTransport::Zenoh { tls_dir: None }) {
        eprintln!("ctc: warning: --insecure: the loop runs over zenoh without TLS");
    }
    let document = match document(scenario, &set) {
        Ok(d) => d,
        Err(code) => return code,
    };
    let h = document.scenario().h;
    let binaries = match Binaries::locate() {
        Ok(b) => b,
        Err(e) => return fail(e, 2),
    };
    let loop_name =
        loop_name.unwrap_or_else(|| crate::launch::unique_loop_name(&document.scenario().name));
    eprintln!("ctc: loop `{loop_name}` (watch it with `ctc monitor {loop_name}`)");
    let mut launch = LaunchBuilder::new(binaries, document)
        .controller_wait(wait)
        .plant_wait(plant_wait)
        .transport(transport)
        .plant(plant);
    if let Some(mode) = mode {
        launch = launch.mode(mode);
    }
    launch = launch.loop_name(loop_name);
    let cores = match cores.as_deref() {
        None => None,
        Some([p, c]) => Some((*p, *c)),
        Some(other) => {
            return fail(
                format!(
                "--cores {other:?}: expected two cores, plant then controller, e.g. `--cores 0,1`"
            ),
                2,
            )
        }
    };
    // What the machine grants, unless declined; held (the latency request) until the end.
    let declined = crate::grants::Declined {
        pin: no_pin,
        rt: no_rt,
        latency_hold: no_latency_hold,
    };
    let grants = crate::grants::take(declined, cores, rt_priority);
    for note in &grants.notes {
        eprintln!("ctc: {note}");
    }
    if let Some((p, c)) = grants.cores {
        launch = launch.cores(p, c);
    }
    if let Some(priority) = grants.rt_priority {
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
    let steal_before = StealSnapshot::now();
    let run = match launch.run() {
        Ok(run) => run,
        Err(e) => return fail(e, 1),
    };
    let steal_after = StealSnapshot::now();
    print!("{run}");
    println!("  machine: {}", grants.notes.join("; "));
    if let Some(line) = steal_line(&steal_before, &steal_after, grants.cores) {
        println!("{line}");
    }
    if reference {
        match &run.plant.deadlines {
            Some(d) => {
                let options = ReferenceOptions {
                    rate_hz: (1.0 / h).round() as u32,
                    seconds: d.seconds,
                    wait: match wait {
                        Wait::Spin => ReferenceWait::Spin,
                        Wait::Event => ReferenceWait::Event,
                        Wait::Hybrid => ReferenceWait::Hybrid,
                    },
                    cores: grants.cores.map(|(p, c)| [p, c]),
                    rt_priority: grants.rt_priority,
                    margin_ns: 100_000,
                };
                eprintln!(
                    "ctc: the reference loop, {:.1} s at {} Hz",
                    options.seconds, options.rate_hz
                );
                match run_reference(&options) {
                    Ok(r) => println!("{}", reference_line(d.misses, &r)),
                    Err(e) => println!("  reference loop: not measured: {e}"),
                }
            }
            None => println!("  reference loop: not run (a lockstep run has no deadlines)"),
        }
    }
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

/// The reference loop's figure beside the run's `misses`.
fn reference_line(misses: u64, r: &ReferenceRun) -> String {
    let ratio = r
        .ratio_of(misses)
        .map_or("the reference missed none".to_string(), |x| {
            format!("{x:.2} x the reference's")
        });
    format!(
        "  reference loop (same rate, waits, cores and priority, right after the run): {} missed of {} \
         ({:.4} %){}; this run's {misses} misses are {ratio}",
        r.misses,
        r.periods,
        r.miss_percent(),
        if r.refused.is_empty() {
            String::new()
        } else {
            format!(", refused: {}", r.refused.join("; "))
        }
    )
}

/// The steal time of the loop's cores (all of them when not pinned) over the run.
fn steal_line(
    before: &StealSnapshot,
    after: &StealSnapshot,
    cores: Option<(usize, usize)>,
) -> Option<String> {
    let cpus: Vec<usize> = match cores {
        Some((p, c)) if p == c => vec![p],
        Some((p, c)) => vec![p, c],
        None => (0..1024)
            .filter(|&c| after.ms_since(before, c).is_some())
            .collect(),
    };
    let parts: Vec<String> = cpus
        .iter()
        .filter_map(|&c| {
            after
                .ms_since(before, c)
                .map(|ms| format!("{ms:.0} ms on core {c}"))
        })
        .collect();
    (!parts.is_empty()).then(|| {
        format!(
            "  steal: the host took {} during the run (/proc/stat, in 10 ms ticks; \
             a held vCPU is on no run queue, so the kernel's evidence above cannot see it)",
            parts.join(", ")
        )
    })
}
