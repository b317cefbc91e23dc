//! Noise models for synthesized sensor data, selectable by name and combinable with `+`
//! (`uip+dropout`). Every model is seeded and deterministic.
//!
//! * `clean`: nothing added.
//! * `uip`: the reference's noisy training configuration, applied to global signals:
//!   acceleration N(0, (0.6 g)²) per component; orientation right-multiplied by a per-sensor bias
//!   (rotation vector σ = 0.05453 rad, constant over the clip) and a per-frame noise (σ = 0.15 rad);
//!   UWB distances plus positive-only noise `max(0, √2·n)`, n ~ N(0, (1.5·L_ij)²) with the UIP-DB
//!   per-pair table L; then UWB sample-and-hold at 20 Hz (frame i takes frame 3⌊i/3⌋).
//! * `nlos`: a pair whose line of sight crosses the torso gets a positive bias equal to the path
//!   length through the torso plus |N(0, 5 cm)|, as body shadowing lengthens UWB ranges.
//! * `dropout`: each pair drops out in bursts (Gilbert–Elliott: 1 % chance per frame to fail,
//!   10 % to recover, ≈ 9 % of frames lost, mean burst 10 frames); dropped pairs are marked
//!   invalid with distance 0, never NaN.
//! * `no-<site>` (`no-lw`, …, `no-head`): that sensor is absent, as in a partial set: its IMU
//!   sample invalid (identity, zero) and its five pairs invalid. `no-uwb`: no ranging at all.
//! * `mount`, `drift`, `uwb-bias`, `imu-noise`: the errors real sensors make (strap
//!   misalignment, heading drift, per-pair ranging bias, MEMS noise; [`super::real_noise`]).
//!   `real` is all four with `nlos`.

use super::GRAVITY;
use super::draws::gaussian_rotation;
use super::draws::{UWB_HOLD_FRAMES, sample_and_hold};
use super::frame::SensorFrame;
use crate::body::fk::Pose;
use crate::body::sensors::{NUM_PAIRS, NUM_SENSORS, PAIRS, ROOT_SENSOR, SENSOR_NAMES};
use crate::body::skeleton::joint;
use glam::{Quat, Vec3};
use rand::{Rng, SeedableRng, rngs::StdRng};
use rand_distr::{Distribution, Normal};

/// UIP-DB per-pair UWB noise scale L (metres), in pair order.
pub const UIP_UWB_SIGMA: [f32; NUM_PAIRS] = [
    0.09, 0.075, 0.075, 0.05, 0.06, 0.075, 0.075, 0.05, 0.06, 0.06, 0.085, 0.03, 0.085, 0.03, 0.04,
];
pub const UIP_UWB_SCALE: f32 = 1.5;
/// The expected σ of each pair's distance noise (m): the UIP-DB table at the `uip` model's scale.
/// The noise-aware guidance weighs each pair by it.
pub const UWB_PAIR_SIGMA: [f32; NUM_PAIRS] = {
    let mut s = UIP_UWB_SIGMA;
    let mut k = 0;
    while k < NUM_PAIRS {
        s[k] *= UIP_UWB_SCALE;
        k += 1;
    }
    s
};
pub const UIP_ACC_SIGMA_G: f32 = 0.6;
pub const UIP_ORI_SIGMA_RAD: f32 = 0.15;
pub const UIP_ORI_BIAS_SIGMA_RAD: f32 = 0.05453;

const NLOS_TORSO_RADIUS: f32 = 0.13;
pub const NLOS_EXTRA_SIGMA: f32 = 0.05;
const DROPOUT_FAIL: f64 = 0.01;
const DROPOUT_RECOVER: f64 = 0.10;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum NoiseKind {
    Uip,
    Nlos,
    Dropout,
    /// The sensor of this site is not worn.
    Without(u8),
    NoUwb,
    Mount,
    Drift,
    UwbBias,
    ImuNoise,
}

/// What `real` stands for: every error of real sensors, with body shadowing of the ranges.
pub const REAL: [NoiseKind; 5] = [
    NoiseKind::Mount,
    NoiseKind::Drift,
    NoiseKind::UwbBias,
    NoiseKind::ImuNoise,
    NoiseKind::Nlos,
];

/// A combination of noise kinds; empty = clean.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct NoiseModel {
    pub kinds: Vec<NoiseKind>,
}

/// A noise model's name that names none.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "unknown noise model '{0}' (expected clean, uip, nlos, dropout, mount, drift, uwb-bias, imu-noise, real, no-lw, no-rw, no-lk, no-rk, no-head, no-uwb, or a '+' combination)"
)]
pub struct UnknownNoise(pub String);

impl std::str::FromStr for NoiseModel {
    type Err = UnknownNoise;
    fn from_str(s: &str) -> Result<Self, UnknownNoise> {
        let mut kinds = Vec::new();
        for part in s.split('+').map(str::trim) {
            match part {
                "clean" => {}
                "uip" => kinds.push(NoiseKind::Uip),
                "nlos" => kinds.push(NoiseKind::Nlos),
                "dropout" => kinds.push(NoiseKind::Dropout),
                "no-uwb" => kinds.push(NoiseKind::NoUwb),
                "mount" => kinds.push(NoiseKind::Mount),
                "drift" => kinds.push(NoiseKind::Drift),
                "uwb-bias" => kinds.push(NoiseKind::UwbBias),
                "imu-noise" => kinds.push(NoiseKind::ImuNoise),
                "real" => kinds.extend(REAL),
                other => match other
                    .strip_prefix("no-")
                    .and_then(|site| SENSOR_NAMES.iter().position(|n| *n == site))
                {
                    Some(s) if s != ROOT_SENSOR => kinds.push(NoiseKind::Without(s as u8)),
                    _ => return Err(UnknownNoise(other.to_owned())),
                },
            }
        }
        // each kind once, in the order first named
        let mut once = Vec::new();
        for k in kinds {
            if !once.contains(&k) {
                once.push(k);
            }
        }
        Ok(NoiseModel { kinds: once })
    }
}

impl std::fmt::Display for NoiseModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.kinds.is_empty() {
            return write!(f, "clean");
        }
        let names: Vec<String> = self
            .kinds
            .iter()
            .map(|k| match k {
                NoiseKind::Uip => "uip".into(),
                NoiseKind::Nlos => "nlos".into(),
                NoiseKind::Dropout => "dropout".into(),
                NoiseKind::Without(s) => format!("no-{}", SENSOR_NAMES[*s as usize]),
                NoiseKind::NoUwb => "no-uwb".into(),
                NoiseKind::Mount => "mount".into(),
                NoiseKind::Drift => "drift".into(),
                NoiseKind::UwbBias => "uwb-bias".into(),
                NoiseKind::ImuNoise => "imu-noise".into(),
            })
            .collect();
        write!(f, "{}", names.join("+"))
    }
}

impl NoiseModel {
    pub fn clean() -> Self {
        NoiseModel::default()
    }

    pub fn is_clean(&self) -> bool {
        self.kinds.is_empty()
    }

    /// Applies the model to frames synthesized from `poses` (needed for body occlusion).
    pub fn apply(
        &self,
        frames: &mut [SensorFrame],
        poses: &[Pose],
        sites: &[[Vec3; NUM_SENSORS]],
        seed: u64,
    ) {
        for (i, kind) in self.kinds.iter().enumerate() {
            let mut rng =
                StdRng::seed_from_u64(seed ^ (0x9E37_79B9_7F4A_7C15u64.wrapping_mul(i as u64 + 1)));
            match kind {
                NoiseKind::Uip => apply_uip(frames, &mut rng),
                NoiseKind::Nlos => apply_nlos(frames, poses, sites, &mut rng),
                NoiseKind::Dropout => apply_dropout(frames, &mut rng),
                NoiseKind::Without(s) => remove_sensor(frames, *s as usize),
                NoiseKind::NoUwb => frames.iter_mut().for_each(|f| {
                    f.uwb_valid = [false; NUM_PAIRS];
                    f.dist = [0.0; NUM_PAIRS];
                }),
                NoiseKind::Mount => super::real_noise::apply_mount(frames, &mut rng),
                NoiseKind::Drift => super::real_noise::apply_drift(frames, &mut rng),
                NoiseKind::UwbBias => super::real_noise::apply_uwb_bias(frames, &mut rng),
                NoiseKind::ImuNoise => super::real_noise::apply_imu_noise(frames, &mut rng),
            }
        }
    }
}

/// Positive-only UWB noise of the reference: `max(0, √2·n)`, n ~ N(0, σ²).
pub fn positive_uwb_noise(rng: &mut impl Rng, sigma: f32) -> f32 {
    let n: f32 = Normal::new(0.0f32, sigma)
        .expect("positive sigma")
        .sample(rng);
    (std::f32::consts::SQRT_2 * n).max(0.0)
}

fn apply_uip(frames: &mut [SensorFrame], rng: &mut StdRng) {
    let acc = Normal::new(0.0f32, UIP_ACC_SIGMA_G * GRAVITY).expect("sigma");
    let bias: [Quat; NUM_SENSORS] =
        std::array::from_fn(|_| gaussian_rotation(rng, UIP_ORI_BIAS_SIGMA_RAD));
    for f in frames.iter_mut() {
        for s in 0..NUM_SENSORS {
            f.acc[s] += Vec3::new(acc.sample(rng), acc.sample(rng), acc.sample(rng));
            f.ori[s] = (f.ori[s] * bias[s] * gaussian_rotation(rng, UIP_ORI_SIGMA_RAD)).normalize();
        }
        for k in 0..NUM_PAIRS {
            if f.uwb_valid[k] {
                f.dist[k] += positive_uwb_noise(rng, UIP_UWB_SCALE * UIP_UWB_SIGMA[k]);
            }
        }
    }
    sample_and_hold(frames, UWB_HOLD_FRAMES);
}

/// Length of the segment a–b inside the torso capsule (pelvis to neck).
pub fn torso_crossing(pose: &Pose, a: Vec3, b: Vec3) -> f32 {
    let (p0, p1) = (pose.joints[joint::PELVIS], pose.joints[joint::NECK]);
    const STEPS: usize = 24;
    let inside = (0..STEPS)
        .filter(|&k| {
            let p = a.lerp(b, (k as f32 + 0.5) / STEPS as f32);
            let axis = p1 - p0;
            let t = ((p - p0).dot(axis) / axis.length_squared()).clamp(0.0, 1.0);
            p.distance(p0 + t * axis) < NLOS_TORSO_RADIUS
        })
        .count();
    inside as f32 / STEPS as f32 * a.distance(b)
}

fn apply_nlos(
    frames: &mut [SensorFrame],
    poses: &[Pose],
    sites: &[[Vec3; NUM_SENSORS]],
    rng: &mut StdRng,
) {
    let extra = Normal::new(0.0f32, NLOS_EXTRA_SIGMA).expect("sigma");
    for ((f, pose), p) in frames.iter_mut().zip(poses).zip(sites) {
        for (k, &(i, j)) in PAIRS.iter().enumerate() {
            let through = torso_crossing(pose, p[i], p[j]);
            // the torso-mounted sensors (head, pelvis) sit on the capsule's surface: only a real
            // crossing counts
            if f.uwb_valid[k] && through > 0.05 {
                f.dist[k] += through + extra.sample(rng).abs();
            }
        }
    }
}

/// The sensor at `s` absent: its IMU sample and its pairs invalid.
fn remove_sensor(frames: &mut [SensorFrame], s: usize) {
    for f in frames.iter_mut() {
        f.imu_valid[s] = false;
        f.ori[s] = Quat::IDENTITY;
        f.acc[s] = Vec3::ZERO;
        for (k, &(i, j)) in PAIRS.iter().enumerate() {
            if i == s || j == s {
                f.uwb_valid[k] = false;
                f.dist[k] = 0.0;
            }
        }
    }
}

fn apply_dropout(frames: &mut [SensorFrame], rng: &mut StdRng) {
    let mut lost = [false; NUM_PAIRS];
    for f in frames.iter_mut() {
        for k in 0..NUM_PAIRS {
            lost[k] = if lost[k] {
                !rng.random_bool(DROPOUT_RECOVER)
            } else {
                rng.random_bool(DROPOUT_FAIL)
            };
            if lost[k] {
                f.uwb_valid[k] = false;
                f.dist[k] = 0.0;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::signals::draws::still_frames as flat;

    #[test]
    fn a_removed_sensor_is_invalid_with_its_pairs() {
        let mut frames = flat(3);
        let m: NoiseModel = "no-head".parse().unwrap();
        m.apply(&mut frames, &[], &[], 0);
        for f in &frames {
            assert!(!f.imu_valid[4] && f.imu_valid[..4].iter().all(|v| *v));
            assert_eq!(f.valid_pairs(), 10);
            assert!(
                PAIRS
                    .iter()
                    .zip(f.uwb_valid)
                    .all(|(&(i, j), v)| v != (i == 4 || j == 4))
            );
        }
    }

    #[test]
    fn names_parse_and_print() {
        let m: NoiseModel = "uip+dropout".parse().unwrap();
        assert_eq!(m.kinds, [NoiseKind::Uip, NoiseKind::Dropout]);
        assert_eq!(m.to_string(), "uip+dropout");
        assert!("clean".parse::<NoiseModel>().unwrap().is_clean());
        let m: NoiseModel = "no-lw+no-uwb".parse().unwrap();
        assert_eq!(m.kinds, [NoiseKind::Without(0), NoiseKind::NoUwb]);
        assert_eq!(m.to_string(), "no-lw+no-uwb");
        assert!(
            "no-root".parse::<NoiseModel>().is_err(),
            "the poser needs the pelvis"
        );
        assert!(
            "fog"
                .parse::<NoiseModel>()
                .unwrap_err()
                .to_string()
                .contains("unknown noise model 'fog'")
        );
    }

    #[test]
    fn uip_statistics_match_the_specification() {
        let n = 30_000;
        let mut frames = flat(n);
        NoiseModel {
            kinds: vec![NoiseKind::Uip],
        }
        .apply(&mut frames, &[], &[], 7);
        // acceleration: zero mean, σ = 0.6 g
        let xs: Vec<f32> = frames.iter().map(|f| f.acc[0].x).collect();
        let mean = xs.iter().sum::<f32>() / n as f32;
        let sd = (xs.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / n as f32).sqrt();
        assert!(mean.abs() < 0.1, "{mean}");
        assert!((sd / (0.6 * GRAVITY) - 1.0).abs() < 0.03, "{sd}");
        // UWB: half of the draws clip to 0; E[max(0, √2 n)] = σ·√2/√(2π) = σ/√π
        let k = 0;
        let sigma = 1.5 * UIP_UWB_SIGMA[k];
        let held: Vec<f32> = frames.iter().step_by(3).map(|f| f.dist[k] - 0.5).collect();
        assert!(held.iter().all(|d| *d >= 0.0));
        let zero_frac = held.iter().filter(|d| **d == 0.0).count() as f32 / held.len() as f32;
        assert!((zero_frac - 0.5).abs() < 0.03, "{zero_frac}");
        let mean = held.iter().sum::<f32>() / held.len() as f32;
        assert!(
            (mean / (sigma / std::f32::consts::PI.sqrt()) - 1.0).abs() < 0.05,
            "{mean}"
        );
        // sample-and-hold
        assert_eq!(frames[3].dist, frames[5].dist);
        assert_ne!(frames[5].dist, frames[6].dist);
        // orientation noise: mean angle of a 3-D Gaussian rotation vector is σ·√(8/π) ≈ 1.596σ,
        // here widened a little by the constant bias
        let ang: f32 = frames
            .iter()
            .map(|f| 2.0 * f.ori[1].w.abs().min(1.0).acos())
            .sum::<f32>()
            / n as f32;
        assert!((0.22..0.30).contains(&ang), "{ang}");
    }

    #[test]
    fn dropout_marks_bursts_invalid_and_never_nan() {
        let n = 50_000;
        let mut frames = flat(n);
        NoiseModel {
            kinds: vec![NoiseKind::Dropout],
        }
        .apply(&mut frames, &[], &[], 3);
        let lost = frames.iter().filter(|f| !f.uwb_valid[4]).count() as f32 / n as f32;
        assert!((lost - 0.0909).abs() < 0.02, "{lost}");
        assert!(frames.iter().all(|f| f.dist.iter().all(|d| d.is_finite())));
        assert!(
            frames
                .iter()
                .filter(|f| !f.uwb_valid[4])
                .all(|f| f.dist[4] == 0.0)
        );
        let mut again = flat(n);
        NoiseModel {
            kinds: vec![NoiseKind::Dropout],
        }
        .apply(&mut again, &[], &[], 3);
        assert_eq!(frames, again, "seeded");
    }

    #[test]
    fn a_segment_through_the_torso_is_occluded() {
        let skel = crate::body::Skeleton::smpl_male();
        let pose =
            crate::body::forward_kinematics(skel, &[Quat::IDENTITY; 24], Vec3::new(0.0, 1.0, 0.0));
        let mid = pose.joints[joint::SPINE2];
        let through = torso_crossing(&pose, mid - Vec3::Z * 0.5, mid + Vec3::Z * 0.5);
        assert!((through - 0.26).abs() < 0.05, "{through}");
        let beside = torso_crossing(
            &pose,
            mid + Vec3::X * 0.4 - Vec3::Z * 0.5,
            mid + Vec3::X * 0.4 + Vec3::Z * 0.5,
        );
        assert_eq!(beside, 0.0);
    }
}
