//! The errors real sensors make, as noise models (`mount`, `drift`, `uwb-bias`, `imu-noise`;
//! `real` combines them with `nlos`). Each is fixed per session where the hardware's error is
//! (a strap, a crystal, a radio's antenna delay) and drawn from the seed.
//!
//! * `mount`: each sensor sits on its bone turned by a fixed rotation (a strap a few degrees
//!   off, [`MOUNT_SIGMA_RAD`]): the orientation it reports is the bone's times that rotation.
//!   Its acceleration, a world-frame free acceleration from its own fusion, is unchanged by where
//!   it sits.
//! * `drift`: each sensor's fusion loses its heading at a rate of its own, either sign
//!   ([`DRIFT_DEG_PER_MIN`]), growing without bound, and holds a small fixed tilt error. Both turn
//!   the world the sensor reports in, so its orientation and its acceleration turn with them, and
//!   the tilt lets gravity leak into the free acceleration (the heading error turns about gravity
//!   and leaks none).
//! * `uwb-bias`: each pair reads long by a fixed bias (antenna delays, a calibration off by
//!   centimetres, [`UWB_BIAS_MAX_M`]) with symmetric noise on every range, sampled at the radios'
//!   rate and held between.
//! * `imu-noise`: acceleration and orientation noise of a worn MEMS IMU, per frame.
//!
//! What each costs the poser: `docs/sensor-errors.md` (`benches/sensor-errors.sh`).

use super::GRAVITY;
use super::draws::{UWB_HOLD_FRAMES, gaussian_rotation, sample_and_hold};
use super::frame::SensorFrame;
use crate::body::sensors::{NUM_PAIRS, NUM_SENSORS};
use glam::{Quat, Vec3};
use rand::{Rng, rngs::StdRng};
use rand_distr::{Distribution, Normal};

/// σ of each component of a strap's rotation vector: a mean misalignment of 6° (the mean angle
/// of a 3-D Gaussian rotation vector is σ·√(8/π)).
pub const MOUNT_SIGMA_RAD: f32 = 0.0656;
/// The range of a sensor's heading drift, °/min (its sign drawn too).
pub const DRIFT_DEG_PER_MIN: (f32, f32) = (1.5, 4.5);
/// σ of each component of a sensor's fixed tilt error.
pub const TILT_SIGMA_RAD: f32 = 0.0175;
/// The largest fixed bias of a pair, m (drawn uniformly from 0 to it).
pub const UWB_BIAS_MAX_M: f32 = 0.10;
/// σ of the symmetric noise on every range, m.
pub const UWB_RANGE_SIGMA_M: f32 = 0.07;
/// σ of a worn IMU's acceleration noise per component, m/s², and of its orientation jitter.
pub const IMU_ACC_SIGMA: f32 = 0.3;
pub const IMU_ORI_SIGMA_RAD: f32 = 0.0087;

pub(super) fn apply_mount(frames: &mut [SensorFrame], rng: &mut StdRng) {
    let mount: [Quat; NUM_SENSORS] =
        std::array::from_fn(|_| gaussian_rotation(rng, MOUNT_SIGMA_RAD));
    for f in frames.iter_mut() {
        for s in 0..NUM_SENSORS {
            f.ori[s] = (f.ori[s] * mount[s]).normalize();
        }
    }
}

/// Each sensor's heading drift rate, rad/s, as `drift` draws it.
pub fn drift_rates(rng: &mut StdRng) -> [f32; NUM_SENSORS] {
    std::array::from_fn(|_| {
        let deg_per_min = rng.random_range(DRIFT_DEG_PER_MIN.0..DRIFT_DEG_PER_MIN.1);
        let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        sign * deg_per_min.to_radians() / 60.0
    })
}

pub(super) fn apply_drift(frames: &mut [SensorFrame], rng: &mut StdRng) {
    let rates = drift_rates(rng);
    let tilt: [Quat; NUM_SENSORS] = std::array::from_fn(|_| gaussian_rotation(rng, TILT_SIGMA_RAD));
    let g = Vec3::Y * GRAVITY;
    for f in frames.iter_mut() {
        for s in 0..NUM_SENSORS {
            // the world the sensor reports in, against the true one
            let err = Quat::from_rotation_y(rates[s] * f.time as f32) * tilt[s];
            f.ori[s] = (err * f.ori[s]).normalize();
            // what it measures (free acceleration plus gravity) turned, its gravity taken off
            f.acc[s] = err * (f.acc[s] + g) - g;
        }
    }
}

pub(super) fn apply_uwb_bias(frames: &mut [SensorFrame], rng: &mut StdRng) {
    let bias: [f32; NUM_PAIRS] = std::array::from_fn(|_| rng.random_range(0.0..UWB_BIAS_MAX_M));
    let noise = Normal::new(0.0f32, UWB_RANGE_SIGMA_M).expect("sigma");
    for f in frames.iter_mut() {
        for k in 0..NUM_PAIRS {
            if f.uwb_valid[k] {
                f.dist[k] = (f.dist[k] + bias[k] + noise.sample(rng)).max(0.0);
            }
        }
    }
    sample_and_hold(frames, UWB_HOLD_FRAMES);
}

pub(super) fn apply_imu_noise(frames: &mut [SensorFrame], rng: &mut StdRng) {
    let acc = Normal::new(0.0f32, IMU_ACC_SIGMA).expect("sigma");
    for f in frames.iter_mut() {
        for s in 0..NUM_SENSORS {
            f.acc[s] += Vec3::new(acc.sample(rng), acc.sample(rng), acc.sample(rng));
            f.ori[s] = (f.ori[s] * gaussian_rotation(rng, IMU_ORI_SIGMA_RAD)).normalize();
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::body::sensors::{NUM_PAIRS, NUM_SENSORS};
    use crate::signals::NoiseModel;
    use glam::{Quat, Vec3};

    /// `n` still frames (every range 0.5 m) with `model` applied.
    fn noisy(model: &str, n: usize, seed: u64) -> Vec<crate::signals::SensorFrame> {
        let mut frames = crate::signals::draws::still_frames(n);
        let m: NoiseModel = model.parse().unwrap();
        m.apply(&mut frames, &[], &[], seed);
        frames
    }

    #[test]
    fn a_strap_turns_each_sensor_by_a_fixed_rotation_of_about_six_degrees() {
        let mut angles = Vec::new();
        for seed in 0..200 {
            let f = noisy("mount", 2, seed);
            assert_eq!(f[0].ori, f[1].ori, "fixed over the session");
            assert_eq!(f[0].acc, [Vec3::ZERO; NUM_SENSORS], "no gravity leaks");
            angles.extend(f[0].ori.iter().map(|q| q.angle_between(Quat::IDENTITY)));
        }
        let mean = angles.iter().sum::<f32>() / angles.len() as f32;
        assert!(
            (mean.to_degrees() - 6.0).abs() < 0.4,
            "{}",
            mean.to_degrees()
        );
    }

    #[test]
    fn heading_drift_grows_without_bound_at_each_sensors_rate_and_tilt_leaks_gravity() {
        let ten_minutes = 36_000;
        let f = noisy("drift", ten_minutes + 1, 3);
        for s in 0..NUM_SENSORS {
            let heading = |q: Quat| {
                let fwd = q * Vec3::Z;
                fwd.x.atan2(fwd.z)
            };
            let (a, b, c) = (
                heading(f[0].ori[s]),
                heading(f[18_000].ori[s]),
                heading(f[ten_minutes].ori[s]),
            );
            let per_min = |x: f32, y: f32, minutes: f32| (y - x).to_degrees() / minutes;
            let (first, second) = (per_min(a, b, 5.0), per_min(b, c, 5.0));
            assert!(
                (1.4..4.6).contains(&first.abs()),
                "sensor {s}: {first} °/min"
            );
            assert!(
                (first - second).abs() < 0.1,
                "a constant rate: {first} then {second}"
            );
            // the tilt lets a little gravity into the free acceleration, the same all along
            let leak = f[0].acc[s].length();
            assert!(leak > 0.0 && leak < 0.2 * crate::signals::GRAVITY, "{leak}");
            assert!((f[ten_minutes].acc[s].length() - leak).abs() < 1e-3);
        }
    }

    #[test]
    fn each_pair_reads_long_by_its_own_bias_with_symmetric_noise_held_at_20_hz() {
        let n = 60_000;
        let f = noisy("uwb-bias", n, 5);
        let mut biases = Vec::new();
        for k in 0..NUM_PAIRS {
            let e: Vec<f32> = f.iter().step_by(3).map(|f| f.dist[k] - 0.5).collect();
            let mean = e.iter().sum::<f32>() / e.len() as f32;
            let sd = (e.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / e.len() as f32).sqrt();
            assert!((0.0..0.105).contains(&mean), "pair {k}: bias {mean}");
            assert!((sd / 0.07 - 1.0).abs() < 0.05, "pair {k}: σ {sd}");
            // as many ranges short of the bias as long of it
            let above = e.iter().filter(|x| **x > mean).count() as f32 / e.len() as f32;
            assert!((above - 0.5).abs() < 0.02, "{above}");
            biases.push(mean);
        }
        assert!(
            biases.windows(2).any(|w| (w[0] - w[1]).abs() > 0.01),
            "a bias per pair"
        );
        assert_eq!(f[3].dist, f[5].dist);
        assert_ne!(f[5].dist, f[6].dist);
    }

    #[test]
    fn real_combines_them_and_names_round_trip() {
        let m: NoiseModel = "real".parse().unwrap();
        assert_eq!(m.to_string(), "mount+drift+uwb-bias+imu-noise+nlos");
        let m: NoiseModel = "uip+mount+drift+uwb-bias".parse().unwrap();
        assert_eq!(m.to_string(), "uip+mount+drift+uwb-bias");
        let f = noisy("mount+drift+uwb-bias+imu-noise", 600, 1);
        assert!(f.iter().all(|f| f.acc.iter().all(|a| a.is_finite())));
    }
}
