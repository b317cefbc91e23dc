//! Reading MCAP messages back, streamed record by record without loading the file: from a
//! complete file, a file cut off mid-chunk (no summary), or one with damaged chunks (each skipped
//! and reported with the time range it held), as the read report says.

use super::mcap_io::RecordError;
use std::collections::HashMap;
use std::io::Read;
use std::path::Path;

/// One channel of a file, as `info` lists it.
#[derive(Clone, Debug, PartialEq)]
pub struct ChannelInfo {
    pub topic: String,
    pub schema: String,
    pub encoding: String,
    pub messages: usize,
}

/// What reading a file found besides its content.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ReadReport {
    pub channels: Vec<ChannelInfo>,
    pub messages: usize,
    pub bytes: u64,
    /// The file ends without its footer: the writer stopped early (crash, kill, full disk).
    /// Everything before the last complete chunk was recovered.
    pub truncated: bool,
    /// Damaged chunks skipped (they fail their CRC, do not decompress or do not parse): the log
    /// time range of each (ns, first and last message), and why. Every intact chunk is read.
    pub lost: Vec<LostChunk>,
    /// Messages skipped because the damaged chunks held their channel's definition.
    pub orphaned_messages: usize,
    pub first_log_ns: Option<u64>,
    pub last_log_ns: Option<u64>,
}

/// A damaged chunk the reader skipped.
#[derive(Clone, Debug, PartialEq)]
pub struct LostChunk {
    pub start_ns: u64,
    pub end_ns: u64,
    pub why: String,
}

impl ReadReport {
    /// One line for a warning: how much was lost and where, or `None` when nothing was.
    pub fn damage(&self) -> Option<String> {
        let (first, last) = (self.lost.first()?, self.lost.last()?);
        let mut line = format!(
            "{} damaged chunk{} skipped ({}), messages logged {:.3} s to {:.3} s lost",
            self.lost.len(),
            if self.lost.len() == 1 { "" } else { "s" },
            first.why,
            first.start_ns as f64 / 1e9,
            last.end_ns as f64 / 1e9
        );
        if self.orphaned_messages > 0 {
            line += &format!(
                "; {} later messages lost with their channel's definition",
                self.orphaned_messages
            );
        }
        Some(line)
    }
}

/// Our largest record (a chunk) is a few hundred kB; anything claiming more than this is damage.
const RECORD_LIMIT: usize = 64 << 20;

/// MCAP opcodes the reader looks at; every other record (indexes, statistics, the header) is
/// skipped unparsed.
const WANTED: [u8; 6] = [
    op::SCHEMA,
    op::CHANNEL,
    op::MESSAGE,
    op::CHUNK,
    op::FOOTER,
    op::METADATA,
];

mod op {
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const METADATA: u8 = 0x0C;
}

/// Whether every length prefix in a record fits in the record. The mcap crate reserves what a
/// prefix claims before reading it, so a damaged prefix (a fuzzer found one claiming 4 GB) would
/// exhaust memory instead of failing.
fn lengths_fit(opcode: u8, body: &[u8]) -> bool {
    struct Cur<'a>(&'a [u8]);
    impl Cur<'_> {
        fn skip(&mut self, n: usize) -> Option<()> {
            self.0 = self.0.get(n..)?;
            Some(())
        }
        fn len32(&mut self) -> Option<usize> {
            let v = u32::from_le_bytes(self.0.get(..4)?.try_into().ok()?) as usize;
            self.skip(4)?;
            Some(v)
        }
        fn string(&mut self) -> Option<()> {
            let n = self.len32()?;
            self.skip(n)
        }
        fn map(&mut self) -> Option<()> {
            let n = self.len32()?;
            let mut inner = Cur(self.0.get(..n)?);
            while !inner.0.is_empty() {
                inner.string()?;
                inner.string()?;
            }
            self.skip(n)
        }
    }
    let mut c = Cur(body);
    let ok = match opcode {
        op::SCHEMA => (|| {
            c.skip(2)?;
            c.string()?;
            c.string()?;
            c.string()
        })(),
        op::CHANNEL => (|| {
            c.skip(4)?;
            c.string()?;
            c.string()?;
            c.map()
        })(),
        op::METADATA => (|| {
            c.string()?;
            c.map()
        })(),
        op::CHUNK => (|| {
            c.skip(8 + 8 + 8 + 4)?;
            c.string()?;
            let n = u64::from_le_bytes(c.0.get(..8)?.try_into().ok()?);
            (n <= (c.0.len() as u64).saturating_sub(8)).then_some(())
        })(),
        _ => Some(()),
    };
    ok.is_some()
}

/// The records inside a chunk: decompressed here with a bounded output and checked against the
/// chunk's CRC. (The mcap crate's own streaming decompression can spin forever on a damaged
/// chunk, which a fuzzer found.)
fn chunk_records(
    header: &mcap::records::ChunkHeader,
    data: &[u8],
) -> Result<Vec<(u8, Vec<u8>)>, String> {
    let size = header.uncompressed_size;
    if size > RECORD_LIMIT as u64 {
        return Err(format!("a chunk claims {size} bytes uncompressed"));
    }
    let plain = match header.compression.as_str() {
        "" => data.to_vec(),
        "zstd" => zstd::bulk::decompress(data, size as usize)
            .map_err(|e| format!("a chunk does not decompress: {e}"))?,
        other => return Err(format!("unsupported chunk compression '{other}'")),
    };
    if plain.len() as u64 != size {
        return Err(format!(
            "a chunk holds {} bytes, its header says {size}",
            plain.len()
        ));
    }
    if header.uncompressed_crc != 0 && crc32fast::hash(&plain) != header.uncompressed_crc {
        return Err("a chunk fails its CRC check (the file is damaged)".into());
    }
    let mut out = Vec::new();
    let mut at = 0usize;
    while at < plain.len() {
        if plain.len() - at < 9 {
            return Err("a chunk ends inside a record header".into());
        }
        let op = plain[at];
        let len = u64::from_le_bytes(plain[at + 1..at + 9].try_into().unwrap());
        let end = (at as u64 + 9)
            .checked_add(len)
            .filter(|&e| e <= plain.len() as u64)
            .ok_or("a record runs past the end of its chunk")? as usize;
        out.push((op, plain[at + 9..end].to_vec()));
        at = end;
    }
    Ok(out)
}

/// Opens a recording to read; a shipped one (`recordings/demo.mcap`) from wherever the binary
/// runs (see `assets`).
pub(super) fn open(path: &Path) -> Result<std::fs::File, RecordError> {
    std::fs::File::open(crate::assets::resolve(path)).map_err(|e| RecordError::Io {
        file: path.to_owned(),
        msg: format!("cannot open: {e}"),
    })
}

/// Streams every message of a file in order: `(topic, schema name, log_time, data)`.
pub fn for_each_message(
    path: &Path,
    visit: impl FnMut(&str, &str, u64, &[u8]) -> Result<(), RecordError>,
    on_metadata: impl FnMut(mcap::records::Metadata),
) -> Result<ReadReport, RecordError> {
    for_each_message_in(open(path)?, path, visit, on_metadata)
}

/// As [`for_each_message`], from any byte source; `path` names it in errors.
pub fn for_each_message_in(
    mut file: impl Read,
    path: &Path,
    mut visit: impl FnMut(&str, &str, u64, &[u8]) -> Result<(), RecordError>,
    mut on_metadata: impl FnMut(mcap::records::Metadata),
) -> Result<ReadReport, RecordError> {
    let corrupt = |msg: String| RecordError::Corrupt {
        file: path.to_owned(),
        msg,
    };
    // chunks come out compressed and are opened here (see `chunk_records`)
    let mut reader = mcap::sans_io::linear_reader::LinearReader::new_with_options(
        mcap::sans_io::linear_reader::LinearReaderOptions::default()
            .with_emit_chunks(true)
            .with_record_length_limit(RECORD_LIMIT),
    );
    let mut report = ReadReport::default();
    let mut schemas: HashMap<u16, String> = HashMap::new();
    let mut channels: HashMap<u16, usize> = HashMap::new();
    let mut seen_footer = false;
    while let Some(event) = reader.next_event() {
        let event = match event {
            Ok(e) => e,
            Err(mcap::McapError::UnexpectedEof) => {
                report.truncated = true;
                break;
            }
            // a writer killed inside a chunk leaves that chunk's length as its placeholder
            // (all ones): the data before it is complete
            Err(mcap::McapError::RecordTooLarge { len: u64::MAX, .. }) if report.messages > 0 => {
                report.truncated = true;
                break;
            }
            Err(e) => {
                if report.messages == 0 {
                    return Err(corrupt(format!("{e}")));
                }
                return Err(corrupt(format!(
                    "{e} after {} readable messages",
                    report.messages
                )));
            }
        };
        match event {
            mcap::sans_io::linear_reader::LinearReadEvent::ReadRequest(need) => {
                let n =
                    file.read(reader.insert(need.max(64 * 1024)))
                        .map_err(|e| RecordError::Io {
                            file: path.to_owned(),
                            msg: e.to_string(),
                        })?;
                report.bytes += n as u64;
                reader.notify_read(n);
            }
            mcap::sans_io::linear_reader::LinearReadEvent::Record { opcode, data } => {
                let parse = |opcode: u8, data: &[u8]| -> Result<Option<mcap::records::Record<'static>>, RecordError> {
                    if !WANTED.contains(&opcode) {
                        return Ok(None);
                    }
                    if !lengths_fit(opcode, data) {
                        return Err(corrupt(format!("record 0x{opcode:02x} has a length field larger than the record")));
                    }
                    let r = mcap::parse_record(opcode, data).map_err(|e| corrupt(e.to_string()))?;
                    Ok(Some(r.into_owned()))
                };
                let Some(record) = parse(opcode, data)? else {
                    continue;
                };
                let records = match &record {
                    // a damaged chunk loses its own messages only: MCAP chunks are independent
                    mcap::records::Record::Chunk { header, data } => {
                        let opened = chunk_records(header, data).and_then(|records| {
                            records
                                .iter()
                                .map(|(op, body)| parse(*op, body).map_err(|e| e.to_string()))
                                .filter_map(Result::transpose)
                                .collect::<Result<Vec<_>, _>>()
                        });
                        match opened {
                            Ok(records) => records,
                            Err(why) => {
                                report.lost.push(LostChunk {
                                    start_ns: header.message_start_time,
                                    end_ns: header.message_end_time,
                                    why,
                                });
                                continue;
                            }
                        }
                    }
                    _ => vec![record],
                };
                for record in records {
                    match record {
                        mcap::records::Record::Schema { header, .. } => {
                            schemas.insert(header.id, header.name);
                        }
                        // the summary section repeats the data section's channels
                        mcap::records::Record::Channel(c) if !channels.contains_key(&c.id) => {
                            channels.insert(c.id, report.channels.len());
                            report.channels.push(ChannelInfo {
                                topic: c.topic,
                                schema: schemas.get(&c.schema_id).cloned().unwrap_or_default(),
                                encoding: c.message_encoding,
                                messages: 0,
                            });
                        }
                        mcap::records::Record::Message { header, data } => {
                            let Some(&ci) = channels.get(&header.channel_id) else {
                                if !report.lost.is_empty() {
                                    report.orphaned_messages += 1;
                                    continue;
                                }
                                return Err(corrupt(format!(
                                    "message on unknown channel {}",
                                    header.channel_id
                                )));
                            };
                            report.channels[ci].messages += 1;
                            report.messages += 1;
                            report.first_log_ns = Some(
                                report
                                    .first_log_ns
                                    .map_or(header.log_time, |t| t.min(header.log_time)),
                            );
                            report.last_log_ns = Some(
                                report
                                    .last_log_ns
                                    .map_or(header.log_time, |t| t.max(header.log_time)),
                            );
                            let c = &report.channels[ci];
                            let (topic, schema) = (c.topic.clone(), c.schema.clone());
                            visit(&topic, &schema, header.log_time, &data)?;
                        }
                        mcap::records::Record::Metadata(m) => on_metadata(m),
                        mcap::records::Record::Footer(_) => seen_footer = true,
                        _ => {}
                    }
                }
            }
        }
    }
    if !seen_footer {
        report.truncated = true;
    }
    if let Some(line) = report.damage() {
        tracing::warn!("{}: {line}", path.display());
    }
    if report.channels.is_empty() {
        return Err(corrupt("no channels (empty or not an MCAP file)".into()));
    }
    Ok(report)
}
