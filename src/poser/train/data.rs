//! Training windows: random 200-frame windows of the corpus (or of recordings), augmented,
//! their sensors synthesized with the noise mix, as plain arrays a batch at a time.

use crate::body::Pose;
use crate::body::motion::Motion;
use crate::body::sensors::{ROOT_SENSOR, SensorSites};
use crate::body::skeleton::Skeleton;
use crate::layout::LayoutTracker;
use crate::motion_io::resample::resample;
use crate::poser::model::LoadedModel;
use crate::poser::model::config::{IMU_DIM, MOTION_DIM, PoserConfig};
use crate::poser::model::features::{self, SITES_DIM, encode_frame};
use crate::poser::model::networks::LAYOUT_DIM;
use crate::signals::noise::{NoiseKind, NoiseModel, REAL};
use crate::signals::{SensorFrame, synthesize};
use glam::{Quat, Vec3};
use rand::{Rng, rngs::StdRng};
use rand_distr::{Distribution, StandardNormal};

use super::TrainSettings;

/// Frames of context on each side of a window so accelerations use the smoothed stencil.
const ACC_MARGIN: usize = 4;

/// Share of synthesized training windows whose motion is played faster or slower, and the
/// largest factor either way (log-uniform in [1/f, f]): the validation people move at other
/// speeds than the training people.
pub(super) const TIME_WARP_SHARE: f64 = 0.5;
pub(super) const TIME_WARP_MAX: f32 = 1.25;

/// `frames` frames of `clip` from `start` played `speed` times as fast (resampled: slerp and
/// lerp), or `None` where the clip ends too soon.
fn time_warped(clip: &Motion, start: usize, frames: usize, speed: f32) -> Option<Motion> {
    // one source frame more than the span needs: where (frames − 1)·speed rounds to a whole
    // number, the resampler's own rounding of fps / speed can otherwise give a frame too few
    let source = ((frames - 1) as f32 * speed).ceil() as usize + 2;
    (start + source <= clip.len()).then(|| {
        let mut m = resample(&clip.slice(start..start + source), clip.fps / speed);
        m.fps = clip.fps;
        m.slice(0..frames)
    })
}

/// One batch, time-major, as plain arrays.
#[derive(Clone)]
pub struct Batch {
    pub b: usize,
    pub x0: Vec<f32>,
    pub history: Vec<f32>,
    pub x_imu: Vec<f32>,
    pub layout: Vec<f32>,
    /// The six sensors' true positions relative to the pelvis sensor, in the root's frame
    /// (point-major): what the Rotation Estimator's oriented layout should be.
    pub sites: Vec<f32>,
    pub steps: Vec<u32>,
    pub noise: Vec<f32>,
}

/// Draws training windows from clips.
pub struct WindowSource {
    clips: Vec<Motion>,
    /// Measured sensor frames per clip (fine-tuning on real recordings); `None`: synthesized.
    measured: Vec<Option<Vec<SensorFrame>>>,
    /// Cumulative sampling weight of each clip's window starts.
    cumulative: Vec<f64>,
    skel: Skeleton,
    sites: SensorSites,
    /// The model's sizes and inputs' settings (window, history, UWB, the body fit).
    config: PoserConfig,
    clean_fraction: f64,
    real_sensor_fraction: f64,
    uwb_outage_fraction: f64,
    missing_sensor_fraction: f64,
}

/// The length of session that drift in a training window is drawn from, s: a window is a few
/// seconds, so without an offset its heading errors would be those of a session's first
/// seconds, never the tens of degrees that minutes of drift turn a sensor by.
const DRIFT_SESSION_S: f64 = 600.0;

/// Square-root balancing of datasets: each dataset's share of the windows is proportional to the
/// square root of its size, so a large homogeneous dataset (Bandai-Namco's 3.6 h of walks and waves)
/// does not drown a small varied one (CMU's 22 min of bends, dances, jumps and fights).
pub fn dataset_weights(groups: &[String], frames: &[usize]) -> Vec<f64> {
    let mut total: std::collections::HashMap<&str, usize> = std::collections::HashMap::new();
    for (g, f) in groups.iter().zip(frames) {
        *total.entry(g.as_str()).or_default() += f;
    }
    groups
        .iter()
        .map(|g| 1.0 / (total[g.as_str()] as f64).sqrt())
        .collect()
}

impl WindowSource {
    /// `weights`: relative sampling weight of each window start, per clip (`None`: uniform).
    pub fn new(
        clips: &[Motion],
        weights: Option<&[f64]>,
        model: &LoadedModel,
        settings: &TrainSettings,
    ) -> Result<Self, super::TrainError> {
        Self::build(clips, vec![None; clips.len()], weights, model, settings)
    }

    /// Windows of recordings with measured sensors (real IMU and UWB) and their ground truth,
    /// for fine-tuning: the condition is what the sensors measured, with the paper's real-data
    /// noise on top; the motion is only rotated about the vertical (mirroring would swap
    /// sensors the hardware did not swap).
    pub fn from_recordings(
        recordings: &[(Motion, Vec<SensorFrame>)],
        model: &LoadedModel,
        settings: &TrainSettings,
    ) -> Result<Self, super::TrainError> {
        let n = |m: &Motion, f: &[SensorFrame]| m.len().min(f.len());
        let clips: Vec<Motion> = recordings
            .iter()
            .map(|(m, f)| m.slice(0..n(m, f)))
            .collect();
        let measured = recordings
            .iter()
            .map(|(m, f)| Some(f[..n(m, f)].to_vec()))
            .collect();
        Self::build(&clips, measured, None, model, settings)
    }

    fn build(
        clips: &[Motion],
        measured: Vec<Option<Vec<SensorFrame>>>,
        weights: Option<&[f64]>,
        model: &LoadedModel,
        settings: &TrainSettings,
    ) -> Result<Self, super::TrainError> {
        let cfg = &model.info.config;
        let need = cfg.history + cfg.window + 2 * ACC_MARGIN;
        let keep: Vec<usize> = (0..clips.len())
            .filter(|&i| clips[i].len() >= need)
            .collect();
        if keep.is_empty() {
            return Err(super::TrainError::ClipsTooShort { need });
        }
        let mut cumulative = Vec::with_capacity(keep.len());
        let mut total = 0.0;
        for &i in &keep {
            total += (clips[i].len() - need + 1) as f64 * weights.map_or(1.0, |w| w[i]);
            cumulative.push(total);
        }
        let clips: Vec<Motion> = keep.iter().map(|&i| clips[i].clone()).collect();
        let measured = keep.iter().map(|&i| measured[i].clone()).collect();
        let skel = Skeleton::smpl_male().clone();
        let sites = SensorSites::from_offsets(&skel);
        Ok(WindowSource {
            clips,
            measured,
            cumulative,
            skel,
            sites,
            config: cfg.clone(),
            clean_fraction: settings.clean_fraction,
            real_sensor_fraction: settings.real_sensor_fraction,
            uwb_outage_fraction: settings.uwb_outage_fraction,
            missing_sensor_fraction: settings.missing_sensor_fraction,
        })
    }

    pub fn frames(&self) -> usize {
        self.clips.iter().map(|c| c.len()).sum()
    }

    pub fn clips(&self) -> usize {
        self.clips.len()
    }

    fn pick(&self, rng: &mut StdRng) -> (usize, usize) {
        let k = rng.random_range(0.0..*self.cumulative.last().unwrap());
        let c = self
            .cumulative
            .partition_point(|&e| e <= k)
            .min(self.clips.len() - 1);
        let need = self.config.history + self.config.window + 2 * ACC_MARGIN;
        (c, rng.random_range(0..=self.clips[c].len() - need))
    }

    /// Builds a batch of `b` windows; `augment = false` gives clean, unaugmented windows (for
    /// validation).
    pub fn batch(&self, b: usize, rng: &mut StdRng, augment: bool) -> Batch {
        let (h, w) = (self.config.history, self.config.window);
        let mut batch = Batch {
            b,
            x0: vec![0.0; w * b * MOTION_DIM],
            history: vec![0.0; h * b * MOTION_DIM],
            x_imu: vec![0.0; w * b * IMU_DIM],
            layout: vec![0.0; w * b * LAYOUT_DIM],
            sites: vec![0.0; w * b * SITES_DIM],
            steps: Vec::with_capacity(b),
            noise: (0..w * b * MOTION_DIM)
                .map(|_| StandardNormal.sample(rng))
                .collect(),
        };
        for item in 0..b {
            let (c, start) = self.pick(rng);
            self.fill_item(&mut batch, item, c, start, rng, augment);
            batch
                .steps
                .push(rng.random_range(0..self.config.diffusion_steps) as u32);
        }
        batch
    }

    /// The noise of one synthesized training window: clean, `uip` (with `nlos` and `dropout`
    /// each with p = ½) or real sensors' errors (each of `real`'s kinds with p = ¾), and now
    /// and then without one sensor other than the pelvis.
    fn synthesized_noise(&self, rng: &mut StdRng) -> NoiseModel {
        let mut noise = if rng.random_bool(self.clean_fraction) {
            NoiseModel::clean()
        } else if rng.random_bool(self.real_sensor_fraction) {
            let kinds = REAL.into_iter().filter(|_| rng.random_bool(0.75));
            NoiseModel {
                kinds: kinds.collect(),
            }
        } else {
            let mut kinds = vec![NoiseKind::Uip];
            if rng.random_bool(0.5) {
                kinds.push(NoiseKind::Nlos);
            }
            if rng.random_bool(0.5) {
                kinds.push(NoiseKind::Dropout);
            }
            NoiseModel { kinds }
        };
        if rng.random_bool(self.missing_sensor_fraction) {
            let s = rng.random_range(0..ROOT_SENSOR) as u8;
            noise.kinds.push(NoiseKind::Without(s));
        }
        noise
    }

    /// A synthesized window's sensor noise ([`Self::synthesized_noise`]).
    fn add_synthesized_noise(&self, frames: &mut [SensorFrame], poses: &[Pose], rng: &mut StdRng) {
        let noise = self.synthesized_noise(rng);
        if noise.is_clean() {
            return;
        }
        let sites: Vec<_> = poses.iter().map(|p| self.sites.positions(p)).collect();
        // drift as it stands at a random time of a session: the window's clock moved on
        let session = if noise.kinds.contains(&NoiseKind::Drift) {
            rng.random_range(0.0..DRIFT_SESSION_S)
        } else {
            0.0
        };
        frames.iter_mut().for_each(|f| f.time += session);
        noise.apply(frames, poses, &sites, rng.random());
        frames.iter_mut().for_each(|f| f.time -= session);
    }

    fn fill_item(
        &self,
        batch: &mut Batch,
        item: usize,
        clip: usize,
        start: usize,
        rng: &mut StdRng,
        augment: bool,
    ) {
        let (h, w, b) = (self.config.history, self.config.window, batch.b);
        let total = h + w;
        let span = start..start + total + 2 * ACC_MARGIN;
        let mut measured = self.measured[clip]
            .as_ref()
            .map(|f| f[span.clone()].to_vec());
        let warped = (augment && measured.is_none() && rng.random_bool(TIME_WARP_SHARE))
            .then(|| {
                let speed = (rng.random_range(-1.0..1.0f32) * TIME_WARP_MAX.ln()).exp();
                time_warped(&self.clips[clip], start, span.len(), speed)
            })
            .flatten();
        let mut m = warped.unwrap_or_else(|| self.clips[clip].slice(span));
        if augment {
            if measured.is_none() && rng.random_bool(0.5) {
                m = m.mirrored();
            }
            let yaw = Quat::from_rotation_y(rng.random_range(0.0..std::f32::consts::TAU));
            m = m.rotated(yaw);
            for f in measured.iter_mut().flatten() {
                for s in 0..f.ori.len() {
                    f.ori[s] = yaw * f.ori[s];
                    f.acc[s] = yaw * f.acc[s];
                }
            }
        }
        let poses = m.poses(&self.skel);
        let real = measured.is_some();
        let mut frames = measured.unwrap_or_else(|| synthesize(&m, &self.skel, &self.sites));
        if augment && real {
            // the paper's configuration for real data: noise on top of what was measured
            let sites: Vec<_> = poses.iter().map(|p| self.sites.positions(p)).collect();
            NoiseModel {
                kinds: vec![NoiseKind::Uip],
            }
            .apply(&mut frames, &poses, &sites, rng.random());
        } else if augment {
            self.add_synthesized_noise(&mut frames, &poses, rng);
            // the reference adds U(−0.1, 0.1) m/s² to every synthesized acceleration
            for f in frames.iter_mut() {
                for a in f.acc.iter_mut() {
                    *a += Vec3::new(
                        rng.random_range(-0.1..0.1),
                        rng.random_range(-0.1..0.1),
                        rng.random_range(-0.1..0.1),
                    );
                }
            }
            if rng.random_bool(self.uwb_outage_fraction) {
                for f in frames.iter_mut() {
                    f.uwb_valid = [false; crate::body::sensors::NUM_PAIRS];
                    f.dist = [0.0; crate::body::sensors::NUM_PAIRS];
                }
            }
        }
        let frames = &frames[ACC_MARGIN..ACC_MARGIN + total];
        let poses = &poses[ACC_MARGIN..ACC_MARGIN + total];
        let contacts = features::contact_labels(poses);
        let mut tracker = LayoutTracker::default();
        for (n, f) in frames.iter().enumerate() {
            let pair = if self.config.ablation.uses_uwb() {
                tracker.push(&f.dist, &f.uwb_valid, None).layouts
            } else {
                None
            };
            if n < h {
                continue;
            }
            let t = n - h;
            let (xi, la) = features::frame_inputs(f, pair.as_ref(), &self.config);
            batch.x_imu[(t * b + item) * IMU_DIM..][..IMU_DIM].copy_from_slice(&xi);
            batch.layout[(t * b + item) * LAYOUT_DIM..][..LAYOUT_DIM].copy_from_slice(&la);
            let sites = features::root_frame_sites(&self.sites.positions(&poses[n]), &poses[n]);
            batch.sites[(t * b + item) * SITES_DIM..][..SITES_DIM].copy_from_slice(&sites);
        }
        let autoregressive = rng.random_bool(0.5);
        let m = m.slice(ACC_MARGIN..ACC_MARGIN + total);
        let anchor = if autoregressive {
            m.root[h - 1]
        } else {
            m.root[h]
        };
        for n in 0..total {
            let row = encode_frame(
                &m.local_rot[n],
                m.root[n],
                anchor,
                contacts[n],
                self.config.joint_rotations,
            );
            if n < h {
                if autoregressive {
                    batch.history[(n * b + item) * MOTION_DIM..][..MOTION_DIM]
                        .copy_from_slice(&row);
                }
            } else {
                batch.x0[((n - h) * b + item) * MOTION_DIM..][..MOTION_DIM].copy_from_slice(&row);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::skeleton::NUM_JOINTS;

    #[test]
    fn a_time_warped_window_moves_at_the_new_speed_and_keeps_its_length() {
        // the root walks 1 cm a frame
        let n = 100;
        let root = (0..n)
            .map(|i| Vec3::new(0.01 * i as f32, 0.9, 0.0))
            .collect();
        let clip = Motion::new(60.0, vec![[Quat::IDENTITY; NUM_JOINTS]; n], root);
        let fast = time_warped(&clip, 10, 40, 1.25).expect("fits");
        assert_eq!((fast.len(), fast.fps), (40, 60.0));
        for (k, r) in fast.root.iter().enumerate() {
            assert!(
                (r.x - 0.01 * (10.0 + 1.25 * k as f32)).abs() < 1e-5,
                "frame {k}: {r}"
            );
        }
        let slow = time_warped(&clip, 0, 40, 0.8).expect("fits");
        assert!((slow.root[39].x - 0.01 * 0.8 * 39.0).abs() < 1e-5);
        // 40 frames at 1.25× need 50 source frames (and one spare): from frame 60 they are not
        // there
        assert!(time_warped(&clip, 60, 40, 1.25).is_none());
        assert!(time_warped(&clip, 49, 40, 1.25).is_some());
    }

    #[test]
    fn a_time_warped_window_has_its_length_at_every_speed() {
        let n = 400;
        let clip = Motion::new(
            60.0,
            vec![[Quat::IDENTITY; NUM_JOINTS]; n],
            vec![Vec3::ZERO; n],
        );
        let mut rng = <StdRng as rand::SeedableRng>::seed_from_u64(5);
        for _ in 0..20_000 {
            let speed = (rng.random_range(-1.0..1.0f32) * TIME_WARP_MAX.ln()).exp();
            if let Some(m) = time_warped(&clip, 0, 208, speed) {
                assert_eq!(m.len(), 208, "speed {speed}");
            }
        }
    }

    #[test]
    fn a_missing_sensor_leaves_its_imu_and_its_pairs_out_of_the_condition() {
        use crate::body::sensors::{NUM_SENSORS, PAIRS};
        use crate::poser::model::features::{ORIENTATION_OFFSET, UWB_OFFSET};
        let cfg = crate::poser::model::config::PoserConfig::tiny();
        let model = LoadedModel::init("t", cfg.clone(), Default::default()).unwrap();
        let n = cfg.history + cfg.window + 2 * ACC_MARGIN + 5;
        let rots = (0..n)
            .map(|i| std::array::from_fn(|j| Quat::from_rotation_x(0.01 * (i + j) as f32)))
            .collect();
        let clip = Motion::new(60.0, rots, vec![Vec3::new(0.0, 0.9, 0.0); n]);
        let settings = TrainSettings {
            missing_sensor_fraction: 1.0,
            uwb_outage_fraction: 0.0,
            ..TrainSettings::default()
        };
        let src = WindowSource::new(&[clip], None, &model, &settings).unwrap();
        let mut rng = <StdRng as rand::SeedableRng>::seed_from_u64(3);
        let batch = src.batch(8, &mut rng, true);
        for item in 0..8 {
            // frame 0 of the window: which sensors have an orientation (never all zeros)
            let x = &batch.x_imu[item * IMU_DIM..(item + 1) * IMU_DIM];
            let worn: Vec<bool> = (0..NUM_SENSORS)
                .map(|s| {
                    x[ORIENTATION_OFFSET + 9 * s..][..9]
                        .iter()
                        .any(|v| *v != 0.0)
                })
                .collect();
            let missing: Vec<usize> = (0..NUM_SENSORS).filter(|&s| !worn[s]).collect();
            assert_eq!(missing.len(), 1, "item {item}: {worn:?}");
            assert_ne!(missing[0], ROOT_SENSOR);
            for &(i, j) in PAIRS
                .iter()
                .filter(|p| p.0 == missing[0] || p.1 == missing[0])
            {
                assert_eq!(x[UWB_OFFSET + 6 * i + j], 0.0, "item {item}: pair {i}-{j}");
            }
        }
    }
}
