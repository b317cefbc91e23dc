//! Reading untrusted compressed input within bounds: a decompression bomb (a `.gz`, or an
//! `.npz` or `.pt` member, that inflates to gigabytes) stops at [`MAX_INFLATED_BYTES`] with an
//! error that names the limit, before memory runs out.

use std::io::Read;

/// The most one compressed stream may inflate to: more than any motion, dataset split or
/// recording the readers take (an hour of 120 Hz motion is a few hundred MB as numbers).
pub const MAX_INFLATED_BYTES: u64 = 512 << 20;

fn too_large() -> std::io::Error {
    std::io::Error::new(
        std::io::ErrorKind::InvalidData,
        format!(
            "inflates to more than {} MiB, the most a compressed file may hold",
            MAX_INFLATED_BYTES >> 20
        ),
    )
}

/// Reads all of `r` into `out`, refusing more than [`MAX_INFLATED_BYTES`]. `declared` is the
/// size the container states (a zip entry's, a gzip trailer's): beyond the limit it is refused
/// before anything is inflated, within it the buffer is sized once, so it never doubles past
/// the limit.
pub fn read_capped(r: impl Read, declared: Option<u64>, out: &mut Vec<u8>) -> std::io::Result<()> {
    if declared.is_some_and(|n| n > MAX_INFLATED_BYTES) {
        return Err(too_large());
    }
    out.try_reserve_exact(declared.unwrap_or(0) as usize + 1)
        .map_err(|_| too_large())?;
    r.take(MAX_INFLATED_BYTES + 1).read_to_end(out)?;
    if out.len() as u64 > MAX_INFLATED_BYTES {
        return Err(too_large());
    }
    Ok(())
}

/// The inflated size a gzip file states in its trailer (modulo 4 GiB, as gzip keeps it).
pub fn gzip_declared_size(gz: &[u8]) -> Option<u64> {
    let tail: [u8; 4] = gz.get(gz.len().checked_sub(4)?..)?.try_into().ok()?;
    Some(u32::from_le_bytes(tail) as u64)
}

/// A zip member (an `.npz` array, a `.pt` pickle or storage) read whole within the limit, sized
/// from the size its entry declares.
pub fn read_zip_entry<R: Read>(entry: &mut zip::read::ZipFile<'_, R>) -> std::io::Result<Vec<u8>> {
    let declared = entry.size();
    let mut out = Vec::new();
    read_capped(entry, Some(declared), &mut out)?;
    Ok(out)
}
