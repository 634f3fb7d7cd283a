//! A recording of a run whose plant was not the project's (`ctc run --plant
//! mujoco --mcap`): the Python plant writes its trajectory CSV (the Rust
//! plant's columns, full precision) and its period log as JSON (`--periods`,
//! python/ctc_plant/report.py `write_periods`); they are read back here into
//! the trace and the period log the Rust plant keeps, and written by the
//! one MCAP writer (`ctc_record::write`; the CSV read by `ctc plot`'s
//! reader), so `ctc replay` and `ctc plot`
//! read it as any other recording. Nothing is read silently wrong: a
//! column, a value or a record that does not parse is an error naming the
//! file, the line or record and the field.

use std::path::{Path, PathBuf};

use serde_json::Value;

use ctc_shared::periods::{Applied, Arrival, Period, PeriodLog, Received};
use ctc_shared::sample::{CommandSample, MAX_L};
use ctc_shared::scenario::Scenario;
use ctc_shared::trace::Trace;

#[derive(Debug, thiserror::Error)]
pub enum ForeignRecordError {
    #[error("{}: {source}", file.display())]
    Read {
        file: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: {at}: {reason}", file.display())]
    Content {
        file: PathBuf,
        at: String,
        reason: String,
    },
    #[error(transparent)]
    Record(#[from] ctc_record::RecordError),
}

fn content(file: &Path, at: impl Into<String>, reason: impl Into<String>) -> ForeignRecordError {
    ForeignRecordError::Content {
        file: file.to_path_buf(),
        at: at.into(),
        reason: reason.into(),
    }
}

fn read(file: &Path) -> Result<String, ForeignRecordError> {
    std::fs::read_to_string(file).map_err(|source| ForeignRecordError::Read {
        file: file.to_path_buf(),
        source,
    })
}

/// The trajectory CSV (`t, q0.., qd0.., sigma, u0.., iterations, residual,
/// condition`) as a trace of n coordinates and l inputs.
pub fn read_trace(file: &Path, n: usize, l: usize) -> Result<Trace, ForeignRecordError> {
    let text = read(file)?;
    // Every column the plant writes, in its order: a column left out would
    // otherwise read as NaN (`ctc plot` allows that; a recording must not).
    let mut expected = vec!["t".to_string()];
    expected.extend((0..n).map(|i| format!("q{i}")));
    expected.extend((0..n).map(|i| format!("qd{i}")));
    expected.push("sigma".into());
    expected.extend((0..l).map(|i| format!("u{i}")));
    expected.extend(["iterations", "residual", "condition"].map(String::from));
    let header = text.lines().next().unwrap_or_default();
    if header != expected.join(",") {
        return Err(content(
            file,
            "line 1",
            format!(
                "the header is `{header}`, expected `{}`",
                expected.join(",")
            ),
        ));
    }
    // The rows are the project's CSV, read as `ctc plot` reads it.
    crate::plot::parse_trace_csv(&text, file).map_err(|e| match e {
        crate::picture::PlotError::Parse { line, message, .. } => {
            content(file, format!("line {line}"), message)
        }
        other => content(file, "the file", other.to_string()),
    })
}

/// A number of the period log: JSON null is NaN, "Infinity" and "-Infinity" the infinities.
fn number(v: &Value) -> Option<f64> {
    match v {
        Value::Null => Some(f64::NAN),
        Value::Number(x) => x.as_f64(),
        Value::String(s) if s == "Infinity" => Some(f64::INFINITY),
        Value::String(s) if s == "-Infinity" => Some(f64::NEG_INFINITY),
        _ => None,
    }
}

/// The period log `--periods` wrote.
pub fn read_periods(file: &Path) -> Result<PeriodLog, ForeignRecordError> {
    let text = read(file)?;
    let root: Value = serde_json::from_str(&text)
        .map_err(|e| content(file, "the file", format!("not JSON: {e}")))?;
    let list = |key: &str| {
        root.get(key)
            .and_then(Value::as_array)
            .ok_or_else(|| content(file, "the file", format!("no `{key}` list")))
    };
    let (periods, commands) = (list("periods")?, list("commands")?);
    let mut log = PeriodLog::with_capacity(periods.len().max(commands.len().div_ceil(2)));
    for (i, p) in periods.iter().enumerate() {
        let at = || format!("periods[{i}]");
        let field = |key: &str| {
            p.get(key)
                .ok_or_else(|| content(file, at(), format!("no `{key}`")))
        };
        let count = |key: &str| -> Result<Option<u64>, ForeignRecordError> {
            match field(key)? {
                Value::Null => Ok(None),
                v => v
                    .as_u64()
                    .map(Some)
                    .ok_or_else(|| content(file, at(), format!("`{key}` = {v}: not a count"))),
            }
        };
        let flag = |key: &str| {
            field(key)?
                .as_bool()
                .ok_or_else(|| content(file, at(), format!("`{key}`: not true or false")))
        };
        let applied = field("applied")?
            .as_str()
            .and_then(Applied::from_key)
            .ok_or_else(|| {
                content(
                    file,
                    at(),
                    "`applied`: not command, late:POLICY, safe:POLICY or none",
                )
            })?;
        log.period(Period {
            seq: count("seq")?.ok_or_else(|| content(file, at(), "`seq` is null"))?,
            t: number(field("t")?).ok_or_else(|| content(file, at(), "`t`: not a number"))?,
            tick_lateness_ns: count("tick_lateness_ns")?,
            round_trip_ns: count("round_trip_ns")?,
            compute_ns: count("compute_ns")?,
            deadline_missed: flag("deadline_missed")?,
            machine_stall: flag("machine_stall")?,
            applied,
        });
    }
    for (i, c) in commands.iter().enumerate() {
        let at = || format!("commands[{i}]");
        let field = |key: &str| {
            c.get(key)
                .ok_or_else(|| content(file, at(), format!("no `{key}`")))
        };
        let count = |key: &str| {
            field(key)?
                .as_u64()
                .ok_or_else(|| content(file, at(), format!("`{key}`: not a count")))
        };
        let small = |key: &str| {
            u32::try_from(count(key)?)
                .map_err(|_| content(file, at(), format!("`{key}`: too large")))
        };
        let real = |key: &str| {
            number(field(key)?).ok_or_else(|| content(file, at(), format!("`{key}`: not a number")))
        };
        let u_values = field("u")?
            .as_array()
            .filter(|u| u.len() == MAX_L)
            .ok_or_else(|| content(file, at(), format!("`u`: not a list of {MAX_L}")))?;
        let mut u = [0.0; MAX_L];
        for (k, v) in u_values.iter().enumerate() {
            u[k] =
                number(v).ok_or_else(|| content(file, at(), format!("`u[{k}]`: not a number")))?;
        }
        let arrival = field("arrival")?
            .as_str()
            .and_then(Arrival::from_key)
            .ok_or_else(|| {
                content(
                    file,
                    at(),
                    "`arrival`: not in-time, late, stale or out-of-sequence",
                )
            })?;
        log.command(Received {
            period: count("period")?,
            t: real("t")?,
            arrival,
            command: CommandSample {
                seq: count("seq")?,
                compute_ns: count("compute_ns")?,
                l: small("l")?,
                status: small("status")?,
                iterations: small("iterations")?,
                rank: small("rank")?,
                residual: real("residual")?,
                condition: real("condition")?,
                u,
            },
        });
    }
    Ok(log)
}

/// Writes the MCAP recording of a run from a foreign plant's CSV and period log.
pub fn write(
    mcap: &Path,
    scenario: &Scenario,
    info: &ctc_record::RunInfo,
    csv: &Path,
    periods: &Path,
) -> Result<ctc_record::Written, ForeignRecordError> {
    let sizes = scenario.sizes();
    let trace = read_trace(csv, sizes.n, sizes.l)?;
    let log = read_periods(periods)?;
    Ok(ctc_record::write(mcap, scenario, info, &trace, &log)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(tag: &str, text: &str) -> PathBuf {
        let path = std::env::temp_dir().join(format!("ctc-foreign-{tag}-{}", std::process::id()));
        std::fs::write(&path, text).expect("temp dir is writable");
        path
    }

    #[test]
    fn a_trajectory_reads_back_exactly_and_a_bad_value_is_named() {
        let header = "t,q0,qd0,sigma,u0,iterations,residual,condition\n";
        let good = file(
            "good.csv",
            &format!("{header}0.0,0.1,0.30000000000000004,nan,1e-300,3,nan,inf\n"),
        );
        let trace = read_trace(&good, 1, 1).expect("reads");
        let row = trace.row(0).expect("one row");
        assert_eq!(row.qd[0], 0.1 + 0.2);
        assert_eq!(row.u[0], 1e-300);
        assert!(row.sigma.is_nan() && row.condition.is_infinite() && row.iterations == 3);
        let bad = file("bad.csv", &format!("{header}0.0,0.1,x,0,0,1,0,0\n"));
        let e = read_trace(&bad, 1, 1).expect_err("refused").to_string();
        assert!(e.contains("line 2") && e.contains("`qd0` = \"x\""), "{e}");
        let other = file("other.csv", "t,q0\n0,0\n");
        let e = read_trace(&other, 1, 1).expect_err("refused").to_string();
        assert!(e.contains("line 1") && e.contains("the header"), "{e}");
        for f in [good, bad, other] {
            let _ = std::fs::remove_file(f);
        }
    }

    #[test]
    fn a_period_log_record_that_does_not_parse_is_named() {
        let u = "[1.5, null, \"Infinity\", 0, 0, 0, 0, 0]";
        let period = r#"{"seq": 0, "t": 0.0, "tick_lateness_ns": null, "round_trip_ns": 50, "compute_ns": 7, "deadline_missed": false, "machine_stall": false, "applied": "command"}"#;
        let command = format!(
            r#"{{"period": 0, "t": 0.0, "arrival": "in-time", "seq": 0, "compute_ns": 7, "l": 1, "status": 0, "iterations": 2, "rank": 3, "residual": null, "condition": 4.5, "u": {u}}}"#
        );
        let good = file(
            "good.json",
            &format!(r#"{{"periods": [{period}], "commands": [{command}]}}"#),
        );
        let log = read_periods(&good).expect("reads");
        assert_eq!(log.periods()[0].round_trip_ns, Some(50));
        let c = log.commands()[0].command;
        assert_eq!((c.u[0], c.rank, c.condition), (1.5, 3, 4.5));
        assert!(c.u[1].is_nan() && c.u[2].is_infinite() && c.residual.is_nan());
        let wrong = command.replace("in-time", "early");
        let bad = file(
            "bad.json",
            &format!(r#"{{"periods": [{period}], "commands": [{wrong}]}}"#),
        );
        let e = read_periods(&bad).expect_err("refused").to_string();
        assert!(e.contains("commands[0]") && e.contains("`arrival`"), "{e}");
        for f in [good, bad] {
            let _ = std::fs::remove_file(f);
        }
    }
}
