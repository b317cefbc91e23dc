//! What the noise models draw on: Gaussian rotations, the UWB radios' sample-and-hold at their
//! rate, and (for their tests) still frames to add noise to.

use super::frame::SensorFrame;
use glam::{Quat, Vec3};
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};

/// UWB of the UIP setup runs at 20 Hz: one new sample every third 60 Hz frame.
pub(super) const UWB_HOLD_FRAMES: usize = 3;

/// A rotation whose rotation vector is Gaussian, σ per component.
pub(super) fn gaussian_rotation(rng: &mut StdRng, sigma: f32) -> Quat {
    let n = Normal::new(0.0f32, sigma).expect("positive sigma");
    Quat::from_scaled_axis(Vec3::new(n.sample(rng), n.sample(rng), n.sample(rng)))
}

/// Frame i takes the UWB sample of frame `hold·⌊i/hold⌋`.
pub(super) fn sample_and_hold(frames: &mut [SensorFrame], hold: usize) {
    for i in 0..frames.len() {
        let src = hold * (i / hold);
        if src != i {
            frames[i].dist = frames[src].dist;
            frames[i].uwb_valid = frames[src].uwb_valid;
        }
    }
}

/// `n` frames at 60 Hz, every sample valid: identity orientations, no acceleration, every
/// range 0.5 m.
#[cfg(test)]
pub(super) fn still_frames(n: usize) -> Vec<SensorFrame> {
    use crate::body::sensors::{NUM_PAIRS, NUM_SENSORS};
    (0..n)
        .map(|i| {
            let mut f = SensorFrame::empty(i as f64 / 60.0);
            f.imu_valid = [true; NUM_SENSORS];
            f.uwb_valid = [true; NUM_PAIRS];
            f.dist = [0.5; NUM_PAIRS];
            f
        })
        .collect()
}
