//! The reference loop (`ctc::doctor::reference`): the thinnest periodic
//! loop of the `ctc` loop's shape, written with std, libc and iceoryx2 only,
//! at one rate, wait, priority and pair of cores; its misses are the floor
//! a loop can reach on this machine. The deadline benchmark runs it beside
//! each of its rows. Prints its result as TOML on stdout, one line on
//! stderr.
//!
//! `cargo run --release -p ctc-bench --bin reference -- --rate 1000 --seconds 15 --wait hybrid --cores 0,1 [--rt-priority 80]`

use std::process::ExitCode;

use clap::Parser;
use ctc::doctor::reference::{run_reference, ReferenceOptions, ReferenceWait};

#[derive(Parser)]
#[command(
    about = "The thinnest loop of the ctc loop's shape: its deadline misses at a rate, wait, priority and cores"
)]
struct Args {
    /// Loop rate (Hz).
    #[arg(long, default_value_t = 1000)]
    rate: u32,
    /// Length of the run (s).
    #[arg(long, default_value_t = 15.0)]
    seconds: f64,
    /// spin, event or hybrid (as the loop's `--wait`, both ends alike).
    #[arg(long, default_value = "hybrid")]
    wait: ReferenceWait,
    /// Plant core, controller core (default: not pinned).
    #[arg(long, value_delimiter = ',')]
    cores: Option<Vec<usize>>,
    /// SCHED_FIFO priority of both threads (also mlockall and /dev/cpu_dma_latency held at 0).
    #[arg(long)]
    rt_priority: Option<i32>,
    /// Hybrid: the controller wakes up this long before each tick (us).
    #[arg(long, default_value_t = 100)]
    margin_us: i64,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let cores = match args.cores.as_deref() {
        None => None,
        Some(&[plant, controller]) => Some([plant, controller]),
        Some(other) => {
            eprintln!("error: --cores {other:?}: expected two cores, plant then controller");
            return ExitCode::from(2);
        }
    };
    let options = ReferenceOptions {
        rate_hz: args.rate,
        seconds: args.seconds,
        wait: args.wait,
        cores,
        rt_priority: args.rt_priority,
        margin_ns: args.margin_us.saturating_mul(1000),
    };
    match run_reference(&options) {
        Ok(run) => {
            eprintln!("reference: {run}");
            match toml::to_string(&run) {
                Ok(text) => {
                    print!("{text}");
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: the result as TOML: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
