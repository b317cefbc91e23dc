//! `ultrapose recover`: a clean, indexed copy of a damaged or cut-off recording, streamed frame
//! by frame (memory bounded by the reader's reorder window, not the recording's length). Each
//! frame is written with what the file still holds of it; a frame lost with a damaged chunk stays
//! empty under its gap mark, never filled with the poses around it, so `metrics` does not score
//! copies. The reader takes channel definitions from the summary section where the chunk that
//! held them is damaged.

use super::frame_stream::{scan_frames, stream_frames};
use super::frame_writer::{FrameWriter, write_staged};
use super::mcap_io::{RecordError, RecordingWriter};
use super::mcap_read::ReadReport;
use std::path::Path;

/// What a recovery kept.
pub struct Recovered {
    pub frames: u64,
    pub report: ReadReport,
}

/// Recovers `input` into `out` (whole or not at all: see `crate::staged`).
pub fn recover(input: &Path, out: &Path) -> Result<Recovered, RecordError> {
    // a first pass gathers what the output's header holds: metadata, gap marks, settings
    let scan = scan_frames(input)?;
    if scan.frames == 0 {
        return Err(RecordError::Corrupt {
            file: input.to_owned(),
            msg: "holds no readable sensor frames".into(),
        });
    }
    let pose = scan.prediction_settings.clone().unwrap_or_default();
    write_staged(out, |tmp| {
        let w = RecordingWriter::create(tmp, &scan.metadata)?;
        let mut w = FrameWriter::new(w, &scan.gaps, &scan.settings_changes, pose)
            .with_estimates(&scan.estimates);
        stream_frames(input, |f| w.write(&f))?;
        w.finish().map(drop)
    })?;
    Ok(Recovered {
        frames: scan.frames,
        report: scan.report,
    })
}
