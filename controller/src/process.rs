//! The controller process: one of the three controllers on one end of a loop.
//! Its command line and run, here so that the tests can wrap them
//! (tests/src/bin/); the `controller` binary is `main(Args::parse())`. The
//! options and steps it shares with the plant are in `ctc_shared::process`.

use std::process::ExitCode;
use std::time::Duration;

use crate::serve::{ControllerLoop, Exit};
use crate::AnyController;
use ctc_shared::process::{self, ProcessArgs};
use ctc_shared::scenario::Scenario;
use ctc_shared::transport::{
    ControllerEndpoint, LoopIdentity, TransportArgs, Wait, WithControllerEnd,
};

#[derive(clap::Parser)]
#[command(version, about = "The controller of a computed torque control loop")]
pub struct Args {
    #[command(flatten)]
    common: ProcessArgs,
    /// How to wait for states: hybrid (sleep until shortly before the next
    /// state is due, spin, fall back to the event), spin or event.
    #[arg(long, default_value = "hybrid")]
    wait: Wait,
    /// How long to wait for the plant to connect (s).
    #[arg(long, default_value_t = 10.0)]
    connect_timeout: f64,
    /// Exit non-zero when no state arrives for this long (s).
    #[arg(long, default_value_t = 2.0)]
    state_timeout: f64,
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
    let started = match process::start(WHO, &args.common, &args.transport) {
        Ok(started) => started,
        Err(code) => return code,
    };
    let scenario = &started.scenario;
    let loop_name = &started.loop_name;
    let identity = LoopIdentity::of(scenario).allowing_model_mismatch(args.allow_model_mismatch);
    let serve = Serve {
        args: &args,
        scenario,
        loop_name,
    };
    match args.transport.controller(
        loop_name,
        identity,
        args.wait,
        Duration::from_secs_f64(args.connect_timeout),
        serve,
    ) {
        Ok(code) => code,
        Err(e) => process::no_transport(WHO, e),
    }
}

/// The controller's name in its messages.
const WHO: &str = "controller";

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
        if let Err(code) =
            process::wait_for_peer(WHO, "plant", link, loop_name, args.connect_timeout)
        {
            return code;
        }
        // With the peer found the transport has started its threads.
        process::enter_loop_thread(WHO, &args.common);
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
        if let Some(dir) = &args.common.hgrm_dir {
            let files = [
                (&control_loop.compute, "controller_compute.hgrm"),
                (&control_loop.wake_up, "controller_wake_up.hgrm"),
            ];
            ok &= process::write_histograms(WHO, dir, &files, false);
        }
        if let Some(path) = &args.common.report {
            ok &= process::write_report(WHO, path, &report);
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
