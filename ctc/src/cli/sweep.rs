//! `ctc sweep`: letters over a grid of two scenario fields, as CSV and a heat map.

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::process::ExitCode;

use super::{document, fail};

/// `ctc sweep`: letters over a grid of two scenario fields.
#[derive(clap::Args)]
pub struct Args {
    /// Scenario file, or the name of a shipped one (default: canonical).
    scenario: Option<PathBuf>,
    /// Change a field first, e.g. `--set controller.method=two-step-mlm` (repeatable).
    #[arg(long = "set", value_name = "FIELD=VALUE")]
    set: Vec<String>,
    /// The x axis: a dotted scenario field and its values.
    #[arg(long, value_name = "FIELD=FROM:TO:COUNT[:lin|:log]", default_value = SWEEP_X)]
    x: crate::sweep::Axis,
    /// The y axis.
    #[arg(long, value_name = "FIELD=FROM:TO:COUNT[:lin|:log]", default_value = SWEEP_Y)]
    y: crate::sweep::Axis,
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

pub fn run(args: Args) -> ExitCode {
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
    let result = pool.install(|| crate::sweep::sweep(&document, &args.x, &args.y, &progress));
    if terminal {
        eprintln!();
    }
    let sweep = match result {
        Ok(s) => s,
        Err(e) => return fail(e, 2),
    };
    let seconds = start.elapsed().as_secs_f64();
    let csv = crate::picture::with_suffix(&args.out, "csv");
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
