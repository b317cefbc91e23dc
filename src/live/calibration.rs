//! Calibration: sensor-to-bone alignment from a short still period in a known pose (T-pose or
//! N-pose), and a heading reset so the body faces +z. Applied to every incoming frame:
//! `R_bone = H · R_sensor · A_i`, `a = H · a_sensor`. A calibration during a live session runs as
//! a small state machine ([`Calibrating`]): a countdown, one still second, the result.

use crate::body::sensors::{NUM_SENSORS, ROOT_SENSOR};
use crate::signals::SensorFrame;
use glam::{Quat, Vec3};
use serde::{Deserialize, Serialize};
use std::time::Instant;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum CalibrationPose {
    /// Arms out to the sides, palms down: SMPL's rest pose.
    TPose,
    /// Arms down along the body.
    NPose,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    pub pose: CalibrationPose,
    /// Per sensor, the rotation from the sensor's frame to its bone's.
    pub sensor_to_bone: [Quat; NUM_SENSORS],
    /// Rotation about y that turns the calibrated body to face +z.
    pub heading: Quat,
    /// Per sensor, the acceleration standard deviation while holding still, m/s²: the one that
    /// moved is the one to hold better.
    pub spread: [f32; NUM_SENSORS],
    /// Per sensor, the RMS angle of its orientation from its mean while holding still, degrees:
    /// how far the alignment found can be off.
    #[serde(default)]
    pub wobble_deg: [f32; NUM_SENSORS],
    /// Which sensors took part (a partial set calibrates the ones it has).
    #[serde(default = "all_present")]
    pub present: [bool; NUM_SENSORS],
}

fn all_present() -> [bool; NUM_SENSORS] {
    [true; NUM_SENSORS]
}

impl crate::settings::Named for CalibrationPose {
    const NAMES: &'static [(Self, &'static str, &'static str)] = &[
        (
            CalibrationPose::TPose,
            "t-pose",
            "arms out to the sides, palms down",
        ),
        (CalibrationPose::NPose, "n-pose", "arms down along the body"),
    ];
}

/// Why a still period gave no calibration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    #[error("{0} frames: hold still for at least half a second")]
    TooShort(usize),
    #[error("no pelvis (root) sensor: it sets the heading")]
    NoPelvis,
    #[error("sensor {0} dropped out while calibrating")]
    DroppedOut(&'static str),
    #[error(
        "not still enough (acceleration spread {spread:.2} m/s², at most {STILL_LIMIT}): hold the pose and try again"
    )]
    Moved { spread: f32 },
}

/// Standard deviation above which a sensor was not still enough to calibrate on, m/s².
pub const STILL_LIMIT: f32 = 0.35;

/// The bones' global orientations in the calibration pose (body facing +z).
fn bone_orientations(pose: CalibrationPose) -> [Quat; NUM_SENSORS] {
    crate::body::sensors::standing_orientations(pose == CalibrationPose::NPose)
}

impl Calibration {
    pub fn identity() -> Self {
        Calibration {
            pose: CalibrationPose::TPose,
            sensor_to_bone: [Quat::IDENTITY; NUM_SENSORS],
            heading: Quat::IDENTITY,
            spread: [0.0; NUM_SENSORS],
            wobble_deg: [0.0; NUM_SENSORS],
            present: all_present(),
        }
    }

    /// `"lk 0.04 m/s² 0.3°, rk …"`: each calibrated sensor's acceleration spread and
    /// orientation wobble while holding still.
    pub fn residual_line(&self) -> String {
        (0..NUM_SENSORS)
            .filter(|&s| self.present[s])
            .map(|s| {
                format!(
                    "{} {:.3} m/s² {:.2}°",
                    crate::body::SENSOR_NAMES[s],
                    self.spread[s],
                    self.wobble_deg[s]
                )
            })
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// The largest acceleration standard deviation seen while holding still, m/s².
    pub fn stillness(&self) -> f32 {
        self.spread.iter().copied().fold(0.0, f32::max)
    }

    /// This calibration with its heading reset so that the body, as it stands in `raw` (a frame
    /// before calibration), faces +z.
    pub fn facing_forward(&self, raw: &SensorFrame) -> Self {
        let root = self.apply(raw).ori[ROOT_SENSOR] * Vec3::Z;
        Calibration {
            heading: (Quat::from_rotation_y(-root.x.atan2(root.z)) * self.heading).normalize(),
            ..*self
        }
    }

    /// From frames recorded while the wearer held `pose`; refuses if anyone moved. A sensor
    /// with no data in any of the frames is left out (a partial set); one that dropped out
    /// part way is an error, and so is a missing pelvis sensor, which sets the heading.
    pub fn from_still(
        frames: &[SensorFrame],
        pose: CalibrationPose,
    ) -> Result<Self, CalibrationError> {
        if frames.len() < 30 {
            return Err(CalibrationError::TooShort(frames.len()));
        }
        let present: [bool; NUM_SENSORS] =
            std::array::from_fn(|s| frames.iter().any(|f| f.imu_valid[s]));
        let mut spread = [0.0f32; NUM_SENSORS];
        let mut wobble_deg = [0.0f32; NUM_SENSORS];
        let mut mean_ori = [Quat::IDENTITY; NUM_SENSORS];
        for s in 0..NUM_SENSORS {
            let name = crate::body::SENSOR_NAMES[s];
            if !present[s] && s == ROOT_SENSOR {
                return Err(CalibrationError::NoPelvis);
            }
            if !present[s] {
                continue;
            }
            if frames.iter().any(|f| !f.imu_valid[s]) {
                return Err(CalibrationError::DroppedOut(name));
            }
            let n = frames.len() as f32;
            let mean: Vec3 = frames.iter().map(|f| f.acc[s]).sum::<Vec3>() / n;
            let var = frames
                .iter()
                .map(|f| (f.acc[s] - mean).length_squared())
                .sum::<f32>()
                / n;
            spread[s] = var.sqrt();
            mean_ori[s] = crate::body::rotation::mean_rotation(frames.iter().map(|f| f.ori[s]));
            let sq: f32 = frames
                .iter()
                .map(|f| f.ori[s].angle_between(mean_ori[s]).powi(2))
                .sum();
            wobble_deg[s] = (sq / n).sqrt().to_degrees();
        }
        // heading: turn the pelvis sensor's forward (its bone's +z once aligned) onto +z; only yaw
        let root_fwd = mean_ori[ROOT_SENSOR] * Vec3::Z;
        let yaw = root_fwd.x.atan2(root_fwd.z);
        let heading = Quat::from_rotation_y(-yaw);
        let bones = bone_orientations(pose);
        let sensor_to_bone = std::array::from_fn(|s| {
            if present[s] {
                ((heading * mean_ori[s]).inverse() * bones[s]).normalize()
            } else {
                Quat::IDENTITY
            }
        });
        let c = Calibration {
            pose,
            sensor_to_bone,
            heading,
            spread,
            wobble_deg,
            present,
        };
        let worst = c.stillness();
        if worst > STILL_LIMIT {
            return Err(CalibrationError::Moved { spread: worst });
        }
        Ok(c)
    }

    pub fn apply(&self, f: &SensorFrame) -> SensorFrame {
        let mut g = *f;
        for s in 0..NUM_SENSORS {
            g.ori[s] = (self.heading * f.ori[s] * self.sensor_to_bone[s]).normalize();
            g.acc[s] = self.heading * f.acc[s];
        }
        g
    }
}

/// Seconds between the sensors starting to stream and the still second of calibration.
pub const CALIBRATION_COUNTDOWN_S: f64 = 3.0;

/// Where a calibration stands: reported with every frame while it runs, and once at its end.
#[derive(Clone, Debug)]
pub enum CalibrationProgress {
    Countdown {
        pose: CalibrationPose,
        seconds_left: f64,
    },
    Holding {
        pose: CalibrationPose,
        frames: usize,
    },
    Done(Calibration),
    /// It starts over after this (the countdown again).
    Failed(CalibrationError),
}

/// Frames of still data a calibration takes (one second).
pub const CALIBRATION_FRAMES: usize = 60;

/// A calibration under way: the countdown from the first frame it sees, then one still second.
pub struct Calibrating {
    pose: CalibrationPose,
    started: Option<Instant>,
    frames: Vec<SensorFrame>,
}

impl Calibrating {
    pub fn new(pose: CalibrationPose) -> Self {
        Calibrating {
            pose,
            started: None,
            frames: Vec::new(),
        }
    }

    /// Takes the next raw frame (`None` for a gap).
    pub fn take(&mut self, frame: Option<&SensorFrame>) -> CalibrationProgress {
        let pose = self.pose;
        let started = *self.started.get_or_insert_with(Instant::now);
        let t = started.elapsed().as_secs_f64();
        if t < CALIBRATION_COUNTDOWN_S {
            return CalibrationProgress::Countdown {
                pose,
                seconds_left: CALIBRATION_COUNTDOWN_S - t,
            };
        }
        self.frames.extend(frame);
        if self.frames.len() < CALIBRATION_FRAMES {
            return CalibrationProgress::Holding {
                pose,
                frames: self.frames.len(),
            };
        }
        match Calibration::from_still(&self.frames, pose) {
            Ok(c) => CalibrationProgress::Done(c),
            Err(e) => {
                *self = Calibrating::new(pose);
                CalibrationProgress::Failed(e)
            }
        }
    }
}

/// The calibration half of a live session, a small state machine: a calibration under way (its
/// own countdown → holding → done or failed), the one in use, a heading reset asked for.
pub struct Calibrator {
    calibrating: Option<Calibrating>,
    in_use: Option<Calibration>,
    reset_heading: bool,
}

impl Calibrator {
    /// Starting with a calibration in `pose` under way, or none.
    pub fn new(pose: Option<CalibrationPose>) -> Self {
        Calibrator {
            calibrating: pose.map(Calibrating::new),
            in_use: None,
            reset_heading: false,
        }
    }

    /// A new calibration in `pose`, from its countdown (one under way starts over).
    pub fn start(&mut self, pose: CalibrationPose) {
        self.calibrating = Some(Calibrating::new(pose));
    }

    /// The heading is reset on the next frame without a gap.
    pub fn reset_heading(&mut self) {
        self.reset_heading = true;
    }

    /// The calibration the frames are corrected with.
    pub fn in_use(&self) -> Option<&Calibration> {
        self.in_use.as_ref()
    }

    /// A frame through the calibration: its progress (while one is under way), and the
    /// calibration in use from this frame on where it changed (a calibration ended, or the
    /// heading was reset).
    pub fn take(
        &mut self,
        f: &super::fuser::FusedFrame,
    ) -> (Option<CalibrationProgress>, Option<Calibration>) {
        let mut changed = None;
        if self.reset_heading && f.gap.is_none() {
            self.reset_heading = false;
            let c = self.in_use.unwrap_or_else(Calibration::identity);
            changed = Some(c.facing_forward(&f.frame));
        }
        let progress = self
            .calibrating
            .as_mut()
            .map(|c| c.take(f.gap.is_none().then_some(&f.frame)));
        if let Some(CalibrationProgress::Done(c)) = &progress {
            self.calibrating = None;
            changed = Some(*c);
        }
        if changed.is_some() {
            self.in_use = changed;
        }
        (progress, changed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn calibrating_on_a_mounted_tpose_recovers_the_bones() {
        // sensors strapped on at arbitrary angles, the wearer facing −x, standing in a T-pose
        let facing = Quat::from_rotation_y(-std::f32::consts::FRAC_PI_2);
        let mounts: [Quat; NUM_SENSORS] =
            std::array::from_fn(|s| Quat::from_scaled_axis(Vec3::new(0.3 * s as f32, -0.5, 0.2)));
        let frame = |noise: f32| {
            let mut f = SensorFrame::empty(0.0);
            for s in 0..NUM_SENSORS {
                f.ori[s] = facing * mounts[s].inverse();
                f.acc[s] = Vec3::splat(noise);
                f.imu_valid[s] = true;
            }
            f
        };
        let frames: Vec<SensorFrame> = (0..60).map(|k| frame(0.01 * (k % 3) as f32)).collect();
        let c = Calibration::from_still(&frames, CalibrationPose::TPose).unwrap();
        let out = c.apply(&frames[0]);
        for s in 0..NUM_SENSORS {
            assert!(
                crate::body::rotation::angle_between(out.ori[s], Quat::IDENTITY) < 1e-3,
                "sensor {s}"
            );
        }
        // turned a quarter to the left after calibrating, then reset: facing +z again
        let mut turned = frames[0];
        for o in &mut turned.ori {
            *o = Quat::from_rotation_y(0.5) * *o;
        }
        let reset = c.facing_forward(&turned);
        let fwd = reset.apply(&turned).ori[ROOT_SENSOR] * Vec3::Z;
        assert!(fwd.x.abs() < 1e-4 && fwd.z > 0.999, "{fwd}");
        assert_eq!(reset.sensor_to_bone, c.sensor_to_bone);
        let shaky: Vec<SensorFrame> = (0..60)
            .map(|k| frame(if k % 2 == 0 { 1.0 } else { -1.0 }))
            .collect();
        assert!(
            Calibration::from_still(&shaky, CalibrationPose::TPose)
                .unwrap_err()
                .to_string()
                .contains("not still enough")
        );
    }
}
