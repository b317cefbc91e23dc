//! `ultrapose recover`: a clean, indexed copy of a damaged or cut-off recording, streamed frame
//! by frame (memory bounded by the reader's reorder window, not the recording's length). Each
//! frame is written with what the file still holds of it; a frame lost with a damaged chunk stays
//! empty under its gap mark, never filled with the poses around it, so `metrics` does not score
//! copies. The reader takes channel definitions from the summary section where the chunk that
//! held them is damaged.

use super::frame_stream::{scan_frames, stream_frames};
use super::mcap_io::{RecordError, RecordingWriter, ns, pose_settings};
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
    crate::staged::replace_file(out, |tmp| {
        let mut w = RecordingWriter::create(tmp, &scan.metadata)?;
        let mut gaps = scan.gaps.iter().peekable();
        let mut changes = scan.settings_changes.iter().peekable();
        stream_frames(input, |f| {
            let (i, t, recv) = (f.index, f.sensor.time, f.receive_ns);
            while let Some(g) = gaps.next_if(|g| g.frame <= i) {
                w.write_gap(g, recv)?;
            }
            while let Some(c) = changes.next_if(|c| c.frame <= i) {
                let s = pose_settings(&pose.model, &pose.driver, &c.settings);
                w.write_settings_change(c.frame, c.sensor_time, recv, &s)?;
            }
            w.write_frame(i, &f.sensor, f.origins.as_ref(), recv)?;
            if let Some(g) = &f.ground_truth {
                w.write_ground_truth(i, t, recv, &g.local_rot, g.root)?;
            }
            if let Some(p) = &f.prediction {
                w.write_prediction(i, t, recv, p, &pose)?;
            }
            if let Some(s) = &f.score {
                w.write_score(i, t, recv, s)?;
            }
            Ok::<_, RecordError>(())
        })?;
        for g in gaps {
            w.write_gap(g, ns(g.sensor_time))?;
        }
        w.finish().map(drop)
    })
    .map_err(|e| match e {
        // the error names the file asked for, not its temporary
        RecordError::Io { msg, .. } => RecordError::Io {
            file: out.to_owned(),
            msg,
        },
        other => other,
    })?;
    Ok(Recovered {
        frames: scan.frames,
        report: scan.report,
    })
}
