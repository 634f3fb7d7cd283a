//! An MCAP file's framing, walked by hand so that every record has its byte
//! offset and every CRC the writer wrote is checked: the magic, then records
//! (opcode u8, length u64 little-endian, body). Chunks (uncompressed, as ctc
//! writes them) are opened after their CRC holds; the data section's CRC is
//! checked at its end record and the summary's at the footer. The `mcap`
//! crate decodes each record's body (`mcap::parse_record`), which also checks
//! an attachment's CRC.
//!
//! A file cut short is not an error here: the walk returns the records
//! before the first incomplete one (a chunk only whole, its CRC checked) and
//! where that one starts. A CRC that fails is: the file was changed.

use mcap::records::{op, Record};

/// A record and the byte of the file it starts at.
pub(crate) struct Framed<'a> {
    pub offset: u64,
    pub record: Record<'a>,
}

/// Where a file is cut short.
pub(crate) struct Cut {
    /// The first byte not read: every record before it is whole.
    pub at: u64,
    pub reason: String,
}

/// The data section's records, chunks opened, in file order.
pub(crate) struct Walked<'a> {
    pub records: Vec<Framed<'a>>,
    pub cut: Option<Cut>,
    /// The data section carried a CRC, and it held.
    pub data_crc_checked: bool,
}

pub(crate) enum Damage {
    /// Not MCAP at all.
    NotMcap(String),
    /// The region from this byte is damaged (a CRC fails, a body does not decode).
    Corrupt { at: u64, reason: String },
}

/// The opcode's record name, for messages.
pub(crate) fn record_name(opcode: u8) -> &'static str {
    match opcode {
        op::HEADER => "header",
        op::FOOTER => "footer",
        op::SCHEMA => "schema",
        op::CHANNEL => "channel",
        op::MESSAGE => "message",
        op::CHUNK => "chunk",
        op::MESSAGE_INDEX => "message index",
        op::CHUNK_INDEX => "chunk index",
        op::ATTACHMENT => "attachment",
        op::ATTACHMENT_INDEX => "attachment index",
        op::STATISTICS => "statistics",
        op::METADATA => "metadata",
        op::METADATA_INDEX => "metadata index",
        op::SUMMARY_OFFSET => "summary offset",
        op::DATA_END => "data end",
        _ => "unknown",
    }
}

/// `a chunk`, `an attachment`.
fn with_article(name: &str) -> String {
    let vowel = name.starts_with(['a', 'e', 'i', 'o', 'u']);
    format!("{} {name}", if vowel { "an" } else { "a" })
}

/// Opcode and length of the record at `at` in `bytes`, if its 9-byte frame fits.
fn frame(bytes: &[u8], at: usize) -> Option<(u8, u64)> {
    let head = bytes.get(at..at + 9)?;
    let mut len = [0u8; 8];
    len.copy_from_slice(&head[1..]);
    Some((head[0], u64::from_le_bytes(len)))
}

fn corrupt(at: usize, reason: String) -> Damage {
    Damage::Corrupt {
        at: at as u64,
        reason,
    }
}

fn decode(opcode: u8, body: &[u8], at: usize) -> Result<Record<'_>, Damage> {
    mcap::parse_record(opcode, body)
        .map_err(|e| corrupt(at, format!("its {} record: {e}", record_name(opcode))))
}

pub(crate) fn walk(bytes: &[u8]) -> Result<Walked<'_>, Damage> {
    if !bytes.starts_with(mcap::MAGIC) {
        return Err(Damage::NotMcap(format!(
            "it does not start with the MCAP magic ({} bytes)",
            bytes.len()
        )));
    }
    let mut walked = Walked {
        records: Vec::new(),
        cut: None,
        data_crc_checked: false,
    };
    let cut = |at: usize, reason: String| {
        Some(Cut {
            at: at as u64,
            reason,
        })
    };
    let mut at = mcap::MAGIC.len();
    // Where the summary section starts (after the data end record).
    let mut summary_from = None;
    loop {
        let left = bytes.len() - at;
        let Some((opcode, len)) = frame(bytes, at) else {
            walked.cut = cut(
                at,
                if left == 0 {
                    "the file ends there, before its footer".to_string()
                } else {
                    format!("{left} bytes of a record's 9-byte opcode and length")
                },
            );
            return Ok(walked);
        };
        let body_at = at + 9;
        let body_len = match usize::try_from(len) {
            Ok(n) if n <= bytes.len() - body_at => n,
            _ => {
                walked.cut = cut(
                    at,
                    format!(
                        "{} record of {len} bytes starts there and {} bytes follow (cut short, \
                         or its length is damaged)",
                        with_article(record_name(opcode)),
                        bytes.len() - body_at
                    ),
                );
                return Ok(walked);
            }
        };
        let body = &bytes[body_at..body_at + body_len];
        let next = body_at + body_len;
        match (opcode, summary_from) {
            (op::FOOTER, Some(from)) => {
                let Record::Footer(footer) = decode(opcode, body, at)? else {
                    return Err(corrupt(at, "its footer does not decode".into()));
                };
                // The summary CRC covers the summary section up to the footer's CRC field.
                let covered = bytes.get(from..body_at + 16).unwrap_or_default();
                let computed = crc32fast::hash(covered);
                if footer.summary_crc != 0 && footer.summary_crc != computed {
                    return Err(corrupt(
                        from,
                        format!(
                            "the summary section (bytes {from} to {}) fails its CRC (saved \
                             {:08x}, computed {computed:08x}): a byte in it was changed",
                            body_at + 16,
                            footer.summary_crc
                        ),
                    ));
                }
                let end = &bytes[next..];
                if end == mcap::MAGIC {
                    return Ok(walked);
                }
                if end.len() < mcap::MAGIC.len() && mcap::MAGIC.starts_with(end) {
                    walked.cut = cut(next, "inside the closing MCAP magic".into());
                    return Ok(walked);
                }
                return Err(corrupt(
                    next,
                    format!(
                        "the {} bytes after the footer are not the closing MCAP magic",
                        end.len()
                    ),
                ));
            }
            // The summary repeats the data section's schemas and channels and
            // indexes them; only its CRC matters here.
            (_, Some(_)) => {}
            (op::DATA_END, None) => {
                let Record::DataEnd(end) = decode(opcode, body, at)? else {
                    return Err(corrupt(at, "its data end does not decode".into()));
                };
                let computed = crc32fast::hash(&bytes[..at]);
                if end.data_section_crc != 0 && end.data_section_crc != computed {
                    // Somewhere in the data section, outside the chunks: from its start.
                    return Err(corrupt(
                        0,
                        format!(
                            "the data section (bytes 0 to {at}) fails its CRC (saved {:08x}, \
                             computed {computed:08x}), while every chunk's CRC holds: a byte \
                             outside the chunks (header, schema, channel, metadata or \
                             attachment record) was changed",
                            end.data_section_crc
                        ),
                    ));
                }
                walked.data_crc_checked = end.data_section_crc != 0;
                summary_from = Some(next);
            }
            (op::CHUNK, None) => chunk(bytes, at, decode(opcode, body, at)?, &mut walked)?,
            (op::FOOTER, None) => {
                return Err(corrupt(at, "a footer before the data end record".into()))
            }
            (_, None) => walked.records.push(Framed {
                offset: at as u64,
                record: decode(opcode, body, at)?,
            }),
        }
        at = next;
    }
}

/// Checks a chunk's CRC, then appends the records it holds.
fn chunk<'a>(
    bytes: &'a [u8],
    at: usize,
    record: Record<'a>,
    walked: &mut Walked<'a>,
) -> Result<(), Damage> {
    let Record::Chunk { header, data } = record else {
        return Err(corrupt(at, "its chunk does not decode".into()));
    };
    let std::borrow::Cow::Borrowed(data) = data else {
        return Err(corrupt(at, "its chunk does not decode in place".into()));
    };
    if !header.compression.is_empty() {
        return Err(corrupt(
            at,
            format!(
                "a chunk compressed with `{}`: ctc writes none, and this build reads none",
                header.compression
            ),
        ));
    }
    // The records' offset in the file (`data` borrows from `bytes`).
    let base = data.as_ptr() as usize - bytes.as_ptr() as usize;
    let end = base + data.len();
    if data.len() as u64 != header.uncompressed_size {
        return Err(corrupt(
            at,
            format!(
                "the chunk at bytes {at} to {end} holds {} bytes of records, its header says {}",
                data.len(),
                header.uncompressed_size
            ),
        ));
    }
    let computed = crc32fast::hash(data);
    if header.uncompressed_crc != 0 && header.uncompressed_crc != computed {
        return Err(corrupt(
            at,
            format!(
                "the chunk at bytes {at} to {end} (messages logged from {} to {} ns) fails its \
                 CRC (saved {:08x}, computed {computed:08x}): a byte in it was changed",
                header.message_start_time, header.message_end_time, header.uncompressed_crc
            ),
        ));
    }
    let mut inner = 0;
    while inner < data.len() {
        let offset = base + inner;
        let Some((opcode, len)) = frame(data, inner) else {
            return Err(corrupt(
                offset,
                "a record cut off at its chunk's end".into(),
            ));
        };
        let body = usize::try_from(len)
            .ok()
            .and_then(|len| data.get(inner + 9..(inner + 9).checked_add(len)?))
            .ok_or_else(|| {
                corrupt(
                    offset,
                    format!(
                        "{} record of {len} bytes runs past its chunk's end",
                        with_article(record_name(opcode))
                    ),
                )
            })?;
        walked.records.push(Framed {
            offset: offset as u64,
            record: decode(opcode, body, offset)?,
        });
        inner += 9 + body.len();
    }
    Ok(())
}
