//! Posing a recording as a stream (`ultrapose infer`): frames are read, posed by a frame driver
//! and written with their prediction and its per-frame scores as they come, so memory does not
//! grow with the recording's length. The output goes to a temporary file moved over `out` at the
//! end, so `out` may name the input and a failed run leaves no half-written recording.

use super::frame_score;
use crate::poser::driver::{PosedFrame, Poser};
use crate::poser::frame_driver::{Driver, FrameDriver};
use crate::poser::sampler::SampleSettings;
use crate::record::frame_stream::StreamedFrame;
use crate::record::mcap_io::{RecordError, ns, pose_settings};
use crate::record::recording::GapMark;
use crate::record::{RecordingWriter, scan_frames, stream_frames};
use std::collections::VecDeque;
use std::io::{Seek, Write};
use std::path::Path;

/// How a posing pass went.
pub struct Inferred {
    pub frames: u64,
    pub seconds: f64,
}

/// Poses `input` with `poser` (its model read from `model_dir`) and writes the recording with
/// the prediction to `out`.
pub fn infer_recording(
    input: &Path,
    out: &Path,
    poser: &Poser,
    settings: &SampleSettings,
    kind: Driver,
    model_dir: &Path,
) -> anyhow::Result<Inferred> {
    // a first pass gathers what the output's header holds: the metadata and the gap marks
    let scan = scan_frames(input)?;
    if scan.frames == 0 {
        anyhow::bail!("{}: holds no sensor frames", input.display());
    }
    let mut driver = FrameDriver::new(poser, settings, kind)?;
    let mut metadata = scan.metadata.clone();
    let model_meta = metadata.entry("model".into()).or_default();
    model_meta.insert("name".into(), poser.model.info.name.clone());
    model_meta.insert("dir".into(), model_dir.display().to_string());
    model_meta.insert("settings".into(), serde_json::to_string(settings)?);
    let start = std::time::Instant::now();
    crate::poser::model::replace_file(out, |tmp| {
        let mut w = PosedWriter {
            w: RecordingWriter::create(tmp, &metadata)?,
            gaps: scan.gaps.iter().peekable(),
            pose: pose_settings(&poser.model.info.name, kind.name(), settings),
            poser,
        };
        // frames wait here until the driver has posed them (at most a window and a little)
        let mut waiting = VecDeque::new();
        stream_frames(input, |f| {
            let posed = driver.push(&f.sensor)?;
            waiting.push_back(f);
            for p in posed {
                w.write(waiting.pop_front().expect("a frame per pose"), p)?;
            }
            anyhow::Ok(())
        })?;
        for p in driver.finish()? {
            w.write(waiting.pop_front().expect("a frame per pose"), p)?;
        }
        w.finish()
    })?;
    Ok(Inferred {
        frames: scan.frames,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// The output recording: each frame with its pose and score, the input's gap marks in place.
struct PosedWriter<'a, W: Write + Seek> {
    w: RecordingWriter<W>,
    gaps: std::iter::Peekable<std::slice::Iter<'a, GapMark>>,
    pose: crate::record::proto::PoseSettings,
    poser: &'a Poser,
}

impl<W: Write + Seek> PosedWriter<'_, W> {
    fn write(&mut self, f: StreamedFrame, p: PosedFrame) -> Result<(), RecordError> {
        let w = &mut self.w;
        let (i, t, recv) = (f.index, f.sensor.time, f.receive_ns);
        while let Some(g) = self.gaps.next_if(|g| g.frame <= i) {
            w.write_gap(g, recv)?;
        }
        w.write_frame(i, &f.sensor, f.origins.as_ref(), recv)?;
        let gt = f.ground_truth.as_ref().map(|g| (&g.local_rot, g.root));
        if let Some((rot, root)) = gt {
            w.write_ground_truth(i, t, recv, rot, root)?;
        }
        w.write_prediction(i, t, recv, &p.pose, &self.pose)?;
        let score = frame_score(
            (&p.pose.local_rot, p.pose.root),
            gt,
            Some(&f.sensor),
            &self.poser.skeleton,
            &self.poser.sites,
        );
        w.write_score(i, t, recv, &score)
    }

    /// The gap marks after the last frame, and the file's summary.
    fn finish(mut self) -> anyhow::Result<()> {
        for g in self.gaps {
            self.w.write_gap(g, ns(g.sensor_time))?;
        }
        self.w.finish()?;
        Ok(())
    }
}
