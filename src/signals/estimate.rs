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

/// A running estimate of the per-frame orientation noise over the last frames pushed.
#[derive(Clone, Debug, Default)]
pub struct OrientationNoise {
    /// Per sensor: its last two valid orientations, the newest last.
    last: [Vec<Quat>; NUM_SENSORS],
    squared_angles: VecDeque<f32>,
}

impl OrientationNoise {
    /// The estimate over all of `frames`.
    pub fn of(frames: &[SensorFrame]) -> Option<f32> {
        let mut est = OrientationNoise::default();
        frames.iter().for_each(|f| est.push(f));
        est.sigma()
    }

    pub fn push(&mut self, f: &SensorFrame) {
        for (s, last) in self.last.iter_mut().enumerate() {
            if !f.imu_valid[s] {
                // a gap: the next difference would span it
                last.clear();
                continue;
            }
            let q = f.ori[s];
            if let [a, b] = last[..] {
                // (q b⁻¹)(b a⁻¹)⁻¹: this frame's turn against the frame before's
                let d = (q * b.inverse()) * (b * a.inverse()).inverse();
                let angle = 2.0 * d.w.abs().min(1.0).acos();
                if self.squared_angles.len() == CAPACITY {
                    self.squared_angles.pop_front();
                }
                self.squared_angles.push_back(angle * angle);
                last.remove(0);
            }
            last.push(q);
        }
    }

    /// σ (rad per axis) of the per-frame orientation noise; `None` until enough frames.
    pub fn sigma(&self) -> Option<f32> {
        if self.squared_angles.len() < MIN_SAMPLES {
            return None;
        }
        let mut v: Vec<f32> = self.squared_angles.iter().copied().collect();
        let mid = v.len() / 2;
        let (_, median, _) = v.select_nth_unstable_by(mid, f32::total_cmp);
        Some((*median / (6.0 * CHI2_3_MEDIAN)).sqrt())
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
