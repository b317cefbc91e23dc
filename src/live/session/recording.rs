//! The recording half of a live session: the file (while one is written) and what its poses are
//! written with. The posing half hands it each datagram, frame, gap and pose as they come; a
//! file that fails stops taking them (`Recorder`) and the session goes on posing.

use super::super::fuser::FusedFrame;
use super::super::receiver::Received;
use super::super::recorder::Recorder;
use crate::poser::drive::offline::PosedFrame;
use crate::record::proto::PoseSettings;
use crate::record::recording::GapMark;
use crate::signals::SensorFrame;

pub(super) struct SessionRecording {
    /// The file, its parts and what failed.
    pub(super) file: Recorder,
    /// What the predictions are written with (model, driver, sampling).
    pose_settings: PoseSettings,
}

impl SessionRecording {
    pub(super) fn new(file: Recorder, pose_settings: PoseSettings) -> Self {
        SessionRecording {
            file,
            pose_settings,
        }
    }

    pub(super) fn pose_settings(&self) -> &PoseSettings {
        &self.pose_settings
    }

    /// The poses from the change written next on are made with `s`.
    pub(super) fn set_pose_settings(&mut self, s: PoseSettings) {
        self.pose_settings = s;
    }

    /// The settings the poses are made with from frame `f` on, as an event at it.
    pub(super) fn change_at(&mut self, f: &FusedFrame) {
        let s = &self.pose_settings;
        let (frame, time) = (f.index, f.frame.time);
        self.file
            .write(|w| w.write_settings_change(frame, time, f.receive_ns, s));
    }

    /// A datagram of the session's `batch`, as it was received (the raw channel).
    pub(super) fn raw(&mut self, r: &Received, batch: u64) {
        let p = &r.packet;
        let id = (p.device, p.sequence, batch);
        self.file
            .write(|w| w.write_raw(r.at, &r.from.to_string(), id, &r.datagram));
    }

    /// Frame `f` as it was posed (`frame`: calibrated where a calibration is in use).
    pub(super) fn frame(&mut self, f: &FusedFrame, frame: &SensorFrame) {
        self.file
            .write(|w| w.write_frame(f.index, frame, Some(&f.origins), f.receive_ns));
    }

    /// Frame `f`, a gap for `reason`: its mark, then the frame.
    pub(super) fn gap(&mut self, f: &FusedFrame, frame: &SensorFrame, reason: &str) {
        let gap = GapMark {
            frame: f.index,
            sensor_time: frame.time,
            frames: 1,
            what: reason.to_owned(),
        };
        self.file.write(|w| {
            w.write_gap(&gap, f.receive_ns)?;
            w.write_frame(f.index, frame, Some(&f.origins), f.receive_ns)
        });
    }

    /// A frame's pose, ready at `ready_ns`.
    pub(super) fn pose(&mut self, (index, time): (u64, f64), ready_ns: u64, p: &PosedFrame) {
        let s = &self.pose_settings;
        self.file
            .write(|w| w.write_prediction(index, time, ready_ns, &p.pose, s));
    }
}
