//! Damaged recordings: a real recording (`ctc simulate --mcap`'s, of the
//! in-process run) cut short at several places, with a byte flipped, with a
//! message or a channel's schema rewritten (a valid MCAP file, CRCs and all,
//! whose content is wrong). Each is an error naming the file and where it is
//! wrong; a file cut short is read up to the cut (`read_intact`) and
//! replayed so only with `ctc replay --intact`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use ctc_record::{RecordError, RunInfo, APPLIED, COMMAND, LATENCY, STATE};
use ctc_tests::{ctc_binary, document, TempFile};
use serde_json::Value;

/// A recording of 0.5 s of the crane (500 periods), in process as `ctc simulate --mcap` writes it.
fn recording(tag: &str) -> (TempFile, Vec<u8>) {
    let doc = document("crane.toml", &["timing.horizon=0.5"]);
    let run = ctc::run(doc.scenario());
    let file = TempFile::new(tag, "mcap");
    let text = doc.text();
    let info = RunInfo {
        recorder: "ctc simulate",
        mode: "in-process",
        scenario_text: &text,
    };
    ctc_record::write(&file.0, doc.scenario(), &info, &run.trace, &run.periods)
        .unwrap_or_else(|e| panic!("{e}"));
    let bytes = std::fs::read(&file.0).expect("written");
    (file, bytes)
}

fn error(path: &Path, bytes: &[u8]) -> RecordError {
    match ctc_record::parse(path, bytes) {
        Ok(r) => panic!("{} bytes read as {} states", bytes.len(), r.states.len()),
        Err(e) => e,
    }
}

/// A message of a ctc topic as the rewrite sees it: `None` drops it.
struct Message {
    topic: String,
    index: usize,
    sequence: u32,
    json: Option<Value>,
}

/// What a rewrite may change.
#[derive(Default)]
struct Edits<'a> {
    /// Schema name -> new schema text.
    schema: BTreeMap<&'a str, String>,
    /// Topic -> new message encoding.
    encoding: BTreeMap<&'a str, &'a str>,
}

/// The recording written again record for record through the mcap crate's
/// writer (every CRC valid), with `edit` applied to each message.
fn rewrite(bytes: &[u8], edits: &Edits, mut edit: impl FnMut(&mut Message)) -> Vec<u8> {
    let options = mcap::WriteOptions::new()
        .compression(None)
        .chunk_size(Some(ctc_record::CHUNK_BYTES));
    let mut w = options
        .create(std::io::Cursor::new(Vec::new()))
        .expect("writer");
    let mut schemas = BTreeMap::new();
    let mut channels = BTreeMap::new();
    let mut counts: BTreeMap<String, usize> = BTreeMap::new();
    let records = mcap::read::ChunkFlattener::new(bytes).expect("a readable recording");
    for record in records {
        match record.expect("a readable recording") {
            mcap::records::Record::Schema { header, data } => {
                let data = edits
                    .schema
                    .get(header.name.as_str())
                    .map_or(data.into_owned(), |s| s.clone().into_bytes());
                let id = w
                    .add_schema(&header.name, &header.encoding, &data)
                    .expect("schema");
                schemas.insert(header.id, id);
            }
            mcap::records::Record::Channel(c) => {
                let encoding = edits
                    .encoding
                    .get(c.topic.as_str())
                    .copied()
                    .unwrap_or(&c.message_encoding);
                let id = w
                    .add_channel(schemas[&c.schema_id], &c.topic, encoding, &c.metadata)
                    .expect("channel");
                channels.insert(c.id, (id, c.topic.clone()));
            }
            mcap::records::Record::Message { header, data } => {
                let (id, topic) = &channels[&header.channel_id];
                let index = counts.entry(topic.clone()).or_default();
                let mut m = Message {
                    topic: topic.clone(),
                    index: *index,
                    sequence: header.sequence,
                    json: Some(serde_json::from_slice(&data).expect("JSON")),
                };
                *index += 1;
                edit(&mut m);
                if let Some(json) = m.json {
                    let header = mcap::records::MessageHeader {
                        channel_id: *id,
                        sequence: m.sequence,
                        ..header
                    };
                    w.write_to_known_channel(&header, json.to_string().as_bytes())
                        .expect("message");
                }
            }
            mcap::records::Record::Metadata(m) => w.write_metadata(&m).expect("metadata"),
            mcap::records::Record::Attachment { header, data, .. } => w
                .attach(&mcap::Attachment {
                    log_time: header.log_time,
                    create_time: header.create_time,
                    name: header.name,
                    media_type: header.media_type,
                    data,
                })
                .expect("attachment"),
            _ => {}
        }
    }
    w.finish().expect("finished");
    w.into_inner().into_inner()
}

/// The byte offsets of the records of a (whole) file, by opcode.
fn records(bytes: &[u8]) -> Vec<(usize, u8, usize)> {
    let mut at = 8;
    let mut list = Vec::new();
    while at + 9 <= bytes.len() {
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().expect("8 bytes")) as usize;
        list.push((at, bytes[at], len));
        at += 9 + len;
    }
    list
}

const CHUNK: u8 = 0x06;
const ATTACHMENT: u8 = 0x09;
const DATA_END: u8 = 0x0F;

/// What a file cut at some byte still holds.
#[derive(Debug, PartialEq)]
enum Left {
    /// Not one state message (or not even the scenario).
    Nothing,
    /// The first states, not all.
    Some,
    /// Every message (the cut is past the last chunk).
    All,
}

#[test]
fn a_recording_cut_short_is_refused_saying_where_it_ends_and_read_up_to_the_cut() {
    let (file, good) = recording("cut");
    let full = ctc_record::parse(&file.0, &good).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(full.states.len(), 501);
    let layout = records(&good);
    let attachment = layout
        .iter()
        .find(|r| r.1 == ATTACHMENT)
        .expect("attachment");
    // The chunks after the attachment hold the messages (the first one, the schemas and channels).
    let chunks: Vec<&(usize, u8, usize)> = layout
        .iter()
        .filter(|r| r.1 == CHUNK && r.0 > attachment.0)
        .collect();
    assert!(
        chunks.len() >= 3,
        "several chunks of at most {} bytes: {layout:?}",
        ctc_record::CHUNK_BYTES
    );
    let data_end = layout.iter().find(|r| r.1 == DATA_END).expect("data end").0;
    let mut cuts = vec![
        (12, Left::Nothing),                // in the header
        (attachment.0 + 40, Left::Nothing), // in the scenario attachment
        (chunks[0].0 + 100, Left::Nothing), // in the first message chunk
        (data_end - 1, Left::All),          // in the last message index
        (data_end + 20, Left::All),         // in the summary
        (good.len() - 3, Left::All),        // in the closing magic
    ];
    cuts.extend(chunks[1..].iter().map(|c| (c.0 + c.2 / 2, Left::Some)));
    let cut_file = TempFile::new("cut-copy", "mcap");
    for (cut, left) in cuts {
        let bytes = &good[..cut];
        let e = error(&file.0, bytes);
        let RecordError::Truncated(t) = &e else {
            panic!("cut at {cut}: {e}");
        };
        let text = e.to_string();
        assert!(
            text.starts_with(&format!("{}: cut short: {cut} bytes", file.0.display())),
            "{text}"
        );
        assert_eq!(t.file_len, cut as u64);
        assert!(t.intact_bytes <= cut as u64, "{text}");
        // `ctc replay` refuses it and says where it ends.
        std::fs::write(&cut_file.0, bytes).expect("temp dir");
        let out = Command::new(ctc_binary())
            .arg("replay")
            .arg(&cut_file.0)
            .output()
            .expect("ctc runs");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{stderr}");
        assert!(
            stderr.contains(&format!("{}: cut short", cut_file.0.display()))
                && stderr.contains("--intact"),
            "{stderr}"
        );
        let intact = ctc_record::parse_intact(&file.0, bytes);
        if left == Left::Nothing {
            assert!(
                matches!(&intact, Err(RecordError::Truncated(_))),
                "cut at {cut}: {intact:?}"
            );
            continue;
        }
        let intact = intact.unwrap_or_else(|e| panic!("cut at {cut}: {e}"));
        assert_eq!(intact.truncated.as_ref(), Some(&**t));
        // What was read is the recording's beginning, value for value.
        let k = intact.states.len();
        assert_eq!(intact.states[..], full.states[..k], "cut at {cut}");
        assert_eq!(intact.applied[..], full.applied[..intact.applied.len()]);
        let last = t.last_message.as_ref().expect("a message survived");
        assert!(text.contains(&last.to_string()), "{text}");
        assert!(last.offset < t.intact_bytes, "{text}");
        if left == Left::All {
            assert_eq!(k, full.states.len(), "cut at {cut}: every message is there");
        } else {
            assert!(k > 0 && k < full.states.len(), "cut at {cut}: {k} states");
            // At most a chunk (and its indexes) is lost; the last message
            // read whole is the last before the cut.
            assert!(
                cut as u64 - t.intact_bytes <= ctc_record::CHUNK_BYTES + 4096,
                "cut at {cut}: {text}"
            );
            assert!(last.log_time >= (intact.states[k - 1].t * 1e9).round() as u64);
        }
        // `--intact` replays what is before the cut, with a warning.
        let out = Command::new(ctc_binary())
            .args(["replay", "--intact"])
            .arg(&cut_file.0)
            .output()
            .expect("ctc runs");
        let stdout = String::from_utf8_lossy(&out.stdout);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(0), "{stdout}{stderr}");
        assert!(
            stderr.contains("warning") && stderr.contains("cut short"),
            "{stderr}"
        );
        assert!(
            stdout.contains("WARNING: the file is cut short")
                && stdout.contains(&format!(
                    "{} states, {} recorded answers",
                    k,
                    intact.commands.len()
                ))
                && stdout.contains(&format!(
                    "{n} of {n} recorded answers identical bit for bit, 0 differ",
                    n = intact.commands.len()
                )),
            "{stdout}"
        );
    }
}

/// The first byte of `needle` at or after `from`.
fn find(bytes: &[u8], from: usize, needle: &[u8]) -> usize {
    from + bytes[from..]
        .windows(needle.len())
        .position(|w| w == needle)
        .unwrap_or_else(|| panic!("{:?} not found", String::from_utf8_lossy(needle)))
}

#[test]
fn a_flipped_byte_anywhere_is_an_error_naming_where() {
    let (file, good) = recording("flip");
    let layout = records(&good);
    let data_end = layout.iter().find(|r| r.1 == DATA_END).expect("data end").0;
    let second_chunk = layout
        .iter()
        .filter(|r| r.1 == CHUNK)
        .nth(1)
        .expect("chunks");
    // A digit of a state's q in the second message chunk (1 -> 2: still a
    // number, still JSON), the scenario's kp in the metadata, a byte of
    // the attachment, a byte of the summary.
    let q = find(&good, second_chunk.0, b"\"q\":[") + 5;
    let digit = q + good[q..]
        .iter()
        .position(u8::is_ascii_digit)
        .expect("a digit");
    let kp = find(&good, 8, b"kp") + 6;
    let attachment = find(&good, 8, b"[controller]");
    let cases: [(&str, usize, &str); 4] = [
        ("a digit of q", digit, "fails its CRC (saved"),
        ("the metadata", kp, "the data section (bytes 0 to"),
        ("the attachment", attachment, "attachment"),
        ("the summary", data_end + 30, "the summary section"),
    ];
    for (what, at, says) in cases {
        let mut bytes = good.clone();
        bytes[at] = if bytes[at] == b'2' { b'3' } else { b'2' };
        let e = error(&file.0, &bytes);
        let text = e.to_string();
        let RecordError::Corrupt {
            file: f, offset, ..
        } = &e
        else {
            panic!("{what}: {text}");
        };
        assert_eq!(f, &file.0);
        assert!(
            text.starts_with(&format!("{}: damaged from byte {offset}", file.0.display()))
                && text.contains(says),
            "{what}: {text}"
        );
        assert!(*offset as usize <= at, "{what}: {text}");
        if what == "a digit of q" {
            assert_eq!(*offset as usize, second_chunk.0, "{text}");
        }
    }
}

/// The error of `bytes` is a field error of `topic`'s message `index`, field `field`.
fn assert_field(path: &Path, bytes: &[u8], topic: &str, index: usize, field: &str, says: &str) {
    let e = error(path, bytes);
    let text = e.to_string();
    let RecordError::Field {
        file,
        at,
        field: f,
        reason,
    } = &e
    else {
        panic!("{topic} {index} {field}: {text}");
    };
    assert_eq!(file, path);
    assert_eq!((at.topic, at.index, *f), (topic, index, field), "{text}");
    assert!(reason.contains(says), "{text}");
    assert!(
        text.starts_with(&format!(
            "{}: {topic} message {index} (sequence {}, log time {} ns, byte {}): field `{field}`: ",
            path.display(),
            at.sequence,
            at.log_time,
            at.offset
        )),
        "{text}"
    );
}

fn set(m: &mut Message, field: &str, value: Value) {
    if let Some(Value::Object(o)) = &mut m.json {
        o.insert(field.to_string(), value);
    }
}

#[test]
fn a_malformed_message_names_file_topic_message_and_field() {
    let (file, good) = recording("field");
    let path: PathBuf = file.0.clone();
    let none = Edits::default();
    // The rewrite alone changes nothing that matters.
    let same = rewrite(&good, &none, |_| {});
    let back = ctc_record::parse(&path, &same).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(back.states.len(), 501);

    let on = |topic: &'static str, index: usize, change: fn(&mut Message)| {
        rewrite(&good, &none, move |m| {
            if m.topic == topic && m.index == index {
                change(m);
            }
        })
    };
    type Case = (
        &'static str,
        usize,
        &'static str,
        &'static str,
        fn(&mut Message),
    );
    let cases: [Case; 12] = [
        (STATE, 40, "q", "the recording's size is", |m| {
            if let Some(Value::Array(q)) = m.json.as_mut().and_then(|j| j.get_mut("q")) {
                q.push(0.5.into());
            }
        }),
        (STATE, 41, "t", "plant time is finite", |m| {
            set(m, "t", Value::Null)
        }),
        (STATE, 42, "t", "log time", |m| set(m, "t", 7.0.into())),
        (STATE, 43, "seq", "without a gap", |m| {
            set(m, "seq", 44.into())
        }),
        (STATE, 44, "sigma", "missing", |m| {
            if let Some(Value::Object(o)) = &mut m.json {
                o.remove("sigma");
            }
        }),
        (STATE, 45, "(message)", "its schema does not have", |m| {
            set(m, "pose", 1.into())
        }),
        (
            STATE,
            46,
            "(sequence)",
            "missing, repeated or out of order",
            |m| m.json = None,
        ),
        (APPLIED, 50, "u", "only finite inputs", |m| {
            if let Some(Value::Array(u)) = m.json.as_mut().and_then(|j| j.get_mut("u")) {
                u[0] = Value::Null;
            }
        }),
        (APPLIED, 51, "seq", "in order", |m| set(m, "seq", 50.into())),
        (COMMAND, 60, "compute_us", "not negative", |m| {
            set(m, "compute_us", (-5.0).into())
        }),
        (COMMAND, 61, "arrival", "not an arrival", |m| {
            set(m, "arrival", "early".into())
        }),
        (LATENCY, 70, "compute_us", "not negative", |m| {
            set(m, "compute_us", "Infinity".into())
        }),
    ];
    // (A dropped message: the next one takes its index, its sequence out of order.)
    for (topic, index, field, says, change) in cases {
        assert_field(&path, &on(topic, index, change), topic, index, field, says);
    }
}

#[test]
fn a_channel_of_another_schema_or_encoding_is_refused_by_name() {
    let (file, good) = recording("schema");
    let path = file.0.clone();
    // /ctc/state with a schema of other fields (what another version might write).
    let mut edits = Edits::default();
    edits.schema.insert(
        "ctc.State",
        r#"{"type": "object", "properties": {"seq": {}, "t": {}, "position": {}, "velocity": {}}}"#
            .to_string(),
    );
    let e = error(&path, &rewrite(&good, &edits, |_| {}));
    let text = e.to_string();
    assert!(
        matches!(&e, RecordError::Channel { topic, .. } if *topic == STATE)
            && text.starts_with(&format!("{}: channel /ctc/state (byte ", path.display()))
            && text.contains("position, seq, t, velocity"),
        "{text}"
    );
    // /ctc/command in another encoding: today's reader skipped the channel
    // and replayed a recording without a single recorded answer.
    let mut edits = Edits::default();
    edits.encoding.insert(COMMAND, "cbor");
    let e = error(&path, &rewrite(&good, &edits, |_| {}));
    let text = e.to_string();
    assert!(
        matches!(&e, RecordError::Channel { topic, .. } if *topic == COMMAND)
            && text.contains("message encoding `cbor`, expected `json`"),
        "{text}"
    );
}
