//! MCAP recordings of a run, for Foxglove (and `ctc plot`, `ctc replay`).
//!
//! Five channels, message encoding `json` with `jsonschema` schemas, so
//! Foxglove plots every field without a plugin:
//!
//! | topic | one message per | fields |
//! |---|---|---|
//! | `/ctc/state` | trace row (as the CSV) | seq, t, q, qd, sigma |
//! | `/ctc/command` | command received | period, seq, arrival, status, u, iterations, residual, condition, rank, compute_us |
//! | `/ctc/applied` | period | seq, t, u applied over [t, t + h], source |
//! | `/ctc/latency` | timed period | seq, t, tick_lateness_us, round_trip_us, compute_us |
//! | `/ctc/deadline` | missed deadline | seq, t, machine_stall, tick_lateness_us, applied |
//!
//! Log times are plant time (t in ns). A number that is not finite is
//! written as `null` (NaN) or the string `"Infinity"` / `"-Infinity"`.
//! The run's scenario (the TOML text the processes read) is attached as
//! `scenario.toml`, and the `ctc.run` metadata record names the recorder,
//! the mode, the sizes and the scenario's hash: what `ctc replay` needs.
//!
//! The writer works from the trace and the period log after the loop has
//! ended (both reserved before it), so recording adds nothing to a period
//! but a few stores into reserved memory. It writes CRCs on every chunk (of
//! at most `CHUNK_BYTES`), on the data section, the summary and the
//! attachment; the reader (`read`) checks them all, so a changed byte is an
//! error, and a file cut short is read up to its last whole chunk.

mod framing;
mod read;

pub use read::{
    parse, parse_intact, read, read_intact, AppliedMessage, DeadlineEvent, MessageAt, Recording,
    StateMessage, Truncation,
};

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use serde_json::{json, Value};

use ctc_shared::periods::PeriodLog;
use ctc_shared::sample::{CommandStatus, MAX_L};
use ctc_shared::scenario::Scenario;
use ctc_shared::trace::Trace;
use ctc_shared::Inputs;

/// The metadata record every ctc recording carries.
pub const METADATA: &str = "ctc.run";
/// The attachment holding the scenario's TOML text.
pub const SCENARIO_ATTACHMENT: &str = "scenario.toml";
/// Recording format version (metadata `format`).
pub const FORMAT: &str = "ctc-mcap-1";

pub const STATE: &str = "/ctc/state";
pub const COMMAND: &str = "/ctc/command";
pub const APPLIED: &str = "/ctc/applied";
pub const LATENCY: &str = "/ctc/latency";
pub const DEADLINE: &str = "/ctc/deadline";

/// Chunk size the writer aims at: what a file cut short loses at most of its
/// messages (each chunk is read only whole, its CRC checked).
pub const CHUNK_BYTES: u64 = 64 * 1024;

const NUMBER: &str = r#"{"type": ["number", "null", "string"], "description": "a number; null for NaN, \"Infinity\" or \"-Infinity\""}"#;

fn schema(title: &str, description: &str, fields: &[(&str, String)]) -> String {
    let properties: Vec<String> = fields
        .iter()
        .map(|(name, s)| format!("\"{name}\": {s}"))
        .collect();
    let required: Vec<String> = fields.iter().map(|(n, _)| format!("\"{n}\"")).collect();
    format!(
        "{{\"$schema\": \"https://json-schema.org/draft/2020-12/schema\", \"title\": \"{title}\", \
         \"description\": \"{description}\", \"type\": \"object\", \"properties\": {{{}}}, \
         \"required\": [{}]}}",
        properties.join(", "),
        required.join(", ")
    )
}

fn integer(description: &str) -> String {
    format!("{{\"type\": \"integer\", \"minimum\": 0, \"description\": \"{description}\"}}")
}

fn number(description: &str) -> String {
    NUMBER.replacen(
        "\"description\": \"a number;",
        &format!("\"description\": \"{description};"),
        1,
    )
}

fn numbers(description: &str) -> String {
    format!("{{\"type\": \"array\", \"items\": {NUMBER}, \"description\": \"{description}\"}}")
}

fn text(description: &str) -> String {
    format!("{{\"type\": \"string\", \"description\": \"{description}\"}}")
}

fn boolean(description: &str) -> String {
    format!("{{\"type\": \"boolean\", \"description\": \"{description}\"}}")
}

/// (topic, schema name, JSON schema) of the five channels.
pub(crate) fn channels() -> [(&'static str, &'static str, String); 5] {
    [
        (
            STATE,
            "ctc.State",
            schema(
                "ctc.State",
                "the measured descriptor state at one sample and its servo error",
                &[
                    ("seq", integer("sample index (t = seq h)")),
                    ("t", number("plant time (s)")),
                    ("q", numbers("descriptor coordinates")),
                    ("qd", numbers("descriptor velocities")),
                    ("sigma", number("servo error")),
                ],
            ),
        ),
        (
            COMMAND,
            "ctc.Command",
            schema(
                "ctc.Command",
                "a command the plant received from the controller",
                &[
                    ("period", integer("the state the plant was waiting on")),
                    ("t", number("plant time of that state (s)")),
                    ("seq", integer("the state this command answers")),
                    ("arrival", text("in-time, late, stale or out-of-sequence")),
                    (
                        "status",
                        text("ok, singular, not-converged, rejected-input, solver-failure"),
                    ),
                    (
                        "u",
                        numbers("the controller's input (empty without a force)"),
                    ),
                    ("iterations", integer("Newton iterations")),
                    ("residual", number("final residual")),
                    ("condition", number("condition estimate")),
                    ("rank", integer("numerical rank")),
                    ("compute_us", number("the controller's step time (us)")),
                ],
            ),
        ),
        (
            APPLIED,
            "ctc.Applied",
            schema(
                "ctc.Applied",
                "what the plant applied over [t, t + h]",
                &[
                    ("seq", integer("period")),
                    ("t", number("plant time (s)")),
                    ("u", numbers("the input applied")),
                    ("source", text("command, late:POLICY, safe:POLICY or none")),
                ],
            ),
        ),
        (
            LATENCY,
            "ctc.Latency",
            schema(
                "ctc.Latency",
                "the latencies of one period",
                &[
                    ("seq", integer("period")),
                    ("t", number("plant time (s)")),
                    (
                        "tick_lateness_us",
                        number("realtime: the plant's wake-up after its tick (us)"),
                    ),
                    (
                        "round_trip_us",
                        number("state published to its answer received (us)"),
                    ),
                    ("compute_us", number("the controller's step time (us)")),
                ],
            ),
        ),
        (
            DEADLINE,
            "ctc.DeadlineEvent",
            schema(
                "ctc.DeadlineEvent",
                "a period without a timely command (realtime)",
                &[
                    ("seq", integer("period")),
                    ("t", number("plant time (s)")),
                    (
                        "machine_stall",
                        boolean("the plant itself woke or published after the deadline"),
                    ),
                    (
                        "tick_lateness_us",
                        number("the plant's wake-up after its tick (us)"),
                    ),
                    ("applied", text("what the plant applied instead")),
                ],
            ),
        ),
    ]
}

/// Why a recording could not be written or read. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("{}: {source}", file.display())]
    Io {
        file: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: not a readable MCAP file: {reason}", file.display())]
    Mcap { file: PathBuf, reason: String },
    /// A CRC fails, or a record does not decode: the file was changed
    /// (`offset`: where the region found damaged starts).
    #[error("{}: damaged from byte {offset}: {reason}", file.display())]
    Corrupt {
        file: PathBuf,
        offset: u64,
        reason: String,
    },
    /// Cut short (`read_intact` reads what is before the cut).
    #[error("{0}")]
    Truncated(Box<Truncation>),
    #[error("{}: not a ctc recording: {reason}", file.display())]
    Foreign { file: PathBuf, reason: String },
    /// A ctc channel with another encoding or schema, or declared twice.
    #[error("{}: channel {topic} (byte {offset}): {reason}", file.display())]
    Channel {
        file: PathBuf,
        topic: &'static str,
        offset: u64,
        reason: String,
    },
    #[error("{}: {at}: field `{field}`: {reason}", file.display())]
    Field {
        file: PathBuf,
        at: MessageAt,
        field: &'static str,
        reason: String,
    },
    #[error("{}: {reason}", file.display())]
    Content { file: PathBuf, reason: String },
}

/// Who recorded a run and how.
#[derive(Clone, Copy, Debug)]
pub struct RunInfo<'a> {
    /// `plant` or `ctc simulate`.
    pub recorder: &'a str,
    /// `lockstep`, `realtime` or `in-process`.
    pub mode: &'a str,
    /// The scenario's TOML text, as the run read it.
    pub scenario_text: &'a str,
}

/// What was written.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Written {
    pub states: usize,
    pub commands: usize,
    pub applied: usize,
    pub latencies: usize,
    pub deadline_events: usize,
}

/// 64-bit FNV-1a of a text, as 16 hex digits.
pub fn text_hash(text: &str) -> String {
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.as_bytes() {
        hash ^= *b as u64;
        hash = hash.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{hash:016x}")
}

fn num(x: f64) -> Value {
    if x.is_finite() {
        json!(x)
    } else if x.is_nan() {
        Value::Null
    } else if x > 0.0 {
        json!("Infinity")
    } else {
        json!("-Infinity")
    }
}

fn nums(v: &[f64]) -> Value {
    Value::Array(v.iter().map(|x| num(*x)).collect())
}

fn us(ns: Option<u64>) -> Value {
    ns.map_or(Value::Null, |ns| num(ns as f64 / 1000.0))
}

pub(crate) fn time_ns(t: f64) -> u64 {
    if t.is_finite() && t > 0.0 {
        (t * 1e9).round() as u64
    } else {
        0
    }
}

fn status_key(code: u32) -> String {
    CommandStatus::from_code(code).map_or_else(|| format!("unknown-{code}"), |s| s.key().into())
}

/// Writes the run as MCAP to `path`.
pub fn write(
    path: &Path,
    scenario: &Scenario,
    info: &RunInfo,
    trace: &Trace,
    log: &PeriodLog,
) -> Result<Written, RecordError> {
    let file = std::fs::File::create(path).map_err(|source| RecordError::Io {
        file: path.to_path_buf(),
        source,
    })?;
    let mcap_error = |e: mcap::McapError| RecordError::Mcap {
        file: path.to_path_buf(),
        reason: e.to_string(),
    };
    let mut w = mcap::WriteOptions::new()
        .compression(None)
        .chunk_size(Some(CHUNK_BYTES))
        .profile("")
        .library(format!("ctc {}", env!("CARGO_PKG_VERSION")))
        .create(BufWriter::new(file))
        .map_err(mcap_error)?;
    let mut ids = BTreeMap::new();
    for (topic, name, schema) in channels() {
        let schema_id = w
            .add_schema(name, "jsonschema", schema.as_bytes())
            .map_err(mcap_error)?;
        let channel = w
            .add_channel(schema_id, topic, "json", &BTreeMap::new())
            .map_err(mcap_error)?;
        ids.insert(topic, (channel, 0u32));
    }
    let mut put = |w: &mut mcap::Writer<BufWriter<std::fs::File>>,
                   topic: &str,
                   t: f64,
                   value: Value|
     -> Result<(), mcap::McapError> {
        let (channel_id, sequence) = ids.get_mut(topic).expect("the five topics are registered");
        *sequence += 1;
        let header = mcap::records::MessageHeader {
            channel_id: *channel_id,
            sequence: *sequence,
            log_time: time_ns(t),
            publish_time: time_ns(t),
        };
        w.write_to_known_channel(&header, value.to_string().as_bytes())
    };

    let sizes = scenario.sizes();
    let mut metadata = BTreeMap::new();
    for (k, v) in [
        ("format", FORMAT.to_string()),
        ("recorder", info.recorder.to_string()),
        ("mode", info.mode.to_string()),
        ("scenario", scenario.name.clone()),
        ("scenario_hash", text_hash(info.scenario_text)),
        ("model", scenario.model_kind().to_string()),
        ("coordinates", scenario.coordinate_set().key().to_string()),
        ("task", scenario.task.key().to_string()),
        ("method", scenario.controller.method.key().to_string()),
        ("kp", format!("{:e}", scenario.controller.kp)),
        ("kd", format!("{:e}", scenario.controller.kd)),
        ("h", format!("{:e}", scenario.h)),
        ("n", sizes.n.to_string()),
        ("m", sizes.m.to_string()),
        ("l", sizes.l.to_string()),
        ("commands_not_kept", log.commands_not_kept().to_string()),
    ] {
        metadata.insert(k.to_string(), v);
    }
    w.write_metadata(&mcap::records::Metadata {
        name: METADATA.to_string(),
        metadata,
    })
    .map_err(mcap_error)?;
    w.attach(&mcap::Attachment {
        log_time: 0,
        create_time: 0,
        name: SCENARIO_ATTACHMENT.to_string(),
        media_type: "application/toml".to_string(),
        data: std::borrow::Cow::Borrowed(info.scenario_text.as_bytes()),
    })
    .map_err(mcap_error)?;

    let mut written = Written {
        states: 0,
        commands: 0,
        applied: 0,
        latencies: 0,
        deadline_events: 0,
    };
    // Merge by plant time so the file's messages are in log-time order.
    let periods = log.periods();
    let commands = log.commands();
    let (mut p, mut c) = (0, 0);
    for (seq, row) in trace.rows().enumerate() {
        let seq = seq as u64;
        put(
            &mut w,
            STATE,
            row.t,
            json!({"seq": seq, "t": num(row.t), "q": nums(&row.q), "qd": nums(&row.qd), "sigma": num(row.sigma)}),
        )
        .map_err(mcap_error)?;
        written.states += 1;
        while c < commands.len() && commands[c].period <= seq {
            let r = &commands[c];
            let cmd = &r.command;
            let l = (cmd.l as usize).min(MAX_L);
            put(
                &mut w,
                COMMAND,
                r.t,
                json!({
                    "period": r.period, "t": num(r.t), "seq": cmd.seq, "arrival": r.arrival.key(),
                    "status": status_key(cmd.status), "u": nums(&cmd.u[..l]),
                    "iterations": cmd.iterations, "residual": num(cmd.residual),
                    "condition": num(cmd.condition), "rank": cmd.rank,
                    "compute_us": num(cmd.compute_ns as f64 / 1000.0),
                }),
            )
            .map_err(mcap_error)?;
            written.commands += 1;
            c += 1;
        }
        while p < periods.len() && periods[p].seq <= seq {
            let period = &periods[p];
            let u = trace
                .row(period.seq as usize)
                .map_or(Inputs::zeros(0), |r| r.u);
            put(
                &mut w,
                APPLIED,
                period.t,
                json!({"seq": period.seq, "t": num(period.t), "u": nums(&u), "source": period.applied.key()}),
            )
            .map_err(mcap_error)?;
            written.applied += 1;
            if period.tick_lateness_ns.is_some()
                || period.round_trip_ns.is_some()
                || period.compute_ns.is_some()
            {
                put(
                    &mut w,
                    LATENCY,
                    period.t,
                    json!({
                        "seq": period.seq, "t": num(period.t),
                        "tick_lateness_us": us(period.tick_lateness_ns),
                        "round_trip_us": us(period.round_trip_ns),
                        "compute_us": us(period.compute_ns),
                    }),
                )
                .map_err(mcap_error)?;
                written.latencies += 1;
            }
            if period.deadline_missed {
                put(
                    &mut w,
                    DEADLINE,
                    period.t,
                    json!({
                        "seq": period.seq, "t": num(period.t),
                        "machine_stall": period.machine_stall,
                        "tick_lateness_us": us(period.tick_lateness_ns),
                        "applied": period.applied.key(),
                    }),
                )
                .map_err(mcap_error)?;
                written.deadline_events += 1;
            }
            p += 1;
        }
    }
    w.finish().map_err(mcap_error)?;
    let mut inner = w.into_inner();
    std::io::Write::flush(&mut inner).map_err(|source| RecordError::Io {
        file: path.to_path_buf(),
        source,
    })?;
    Ok(written)
}

#[cfg(test)]
mod tests;
