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
//! but a few stores into reserved memory.

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use serde_json::{json, Value};

use ctc_shared::periods::{Applied, Arrival, Period, PeriodLog, Received};
use ctc_shared::sample::{CommandSample, CommandStatus, MAX_L};
use ctc_shared::scenario::Scenario;
use ctc_shared::trace::{Row, Trace};
use ctc_shared::{Coordinates, Inputs};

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
fn channels() -> [(&'static str, &'static str, String); 5] {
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
    #[error("{}: not a ctc recording: {reason}", file.display())]
    Foreign { file: PathBuf, reason: String },
    #[error("{}: {topic} message {index}: field `{field}`: {reason}", file.display())]
    Field {
        file: PathBuf,
        topic: String,
        index: usize,
        field: String,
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

fn time_ns(t: f64) -> u64 {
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

/// One `/ctc/state` message.
#[derive(Clone, Debug, PartialEq)]
pub struct StateMessage {
    pub seq: u64,
    pub t: f64,
    pub q: Vec<f64>,
    pub qd: Vec<f64>,
    pub sigma: f64,
}

/// One `/ctc/applied` message.
#[derive(Clone, Debug, PartialEq)]
pub struct AppliedMessage {
    pub seq: u64,
    pub t: f64,
    pub u: Vec<f64>,
    pub source: Applied,
}

/// One `/ctc/deadline` message.
#[derive(Clone, Debug, PartialEq)]
pub struct DeadlineEvent {
    pub seq: u64,
    pub t: f64,
    pub machine_stall: bool,
    pub tick_lateness_us: f64,
    pub applied: Applied,
}

/// A recording read back.
#[derive(Clone, Debug)]
pub struct Recording {
    pub file: PathBuf,
    /// The `ctc.run` metadata.
    pub metadata: BTreeMap<String, String>,
    /// The scenario's TOML text (its hash checked against the metadata).
    pub scenario_text: String,
    pub n: usize,
    pub l: usize,
    pub states: Vec<StateMessage>,
    pub commands: Vec<Received>,
    pub applied: Vec<AppliedMessage>,
    /// One per timed period (the `/ctc/latency` messages).
    pub latencies: Vec<Period>,
    pub deadline_events: Vec<DeadlineEvent>,
}

impl Recording {
    /// The trace, row for row as the run's CSV has it.
    pub fn trace(&self) -> Trace {
        let (n, l) = (self.n, self.l);
        let mut trace = Trace::with_capacity(self.states.len(), n, l);
        let applied: BTreeMap<u64, &AppliedMessage> =
            self.applied.iter().map(|a| (a.seq, a)).collect();
        let in_time: BTreeMap<u64, &CommandSample> = self
            .commands
            .iter()
            .filter(|r| r.arrival == Arrival::InTime)
            .map(|r| (r.period, &r.command))
            .collect();
        for s in &self.states {
            let mut row = Row {
                t: s.t,
                q: Coordinates::from_slice(&s.q).unwrap_or(Coordinates::zeros(0)),
                qd: Coordinates::from_slice(&s.qd).unwrap_or(Coordinates::zeros(0)),
                sigma: s.sigma,
                u: Inputs::repeat(l, f64::NAN),
                iterations: 0,
                residual: f64::NAN,
                condition: f64::NAN,
            };
            if let Some(a) = applied.get(&s.seq) {
                row.u = Inputs::from_slice(&a.u).unwrap_or(row.u);
                if a.source == Applied::Command {
                    if let Some(c) = in_time.get(&s.seq) {
                        row.iterations = c.iterations;
                        row.residual = c.residual;
                        row.condition = c.condition;
                    }
                }
            }
            trace.push(&row);
        }
        trace
    }

    pub fn meta(&self, key: &str) -> Option<&str> {
        self.metadata.get(key).map(String::as_str)
    }
}

/// Reads a recording written by `write`; a broken, foreign or altered file
/// is an error naming the file and what is wrong, never a panic.
pub fn read(path: &Path) -> Result<Recording, RecordError> {
    let bytes = std::fs::read(path).map_err(|source| RecordError::Io {
        file: path.to_path_buf(),
        source,
    })?;
    parse(path, &bytes)
}

/// `read` on bytes already in memory; `path` names them in messages.
pub fn parse(path: &Path, bytes: &[u8]) -> Result<Recording, RecordError> {
    let file = path.to_path_buf();
    let mcap_error = |e: mcap::McapError| RecordError::Mcap {
        file: file.clone(),
        reason: e.to_string(),
    };
    let foreign = |reason: String| RecordError::Foreign {
        file: file.clone(),
        reason,
    };
    let reader = mcap::read::ChunkFlattener::new(bytes).map_err(mcap_error)?;
    let mut topics: BTreeMap<u16, String> = BTreeMap::new();
    let mut messages: BTreeMap<String, Vec<Value>> = BTreeMap::new();
    let mut metadata = None;
    let mut scenario_text = None;
    let mut footer = false;
    for record in reader {
        match record.map_err(mcap_error)? {
            mcap::records::Record::Footer(_) => footer = true,
            mcap::records::Record::Channel(c) => {
                if c.message_encoding != "json" {
                    continue;
                }
                topics.insert(c.id, c.topic);
            }
            mcap::records::Record::Message { header, data } => {
                let Some(topic) = topics.get(&header.channel_id) else {
                    continue;
                };
                let list = messages.entry(topic.clone()).or_default();
                let value: Value =
                    serde_json::from_slice(&data).map_err(|e| RecordError::Field {
                        file: file.clone(),
                        topic: topic.clone(),
                        index: list.len(),
                        field: "(message)".into(),
                        reason: format!("not JSON: {e}"),
                    })?;
                list.push(value);
            }
            mcap::records::Record::Metadata(m) if m.name == METADATA => {
                metadata = Some(m.metadata);
            }
            mcap::records::Record::Attachment { header, data, .. }
                if header.name == SCENARIO_ATTACHMENT =>
            {
                scenario_text = Some(String::from_utf8(data.into_owned()).map_err(|_| {
                    RecordError::Content {
                        file: file.clone(),
                        reason: format!("the `{SCENARIO_ATTACHMENT}` attachment is not UTF-8"),
                    }
                })?);
            }
            _ => {}
        }
    }
    if !footer || !bytes.ends_with(mcap::MAGIC) {
        return Err(RecordError::Mcap {
            file: file.clone(),
            reason: "it ends before its footer (cut short, or its writer did not finish)".into(),
        });
    }
    let metadata = metadata.ok_or_else(|| {
        foreign(format!(
            "no `{METADATA}` metadata record (its JSON channels: {})",
            if topics.is_empty() {
                "none".to_string()
            } else {
                topics.values().cloned().collect::<Vec<_>>().join(", ")
            }
        ))
    })?;
    match metadata.get("format").map(String::as_str) {
        Some(FORMAT) => {}
        other => {
            return Err(foreign(format!(
                "metadata `format` is {other:?}, expected `{FORMAT}`"
            )))
        }
    }
    let scenario_text =
        scenario_text.ok_or_else(|| foreign(format!("no `{SCENARIO_ATTACHMENT}` attachment")))?;
    let hash = text_hash(&scenario_text);
    if metadata.get("scenario_hash") != Some(&hash) {
        return Err(RecordError::Content {
            file: file.clone(),
            reason: format!(
                "the `{SCENARIO_ATTACHMENT}` attachment hashes to {hash}, the metadata says {:?}: \
                 the file was altered",
                metadata.get("scenario_hash")
            ),
        });
    }
    let size = |key: &str, cap: usize| -> Result<usize, RecordError> {
        let value = metadata.get(key);
        value
            .and_then(|v| v.parse::<usize>().ok())
            .filter(|v| *v <= cap)
            .ok_or_else(|| RecordError::Content {
                file: file.clone(),
                reason: format!("metadata `{key}` = {value:?}: expected a size up to {cap}"),
            })
    };
    let n = size("n", ctc_shared::sample::MAX_N)?;
    let l = size("l", MAX_L)?;

    let take = |topic: &str| messages.get(topic).map(Vec::as_slice).unwrap_or(&[]);
    let mut recording = Recording {
        file: file.clone(),
        metadata: metadata.clone(),
        scenario_text,
        n,
        l,
        states: Vec::new(),
        commands: Vec::new(),
        applied: Vec::new(),
        latencies: Vec::new(),
        deadline_events: Vec::new(),
    };
    for (index, v) in take(STATE).iter().enumerate() {
        let f = Fields::new(&file, STATE, index, v)?;
        recording.states.push(StateMessage {
            seq: f.u64("seq")?,
            t: f.f64("t")?,
            q: f.array("q", Some(n))?,
            qd: f.array("qd", Some(n))?,
            sigma: f.f64("sigma")?,
        });
    }
    for (index, v) in take(COMMAND).iter().enumerate() {
        let f = Fields::new(&file, COMMAND, index, v)?;
        let status = f.string("status")?;
        let status = (0..8)
            .filter_map(CommandStatus::from_code)
            .find(|s| s.key() == status)
            .ok_or_else(|| f.error("status", format!("`{status}` is not a command status")))?;
        let u = f.array("u", None)?;
        if u.len() > MAX_L {
            return Err(f.error("u", format!("{} entries, at most {MAX_L}", u.len())));
        }
        let mut command = CommandSample::EMPTY;
        command.seq = f.u64("seq")?;
        command.l = u.len() as u32;
        command.u[..u.len()].copy_from_slice(&u);
        command.status = status as u32;
        command.iterations = f.u32("iterations")?;
        command.rank = f.u32("rank")?;
        command.residual = f.f64("residual")?;
        command.condition = f.f64("condition")?;
        let compute_us = f.f64("compute_us")?;
        command.compute_ns = if compute_us.is_finite() && compute_us >= 0.0 {
            (compute_us * 1000.0).round() as u64
        } else {
            0
        };
        let arrival = f.string("arrival")?;
        recording.commands.push(Received {
            period: f.u64("period")?,
            t: f.f64("t")?,
            arrival: Arrival::from_key(arrival)
                .ok_or_else(|| f.error("arrival", format!("`{arrival}` is not an arrival")))?,
            command,
        });
    }
    for (index, v) in take(APPLIED).iter().enumerate() {
        let f = Fields::new(&file, APPLIED, index, v)?;
        let source = f.string("source")?;
        recording.applied.push(AppliedMessage {
            seq: f.u64("seq")?,
            t: f.f64("t")?,
            u: f.array("u", Some(l))?,
            source: Applied::from_key(source)
                .ok_or_else(|| f.error("source", format!("`{source}` is not a source")))?,
        });
    }
    for (index, v) in take(LATENCY).iter().enumerate() {
        let f = Fields::new(&file, LATENCY, index, v)?;
        let ns = |key: &str| -> Result<Option<u64>, RecordError> {
            let x = f.f64(key)?;
            Ok((x.is_finite() && x >= 0.0).then(|| (x * 1000.0).round() as u64))
        };
        recording.latencies.push(Period {
            seq: f.u64("seq")?,
            t: f.f64("t")?,
            tick_lateness_ns: ns("tick_lateness_us")?,
            round_trip_ns: ns("round_trip_us")?,
            compute_ns: ns("compute_us")?,
            deadline_missed: false,
            machine_stall: false,
            applied: Applied::Nothing,
        });
    }
    for (index, v) in take(DEADLINE).iter().enumerate() {
        let f = Fields::new(&file, DEADLINE, index, v)?;
        let applied = f.string("applied")?;
        recording.deadline_events.push(DeadlineEvent {
            seq: f.u64("seq")?,
            t: f.f64("t")?,
            machine_stall: f.bool("machine_stall")?,
            tick_lateness_us: f.f64("tick_lateness_us")?,
            applied: Applied::from_key(applied)
                .ok_or_else(|| f.error("applied", format!("`{applied}` is not a source")))?,
        });
    }
    if recording.states.is_empty() {
        return Err(RecordError::Content {
            file,
            reason: format!("no {STATE} message"),
        });
    }
    Ok(recording)
}

/// The fields of one JSON message, each read with an error naming it.
struct Fields<'a> {
    file: &'a Path,
    topic: &'a str,
    index: usize,
    object: &'a serde_json::Map<String, Value>,
}

impl<'a> Fields<'a> {
    fn new(
        file: &'a Path,
        topic: &'a str,
        index: usize,
        value: &'a Value,
    ) -> Result<Self, RecordError> {
        match value.as_object() {
            Some(object) => Ok(Fields {
                file,
                topic,
                index,
                object,
            }),
            None => Err(RecordError::Field {
                file: file.to_path_buf(),
                topic: topic.into(),
                index,
                field: "(message)".into(),
                reason: "not a JSON object".into(),
            }),
        }
    }

    fn error(&self, field: &str, reason: String) -> RecordError {
        RecordError::Field {
            file: self.file.to_path_buf(),
            topic: self.topic.into(),
            index: self.index,
            field: field.into(),
            reason,
        }
    }

    fn get(&self, field: &str) -> Result<&'a Value, RecordError> {
        self.object
            .get(field)
            .ok_or_else(|| self.error(field, "missing".into()))
    }

    fn number(&self, field: &str, v: &Value) -> Result<f64, RecordError> {
        match v {
            Value::Number(x) => x
                .as_f64()
                .ok_or_else(|| self.error(field, format!("{x} is not a number"))),
            Value::Null => Ok(f64::NAN),
            Value::String(s) if s == "Infinity" => Ok(f64::INFINITY),
            Value::String(s) if s == "-Infinity" => Ok(f64::NEG_INFINITY),
            other => Err(self.error(field, format!("{other} is not a number"))),
        }
    }

    fn f64(&self, field: &str) -> Result<f64, RecordError> {
        self.number(field, self.get(field)?)
    }

    fn u64(&self, field: &str) -> Result<u64, RecordError> {
        let v = self.get(field)?;
        v.as_u64()
            .ok_or_else(|| self.error(field, format!("{v} is not a non-negative integer")))
    }

    fn u32(&self, field: &str) -> Result<u32, RecordError> {
        let v = self.u64(field)?;
        u32::try_from(v).map_err(|_| self.error(field, format!("{v} is beyond 32 bits")))
    }

    fn bool(&self, field: &str) -> Result<bool, RecordError> {
        let v = self.get(field)?;
        v.as_bool()
            .ok_or_else(|| self.error(field, format!("{v} is not true or false")))
    }

    fn string(&self, field: &str) -> Result<&'a str, RecordError> {
        let v = self.get(field)?;
        v.as_str()
            .ok_or_else(|| self.error(field, format!("{v} is not a string")))
    }

    fn array(&self, field: &str, len: Option<usize>) -> Result<Vec<f64>, RecordError> {
        let v = self.get(field)?;
        let items = v
            .as_array()
            .ok_or_else(|| self.error(field, format!("{v} is not an array")))?;
        if let Some(len) = len.filter(|len| *len != items.len()) {
            return Err(self.error(
                field,
                format!("{} entries, the recording's size is {len}", items.len()),
            ));
        }
        items.iter().map(|x| self.number(field, x)).collect()
    }
}

#[cfg(test)]
mod tests;
