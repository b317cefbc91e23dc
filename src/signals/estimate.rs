//! Noise read off the signals themselves. A sensor at 60 Hz turns smoothly, so the change of its
//! frame-to-frame rotation from one frame to the next (the rotation's second difference) is
//! mostly noise: for per-frame noise of σ per axis (the `uip` model's), the second difference is
//! a rotation vector of variance 6σ² per axis, so its squared angle has median 6σ² × 2.366 (the
//! χ²₃ median). A median is not moved by the few frames where the motion itself jerks, and a
//! constant bias (a misaligned strap) cancels.

use super::frame::SensorFrame;
use crate::body::sensors::NUM_SENSORS;
use glam::Quat;
use std::collections::VecDeque;

/// Median of χ² with three degrees of freedom.
const CHI2_3_MEDIAN: f32 = 2.366;
/// Second differences kept: the last 10 s of a 60 Hz stream for five or six sensors.
const CAPACITY: usize = 3600;
/// Fewer second differences than this say nothing.
const MIN_SAMPLES: usize = 30;
/// Second differences between two medians: a stream's noise changes over seconds, so the
/// median (a sort of up to [`CAPACITY`] values) is taken once a 60 Hz second of six sensors,
/// not every frame.
const REFRESH: usize = 360;

/// A running estimate of the per-frame orientation noise over the last frames pushed.
#[derive(Clone, Debug, Default)]
pub struct OrientationNoise {
    /// Per sensor: its last valid orientation and its turn since the valid one before.
    last: [Option<Quat>; NUM_SENSORS],
    turn: [Option<Quat>; NUM_SENSORS],
    squared_angles: VecDeque<f32>,
    /// Second differences since the last median, the median's σ, and its sort's buffer.
    since: usize,
    sigma: Option<f32>,
    scratch: Vec<f32>,
}

impl OrientationNoise {
    /// The estimate over all of `frames`.
    pub fn of(frames: &[SensorFrame]) -> Option<f32> {
        let mut est = OrientationNoise::default();
        frames.iter().for_each(|f| est.push(f));
        est.refresh();
        est.sigma
    }

    pub fn push(&mut self, f: &SensorFrame) {
        for s in 0..NUM_SENSORS {
            if !f.imu_valid[s] {
                // a gap: the next difference would span it
                (self.last[s], self.turn[s]) = (None, None);
                continue;
            }
            let q = f.ori[s];
            let turn = self.last[s].map(|p| q * p.inverse());
            if let (Some(t), Some(before)) = (turn, self.turn[s]) {
                // this frame's turn against the frame before's
                let d = t * before.inverse();
                let angle = 2.0 * d.w.abs().min(1.0).acos();
                if self.squared_angles.len() == CAPACITY {
                    self.squared_angles.pop_front();
                }
                self.squared_angles.push_back(angle * angle);
                self.since += 1;
            }
            (self.last[s], self.turn[s]) = (Some(q), turn);
        }
        if self.since >= REFRESH || (self.sigma.is_none() && self.since > 0) {
            self.refresh();
        }
    }

    /// σ (rad per axis) of the per-frame orientation noise, as of the last median; `None` until
    /// enough frames.
    pub fn sigma(&self) -> Option<f32> {
        self.sigma
    }

    /// The median of the kept second differences, as σ.
    fn refresh(&mut self) {
        self.since = 0;
        if self.squared_angles.len() < MIN_SAMPLES {
            return;
        }
        self.scratch.clear();
        self.scratch.extend(self.squared_angles.iter());
        let mid = self.scratch.len() / 2;
        let (_, median, _) = self.scratch.select_nth_unstable_by(mid, f32::total_cmp);
        self.sigma = Some((*median / (6.0 * CHI2_3_MEDIAN)).sqrt());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;
    use rand::{SeedableRng, rngs::StdRng};
    use rand_distr::{Distribution, Normal};

    /// A sensor turning at a changing rate (up to 3 rad/s) at 60 Hz, per-frame noise σ on top.
    fn turning(frames: usize, sigma: f32, seed: u64) -> Vec<SensorFrame> {
        let mut rng = StdRng::seed_from_u64(seed);
        let n = Normal::new(0.0f32, sigma.max(1e-12)).unwrap();
        (0..frames)
            .map(|i| {
                let t = i as f32 / 60.0;
                let truth = Quat::from_axis_angle(Vec3::Y, 1.5 * t + 0.5 * (2.0 * t).sin())
                    * Quat::from_axis_angle(Vec3::X, 0.4 * (1.3 * t).sin());
                let mut f = SensorFrame::empty(t as f64);
                f.imu_valid = [true; NUM_SENSORS];
                f.ori = std::array::from_fn(|_| {
                    let e = Vec3::new(n.sample(&mut rng), n.sample(&mut rng), n.sample(&mut rng));
                    truth * Quat::from_scaled_axis(e)
                });
                f
            })
            .collect()
    }

    #[test]
    fn the_estimate_finds_the_per_frame_noise_and_next_to_none_in_smooth_motion() {
        for sigma in [0.05f32, 0.15] {
            let got = OrientationNoise::of(&turning(600, sigma, 1)).unwrap();
            assert!(
                (got / sigma - 1.0).abs() < 0.1,
                "σ {sigma}: estimated {got}"
            );
        }
        let clean = OrientationNoise::of(&turning(600, 0.0, 1)).unwrap();
        assert!(clean < 0.002, "clean: {clean}");
        assert_eq!(OrientationNoise::of(&turning(5, 0.15, 1)), None);
    }

    #[test]
    fn a_missing_sample_starts_the_differences_again() {
        let mut frames = turning(200, 0.0, 2);
        // the sensor drops out, then comes back half a turn on: no difference spans the gap
        for f in &mut frames[100..103] {
            f.imu_valid = [false; NUM_SENSORS];
        }
        for f in &mut frames[103..] {
            f.ori = f.ori.map(|q| Quat::from_axis_angle(Vec3::Z, 1.5) * q);
        }
        assert!(OrientationNoise::of(&frames).unwrap() < 0.002);
    }
}
