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
    for_each_message_in(
        std::io::BufReader::new(open(path)?),
        path,
        visit,
        on_metadata,
    )
}

/// The length of an MCAP footer record with the closing magic: opcode, length, summary start,
/// summary offset start, summary CRC, magic.
const FOOTER_AND_MAGIC: u64 = 1 + 8 + 8 + 8 + 4 + 8;

/// The schema and channel records of the summary section, which repeats the data section's:
/// what a message needs when the chunk that defined its channel is damaged. None where the file
/// has no intact footer or summary (cut off, or written without one).
fn summary_definitions(file: &mut (impl Read + Seek)) -> Vec<mcap::records::Record<'static>> {
    let mut read = || -> Option<Vec<mcap::records::Record<'static>>> {
        let end = file.seek(SeekFrom::End(0)).ok()?;
        file.seek(SeekFrom::Start(end.checked_sub(FOOTER_AND_MAGIC)?))
            .ok()?;
        let mut footer = [0u8; FOOTER_AND_MAGIC as usize];
        file.read_exact(&mut footer).ok()?;
        if footer[0] != op::FOOTER || footer[29..] != *mcap::MAGIC {
            return None;
        }
        let start = u64::from_le_bytes(footer[9..17].try_into().ok()?);
        let len = (end - FOOTER_AND_MAGIC).checked_sub(start)?;
        if start == 0 || len > RECORD_LIMIT as u64 {
            return None;
        }
        file.seek(SeekFrom::Start(start)).ok()?;
        let mut summary = vec![0u8; len as usize];
        file.read_exact(&mut summary).ok()?;
        let mut out = Vec::new();
        let mut at = 0usize;
        while summary.len() - at >= 9 {
            let opcode = summary[at];
            let n = u64::from_le_bytes(summary[at + 1..at + 9].try_into().ok()?);
            let body = summary.get(at + 9..(at + 9).checked_add(n as usize)?)?;
            at += 9 + body.len();
            if matches!(opcode, op::SCHEMA | op::CHANNEL)
                && lengths_fit(opcode, body)
                && let Ok(r) = mcap::parse_record(opcode, body)
            {
                out.push(r.into_owned());
            }
        }
        Some(out)
    };
    let found = read().unwrap_or_default();
    // the pass reads from the start whatever happened here
    let _ = file.seek(SeekFrom::Start(0));
    found
}

/// As [`for_each_message`], from any byte source; `path` names it in errors.
pub fn for_each_message_in(
    mut file: impl Read + Seek,
    path: &Path,
    mut visit: impl FnMut(&str, &str, u64, &[u8]) -> Result<(), RecordError>,
    mut on_metadata: impl FnMut(mcap::records::Metadata),
) -> Result<ReadReport, RecordError> {
    use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
    // chunks come out compressed and are opened here (see `chunk_records`)
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_emit_chunks(true)
            .with_record_length_limit(RECORD_LIMIT),
    );
    let mut pass = Pass {
        path,
        report: ReadReport::default(),
        schemas: HashMap::new(),
        channels: HashMap::new(),
        summary: HashMap::new(),
        seen_footer: false,
    };
    for record in summary_definitions(&mut file) {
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
    while let Some(event) = reader.next_event() {
        let Some(event) = pass.readable(event)? else {
            break;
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
                for record in pass.records(opcode, data)? {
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
}

impl Pass<'_> {
    fn corrupt(&self, msg: String) -> RecordError {
        RecordError::Corrupt {
            file: self.path.to_owned(),
            msg,
        }
    }

    /// The reader's next event, `None` where the file ends early (cut off, or a writer killed
    /// inside a chunk), or why it cannot be read on.
    fn readable<T>(&mut self, event: Result<T, mcap::McapError>) -> Result<Option<T>, RecordError> {
        match event {
            Ok(e) => Ok(Some(e)),
            Err(mcap::McapError::UnexpectedEof) => {
                self.report.truncated = true;
                Ok(None)
            }
            // a writer killed inside a chunk leaves that chunk's length as its placeholder
            // (all ones): the data before it is complete
            Err(mcap::McapError::RecordTooLarge { len: u64::MAX, .. })
                if self.report.messages > 0 =>
            {
                self.report.truncated = true;
                Ok(None)
            }
            Err(e) if self.report.messages == 0 => Err(self.corrupt(format!("{e}"))),
            Err(e) => Err(self.corrupt(format!(
                "{e} after {} readable messages",
                self.report.messages
            ))),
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
    /// loses its own messages only (MCAP chunks are independent): it is noted and skipped.
    fn records(
        &mut self,
        opcode: u8,
        data: &[u8],
    ) -> Result<Vec<mcap::records::Record<'static>>, RecordError> {
        let Some(record) = self.parse(opcode, data)? else {
            return Ok(Vec::new());
        };
        let mcap::records::Record::Chunk { header, data } = &record else {
            return Ok(vec![record]);
        };
        let opened = chunk_records(header, data).and_then(|records| {
            records
                .iter()
                .map(|(op, body)| self.parse(*op, body).map_err(|e| e.to_string()))
                .filter_map(Result::transpose)
                .collect::<Result<Vec<_>, _>>()
        });
        opened.or_else(|why| {
            self.report.lost.push(LostChunk {
                start_ns: header.message_start_time,
                end_ns: header.message_end_time,
                why,
            });
            Ok(Vec::new())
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
