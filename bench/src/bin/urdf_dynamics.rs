//! The URDF dynamics beside Pinocchio 4.1's C++ in the same run
//! (`ctc_bench::pinocchio`): for each robot of `models/urdf/` (and the Panda
//! with its fingers welded, n = 7, as its machine runs it), rounds that
//! alternate this project's timings and Pinocchio's, then the median of the
//! round medians and the ratio ours / Pinocchio's, as a Markdown table.
//!
//! ```sh
//! ./test.sh --test pinocchio          # makes target/venv with the pin wheel
//! apt-get install libeigen3-dev
//! bash bench/pinocchio/build.sh       # target/pinocchio-timing
//! cargo build --release -p ctc-bench --bin urdf_dynamics
//! taskset -c 1 target/release/urdf_dynamics
//! ```

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use ctc_bench::pinocchio::{median_of, time_ours, PinocchioTimer, TimedRobot, Times, ALGORITHMS};

#[derive(Parser)]
#[command(
    about = "The URDF dynamics (CRBA, RNEA, their derivatives) beside Pinocchio's C++, same run"
)]
struct Args {
    /// Calls per batch.
    #[arg(long, default_value_t = 2000)]
    batch: usize,
    /// Batches per timing (the median is taken over them).
    #[arg(long, default_value_t = 101)]
    batches: usize,
    /// Rounds of ours-then-Pinocchio per robot.
    #[arg(long, default_value_t = 3)]
    rounds: usize,
    /// Pinocchio's timing program (bench/pinocchio/build.sh).
    #[arg(long, default_value = "target/pinocchio-timing")]
    pinocchio: PathBuf,
    /// The Python with the `pin` wheel (default: $CTC_PYTHON, else target/venv's).
    #[arg(long)]
    python: Option<PathBuf>,
    /// Only the robots whose name contains this.
    #[arg(long)]
    only: Option<String>,
}

fn robots(root: &std::path::Path) -> std::io::Result<Vec<TimedRobot>> {
    let urdf = |name: &str| root.join("models/urdf").join(name);
    let panda = TimedRobot::read("panda (n = 9)", &urdf("panda.urdf"))?;
    let welded = panda.welded("panda, fingers welded (n = 7)");
    Ok(vec![
        TimedRobot::read("double pendulum (n = 2)", &urdf("double_pendulum.urdf"))?,
        TimedRobot::read("cart pendulum (n = 2)", &urdf("cart_pendulum.urdf"))?,
        TimedRobot::read("four-bar tree (n = 3)", &urdf("four_bar.urdf"))?,
        TimedRobot::read("ur5 (n = 6)", &urdf("ur5.urdf"))?,
        welded,
        panda,
    ])
}

fn cell(t: Option<f64>) -> String {
    t.map_or("-".to_string(), |ns| format!("{ns:.0}"))
}

fn main() -> ExitCode {
    let args = Args::parse();
    if args.batch == 0 || args.batches == 0 || args.rounds == 0 {
        eprintln!("error: --batch, --batches and --rounds must be positive");
        return ExitCode::from(2);
    }
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let python = args
        .python
        .or_else(|| std::env::var_os("CTC_PYTHON").map(PathBuf::from))
        .unwrap_or_else(|| root.join("target/venv/bin/python3"));
    let timer = PinocchioTimer {
        program: args.pinocchio,
        python,
        work: root.join("target/tmp/pinocchio"),
    };
    let robots = match robots(&root) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: reading models/urdf: {e}");
            return ExitCode::FAILURE;
        }
    };
    println!(
        "urdf_dynamics: {} rounds per robot of ours then Pinocchio's, {} batches of {} calls each \
         (RNEA derivatives: {} calls), 64 random states; median of the round medians, ns per call",
        args.rounds,
        args.batches,
        args.batch,
        args.batch.div_ceil(8)
    );
    println!();
    println!("| robot | algorithm | ours (ns) | Pinocchio (ns) | ours / Pinocchio |");
    println!("|---|---|---|---|---|");
    for robot in robots
        .iter()
        .filter(|r| args.only.as_deref().is_none_or(|o| r.name.contains(o)))
    {
        let model = match timer.model_file(robot) {
            Ok(m) => m,
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::FAILURE;
            }
        };
        let mut ours: Vec<Times> = Vec::new();
        let mut theirs: Vec<Times> = Vec::new();
        for _ in 0..args.rounds {
            match time_ours(robot, args.batch, args.batches) {
                Ok(t) => ours.push(t),
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::FAILURE;
                }
            }
            match timer.time(&model, args.batch, args.batches) {
                Ok(t) => theirs.push(t),
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::FAILURE;
                }
            }
        }
        let (ours, theirs) = (median_of(&ours), median_of(&theirs));
        for (k, name) in ALGORITHMS.iter().enumerate() {
            let ratio = match (ours[k], theirs[k]) {
                (Some(a), Some(b)) if b > 0.0 => format!("{:.2}", a / b),
                _ => "-".to_string(),
            };
            println!(
                "| {} | {name} | {} | {} | {ratio} |",
                robot.name,
                cell(ours[k]),
                cell(theirs[k])
            );
        }
    }
    ExitCode::SUCCESS
}
