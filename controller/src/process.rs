//! The controller process: one of the three controllers on one end of a loop.
//! Its command line and run, here so that the tests can wrap them
//! (tests/src/bin/); the `controller` binary is `main(Args::parse())`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use crate::serve::{ControllerLoop, Exit};
use crate::AnyController;
use ctc_shared::rt;
use ctc_shared::scenario::Scenario;
use ctc_shared::transport::{
    ControllerEndpoint, LoopIdentity, TransportArgs, Wait, WithControllerEnd,
};

#[derive(clap::Parser)]
#[command(version, about = "The controller of a computed torque control loop")]
pub struct Args {
    /// Scenario file.
    scenario: PathBuf,
    /// Loop name (service names derive from it); default: the scenario's name.
    #[arg(long)]
    loop_name: Option<String>,
    /// How to wait for states: hybrid (sleep until shortly before the next
    /// state is due, spin, fall back to the event), spin or event.
    #[arg(long, default_value = "hybrid")]
    wait: Wait,
    /// Pin to this core.
    #[arg(long)]
    core: Option<usize>,
    /// SCHED_FIFO priority (with mlockall; idle CPUs kept polling: /dev/cpu_dma_latency held at 0).
    #[arg(long)]
    rt_priority: Option<i32>,
    /// How long to wait for the plant to connect (s).
    #[arg(long, default_value_t = 10.0)]
    connect_timeout: f64,
    /// Exit non-zero when no state arrives for this long (s).
    #[arg(long, default_value_t = 2.0)]
    state_timeout: f64,
    /// Write the histograms as .hgrm files into this folder.
    #[arg(long)]
    hgrm_dir: Option<PathBuf>,
    /// Write the report as TOML (for the launcher).
    #[arg(long)]
    report: Option<PathBuf>,
    /// Accept a plant whose model parameters differ from the scenario's
    /// (a plant that is heavier than the controller believes, on purpose).
    #[arg(long)]
    allow_model_mismatch: bool,
    #[command(flatten)]
    pub transport: TransportArgs,
}

/// The controller process with its command line parsed: what `main` of the
/// `controller` binary runs (and the tests' wrapper of it, with the test fault
/// layer set in `args.transport`).
pub fn main(args: Args) -> ExitCode {
    rt::install_stop_handler();
    let scenario = match Scenario::load(&args.scenario) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("controller: error: {e}");
            return ExitCode::from(2);
        }
    };
    let loop_name = args
        .loop_name
        .clone()
        .unwrap_or_else(|| scenario.name.clone());
    let wait = args.wait;
    rt::apply_process_settings("controller", args.core, args.rt_priority);
    let identity = LoopIdentity::of(&scenario).allowing_model_mismatch(args.allow_model_mismatch);
    for warning in args.transport.warnings() {
        eprintln!("controller: warning: {warning}");
    }
    let serve = Serve {
        args: &args,
        scenario: &scenario,
        loop_name: &loop_name,
    };
    match args.transport.controller(
        &loop_name,
        identity,
        wait,
        Duration::from_secs_f64(args.connect_timeout),
        serve,
    ) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("controller: error: {e}");
            ExitCode::from(3)
        }
    }
}

/// The controller's run once it has its end of the loop, whatever the transport.
struct Serve<'a> {
    args: &'a Args,
    scenario: &'a Scenario,
    loop_name: &'a str,
}

impl WithControllerEnd for Serve<'_> {
    type Output = ExitCode;

    fn with<L: ControllerEndpoint>(self, link: &L) -> ExitCode {
        let Serve {
            args,
            scenario,
            loop_name,
        } = self;
        if !link.wait_for_peer(Duration::from_secs_f64(args.connect_timeout)) {
            eprintln!(
                "controller: error: no plant connected to loop `{loop_name}` within {} s",
                args.connect_timeout
            );
            return ExitCode::from(4);
        }
        if !link.model_differences().is_empty() {
            eprintln!(
                "controller: warning: the plant's model differs ({}); accepted (--allow-model-mismatch)",
                link.model_differences().join(", ")
            );
        }
        let mut control_loop = ControllerLoop::new(
            AnyController::new(scenario),
            scenario.sizes(),
            link,
            Duration::from_secs_f64(args.state_timeout),
        )
        .period(scenario.h);
        eprintln!("controller: {}", control_loop.throttling_note());
        let exit = control_loop.run();
        let report = control_loop.report();
        print!("{report}");
        let mut ok = true;
        if let Some(dir) = &args.hgrm_dir {
            for (histogram, file) in [
                (&control_loop.compute, "controller_compute.hgrm"),
                (&control_loop.wake_up, "controller_wake_up.hgrm"),
            ] {
                let path = dir.join(file);
                if let Err(e) = histogram.write_hgrm(&path) {
                    eprintln!("controller: error: {}: {e}", path.display());
                    ok = false;
                }
            }
        }
        if let Some(path) = &args.report {
            let text = toml::to_string(&report).unwrap_or_else(|e| {
                eprintln!("controller: error: the report does not serialise as TOML: {e}");
                String::new()
            });
            if let Err(e) = std::fs::write(path, text) {
                eprintln!("controller: error: {}: {e}", path.display());
                ok = false;
            }
        }
        match exit {
            Ok(Exit::Finished) if ok => ExitCode::SUCCESS,
            Ok(Exit::Finished) => ExitCode::FAILURE,
            Ok(Exit::Stopped) => {
                eprintln!("controller: stopped by signal");
                ExitCode::SUCCESS
            }
            Ok(Exit::PlantSilent) => {
                eprintln!(
                    "controller: error: no state from the plant for {} s: the plant is gone; publishing nothing more",
                    args.state_timeout
                );
                ExitCode::from(5)
            }
            Err(e) => {
                eprintln!("controller: error: {e}");
                ExitCode::FAILURE
            }
        }
    }
}
