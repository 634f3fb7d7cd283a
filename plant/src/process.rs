//! The plant process: the simulator (or any `PlantDriver`) on one end of a loop.
//! Its command line and run, here so that the tests can wrap them
//! (tests/src/bin/); the `plant` binary is `main(Args::parse())`. The
//! options and steps it shares with the controller are in
//! `ctc_shared::process`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use crate::driver::SimulatedPlant;
use crate::serve::{PlantLoop, PlantOptions};
use crate::Simulator;
use ctc_shared::monitor::Mirror;
use ctc_shared::process::{self, ProcessArgs};
use ctc_shared::rt;
use ctc_shared::scenario::{LoopMode, Scenario};
use ctc_shared::transport::{LoopIdentity, PlantEndpoint, TransportArgs, Wait, WithPlantEnd};

#[derive(clap::Parser)]
#[command(version, about = "The plant of a computed torque control loop")]
pub struct Args {
    #[command(flatten)]
    common: ProcessArgs,
    /// Timing mode, lockstep or realtime; default: the scenario's loop.mode.
    #[arg(long)]
    mode: Option<LoopMode>,
    /// How to wait for the tick and the commands: hybrid (sleep, then spin
    /// to the tick; spin, then the event for the command), spin or event.
    #[arg(long, default_value = "hybrid")]
    wait: Wait,
    /// How long to wait for the controller to connect (s).
    #[arg(long, default_value_t = 10.0)]
    connect_timeout: f64,
    /// Lockstep: how long to wait for one command (s).
    #[arg(long, default_value_t = 5.0)]
    command_timeout: f64,
    /// Write the trajectory as CSV.
    #[arg(long)]
    csv: Option<PathBuf>,
    /// Write the run as MCAP (state, command, applied input, latency and
    /// deadline channels, the scenario attached) for Foxglove, `ctc plot`
    /// and `ctc replay`. Written after the loop from what it kept in memory.
    #[arg(long)]
    mcap: Option<PathBuf>,
    /// Realtime: write the per-period timeline (tick lateness, round trip,
    /// misses, machine stalls) as CSV, for `ctc plot --timeline`.
    #[arg(long)]
    timeline: Option<PathBuf>,
    #[command(flatten)]
    pub transport: TransportArgs,
}

/// The plant process with its command line parsed: what `main` of the
/// `plant` binary runs (and the tests' wrapper of it, with the test fault
/// layer set in `args.transport`).
pub fn main(args: Args) -> ExitCode {
    let started = match process::start(WHO, &args.common, &args.transport) {
        Ok(started) => started,
        Err(code) => return code,
    };
    let scenario = &started.scenario;
    let loop_name = &started.loop_name;
    let mode = args.mode.unwrap_or(scenario.control_loop.mode);
    let serve = Serve {
        args: &args,
        scenario,
        scenario_text: &started.scenario_text,
        loop_name,
        mode,
    };
    match args.transport.plant(
        loop_name,
        LoopIdentity::of_plant(scenario),
        args.wait,
        serve,
    ) {
        Ok(code) => code,
        Err(e) => process::no_transport(WHO, e),
    }
}

/// The plant's name in its messages.
const WHO: &str = "plant";

/// The plant's run once it has its end of the loop, whatever the transport.
struct Serve<'a> {
    args: &'a Args,
    scenario: &'a Scenario,
    scenario_text: &'a str,
    loop_name: &'a str,
    mode: LoopMode,
}

impl WithPlantEnd for Serve<'_> {
    type Output = ExitCode;

    fn with<L: PlantEndpoint>(self, link: &L) -> ExitCode {
        let Serve {
            args,
            scenario,
            scenario_text,
            loop_name,
            mode,
        } = self;
        let wait = link.wait();
        // The read-only mirror for `ctc monitor`; the loop runs without it if it cannot be had.
        let mirror = match Mirror::create(loop_name, scenario, mode, wait.key()) {
            Ok(mirror) => Some(mirror),
            Err(e) => {
                eprintln!("plant: warning: no monitor service: {e}");
                None
            }
        };
        if let Err(code) =
            process::wait_for_peer(WHO, "controller", link, loop_name, args.connect_timeout)
        {
            return code;
        }
        // With the peer found the transport has started its threads.
        process::enter_loop_thread(WHO, &args.common);
        if !link.model_differences().is_empty() {
            eprintln!(
                "plant: warning: the controller believes other model parameters ({}); \
                 it accepts that (--allow-model-mismatch)",
                link.model_differences().join(", ")
            );
        }
        let options = PlantOptions {
            mode,
            command_timeout: Duration::from_secs_f64(args.command_timeout),
            record_trace: args.csv.is_some() || args.mcap.is_some(),
        };
        let mut plant_loop = PlantLoop::new(
            scenario,
            SimulatedPlant(Simulator::new(scenario)),
            link,
            options,
        );
        if let Some(mirror) = &mirror {
            plant_loop.mirror_to(mirror);
        }
        if args.timeline.is_some() {
            plant_loop.keep_timeline();
        }
        if args.mcap.is_some() {
            plant_loop.keep_periods();
        }
        eprintln!("plant: {}", plant_loop.throttling_note());
        let result = plant_loop.run();
        // Whatever happened, what was recorded is written.
        let mut ok = true;
        if let Some(csv) = &args.csv {
            if let Err(e) = plant_loop.trace.write_csv(csv) {
                eprintln!("plant: error: {}: {e}", csv.display());
                ok = false;
            }
        }
        if let Some(path) = &args.mcap {
            let info = ctc_record::RunInfo {
                recorder: "plant",
                mode: mode.key(),
                scenario_text,
            };
            if let Err(e) = ctc_record::write(
                path,
                scenario,
                &info,
                &plant_loop.trace,
                plant_loop.periods(),
            ) {
                eprintln!("plant: error: {e}");
                ok = false;
            }
        }
        if let Some(path) = &args.timeline {
            if let Err(e) = plant_loop.deadlines().write_timeline_csv(path) {
                eprintln!("plant: error: {}: {e}", path.display());
                ok = false;
            }
        }
        if let Some(dir) = &args.common.hgrm_dir {
            let files = [
                (&plant_loop.round_trip, "plant_round_trip.hgrm"),
                (&plant_loop.tick_jitter, "plant_tick_jitter.hgrm"),
            ];
            ok &= process::write_histograms(WHO, dir, &files, true);
        }
        match result {
            Ok(report) => {
                // The outages the loop recorded, said after it (no writes on its path).
                for outage in &report.outages {
                    eprintln!("{}", outage.notice());
                }
                if report.outages_not_itemised > 0 {
                    eprintln!(
                        "plant: and {} more outages, not itemised",
                        report.outages_not_itemised
                    );
                }
                print!("{report}");
                if let Some(path) = &args.common.report {
                    ok &= process::write_report(WHO, path, &report);
                }
                if rt::stop_requested() {
                    eprintln!("plant: stopped by signal");
                }
                if ok {
                    ExitCode::SUCCESS
                } else {
                    ExitCode::FAILURE
                }
            }
            Err(e) => {
                eprintln!("plant: error: {e}");
                ExitCode::FAILURE
            }
        }
    }
}
