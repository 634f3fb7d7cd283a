//! `ctc replay`: a recording's states fed to a fresh controller offline.

use std::path::PathBuf;
use std::process::ExitCode;

use super::fail;

#[derive(clap::Args)]
pub struct Args {
    /// The recording (from `ctc run --mcap`, `ctc simulate --mcap` or `plant --mcap`).
    file: PathBuf,
    /// Change a setting of the recorded scenario first, e.g. `--set controller.kp=25` (repeatable).
    #[arg(long = "set", value_name = "FIELD=VALUE")]
    set: Vec<String>,
    /// Write the recorded and the replayed answers as CSV (with `--set`: default STEM.csv).
    #[arg(long)]
    csv: Option<PathBuf>,
    /// With `--set`: writes STEM.csv, STEM.png and STEM.svg (default: the recording's name + `-replay`).
    #[arg(long, value_name = "STEM")]
    out: Option<PathBuf>,
    /// Replay a recording cut short up to the cut, with a warning (without it such a file is refused).
    #[arg(long)]
    intact: bool,
}

pub fn run(args: Args) -> ExitCode {
    let Args {
        file,
        set,
        csv,
        out,
        intact,
    } = args;
    let replayed = if intact {
        crate::replay::replay_intact(&file, &set)
    } else {
        crate::replay::replay(&file, &set)
    };
    let replay = match replayed {
        Ok(r) => r,
        Err(e @ crate::replay::ReplayError::Record(ctc_record::RecordError::Truncated(_))) => {
            eprintln!("error: {e}\n  (`ctc replay --intact` replays what is before the cut)");
            return ExitCode::from(2);
        }
        Err(e) => return fail(e, 2),
    };
    if let Some(cut) = replay.truncated() {
        eprintln!("ctc: warning: {cut}; replaying what is before the cut");
    }
    print!("{replay}");
    let stem = out.unwrap_or_else(|| {
        let name = file
            .file_stem()
            .map_or("replay".into(), |n| n.to_string_lossy().into_owned());
        file.with_file_name(format!("{name}-replay"))
    });
    let csv = csv.or_else(|| (!set.is_empty()).then(|| crate::picture::with_suffix(&stem, "csv")));
    if let Some(csv) = &csv {
        if let Err(e) = replay.write_csv(csv) {
            return fail(e, 1);
        }
        println!(
            "  recorded and replayed answers written to {}",
            csv.display()
        );
    }
    if !set.is_empty() {
        match crate::plot::write_runs(&replay.columns(), &stem) {
            Ok(written) => println!("  both written to {written}"),
            Err(e) => return fail(e, 1),
        }
        return ExitCode::SUCCESS;
    }
    if replay.reproduces() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}
