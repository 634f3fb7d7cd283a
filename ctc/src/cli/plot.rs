//! `ctc plot`: a run in the paper's Fig. 2 layout, Fig. 2 itself, latency
//! distributions, a deadline timeline, or a model file's sketch.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use super::{document, fail, summary};
use crate::plot::{coordinate_names, RunColumn};

/// `ctc plot`: a run in the paper's Fig. 2 layout, Fig. 2 itself, or latency distributions.
#[derive(clap::Args)]
pub struct Args {
    /// Scenario file or shipped name (default: canonical); run in-process unless --csv or --mcap is given.
    scenario: Option<PathBuf>,
    /// Change a field first, e.g. `--set controller.kp=100` (repeatable).
    #[arg(long = "set", value_name = "FIELD=VALUE")]
    set: Vec<String>,
    /// Plot this trajectory CSV (from `ctc run --csv` or `ctc simulate --csv`) instead of
    /// running; a scenario given too only names the coordinates.
    #[arg(long, conflicts_with_all = ["fig2", "hgrm", "mcap"])]
    csv: Option<PathBuf>,
    /// Plot this recording (from `--mcap`) as a CSV is plotted.
    #[arg(long, conflicts_with_all = ["fig2", "hgrm"])]
    mcap: Option<PathBuf>,
    /// The paper's Fig. 2: non-collocated type 1, 2-step MLM; left relative
    /// coordinates (an A), right absolute coordinates (a B).
    #[arg(long, conflicts_with = "hgrm")]
    fig2: bool,
    /// Latency percentile distribution (.hgrm) to overlay, `FILE` or `LABEL=FILE` (repeatable).
    #[arg(long, value_name = "[LABEL=]FILE", conflicts_with_all = ["scenario", "set"])]
    hgrm: Vec<String>,
    /// Title of the latency picture.
    #[arg(long, requires = "hgrm")]
    title: Option<String>,
    /// A realtime run's deadline timeline (`ctc run --timeline FILE`):
    /// tick lateness, round trip and every missed deadline over time.
    #[arg(long, conflicts_with_all = ["fig2", "hgrm", "csv", "mcap"])]
    timeline: Option<PathBuf>,
    /// A sketch of a model file's machine in its reference configuration.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["fig2", "hgrm", "csv", "timeline", "scenario", "set"])]
    model: Option<PathBuf>,
    /// Writes STEM.png and STEM.svg (default: fig2, latency, the model's or the scenario's name).
    #[arg(long, value_name = "STEM")]
    out: Option<PathBuf>,
}

pub fn run(args: Args) -> ExitCode {
    if let Some(path) = args.model.clone() {
        return sketch(&path, args.out);
    }
    if let Some(path) = args.timeline.clone() {
        return timeline(&path, args);
    }
    if !args.hgrm.is_empty() {
        return latency(args);
    }
    runs(args)
}

/// `--model FILE`: the machine's sketch.
fn sketch(path: &Path, out: Option<PathBuf>) -> ExitCode {
    let model = match crate::shipped::model_file(path) {
        Ok(m) => m,
        Err(e) => return fail(e, 2),
    };
    let stem = out.unwrap_or_else(|| PathBuf::from(path.file_stem().unwrap_or_default()));
    match crate::sketch::write_sketch(&model, &stem) {
        Ok(written) => {
            println!("{}: sketch written to {written}", model.name);
            ExitCode::SUCCESS
        }
        Err(e) => fail(e, 1),
    }
}

/// `--timeline FILE`: a realtime run's deadline timeline.
fn timeline(path: &Path, args: Args) -> ExitCode {
    let timeline = match crate::timeline_plot::Timeline::load(path) {
        Ok(t) => t,
        Err(e) => return fail(e, 2),
    };
    // The deadline line needs the scenario's h: the given scenario, else the canonical one.
    let document = match document(args.scenario, &args.set) {
        Ok(d) => d,
        Err(code) => return code,
    };
    let deadline_us = document.scenario().h * ctc_plant::serve::DEADLINE_FRACTION * 1e6;
    let stem = args
        .out
        .unwrap_or_else(|| path.with_extension("").to_path_buf());
    match crate::timeline_plot::write_timeline(&timeline, Some(deadline_us), &stem) {
        Ok(written) => {
            println!(
                "{} periods, {} missed ({} machine stalls); timeline written to {written}",
                timeline.points.len(),
                timeline.misses(),
                timeline.stalls()
            );
            ExitCode::SUCCESS
        }
        Err(e) => fail(e, 1),
    }
}

/// `--hgrm [LABEL=]FILE...`: latency distributions overlaid.
fn latency(args: Args) -> ExitCode {
    let mut histograms = Vec::with_capacity(args.hgrm.len());
    for argument in &args.hgrm {
        match crate::latency_plot::Hgrm::load_labelled(argument) {
            Ok(h) => histograms.push(h),
            Err(e) => return fail(e, 2),
        }
    }
    let stem = args.out.unwrap_or_else(|| PathBuf::from("latency"));
    let title = args
        .title
        .unwrap_or_else(|| "latency percentile distribution".to_string());
    match crate::latency_plot::write_latency(&histograms, &title, &stem) {
        Ok(written) => {
            println!("latency distributions written to {written}");
            ExitCode::SUCCESS
        }
        Err(e) => fail(e, 1),
    }
}

/// Fig. 2, a CSV or MCAP trajectory, or the scenario run in-process.
fn runs(args: Args) -> ExitCode {
    let given = args.scenario.is_some() || !args.set.is_empty();
    let document = match document(args.scenario, &args.set) {
        Ok(d) => d,
        Err(code) => return code,
    };
    let scenario = document.scenario();
    let (columns, default_stem) = if args.fig2 {
        let columns = crate::plot::fig2_columns(scenario);
        for c in &columns {
            println!("{}", c.title);
        }
        (columns, "fig2".to_string())
    } else if let Some(csv) = args.csv.as_ref().or(args.mcap.as_ref()) {
        let trace = if args.mcap.is_some() {
            ctc_record::read(csv)
                .map(|r| r.trace())
                .map_err(|e| e.to_string())
        } else {
            crate::plot::read_trace_csv(csv).map_err(|e| e.to_string())
        };
        let trace = match trace {
            Ok(t) => t,
            Err(e) => return fail(e, 2),
        };
        let title = csv.file_name().map_or_else(
            || csv.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        );
        let n = trace.row(0).map_or(0, |r| r.q.len());
        let coordinates = if given && scenario.sizes().n == n {
            coordinate_names(scenario)
        } else {
            (0..n).map(|i| format!("q{i}")).collect()
        };
        let stem = csv.with_extension("").display().to_string();
        (
            vec![RunColumn {
                title,
                coordinates,
                trace,
            }],
            stem,
        )
    } else {
        let report = crate::run(scenario);
        println!("{}", summary(scenario, &report));
        (
            vec![RunColumn::from_run(scenario, &report)],
            scenario.name.clone(),
        )
    };
    let stem = args.out.unwrap_or_else(|| PathBuf::from(default_stem));
    match crate::plot::write_runs(&columns, &stem) {
        Ok(written) => {
            println!("written to {written}");
            ExitCode::SUCCESS
        }
        Err(e) => fail(e, 1),
    }
}
