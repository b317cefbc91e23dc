//! Reading untrusted compressed input within bounds: a decompression bomb (a `.gz`, or an
//! `.npz` or `.pt` member, that inflates to gigabytes) stops at [`MAX_INFLATED_BYTES`] with an
//! error that names the limit, before memory runs out.

use std::io::Read;

/// The most one compressed stream may inflate to.
pub const MAX_INFLATED_BYTES: u64 = 1 << 30;

/// Reads all of `r` into `out`, refusing more than [`MAX_INFLATED_BYTES`].
pub fn read_capped(r: impl Read, out: &mut Vec<u8>) -> std::io::Result<()> {
    r.take(MAX_INFLATED_BYTES + 1).read_to_end(out)?;
    if out.len() as u64 > MAX_INFLATED_BYTES {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!(
                "inflates to more than {} MiB, the most a compressed file may hold",
                MAX_INFLATED_BYTES >> 20
            ),
        ));
    }
    Ok(())
}
