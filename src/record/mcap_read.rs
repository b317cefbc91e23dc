//! Reading MCAP messages back, streamed record by record without loading the file: from a
//! complete file, a file cut off mid-chunk (no summary), or one with damaged chunks (each skipped
//! and reported with the time range it held), as the read report says.

use super::mcap_io::RecordError;
use std::collections::HashMap;
use std::io::{Read, Seek, SeekFrom};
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
    /// Messages skipped because the damaged chunks held their channel's definition (and the
    /// summary section has no copy of it).
    pub orphaned_messages: usize,
    /// Records outside chunks that do not parse, skipped.
    pub damaged_records: usize,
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
        if self.damaged_records > 0 {
            line += &format!("; {} damaged records skipped", self.damaged_records);
        }
        Some(line)
    }
}

mod salvage;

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
    pub const DATA_END: u8 = 0x0F;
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

/// Why a chunk's records were lost (the recording's report keeps it).
#[derive(Debug, thiserror::Error)]
enum ChunkError {
    #[error("a chunk claims {0} bytes uncompressed")]
    Claims(u64),
    #[error("a chunk does not decompress: {0}")]
    Decompress(std::io::Error),
    #[error("unsupported chunk compression '{0}'")]
    Compression(String),
    #[error("a chunk holds {holds} bytes, its header says {says}")]
    Size { holds: usize, says: u64 },
    #[error("a chunk fails its CRC check (the file is damaged)")]
    Crc,
    #[error("a chunk {0}")]
    Records(&'static str),
    #[error("{0}")]
    Record(String),
}

/// The records inside a chunk: decompressed here with a bounded output and checked against the
/// chunk's CRC. (The mcap crate's own streaming decompression can spin forever on a damaged
/// chunk, which a fuzzer found.)
fn chunk_records(
    header: &mcap::records::ChunkHeader,
    data: &[u8],
) -> Result<Vec<(u8, Vec<u8>)>, ChunkError> {
    let size = header.uncompressed_size;
    if size > RECORD_LIMIT as u64 {
        return Err(ChunkError::Claims(size));
    }
    let plain = match header.compression.as_str() {
        "" => data.to_vec(),
        "zstd" => zstd::bulk::decompress(data, size as usize).map_err(ChunkError::Decompress)?,
        other => return Err(ChunkError::Compression(other.to_owned())),
    };
    if plain.len() as u64 != size {
        return Err(ChunkError::Size {
            holds: plain.len(),
            says: size,
        });
    }
    if header.uncompressed_crc != 0 && crc32fast::hash(&plain) != header.uncompressed_crc {
        return Err(ChunkError::Crc);
    }
    split_records(&plain)
        .map(|r| {
            r.map(|(op, body)| (op, body.to_vec()))
                .map_err(ChunkError::Records)
        })
        .collect()
}

/// The records laid end to end in `bytes` (a chunk's inside, a summary section): opcode and
/// body each, up to the first that does not fit, which is an error saying why.
fn split_records(bytes: &[u8]) -> impl Iterator<Item = Result<(u8, &[u8]), &'static str>> {
    let mut at = 0usize;
    std::iter::from_fn(move || {
        if at >= bytes.len() {
            return None;
        }
        let Some(header) = bytes.get(at..at + 9) else {
            at = bytes.len();
            return Some(Err("ends inside a record header"));
        };
        let len = u64::from_le_bytes(header[1..].try_into().expect("8 bytes"));
        let body = (at as u64 + 9)
            .checked_add(len)
            .filter(|&e| e <= bytes.len() as u64)
            .map(|end| &bytes[at + 9..end as usize]);
        let Some(body) = body else {
            at = bytes.len();
            return Some(Err("has a record that runs past its end"));
        };
        at += 9 + body.len();
        Some(Ok((header[0], body)))
    })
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
    for_each_message_in(
        std::io::BufReader::new(open(path)?),
        path,
        visit,
        on_metadata,
    )
}

/// As [`for_each_message`], from any byte source; `path` names it in errors.
pub fn for_each_message_in(
    mut file: impl Read + Seek,
    path: &Path,
    mut visit: impl FnMut(&str, &str, u64, &[u8]) -> Result<(), RecordError>,
    mut on_metadata: impl FnMut(mcap::records::Metadata),
) -> Result<ReadReport, RecordError> {
    use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
    // chunks come out compressed and are opened here (see `chunk_records`); after a resync the
    // reader starts at a chunk, without the file's magic
    let reader_from = |at_start: bool| {
        LinearReader::new_with_options(
            LinearReaderOptions::default()
                .with_emit_chunks(true)
                .with_record_length_limit(RECORD_LIMIT)
                .with_skip_start_magic(!at_start),
        )
    };
    let mut reader = reader_from(true);
    let mut pass = Pass {
        path,
        report: ReadReport::default(),
        schemas: HashMap::new(),
        channels: HashMap::new(),
        summary: HashMap::new(),
        seen_footer: false,
        seen_data_end: false,
        ends_whole: false,
        damage: None,
    };
    let summary = salvage::summary_definitions(&mut file);
    pass.ends_whole = summary.is_some();
    for record in summary.into_iter().flatten() {
        match record {
            mcap::records::Record::Schema { header, .. } => {
                pass.schemas.entry(header.id).or_insert(header.name);
            }
            mcap::records::Record::Channel(c) => {
                pass.summary.insert(c.id, c);
            }
            _ => {}
        }
    }
    // where the next top-level record starts
    let mut at = mcap::MAGIC.len() as u64;
    while let Some(event) = reader.next_event() {
        let event = match event {
            Ok(e) => e,
            Err(e) => {
                if !pass.resyncs(e)? {
                    break;
                }
                // a length field the reader cannot trust: on at the next chunk
                let Some((next, start_ns)) = salvage::next_chunk(&mut file, at + 1) else {
                    if pass.report.channels.is_empty() {
                        // nothing read and nothing to read on at: not a recording
                        let why = pass.damage.take().unwrap_or_default();
                        return Err(pass.corrupt(why));
                    }
                    pass.report.truncated = true;
                    break;
                };
                pass.report.lost.push(LostChunk {
                    start_ns: pass.report.last_log_ns.unwrap_or(0),
                    end_ns: start_ns,
                    why: format!("a damaged record at byte {at}; read on at the next chunk"),
                });
                file.seek(SeekFrom::Start(next))
                    .map_err(|e| pass.corrupt(e.to_string()))?;
                (reader, at) = (reader_from(false), next);
                continue;
            }
        };
        match event {
            LinearReadEvent::ReadRequest(need) => {
                let n =
                    file.read(reader.insert(need.max(64 * 1024)))
                        .map_err(|e| RecordError::Io {
                            file: path.to_owned(),
                            msg: e.to_string(),
                        })?;
                pass.report.bytes += n as u64;
                reader.notify_read(n);
            }
            LinearReadEvent::Record { opcode, data } => {
                at += 9 + data.len() as u64;
                for record in pass.records(opcode, data) {
                    pass.take(record, &mut visit, &mut on_metadata)?;
                }
            }
        }
    }
    let mut report = pass.report;
    if !pass.seen_footer {
        report.truncated = true;
    }
    if let Some(line) = report.damage() {
        tracing::warn!("{}: {line}", path.display());
    }
    if report.channels.is_empty() {
        return Err(RecordError::Corrupt {
            file: path.to_owned(),
            msg: "no channels (empty or not an MCAP file)".into(),
        });
    }
    Ok(report)
}

/// One reading pass: what it has found so far, and the schema and channel tables the messages
/// refer to.
struct Pass<'a> {
    path: &'a Path,
    report: ReadReport,
    schemas: HashMap<u16, String>,
    /// Channel id → index in `report.channels`.
    channels: HashMap<u16, usize>,
    /// The summary section's channels, for messages whose definition was in a damaged chunk.
    summary: HashMap<u16, mcap::records::Channel>,
    seen_footer: bool,
    /// Past the data section: what follows is the summary, an index.
    seen_data_end: bool,
    /// The first damage the reader could not step over, for the error if nothing is readable.
    damage: Option<String>,
    /// The file's footer is intact: a record running past the end is damage, not a cut.
    ends_whole: bool,
}

impl Pass<'_> {
    fn corrupt(&self, msg: String) -> RecordError {
        RecordError::Corrupt {
            file: self.path.to_owned(),
            msg,
        }
    }

    /// Whether the reader's error `e` is damage to read past (at the next chunk); false where
    /// the file ends there (cut off, a writer killed inside a chunk, or damage in the summary,
    /// which only indexes what was read); an error where nothing could be read at all.
    fn resyncs(&mut self, e: mcap::McapError) -> Result<bool, RecordError> {
        match e {
            _ if self.seen_data_end => Ok(false),
            mcap::McapError::UnexpectedEof if !self.ends_whole => {
                self.report.truncated = true;
                Ok(false)
            }
            // a writer killed inside a chunk leaves that chunk's length as its placeholder
            // (all ones): the data before it is complete
            mcap::McapError::RecordTooLarge { len: u64::MAX, .. }
                if self.report.messages > 0 && !self.ends_whole =>
            {
                self.report.truncated = true;
                Ok(false)
            }
            _ => {
                self.damage.get_or_insert(e.to_string());
                Ok(true)
            }
        }
    }

    /// One record parsed, where it is one we read.
    fn parse(
        &self,
        opcode: u8,
        data: &[u8],
    ) -> Result<Option<mcap::records::Record<'static>>, RecordError> {
        if !WANTED.contains(&opcode) {
            return Ok(None);
        }
        if !lengths_fit(opcode, data) {
            return Err(self.corrupt(format!(
                "record 0x{opcode:02x} has a length field larger than the record"
            )));
        }
        let r = mcap::parse_record(opcode, data).map_err(|e| self.corrupt(e.to_string()))?;
        Ok(Some(r.into_owned()))
    }

    /// The records one top-level record holds: itself, or a chunk's records. A damaged chunk
    /// loses its own messages only (MCAP chunks are independent): it is noted and skipped, as is
    /// a damaged record outside chunks.
    fn records(&mut self, opcode: u8, data: &[u8]) -> Vec<mcap::records::Record<'static>> {
        if opcode == op::DATA_END {
            self.seen_data_end = true;
        }
        let record = match self.parse(opcode, data) {
            Ok(Some(r)) => r,
            Ok(None) => return Vec::new(),
            Err(_) if opcode == op::CHUNK => {
                let t = self.report.last_log_ns.unwrap_or(0);
                self.report.lost.push(LostChunk {
                    start_ns: t,
                    end_ns: t,
                    why: "a chunk's header is damaged".into(),
                });
                return Vec::new();
            }
            Err(_) => {
                self.report.damaged_records += 1;
                return Vec::new();
            }
        };
        let mcap::records::Record::Chunk { header, data } = &record else {
            return vec![record];
        };
        let opened = chunk_records(header, data).and_then(|records| {
            records
                .iter()
                .map(|(op, body)| {
                    self.parse(*op, body)
                        .map_err(|e| ChunkError::Record(e.to_string()))
                })
                .filter_map(Result::transpose)
                .collect::<Result<Vec<_>, _>>()
        });
        opened.unwrap_or_else(|why| {
            self.report.lost.push(LostChunk {
                start_ns: header.message_start_time,
                end_ns: header.message_end_time,
                why: why.to_string(),
            });
            Vec::new()
        })
    }

    fn define(&mut self, c: mcap::records::Channel) {
        self.channels.insert(c.id, self.report.channels.len());
        self.report.channels.push(ChannelInfo {
            topic: c.topic,
            schema: self.schemas.get(&c.schema_id).cloned().unwrap_or_default(),
            encoding: c.message_encoding,
            messages: 0,
        });
    }

    /// A schema or channel into the tables, a message to `visit`, metadata to `on_metadata`.
    fn take(
        &mut self,
        record: mcap::records::Record<'static>,
        visit: &mut impl FnMut(&str, &str, u64, &[u8]) -> Result<(), RecordError>,
        on_metadata: &mut impl FnMut(mcap::records::Metadata),
    ) -> Result<(), RecordError> {
        match record {
            mcap::records::Record::Schema { header, .. } => {
                self.schemas.insert(header.id, header.name);
            }
            // the summary section repeats the data section's channels
            mcap::records::Record::Channel(c) if !self.channels.contains_key(&c.id) => {
                self.define(c);
            }
            mcap::records::Record::Message { header, data } => {
                // a channel whose definition was lost with its chunk: the summary's copy
                if !self.channels.contains_key(&header.channel_id)
                    && let Some(c) = self.summary.remove(&header.channel_id)
                {
                    self.define(c);
                }
                let report = &mut self.report;
                let Some(&ci) = self.channels.get(&header.channel_id) else {
                    if !report.lost.is_empty() {
                        report.orphaned_messages += 1;
                        return Ok(());
                    }
                    let msg = format!("message on unknown channel {}", header.channel_id);
                    return Err(self.corrupt(msg));
                };
                report.channels[ci].messages += 1;
                report.messages += 1;
                let t = header.log_time;
                report.first_log_ns = Some(report.first_log_ns.map_or(t, |f| f.min(t)));
                report.last_log_ns = Some(report.last_log_ns.map_or(t, |l| l.max(t)));
                let c = &report.channels[ci];
                visit(&c.topic, &c.schema, t, &data)?;
            }
            mcap::records::Record::Metadata(m) => on_metadata(m),
            mcap::records::Record::Footer(_) => self.seen_footer = true,
            _ => {}
        }
        Ok(())
    }
}
