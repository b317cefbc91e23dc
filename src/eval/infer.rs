//! Posing a recording as a stream (`ultrapose infer`): frames are read, posed by a frame driver
//! and written with their prediction and its per-frame scores as they come, so memory does not
//! grow with the recording's length. The output goes to a temporary file moved over `out` at the
//! end, so `out` may name the input and a failed run leaves no half-written recording.

use super::{EvalError, frame_score};
use crate::poser::drive::frame_driver::{Driver, FrameDriver};
use crate::poser::drive::offline::{PosedFrame, Poser};
use crate::record::frame_stream::StreamedFrame;
use crate::record::recording::PoseSource;
use crate::record::{FrameWriter, RecordingWriter, scan_frames, stream_frames};
use crate::settings::SampleSettings;
use std::collections::VecDeque;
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
) -> Result<Inferred, EvalError> {
    // a first pass gathers what the output's header holds: the metadata and the gap marks
    let scan = scan_frames(input)?;
    if scan.frames == 0 {
        return Err(EvalError::Lacks {
            file: input.to_owned(),
            reason: "holds no sensor frames",
        });
    }
    let mut driver = FrameDriver::new(poser, settings, kind)?;
    let mut metadata = scan.metadata.clone();
    let model_meta = metadata.entry("model".into()).or_default();
    model_meta.insert("name".into(), poser.model.info.name.clone());
    model_meta.insert("dir".into(), model_dir.display().to_string());
    model_meta.insert("settings".into(), serde_json::to_string(settings)?);
    let start = std::time::Instant::now();
    crate::poser::model::replace_file(out, |tmp| {
        let w = RecordingWriter::create(tmp, &metadata)?;
        let pose = PoseSource {
            model: poser.model.info.name.clone(),
            driver: kind.kind(),
            settings: settings.clone(),
        };
        // the input's gap marks stay; its settings changes were another posing's
        let mut w = FrameWriter::new(w, &scan.gaps, &[], pose);
        // frames wait here until the driver has posed them (at most a window and a little)
        let mut waiting = VecDeque::new();
        stream_frames(input, |f| {
            let posed = driver.push(&f.sensor)?;
            waiting.push_back(f);
            for p in posed {
                let f = waiting.pop_front().expect("a frame per pose");
                w.write(&with_pose(f, p, poser))?;
            }
            Ok::<(), EvalError>(())
        })?;
        for p in driver.finish()? {
            let f = waiting.pop_front().expect("a frame per pose");
            w.write(&with_pose(f, p, poser))?;
        }
        w.finish()?;
        Ok::<_, EvalError>(())
    })?;
    Ok(Inferred {
        frames: scan.frames,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// `f` with the pose the driver gave it and that pose's score in place of what the input held.
fn with_pose(mut f: StreamedFrame, p: PosedFrame, poser: &Poser) -> StreamedFrame {
    let gt = f.ground_truth.as_ref().map(|g| (&g.local_rot, g.root));
    f.score = Some(frame_score(
        (&p.pose.local_rot, p.pose.root),
        gt,
        Some(&f.sensor),
        &poser.skeleton,
        &poser.sites,
    ));
    f.prediction = Some(p.pose);
    f
}
