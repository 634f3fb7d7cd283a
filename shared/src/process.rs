//! What the `plant` and `controller` processes share: the options both take
//! and the steps around their loops. Each process's own options, its loop
//! and its outputs stay in its crate (`plant/src/process.rs`,
//! `controller/src/process.rs`).
//!
//! Exit codes of both: 0 done, 1 a failure in or after the loop, 2 the
//! scenario cannot be read, 3 no end of the loop (the transport), 4 no peer
//! connected in time (the controller adds 5: the plant went silent).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use crate::latency::Latency;
use crate::rt;
use crate::scenario::{Scenario, ScenarioError};
use crate::transport::{Endpoint, TransportArgs};

/// The scenario cannot be read or checked.
pub const EXIT_SCENARIO: u8 = 2;
/// No end of the loop: the transport could not be set up.
pub const EXIT_TRANSPORT: u8 = 3;
/// The other process did not connect within `--connect-timeout`.
pub const EXIT_NO_PEER: u8 = 4;

/// The options both processes take (each adds its own, and `TransportArgs`).
#[derive(clap::Args)]
pub struct ProcessArgs {
    /// Scenario file.
    pub scenario: PathBuf,
    /// Loop name (service names derive from it); default: the scenario's name.
    #[arg(long)]
    pub loop_name: Option<String>,
    /// Pin to this core.
    #[arg(long)]
    pub core: Option<usize>,
    /// SCHED_FIFO priority (with mlockall; idle CPUs kept polling: /dev/cpu_dma_latency held at 0).
    #[arg(long)]
    pub rt_priority: Option<i32>,
    /// Write the histograms as .hgrm files into this folder.
    #[arg(long)]
    pub hgrm_dir: Option<PathBuf>,
    /// Write the report as TOML (for the launcher).
    #[arg(long)]
    pub report: Option<PathBuf>,
}

/// A process once started: its scenario (and the text it was read from) and its loop's name.
pub struct Started {
    pub scenario: Scenario,
    pub scenario_text: String,
    pub loop_name: String,
}

/// The start both processes make, `who` naming them in messages: the stop
/// handler, the scenario (an error and exit 2 when it cannot be read), the
/// loop name, the timer slack, and the transport's warnings. `--core` and
/// `--rt-priority` wait for [`enter_loop_thread`], once the link is open.
pub fn start(
    who: &str,
    args: &ProcessArgs,
    transport: &TransportArgs,
) -> Result<Started, ExitCode> {
    rt::install_stop_handler();
    let loaded = std::fs::read_to_string(&args.scenario)
        .map_err(|source| ScenarioError::Read {
            file: args.scenario.clone(),
            source,
        })
        .and_then(|text| Scenario::from_toml(&text, &args.scenario).map(|s| (text, s)));
    let (scenario_text, scenario) = match loaded {
        Ok(loaded) => loaded,
        Err(e) => {
            eprintln!("{who}: error: {e}");
            return Err(ExitCode::from(EXIT_SCENARIO));
        }
    };
    let loop_name = args
        .loop_name
        .clone()
        .unwrap_or_else(|| scenario.name.clone());
    rt::reduce_timer_slack(who);
    for warning in transport.warnings() {
        eprintln!("{who}: warning: {warning}");
    }
    Ok(Started {
        scenario,
        scenario_text,
        loop_name,
    })
}

/// `--core` and `--rt-priority` on the calling thread, which runs the loop:
/// called with the link open, after the transport's own threads have
/// started, so that they inherit neither (`rt::apply_loop_thread_settings`).
pub fn enter_loop_thread(who: &str, args: &ProcessArgs) {
    rt::apply_loop_thread_settings(who, args.core, args.rt_priority);
}

/// The transport gave no end of the loop: the error, exit 3.
pub fn no_transport(who: &str, e: impl std::fmt::Display) -> ExitCode {
    eprintln!("{who}: error: {e}");
    ExitCode::from(EXIT_TRANSPORT)
}

/// Waits up to `connect_timeout` seconds for the `peer` process on `link`;
/// when none comes, the error and exit 4.
pub fn wait_for_peer<L: Endpoint>(
    who: &str,
    peer: &str,
    link: &L,
    loop_name: &str,
    connect_timeout: f64,
) -> Result<(), ExitCode> {
    if link.wait_for_peer(Duration::from_secs_f64(connect_timeout)) {
        return Ok(());
    }
    eprintln!("{who}: error: no {peer} connected to loop `{loop_name}` within {connect_timeout} s");
    Err(ExitCode::from(EXIT_NO_PEER))
}

/// Writes each histogram into `dir` under its file name (`--hgrm-dir`),
/// leaving out the empty ones when `skip_empty`; false when one could not be written.
pub fn write_histograms(
    who: &str,
    dir: &Path,
    files: &[(&Latency, &str)],
    skip_empty: bool,
) -> bool {
    let mut ok = true;
    for &(histogram, file) in files {
        if skip_empty && histogram.count() == 0 {
            continue;
        }
        let path = dir.join(file);
        if let Err(e) = histogram.write_hgrm(&path) {
            eprintln!("{who}: error: {}: {e}", path.display());
            ok = false;
        }
    }
    ok
}

/// Writes the report as TOML (`--report`); false when it could not be written.
pub fn write_report(who: &str, path: &Path, report: &impl serde::Serialize) -> bool {
    let text = toml::to_string(report).unwrap_or_else(|e| {
        eprintln!("{who}: error: the report does not serialise as TOML: {e}");
        String::new()
    });
    if let Err(e) = std::fs::write(path, text) {
        eprintln!("{who}: error: {}: {e}", path.display());
        return false;
    }
    true
}
