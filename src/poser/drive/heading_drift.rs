//! Each limb sensor's heading drift, from its hinge, corrected while posing.
//!
//! A sensor's fusion loses its heading over minutes; UWB ranges and bones do not drift. A knee or
//! elbow is a hinge: its axis, which the shank's or forearm's sensor carries, stays square to the
//! thigh or upper arm, whose direction the pose takes from the ranges and the body. A sensor
//! turned about the vertical by δ tips its hinge axis out of square by about δ·g, g = (ŷ × a)·t
//! (a the measured axis, t the limb's direction), so over frames where the limb is not
//! vertical the least-squares turn Σ g·r / Σ g² (r the axis's departure from square) measures δ.
//! The pose follows the sensors part of the way, so this sees a share of the drift, not all
//! of it, and its level holds the body's own departure from an ideal hinge too: the drift is
//! the change of that turn since the session's first seconds (when there is none yet), and it
//! is taken off the sensor's orientation and acceleration by an integrator, which drives the
//! change to zero whatever the share.

use crate::body::Pose;
use crate::body::sensors::NUM_SENSORS;
use crate::body::skeleton::{HINGES, HingeAxes, Skeleton};
use crate::signals::SensorFrame;
use glam::{Quat, Vec3};

/// The sensor on each hinge's child (`HINGES` order): left knee, right knee, left wrist, right
/// wrist.
const HINGE_SENSOR: [usize; 4] = [2, 3, 0, 1];
/// Frames at the start of a session whose turn is the level the drift is measured from.
pub const BASELINE_FRAMES: usize = 1800;
/// Frames the running turn averages over.
const MEMORY_FRAMES: f32 = 600.0;
/// Per frame, the share of the measured drift the integrator takes off.
const GAIN: f32 = 1.0 / 1200.0;
/// Below this mean g² (the limb within a few degrees of vertical) a turn says nothing.
const MIN_LEVER: f32 = 0.01;

/// Σ g·r and Σ g² of one hinge.
#[derive(Clone, Copy, Debug, Default)]
struct Turn {
    gr: f32,
    gg: f32,
}

impl Turn {
    fn angle(&self, frames: f32) -> Option<f32> {
        (self.gg > MIN_LEVER * frames).then(|| self.gr / self.gg)
    }
}

/// The running estimate and correction of every limb sensor's heading.
#[derive(Clone, Debug)]
pub struct HeadingDrift {
    axes: [HingeAxes; 4],
    baseline: [Turn; 4],
    running: [Turn; 4],
    frames: usize,
    /// Each sensor's correction, rad about the vertical.
    correction: [f32; NUM_SENSORS],
}

impl HeadingDrift {
    pub fn new(skel: &Skeleton) -> Self {
        HeadingDrift {
            axes: HINGES.map(|h| HingeAxes::new(skel.rest_joints(), h)),
            baseline: [Turn::default(); 4],
            running: [Turn::default(); 4],
            frames: 0,
            correction: [0.0; NUM_SENSORS],
        }
    }

    /// `frame` with each sensor's heading turned back by its correction so far.
    pub fn correct(&self, frame: &SensorFrame) -> SensorFrame {
        let mut f = frame.clone();
        for s in 0..NUM_SENSORS {
            let back = Quat::from_rotation_y(-self.correction[s]);
            f.ori[s] = back * f.ori[s];
            f.acc[s] = back * f.acc[s];
        }
        f
    }

    /// Takes a posed frame: the corrected frame it was posed from and its pose.
    pub fn observe(&mut self, frame: &SensorFrame, pose: &Pose) {
        let joints = &pose.joints;
        self.frames += 1;
        let forget = 1.0 - 1.0 / MEMORY_FRAMES;
        for (k, &(limb, child, _, _)) in HINGES.iter().enumerate() {
            let s = HINGE_SENSOR[k];
            if !frame.imu_valid[s] {
                continue;
            }
            let t = (joints[child] - joints[limb]).normalize_or_zero();
            let a = frame.ori[s] * self.axes[k].axis_in_child;
            let square = self.axes[k].axis_in_child.dot(self.axes[k].bone);
            let (g, r) = (Vec3::Y.cross(a).dot(t), square - a.dot(t));
            if self.frames <= BASELINE_FRAMES {
                self.baseline[k].gr += g * r;
                self.baseline[k].gg += g * g;
                continue;
            }
            let run = &mut self.running[k];
            run.gr = forget * run.gr + g * r;
            run.gg = forget * run.gg + g * g;
            let level = self.baseline[k].angle(BASELINE_FRAMES as f32);
            let now = run.angle(MEMORY_FRAMES.min((self.frames - BASELINE_FRAMES) as f32));
            if let (Some(level), Some(now)) = (level, now) {
                // the turn undoes the drift: the drift is its negative
                self.correction[s] -= GAIN * (now - level);
            }
        }
    }

    /// Each sensor's heading correction so far, rad.
    pub fn corrections(&self) -> [f32; NUM_SENSORS] {
        self.correction
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::forward_kinematics;
    use crate::body::skeleton::{NUM_JOINTS, joint};

    /// Ten minutes of a left leg swinging straight from the hip (a straight knee keeps its
    /// hinge square), posed exactly, its shank's sensor drifting 3 °/min after the first 30 s;
    /// returns the correction and the drift at each minute's end.
    fn swinging_leg(deg_per_min: f32) -> Vec<(f32, f32)> {
        let skel = Skeleton::smpl_male();
        let mut drift = HeadingDrift::new(skel);
        let mut out = Vec::new();
        for n in 0..36_000usize {
            let t = n as f32 / 60.0;
            let mut local = [Quat::IDENTITY; NUM_JOINTS];
            local[joint::L_HIP] = Quat::from_rotation_x(0.5 + 0.4 * (1.3 * t).sin());
            let pose = forward_kinematics(skel, &local, Vec3::ZERO);
            let since = (t - BASELINE_FRAMES as f32 / 60.0).max(0.0);
            let truth = (deg_per_min * since / 60.0).to_radians();
            let mut f = SensorFrame::empty(t as f64);
            f.imu_valid[2] = true;
            f.ori[2] = Quat::from_rotation_y(truth) * pose.global_rot[joint::L_KNEE];
            let corrected = drift.correct(&f);
            drift.observe(&corrected, &pose);
            if (n + 1) % 3600 == 0 {
                out.push((drift.corrections()[2], truth));
            }
        }
        out
    }

    #[test]
    fn a_three_degree_a_minute_drift_is_held_within_two_degrees_over_ten_minutes() {
        for (minute, (c, truth)) in swinging_leg(3.0).into_iter().enumerate() {
            let off = (c - truth).to_degrees();
            assert!(off.abs() < 2.0, "minute {}: {off}°", minute + 1);
        }
    }

    #[test]
    fn no_drift_is_no_correction() {
        for (c, _) in swinging_leg(0.0) {
            assert!(c.to_degrees().abs() < 0.1, "{}", c.to_degrees());
        }
    }
}
