//! A stream without UWB posed by the IMU-only model. The model a session starts with leans on
//! the ranges; without any it poses worse than one trained without them (`docs/imu-only.md`).
//! A session given an IMU-only model watches its first frames: if a second of them holds no
//! valid pair, it goes on with that model, says so, and marks the change in its recording.

use super::{LiveError, Posing, capture_meta};
use crate::live::clock::unix_ns;
use crate::live::fuser::FusedFrame;
use crate::poser::drive::offline::Poser;
use crate::poser::drive::online::OnlinePoser;
use crate::poser::model::LoadedModel;
use crate::record::pose_settings::pose_settings;
use crate::record::recording::Metadata;
use crate::settings::DriverKind;
use crate::signals::SensorFrame;
use std::cell::OnceCell;
use std::path::PathBuf;

/// Frames without one valid pair after which a session takes the IMU-only model: a second at
/// 60 Hz, where UWB radios range at 10–20 Hz, so a stream with UWB shows a pair well within it.
pub const NO_UWB_FRAMES: u32 = 60;

/// Whether the stream carries UWB, decided once, and the model to go on with where it does not.
#[derive(Default)]
pub(super) struct UwbWatch {
    /// The IMU-only model's directory (`None`: the session's model poses whatever comes).
    model: Option<PathBuf>,
    without: u32,
    decided: bool,
}

impl UwbWatch {
    pub(super) fn new(model: Option<PathBuf>) -> Self {
        UwbWatch {
            model,
            ..Default::default()
        }
    }

    /// Where the stream has shown no UWB by `f` (a gap is no evidence): poses with the IMU-only
    /// model from `f` on (loaded into `imu_only`, which outlives the posing); the line that says
    /// so. A model that does not load leaves the session's own posing, and the line says that.
    pub(super) fn go_on<'p>(
        &mut self,
        posing: &mut Posing<'p>,
        imu_only: &'p OnceCell<Poser>,
        f: &FusedFrame,
        metadata: &mut Metadata,
    ) -> Result<Option<String>, LiveError> {
        if self.model.is_none() || f.gap.is_some() || !self.decides_none(&f.frame) {
            return Ok(None);
        }
        let dir = self.model.as_deref().expect("checked above");
        let line = match LoadedModel::load(dir) {
            Ok(m) => posing.pose_with(imu_only.get_or_init(|| Poser::new(m)), f.index, metadata)?,
            Err(e) => format!("no UWB in the stream, and {e}: the session's model goes on"),
        };
        Ok(Some(line))
    }

    /// Takes a frame (not a gap); true once, at the frame that decides the stream has no UWB.
    pub(super) fn decides_none(&mut self, f: &SensorFrame) -> bool {
        if self.decided {
            return false;
        }
        if f.valid_pairs() > 0 {
            self.decided = true;
            return false;
        }
        self.without += 1;
        self.decided = self.without >= NO_UWB_FRAMES;
        self.decided
    }
}

impl<'p> Posing<'p> {
    /// Poses from frame `index` on with `poser` (the stream has no UWB): the poses the session's
    /// model still holds are recorded, the new model goes into the recording as a settings
    /// change at the next frame posed and into its capture metadata; a line says so.
    pub(super) fn pose_with(
        &mut self,
        poser: &'p Poser,
        index: u64,
        metadata: &mut Metadata,
    ) -> Result<String, LiveError> {
        let settings = self.online.settings().clone();
        let mut before = std::mem::replace(&mut self.online, OnlinePoser::new(poser, settings)?);
        let done = unix_ns();
        let held: Vec<_> = self.taken.drain(..).zip(before.finish()).collect();
        self.report.posed += held.len() as u64;
        for ((index, time, _), p) in held {
            self.recording.pose((index, time), done, &p);
        }
        let (name, sample) = (
            &poser.model.info.name,
            self.online.settings().sample.clone(),
        );
        let changed = pose_settings(name, DriverKind::Online, &sample);
        self.recording.set_pose_settings(changed);
        self.settings_changed = Some(sample);
        let line = format!("no UWB in the stream: posed by {name} from frame {index}");
        capture_meta(metadata, "without_uwb", line.clone());
        self.recording
            .file
            .write(|w| w.write_metadata("capture", &metadata["capture"]));
        self.report.without_uwb = Some(line.clone());
        Ok(line)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::sensors::NUM_PAIRS;

    #[test]
    fn a_second_without_a_pair_decides_once_and_one_pair_keeps_the_model() {
        let none = SensorFrame::empty(0.0);
        let mut watch = UwbWatch::default();
        let decided: Vec<bool> = (0..2 * NO_UWB_FRAMES)
            .map(|_| watch.decides_none(&none))
            .collect();
        assert_eq!(decided.iter().filter(|d| **d).count(), 1);
        assert!(decided[NO_UWB_FRAMES as usize - 1]);
        let mut ranged = SensorFrame::empty(0.0);
        ranged.uwb_valid = [true; NUM_PAIRS];
        let mut watch = UwbWatch::default();
        assert!(!watch.decides_none(&none));
        assert!(!watch.decides_none(&ranged));
        assert!((0..2 * NO_UWB_FRAMES).all(|_| !watch.decides_none(&none)));
    }
}
