//! `ctc doctor`: is this machine ready for a real-time run?

use std::process::ExitCode;

use super::fail;

#[derive(clap::Args)]
pub struct Args {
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
}

pub fn run(args: Args) -> ExitCode {
    let Args {
        cores,
        seconds,
        interval_us,
        rt_priority,
        rate,
    } = args;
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
    let options = crate::doctor::FloorOptions {
        interval: std::time::Duration::from_micros(interval_us),
        duration: std::time::Duration::from_secs_f64(seconds),
        rt_priority,
    };
    let diagnosis = crate::doctor::diagnose(&cores, options, rate);
    print!("{diagnosis}");
    let reference_ok = diagnosis.reference.as_ref().is_none_or(|(_, r)| r.is_ok());
    if diagnosis.floors.is_ok() && reference_ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}
