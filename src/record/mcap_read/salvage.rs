//! What a damaged recording still holds: the summary section's channel definitions (for the
//! messages whose defining chunk is damaged), and where the next chunk starts past a record
//! whose length field is damaged (the reader cannot step over it by its length).

use super::{RECORD_LIMIT, lengths_fit, op, split_records};
use std::io::{Read, Seek, SeekFrom};

/// The length of an MCAP footer record with the closing magic: opcode, length, summary start,
/// summary offset start, summary CRC, magic.
const FOOTER_AND_MAGIC: u64 = 1 + 8 + 8 + 8 + 4 + 8;

/// Where the file ends whole (its footer and closing magic intact: so it was not cut off), the
/// schema and channel records of its summary section, which repeats the data section's: what a
/// message needs when the chunk that defined its channel is damaged. `None` where the end is not
/// intact (cut off, or not an MCAP file); the records found where the summary is damaged.
pub(super) fn summary_definitions(
    file: &mut (impl Read + Seek),
) -> Option<Vec<mcap::records::Record<'static>>> {
    let mut footer = || -> Option<(u64, u64)> {
        let end = file.seek(SeekFrom::End(0)).ok()?;
        file.seek(SeekFrom::Start(end.checked_sub(FOOTER_AND_MAGIC)?))
            .ok()?;
        let mut footer = [0u8; FOOTER_AND_MAGIC as usize];
        file.read_exact(&mut footer).ok()?;
        (footer[0] == op::FOOTER && footer[29..] == *mcap::MAGIC).then(|| {
            let start = u64::from_le_bytes(footer[9..17].try_into().expect("8 bytes"));
            (start, end - FOOTER_AND_MAGIC)
        })
    };
    let found = footer().map(|(start, end)| {
        // (a summary start of 0: the writer kept none)
        if start == 0 {
            return Vec::new();
        }
        let mut summary = vec![0u8; end.saturating_sub(start).min(RECORD_LIMIT as u64) as usize];
        if file.seek(SeekFrom::Start(start)).is_err() || file.read_exact(&mut summary).is_err() {
            return Vec::new();
        }
        // what parses before any damage
        split_records(&summary)
            .map_while(Result::ok)
            .filter(|(opcode, body)| {
                matches!(*opcode, op::SCHEMA | op::CHANNEL) && lengths_fit(*opcode, body)
            })
            .filter_map(|(opcode, body)| mcap::parse_record(opcode, body).ok())
            .map(|r| r.into_owned())
            .collect()
    });
    // the pass reads from the start whatever happened here
    let _ = file.seek(SeekFrom::Start(0));
    found
}

/// The offset of the first plausible chunk record at or after `from`, and the log time its
/// messages start at: opcode, a length within the file and the record limit, a compression a
/// writer uses and a records length that fits the record, all read off the header alone (so a
/// file of false candidates costs one pass). The chunk's CRC, checked when it is read, decides
/// whether it is one.
pub(super) fn next_chunk(file: &mut (impl Read + Seek), from: u64) -> Option<(u64, u64)> {
    const BLOCK: usize = 1 << 20;
    /// Opcode, length, start and end times, uncompressed size and CRC, the compression's length
    /// and name (at most `zstd`), the records' length.
    const PROBE: usize = 1 + 8 + 8 + 8 + 8 + 4 + 4 + 4 + 8;
    let end = file.seek(SeekFrom::End(0)).ok()?;
    let mut at = from;
    let mut buf = vec![0u8; BLOCK + PROBE];
    let u64_at = |b: &[u8], i: usize| u64::from_le_bytes(b[i..i + 8].try_into().expect("8 bytes"));
    while at < end {
        file.seek(SeekFrom::Start(at)).ok()?;
        let n = read_up_to(file, &mut buf).ok()?;
        for i in (0..n.saturating_sub(PROBE - 1)).filter(|&i| buf[i] == op::CHUNK) {
            let len = u64_at(&buf, i + 1);
            let name_len = u32::from_le_bytes(buf[i + 37..i + 41].try_into().expect("4 bytes"));
            let named = match name_len {
                0 => true,
                4 => &buf[i + 41..i + 45] == b"zstd",
                _ => false,
            };
            if !named {
                continue;
            }
            let header = 8 + 8 + 8 + 4 + 4 + name_len as u64 + 8;
            let records = u64_at(&buf, i + 41 + name_len as usize);
            let start = at + i as u64;
            if len <= RECORD_LIMIT as u64
                && start + 9 + len <= end
                && header.checked_add(records) == Some(len)
            {
                return Some((start, u64_at(&buf, i + 9)));
            }
        }
        if n < buf.len() {
            return None;
        }
        at += BLOCK as u64;
    }
    None
}

/// Reads as much of `buf` as the source holds.
fn read_up_to(file: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match file.read(&mut buf[n..])? {
            0 => break,
            k => n += k,
        }
    }
    Ok(n)
}
