//! A causal filter of each sensor's orientation for noisy streams: an α-β filter on the
//! rotation group, at constant angular velocity. Each frame it predicts the orientation from the
//! last estimate turned on by the last turn, and moves the estimate a share α of the way to the
//! measurement and the turn a share β; a steady turn passes with no lag, as an exponential
//! smoother's would not. The gains are the steady-state Kalman gains for per-frame noise σ (as
//! [`super::estimate::OrientationNoise`] reads it off the stream) against how much a body's
//! turn changes from frame to frame ([`TURN_CHANGE`]): clean sensors pass almost untouched.

use super::frame::SensorFrame;
use crate::body::sensors::NUM_SENSORS;
use glam::{Quat, Vec3};

/// How much a limb's turn per frame may change from one frame to the next, rad per axis (the
/// body's angular acceleration × frame time²): the filter's process noise. The body's own RMS
/// (`cargo run --release --example turn_change`) is a few times smaller, but it is the fast
/// moments where a filter's lag costs the pose; this is where the filter costs the online poses
/// no accuracy (docs/experiments.md, "Online poses under orientation noise").
pub const TURN_CHANGE: f32 = 0.05;

/// The α-β gains at tracking index λ = process noise / measurement noise (Kalata's steady
/// state of the constant-velocity Kalman filter).
pub fn gains(lambda: f32) -> (f32, f32) {
    let r = (4.0 + lambda - (8.0 * lambda + lambda * lambda).sqrt()) / 4.0;
    let alpha = 1.0 - r * r;
    let beta = 2.0 * (2.0 - alpha) - 4.0 * (1.0 - alpha).sqrt();
    (alpha, beta)
}

/// The rotation vector of `q`, the short way round.
fn rotation_vector(q: Quat) -> Vec3 {
    let q = if q.w < 0.0 { -q } else { q };
    q.to_scaled_axis()
}

/// Per sensor, the filtered orientation and its turn per frame (a world rotation vector).
#[derive(Clone, Debug, Default)]
pub struct OrientationFilter {
    state: [Option<(Quat, Vec3)>; NUM_SENSORS],
}

impl OrientationFilter {
    /// Filters `f`'s valid orientations in place, for per-frame noise `sigma` (rad per axis;
    /// `None`: not yet known, passed as they are). A gap starts the sensor afresh.
    pub fn apply(&mut self, f: &mut SensorFrame, sigma: Option<f32>, turn_change: f32) {
        let (alpha, beta) = match sigma {
            Some(s) if s > 0.0 => gains(turn_change / s),
            _ => (1.0, 1.0),
        };
        for s in 0..NUM_SENSORS {
            if !f.imu_valid[s] {
                self.state[s] = None;
                continue;
            }
            let measured = f.ori[s];
            self.state[s] = Some(match self.state[s] {
                None => (measured, Vec3::ZERO),
                Some((estimate, turn)) => {
                    let predicted = (Quat::from_scaled_axis(turn) * estimate).normalize();
                    let residual = rotation_vector(measured * predicted.inverse());
                    let filtered =
                        (Quat::from_scaled_axis(alpha * residual) * predicted).normalize();
                    (filtered, turn + beta * residual)
                }
            });
            f.ori[s] = self.state[s].map_or(measured, |(q, _)| q);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{SeedableRng, rngs::StdRng};
    use rand_distr::{Distribution, Normal};

    /// A sensor turning about y at `rate` rad/s, and the same with per-frame noise σ.
    fn turning(frames: usize, rate: f32, sigma: f32) -> Vec<(Quat, SensorFrame)> {
        let mut rng = StdRng::seed_from_u64(3);
        let n = Normal::new(0.0f32, sigma.max(1e-12)).unwrap();
        (0..frames)
            .map(|i| {
                let truth = Quat::from_axis_angle(Vec3::Y, rate * i as f32 / 60.0);
                let mut f = SensorFrame::empty(i as f64 / 60.0);
                f.imu_valid = [true; NUM_SENSORS];
                f.ori = std::array::from_fn(|_| {
                    let e = Vec3::new(n.sample(&mut rng), n.sample(&mut rng), n.sample(&mut rng));
                    truth * Quat::from_scaled_axis(e)
                });
                (truth, f)
            })
            .collect()
    }

    /// After the first second: the RMS angle (rad) between the filtered orientations and the
    /// truth, and the RMS of their second difference (what a pose's jerk sees).
    fn errors(frames: Vec<(Quat, SensorFrame)>, sigma: Option<f32>) -> (f32, f32) {
        let mut filter = OrientationFilter::default();
        let (mut off, mut rough, mut n) = (0.0, 0.0, 0);
        let mut last: Vec<Quat> = Vec::new();
        for (i, (truth, mut f)) in frames.into_iter().enumerate() {
            filter.apply(&mut f, sigma, TURN_CHANGE);
            let q = f.ori[0];
            if i >= 60 {
                off += q.angle_between(truth).powi(2);
                let [a, b] = [last[last.len() - 2], last[last.len() - 1]];
                let d = (q * b.inverse()) * (b * a.inverse()).inverse();
                rough += d.angle_between(Quat::IDENTITY).powi(2);
                n += 1;
            }
            last.push(q);
        }
        ((off / n as f32).sqrt(), (rough / n as f32).sqrt())
    }

    #[test]
    fn a_steady_turn_passes_without_lag_and_noise_is_damped() {
        // noiseless at 3 rad/s, filtered as if the stream were noisy: no lag once it has the rate
        assert!(errors(turning(300, 3.0, 0.0), Some(0.15)).0 < 1e-3);
        // per-frame noise of σ per axis: its angle's RMS is √3 σ raw; filtered, less of it, and
        // far less of its frame-to-frame change
        let raw = errors(turning(600, 1.0, 0.15), None);
        let filtered = errors(turning(600, 1.0, 0.15), Some(0.15));
        assert!(
            (raw.0 / (3f32.sqrt() * 0.15) - 1.0).abs() < 0.1,
            "raw {raw:?}"
        );
        assert!(
            filtered.0 < 0.75 * raw.0,
            "filtered {filtered:?} against raw {raw:?}"
        );
        assert!(
            filtered.1 < 0.5 * raw.1,
            "filtered {filtered:?} against raw {raw:?}"
        );
        // clean sensors' σ (the motion's own, a few mrad) leaves the orientations almost as they are
        let (alpha, _) = gains(TURN_CHANGE / 0.002);
        assert!(alpha > 0.95, "α {alpha}");
    }

    #[test]
    fn a_gap_starts_the_sensor_afresh() {
        let mut filter = OrientationFilter::default();
        let mut frames = turning(120, 2.0, 0.0);
        for (_, f) in &mut frames[60..63] {
            f.imu_valid = [false; NUM_SENSORS];
        }
        // back half a turn on: the first sample after the gap is taken as it is
        let back = Quat::from_axis_angle(Vec3::X, 1.5);
        for (_, f) in &mut frames[63..] {
            f.ori = [back; NUM_SENSORS];
        }
        for (i, (_, mut f)) in frames.into_iter().enumerate() {
            filter.apply(&mut f, Some(0.15), TURN_CHANGE);
            if i == 63 {
                assert!(f.ori[0].angle_between(back) < 1e-6);
            }
        }
    }
}
