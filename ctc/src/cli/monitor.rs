//! `ctc monitor`: watch a running loop, read-only.
//!
//! Exit 0 done, 1 a runtime failure, 2 bad arguments, 3 refused (the loop
//! has its monitors), 4 no such loop running (or it has ended: its monitor
//! service is left over).

use std::io::IsTerminal;
use std::process::ExitCode;

use super::fail;
use ctc_shared::monitor::{list_loops, MonitorError, MonitorLink};

#[derive(clap::Args)]
pub struct Args {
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
}

pub fn run(args: Args) -> ExitCode {
    let Args {
        loop_name,
        list,
        text,
        seconds,
    } = args;
    if list {
        return match list_loops() {
            Ok(loops) => {
                print!("{}", crate::monitor::list_table(&loops));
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
        crate::monitor::run_text(&link, seconds, &mut std::io::stdout().lock())
    } else {
        crate::monitor::run_tui(&link, seconds)
    };
    match result {
        Ok(view) => {
            if !text {
                println!("{}", crate::monitor::text_line(&view));
            }
            ExitCode::SUCCESS
        }
        Err(e) => fail(format!("ctc monitor: {e}"), 1),
    }
}
