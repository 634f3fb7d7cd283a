//! Reading a recording back. Nothing damaged is read as something else:
//! every CRC the writer wrote is checked (`framing`), each of the five
//! channels must carry its schema, each message its schema's fields (no
//! more, no fewer) with values of their kind, numbered in order and
//! consistent with the state it belongs to. Every error names the file, and
//! where a message is wrong its topic, index, MCAP sequence, log time, byte
//! and field. A file cut short is read up to its first incomplete record
//! (`read_intact`); `read` refuses it, saying where it ends.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use serde_json::Value;

use ctc_shared::periods::{Applied, Arrival, Period, Received};
use ctc_shared::sample::{CommandSample, CommandStatus, MAX_L, MAX_N};
use ctc_shared::trace::{Row, Trace};
use ctc_shared::{Coordinates, Inputs};

use crate::framing::{self, Damage, Framed};
use crate::{
    channels, time_ns, RecordError, APPLIED, COMMAND, DEADLINE, FORMAT, LATENCY, METADATA,
    SCENARIO_ATTACHMENT, STATE,
};

/// One `/ctc/state` message.
#[derive(Clone, Debug, PartialEq)]
pub struct StateMessage {
    pub seq: u64,
    pub t: f64,
    pub q: Coordinates,
    pub qd: Coordinates,
    pub sigma: f64,
}

/// One `/ctc/applied` message.
#[derive(Clone, Debug, PartialEq)]
pub struct AppliedMessage {
    pub seq: u64,
    pub t: f64,
    pub u: Inputs,
    pub source: Applied,
}

/// One `/ctc/deadline` message.
#[derive(Clone, Debug, PartialEq)]
pub struct DeadlineEvent {
    pub seq: u64,
    pub t: f64,
    pub machine_stall: bool,
    /// NaN when the recording has none.
    pub tick_lateness_us: f64,
    pub applied: Applied,
}

/// Where a message is in a recording.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MessageAt {
    pub topic: &'static str,
    /// Its index among its topic's messages (from 0).
    pub index: usize,
    /// Its MCAP sequence number and log time (ns).
    pub sequence: u32,
    pub log_time: u64,
    /// The byte of the file its record starts at.
    pub offset: u64,
}

impl std::fmt::Display for MessageAt {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} message {} (sequence {}, log time {} ns, byte {})",
            self.topic, self.index, self.sequence, self.log_time, self.offset
        )
    }
}

/// Where a file cut short ends, and what of it was read.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Truncation {
    pub file: PathBuf,
    /// The file's length, and the first byte not read: the records before
    /// it are whole (a chunk only with its CRC checked).
    pub file_len: u64,
    pub intact_bytes: u64,
    /// What is at `intact_bytes`.
    pub reason: String,
    /// The last message read whole; None when none was.
    pub last_message: Option<MessageAt>,
}

impl std::fmt::Display for Truncation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}: cut short: {} bytes, whole up to byte {} ({}); the last message read whole is ",
            self.file.display(),
            self.file_len,
            self.intact_bytes,
            self.reason
        )?;
        match &self.last_message {
            Some(m) => write!(f, "{m}"),
            None => write!(f, "none"),
        }
    }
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
    /// Some when the file was cut short (`read_intact`): what is above is
    /// what it held before the cut.
    pub truncated: Option<Truncation>,
}

impl Recording {
    /// The trace, row for row as the run's CSV has it.
    pub fn trace(&self) -> Trace {
        let (n, l) = (self.n, self.l);
        let mut trace = Trace::with_capacity(self.states.len(), n, l);
        let applied: BTreeMap<u64, &AppliedMessage> =
            self.applied.iter().map(|a| (a.seq, a)).collect();
        // At most one per period (checked when read).
        let in_time: BTreeMap<u64, &CommandSample> = self
            .commands
            .iter()
            .filter(|r| r.arrival == Arrival::InTime)
            .map(|r| (r.period, &r.command))
            .collect();
        for s in &self.states {
            let mut row = Row {
                t: s.t,
                q: s.q,
                qd: s.qd,
                sigma: s.sigma,
                u: Inputs::repeat(l, f64::NAN),
                iterations: 0,
                residual: f64::NAN,
                condition: f64::NAN,
            };
            if let Some(a) = applied.get(&s.seq) {
                row.u = a.u;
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

/// Reads a recording written by `write`; a broken, foreign, altered or
/// truncated file is an error naming the file and what is wrong, never a panic.
pub fn read(path: &Path) -> Result<Recording, RecordError> {
    parse(path, &load(path)?)
}

/// As `read`, but a file cut short is read up to the damage: the recording
/// says where it ends (`truncated`). Any other damage is still an error.
pub fn read_intact(path: &Path) -> Result<Recording, RecordError> {
    parse_intact(path, &load(path)?)
}

fn load(path: &Path) -> Result<Vec<u8>, RecordError> {
    std::fs::read(path).map_err(|source| RecordError::Io {
        file: path.to_path_buf(),
        source,
    })
}

/// `read` on bytes already in memory; `path` names them in messages.
pub fn parse(path: &Path, bytes: &[u8]) -> Result<Recording, RecordError> {
    let recording = parse_intact(path, bytes)?;
    match recording.truncated {
        Some(cut) => Err(RecordError::Truncated(Box::new(cut))),
        None => Ok(recording),
    }
}

/// One message of a ctc topic, its JSON parsed.
struct Raw {
    at: MessageAt,
    value: Value,
}

/// `read_intact` on bytes already in memory.
pub fn parse_intact(path: &Path, bytes: &[u8]) -> Result<Recording, RecordError> {
    let file = path.to_path_buf();
    let walked = framing::walk(bytes).map_err(|damage| match damage {
        Damage::NotMcap(reason) => RecordError::Mcap {
            file: file.clone(),
            reason,
        },
        Damage::Corrupt { at, reason } => RecordError::Corrupt {
            file: file.clone(),
            offset: at,
            reason,
        },
    })?;
    let content = |reason: String| RecordError::Content {
        file: file.clone(),
        reason,
    };
    let foreign = |reason: String| RecordError::Foreign {
        file: file.clone(),
        reason,
    };
    let expected: Vec<(&'static str, &'static str, Vec<String>)> = channels()
        .into_iter()
        .map(|(topic, name, schema)| (topic, name, schema_fields(&schema).unwrap_or_default()))
        .collect();

    let mut schemas: BTreeMap<u16, (String, String, Vec<u8>)> = BTreeMap::new();
    // Channel id to the ctc topic it carries (None: another topic).
    let mut channel_topics: BTreeMap<u16, Option<&'static str>> = BTreeMap::new();
    let mut topic_channels: BTreeMap<&'static str, u16> = BTreeMap::new();
    let mut other_topics: Vec<String> = Vec::new();
    let mut messages: BTreeMap<&'static str, Vec<Raw>> = BTreeMap::new();
    let mut last_message: Option<MessageAt> = None;
    let mut metadata = None;
    let mut scenario_text = None;
    for Framed { offset, record } in walked.records {
        match record {
            mcap::records::Record::Schema { header, data } => {
                schemas.insert(header.id, (header.name, header.encoding, data.into_owned()));
            }
            mcap::records::Record::Channel(c) => {
                let Some((topic, name, fields)) = expected
                    .iter()
                    .find(|(t, ..)| *t == c.topic)
                    .map(|(t, n, f)| (*t, *n, f))
                else {
                    channel_topics.insert(c.id, None);
                    other_topics.push(c.topic);
                    continue;
                };
                let wrong = |reason: String| RecordError::Channel {
                    file: file.clone(),
                    topic,
                    offset,
                    reason,
                };
                match topic_channels.get(topic) {
                    Some(id) if *id == c.id => continue,
                    Some(id) => {
                        return Err(wrong(format!(
                            "declared twice, as channels {id} and {}",
                            c.id
                        )))
                    }
                    None => {}
                }
                if c.message_encoding != "json" {
                    return Err(wrong(format!(
                        "message encoding `{}`, expected `json`",
                        c.message_encoding
                    )));
                }
                let Some((schema_name, encoding, data)) = schemas.get(&c.schema_id) else {
                    return Err(wrong(format!(
                        "its schema {} is not in the file before it",
                        c.schema_id
                    )));
                };
                if schema_name.as_str() != name || encoding != "jsonschema" {
                    return Err(wrong(format!(
                        "schema `{schema_name}` ({encoding}), expected `{name}` (jsonschema)"
                    )));
                }
                let theirs = schema_fields(&String::from_utf8_lossy(data));
                if theirs.as_ref() != Some(fields) {
                    return Err(wrong(format!(
                        "schema `{name}` with the fields {}, expected {}",
                        theirs.map_or("(not a JSON schema)".to_string(), |f| f.join(", ")),
                        fields.join(", ")
                    )));
                }
                channel_topics.insert(c.id, Some(topic));
                topic_channels.insert(topic, c.id);
            }
            mcap::records::Record::Message { header, data } => {
                let topic = match channel_topics.get(&header.channel_id) {
                    Some(Some(topic)) => *topic,
                    Some(None) => continue,
                    None => {
                        return Err(RecordError::Corrupt {
                            file: file.clone(),
                            offset,
                            reason: format!(
                                "a message on channel {}, which no channel record before it \
                                 declares",
                                header.channel_id
                            ),
                        })
                    }
                };
                let list = messages.entry(topic).or_default();
                let at = MessageAt {
                    topic,
                    index: list.len(),
                    sequence: header.sequence,
                    log_time: header.log_time,
                    offset,
                };
                let error = |field: &'static str, reason: String| RecordError::Field {
                    file: file.clone(),
                    at: at.clone(),
                    field,
                    reason,
                };
                // The writer numbers each channel's messages from 1.
                let previous = list.last().map_or(0, |m| m.at.sequence);
                if u64::from(header.sequence) != u64::from(previous) + 1 {
                    return Err(error(
                        "(sequence)",
                        format!(
                            "sequence {} after {previous}: a message is missing, repeated or out \
                             of order",
                            header.sequence
                        ),
                    ));
                }
                let value: Value = serde_json::from_slice(&data)
                    .map_err(|e| error("(message)", format!("not JSON: {e}")))?;
                last_message = Some(at.clone());
                list.push(Raw { at, value });
            }
            mcap::records::Record::Metadata(m) if m.name == METADATA => {
                if metadata.is_some() {
                    return Err(content(format!(
                        "a second `{METADATA}` metadata record at byte {offset}"
                    )));
                }
                metadata = Some(m.metadata);
            }
            mcap::records::Record::Attachment { header, data, .. }
                if header.name == SCENARIO_ATTACHMENT =>
            {
                if scenario_text.is_some() {
                    return Err(content(format!(
                        "a second `{SCENARIO_ATTACHMENT}` attachment at byte {offset}"
                    )));
                }
                scenario_text = Some(String::from_utf8(data.into_owned()).map_err(|_| {
                    content(format!(
                        "the `{SCENARIO_ATTACHMENT}` attachment is not UTF-8"
                    ))
                })?);
            }
            _ => {}
        }
    }
    let truncated = walked.cut.map(|cut| Truncation {
        file: file.clone(),
        file_len: bytes.len() as u64,
        intact_bytes: cut.at,
        reason: cut.reason,
        last_message,
    });
    let cut_short = |what: String| match &truncated {
        // Cut before it: say where the file ends rather than what is missing.
        Some(t) => RecordError::Truncated(Box::new(Truncation {
            reason: format!("{}; {what}", t.reason),
            ..t.clone()
        })),
        None => foreign(what),
    };
    let metadata = metadata.ok_or_else(|| {
        let mut json: Vec<&str> = topic_channels.keys().copied().collect();
        json.extend(other_topics.iter().map(String::as_str));
        cut_short(format!(
            "no `{METADATA}` metadata record (its channels: {})",
            if json.is_empty() {
                "none".to_string()
            } else {
                json.join(", ")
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
    if truncated.is_none() && !walked.data_crc_checked {
        return Err(content(
            "its data section carries no CRC (ctc writes one): a changed byte would go unseen"
                .into(),
        ));
    }
    let scenario_text =
        scenario_text.ok_or_else(|| cut_short(format!("no `{SCENARIO_ATTACHMENT}` attachment")))?;
    let hash = crate::text_hash(&scenario_text);
    if metadata.get("scenario_hash") != Some(&hash) {
        return Err(content(format!(
            "the `{SCENARIO_ATTACHMENT}` attachment hashes to {hash}, the metadata says {:?}: \
             the file was altered",
            metadata.get("scenario_hash")
        )));
    }
    let size = |key: &str, cap: usize| -> Result<usize, RecordError> {
        let value = metadata.get(key);
        value
            .and_then(|v| v.parse::<usize>().ok())
            .filter(|v| *v <= cap)
            .ok_or_else(|| {
                content(format!(
                    "metadata `{key}` = {value:?}: expected a size up to {cap}"
                ))
            })
    };
    let n = size("n", MAX_N)?;
    let l = size("l", MAX_L)?;
    let commands_not_kept = size("commands_not_kept", usize::MAX)?;
    for (topic, ..) in &expected {
        if !topic_channels.contains_key(topic) {
            return Err(cut_short(format!("no `{topic}` channel")));
        }
    }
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
        truncated: truncated.clone(),
    };
    let fields_of = |topic: &str| fields_of(&expected, topic);
    let take = |topic: &str| messages.get(topic).map(Vec::as_slice).unwrap_or(&[]);

    for raw in take(STATE) {
        let f = Fields::new(&file, raw, fields_of(STATE))?;
        let seq = f.u64("seq")?;
        if seq != raw.at.index as u64 {
            return Err(f.error(
                "seq",
                format!(
                    "{seq}, expected {}: rows are numbered from 0 without a gap",
                    raw.at.index
                ),
            ));
        }
        recording.states.push(StateMessage {
            seq,
            t: f.time()?,
            q: f.vector("q", n)?,
            qd: f.vector("qd", n)?,
            sigma: f.f64("sigma")?,
        });
    }
    let states = &recording.states;
    // The state a message of period `seq` belongs to: in the file before it, at the same time.
    let state_of =
        |f: &Fields, field: &'static str, seq: u64, t: f64| match states.get(seq as usize) {
            None => Err(f.error(
                field,
                format!(
                    "{seq}: no state {seq} comes before it ({} do)",
                    states.len()
                ),
            )),
            Some(s) if s.t.to_bits() != t.to_bits() => {
                Err(f.error("t", format!("{t}, its state {seq} was at t = {}", s.t)))
            }
            Some(_) => Ok(()),
        };

    let mut in_time = BTreeSet::new();
    for raw in take(COMMAND) {
        let f = Fields::new(&file, raw, fields_of(COMMAND))?;
        let status = f.string("status")?;
        let status = status_code(status)
            .ok_or_else(|| f.error("status", format!("`{status}` is not a command status")))?;
        let u = f.array("u")?;
        if u.len() > MAX_L {
            return Err(f.error("u", format!("{} entries, at most {MAX_L}", u.len())));
        }
        let period = f.u64("period")?;
        if let Some(before) = recording.commands.last().map(|r| r.period) {
            if period < before {
                return Err(f.error(
                    "period",
                    format!("{period} after a command of period {before}: out of order"),
                ));
            }
        }
        let t = f.time()?;
        state_of(&f, "period", period, t)?;
        let mut command = CommandSample::EMPTY;
        command.seq = f.u64("seq")?;
        command.l = u.len() as u32;
        command.u[..u.len()].copy_from_slice(&u);
        command.status = status;
        command.iterations = f.u32("iterations")?;
        command.rank = f.u32("rank")?;
        command.residual = f.f64("residual")?;
        command.condition = f.f64("condition")?;
        command.compute_ns = f.micros("compute_us")?.ok_or_else(|| {
            f.error(
                "compute_us",
                "null: every command says its step time".into(),
            )
        })?;
        let arrival = f.string("arrival")?;
        let arrival = Arrival::from_key(arrival)
            .ok_or_else(|| f.error("arrival", format!("`{arrival}` is not an arrival")))?;
        if arrival == Arrival::InTime {
            if command.seq != period {
                return Err(f.error(
                    "seq",
                    format!(
                        "{}: an in-time command answers its period, {period}",
                        command.seq
                    ),
                ));
            }
            if !in_time.insert(period) {
                return Err(f.error(
                    "arrival",
                    format!("a second in-time command for period {period}"),
                ));
            }
        }
        recording.commands.push(Received {
            period,
            t,
            arrival,
            command,
        });
    }
    let mut applied_sources = BTreeMap::new();
    for raw in take(APPLIED) {
        let f = Fields::new(&file, raw, fields_of(APPLIED))?;
        let seq = f.u64("seq")?;
        f.increasing("seq", seq, recording.applied.last().map(|a| a.seq))?;
        let t = f.time()?;
        state_of(&f, "seq", seq, t)?;
        let source = f.string("source")?;
        let source = Applied::from_key(source)
            .ok_or_else(|| f.error("source", format!("`{source}` is not a source")))?;
        let u = f.vector("u", l)?;
        if source != Applied::Nothing && !u.iter().all(|x| x.is_finite()) {
            return Err(f.error(
                "u",
                format!(
                    "{:?} with source `{}`: the plant applies only finite inputs",
                    u.as_slice(),
                    source.key()
                ),
            ));
        }
        if source == Applied::Command && !in_time.contains(&seq) && commands_not_kept == 0 {
            return Err(f.error(
                "source",
                format!("`command`, but no in-time command of period {seq} comes before it"),
            ));
        }
        applied_sources.insert(seq, source);
        recording.applied.push(AppliedMessage { seq, t, u, source });
    }
    // Written right after its period's applied message.
    let applied_of = |f: &Fields, seq: u64| {
        applied_sources.get(&seq).copied().ok_or_else(|| {
            f.error(
                "seq",
                format!("{seq}: no applied message of period {seq} comes before it"),
            )
        })
    };
    for raw in take(LATENCY) {
        let f = Fields::new(&file, raw, fields_of(LATENCY))?;
        let seq = f.u64("seq")?;
        f.increasing("seq", seq, recording.latencies.last().map(|p| p.seq))?;
        applied_of(&f, seq)?;
        let t = f.time()?;
        state_of(&f, "seq", seq, t)?;
        recording.latencies.push(Period {
            seq,
            t,
            tick_lateness_ns: f.micros("tick_lateness_us")?,
            round_trip_ns: f.micros("round_trip_us")?,
            compute_ns: f.micros("compute_us")?,
            deadline_missed: false,
            machine_stall: false,
            applied: Applied::Nothing,
        });
    }
    for raw in take(DEADLINE) {
        let f = Fields::new(&file, raw, fields_of(DEADLINE))?;
        let seq = f.u64("seq")?;
        f.increasing("seq", seq, recording.deadline_events.last().map(|d| d.seq))?;
        let source = applied_of(&f, seq)?;
        let t = f.time()?;
        state_of(&f, "seq", seq, t)?;
        let applied = f.string("applied")?;
        let applied = Applied::from_key(applied)
            .ok_or_else(|| f.error("applied", format!("`{applied}` is not a source")))?;
        if applied != source {
            return Err(f.error(
                "applied",
                format!(
                    "`{}`, the applied message of period {seq} says `{}`",
                    applied.key(),
                    source.key()
                ),
            ));
        }
        recording.deadline_events.push(DeadlineEvent {
            seq,
            t,
            machine_stall: f.bool("machine_stall")?,
            tick_lateness_us: f
                .micros("tick_lateness_us")?
                .map_or(f64::NAN, |ns| ns as f64 / 1000.0),
            applied,
        });
    }
    if recording.states.is_empty() {
        return Err(cut_short(format!("no {STATE} message")));
    }
    Ok(recording)
}

/// A status key as the writer writes it: `ok`, `singular`, ..., or
/// `unknown-N` for a code N no controller sends (a peer's garbage, kept as received).
fn status_code(key: &str) -> Option<u32> {
    if let Some(known) = (0..8)
        .filter_map(CommandStatus::from_code)
        .find(|s| s.key() == key)
    {
        return Some(known as u32);
    }
    let code: u32 = key.strip_prefix("unknown-")?.parse().ok()?;
    // Only the writer's spelling of it: no sign, no leading zero.
    (CommandStatus::from_code(code).is_none() && code.to_string() == key["unknown-".len()..])
        .then_some(code)
}

/// The fields the schema of `topic` has.
fn fields_of<'e>(expected: &'e [(&str, &str, Vec<String>)], topic: &str) -> &'e [String] {
    expected
        .iter()
        .find(|(t, ..)| *t == topic)
        .map_or(&[], |(.., f)| f.as_slice())
}

/// The property names of a JSON schema (sorted), if it is one.
fn schema_fields(schema: &str) -> Option<Vec<String>> {
    let value: Value = serde_json::from_str(schema).ok()?;
    let mut fields: Vec<String> = value
        .get("properties")?
        .as_object()?
        .keys()
        .cloned()
        .collect();
    fields.sort();
    Some(fields)
}

/// The fields of one JSON message, each read with an error naming it.
struct Fields<'a> {
    file: &'a Path,
    at: &'a MessageAt,
    object: &'a serde_json::Map<String, Value>,
}

impl<'a> Fields<'a> {
    /// The message's object; it has exactly the schema's fields.
    fn new(file: &'a Path, raw: &'a Raw, fields: &[String]) -> Result<Self, RecordError> {
        let error = |field: &'static str, reason: String| RecordError::Field {
            file: file.to_path_buf(),
            at: raw.at.clone(),
            field,
            reason,
        };
        let object = raw
            .value
            .as_object()
            .ok_or_else(|| error("(message)", "not a JSON object".into()))?;
        if let Some(extra) = object.keys().find(|k| !fields.contains(k)) {
            return Err(error(
                "(message)",
                format!("a field `{extra}` its schema does not have"),
            ));
        }
        Ok(Fields {
            file,
            at: &raw.at,
            object,
        })
    }

    fn error(&self, field: &'static str, reason: String) -> RecordError {
        RecordError::Field {
            file: self.file.to_path_buf(),
            at: self.at.clone(),
            field,
            reason,
        }
    }

    fn get(&self, field: &'static str) -> Result<&'a Value, RecordError> {
        self.object
            .get(field)
            .ok_or_else(|| self.error(field, "missing".into()))
    }

    fn number(&self, field: &'static str, v: &Value) -> Result<f64, RecordError> {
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

    fn f64(&self, field: &'static str) -> Result<f64, RecordError> {
        self.number(field, self.get(field)?)
    }

    /// `t`: finite, and the message's log time (what the writer made of it).
    fn time(&self) -> Result<f64, RecordError> {
        let t = self.f64("t")?;
        if !t.is_finite() {
            return Err(self.error("t", format!("{t}: plant time is finite")));
        }
        if time_ns(t) != self.at.log_time {
            return Err(self.error(
                "t",
                format!(
                    "{t} s, but the message's log time is {} ns",
                    self.at.log_time
                ),
            ));
        }
        Ok(t)
    }

    /// A duration in microseconds as ns: null is none, else finite and not negative.
    fn micros(&self, field: &'static str) -> Result<Option<u64>, RecordError> {
        let v = self.get(field)?;
        if v.is_null() {
            return Ok(None);
        }
        let x = self.number(field, v)?;
        if x.is_finite() && x >= 0.0 {
            Ok(Some((x * 1000.0).round() as u64))
        } else {
            Err(self.error(
                field,
                format!("{v}: a duration is null or a number of microseconds, not negative"),
            ))
        }
    }

    fn u64(&self, field: &'static str) -> Result<u64, RecordError> {
        let v = self.get(field)?;
        v.as_u64()
            .ok_or_else(|| self.error(field, format!("{v} is not a non-negative integer")))
    }

    fn u32(&self, field: &'static str) -> Result<u32, RecordError> {
        let v = self.u64(field)?;
        u32::try_from(v).map_err(|_| self.error(field, format!("{v} is beyond 32 bits")))
    }

    /// `seq` after the previous message's of the topic.
    fn increasing(
        &self,
        field: &'static str,
        seq: u64,
        previous: Option<u64>,
    ) -> Result<(), RecordError> {
        match previous {
            Some(p) if seq <= p => Err(self.error(
                field,
                format!("{seq} after {p}: one message per period, in order"),
            )),
            _ => Ok(()),
        }
    }

    fn bool(&self, field: &'static str) -> Result<bool, RecordError> {
        let v = self.get(field)?;
        v.as_bool()
            .ok_or_else(|| self.error(field, format!("{v} is not true or false")))
    }

    fn string(&self, field: &'static str) -> Result<&'a str, RecordError> {
        let v = self.get(field)?;
        v.as_str()
            .ok_or_else(|| self.error(field, format!("{v} is not a string")))
    }

    fn array(&self, field: &'static str) -> Result<Vec<f64>, RecordError> {
        let v = self.get(field)?;
        let items = v
            .as_array()
            .ok_or_else(|| self.error(field, format!("{v} is not an array")))?;
        items.iter().map(|x| self.number(field, x)).collect()
    }

    /// An array of exactly `len` numbers (the recording's n or l).
    fn vector<const CAP: usize>(
        &self,
        field: &'static str,
        len: usize,
    ) -> Result<ctc_shared::fixed::Fixed<CAP>, RecordError> {
        let items = self.array(field)?;
        if items.len() != len {
            return Err(self.error(
                field,
                format!("{} entries, the recording's size is {len}", items.len()),
            ));
        }
        ctc_shared::fixed::Fixed::from_slice(&items)
            .ok_or_else(|| self.error(field, format!("{len} entries, at most {CAP}")))
    }
}
