//! Turning a stream of sensor frames into motion: the offline driver (170-frame windows after 30
//! frames of history, translation carried across windows, Gaussian smoothing at the end). The
//! online driver (`super::online`) runs the same windows causally, one frame at a time.
//!
//! Unlike the reference code, which zeroes the embedded history (so windows see only an "has
//! history" flag), the previous window's last 30 frames really condition the next window: their
//! rotations as predicted, their translation shifted so the last history frame sits at x = z = 0.
//! The model was trained that way (see `train`), so continuity across windows comes from the
//! network and not only from stitching.

use super::contact_root::ContactRoot;
use super::heading_drift::HeadingDrift;
use crate::body::motion::{FramePose, MODEL_FPS, Motion};
use crate::body::sensors::{NUM_PAIRS, NUM_SENSORS, SensorSites};
use crate::body::skeleton::{NUM_JOINTS, Skeleton};
use crate::layout::{LayoutPair, LayoutTracker};
use crate::poser::model::LoadedModel;
use crate::poser::model::config::{IMU_DIM, MOTION_DIM, PoserConfig};
use crate::poser::model::features::{self, CONTACT, TRANSLATION, decode_frame};
use crate::poser::model::networks::{BETA_DIM, LAYOUT_DIM, PoserNet, WindowPrefix};
use crate::poser::sampling::guidance::{Guidance, WHOLE_TRUST};
use crate::poser::sampling::range_trust::{RESAMPLE_BELOW, window_trust};
use crate::poser::sampling::sampler::{Guide, X0Model, sample};
use crate::poser::sampling::smoothing::{SMOOTHING_SIGMA, gaussian_weights, reflect};
use crate::settings::SampleSettings;
use crate::signals::SensorFrame;
use crate::signals::estimate::OrientationNoise;
use candle_core::{DType, Device, Result, Tensor};
use glam::{Quat, Vec3};
use std::sync::atomic::{AtomicBool, Ordering};

pub struct Poser {
    pub model: LoadedModel,
    pub skeleton: Skeleton,
    pub sites: SensorSites,
}

/// Optional progress report (frames done, frames total) and cancellation.
#[derive(Default, Clone, Copy)]
pub struct Hooks<'a> {
    pub progress: Option<&'a (dyn Fn(usize, usize) + Sync)>,
    pub cancel: Option<&'a AtomicBool>,
}

/// The offline driver's result.
#[derive(Clone, Debug)]
pub struct PosedSequence {
    pub motion: Motion,
    pub contacts: Vec<[f32; 4]>,
    /// Per frame: the canonical MDS layout and its mirror (`None` without UWB).
    pub layouts: Vec<Option<LayoutPair>>,
    /// Per frame: the Rotation Estimator's oriented layout P (pelvis-relative, world axes).
    pub oriented: Vec<[Vec3; NUM_SENSORS]>,
    /// Frames that had no UWB pair at all, so the poser ran on the IMUs alone.
    pub imu_only_frames: usize,
    pub seconds: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum PoseError {
    #[error("cancelled")]
    Cancelled,
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
}

/// The denoiser on one window: its condition and history enter once, in the prefix.
struct WindowModel<'a> {
    net: &'a PoserNet,
    prefix: WindowPrefix,
}

impl X0Model for WindowModel<'_> {
    fn predict_x0(&self, x_t: &Tensor, step: usize) -> Result<Tensor> {
        let steps = Tensor::new(&[step as u32], x_t.device())?;
        self.net
            .denoiser
            .forward_with_prefix(&self.prefix, x_t, &steps)
    }
}

/// Per-frame network inputs of a frame sequence: x_imu (T·132), layout (T·36), layouts.
pub(super) struct Inputs {
    pub(super) x_imu: Vec<f32>,
    pub(super) layout: Vec<f32>,
    pub(super) pairs: Vec<Option<LayoutPair>>,
    imu_only: usize,
}

/// `frames` must be sanitized.
pub(super) fn inputs(
    frames: &[SensorFrame],
    cfg: &PoserConfig,
    tracker: &mut LayoutTracker,
    predicted: Option<&[f32; NUM_PAIRS]>,
) -> Inputs {
    let mut out = Inputs {
        x_imu: Vec::with_capacity(frames.len() * IMU_DIM),
        layout: Vec::with_capacity(frames.len() * LAYOUT_DIM),
        pairs: Vec::with_capacity(frames.len()),
        imu_only: 0,
    };
    for f in frames {
        let pair = if cfg.ablation.uses_uwb() {
            tracker.push(&f.dist, &f.uwb_valid, predicted).layouts
        } else {
            None
        };
        if f.valid_pairs() == 0 {
            out.imu_only += 1;
        }
        let (x_imu, layout) = features::frame_inputs(f, pair.as_ref(), cfg);
        out.x_imu.extend_from_slice(&x_imu);
        out.layout.extend_from_slice(&layout);
        out.pairs.push(pair);
    }
    out
}

impl Poser {
    pub fn new(model: LoadedModel) -> Self {
        let skeleton = Skeleton::smpl_male().clone();
        let sites = SensorSites::from_offsets(&skeleton);
        Poser {
            model,
            skeleton,
            sites,
        }
    }

    fn net(&self) -> &PoserNet {
        &self.model.net
    }

    /// A sampled row (rotations in the model's [`JointRotations`](super::JointRotations), root
    /// absolute) as local rotations, root and contact logits.
    pub(super) fn decode(&self, row: &[f32]) -> ([Quat; NUM_JOINTS], Vec3, [f32; 4]) {
        decode_frame(row, Vec3::ZERO, self.net().config.joint_rotations)
    }

    /// The distances between the sensors of a sampled row's pose.
    fn posed_distances(&self, row: &[f32; MOTION_DIM]) -> [f32; NUM_PAIRS] {
        let (local_rot, root, _) = self.decode(row);
        let pose = crate::body::forward_kinematics(&self.skeleton, &local_rot, root);
        crate::body::sensors::site_distances(&self.sites.positions(&pose))
    }

    fn device(&self) -> Device {
        Device::Cpu
    }

    /// Condition (T, 1, 178) for `t` frames of inputs.
    fn condition(&self, x_imu: &[f32], layout: &[f32], t: usize) -> Result<Tensor> {
        let dev = self.device();
        let xi = Tensor::from_slice(x_imu, (t, 1, IMU_DIM), &dev)?;
        let la = Tensor::from_slice(layout, (t, 1, LAYOUT_DIM), &dev)?;
        let be = Tensor::zeros((t, 1, BETA_DIM), DType::F32, &dev)?;
        self.net().condition(&xi, &la, &be, false)
    }

    /// History tokens (H, 1, 151) from previous outputs (absolute roots), anchored at the last.
    pub(super) fn history(&self, previous: &[[f32; MOTION_DIM]]) -> Result<(Tensor, Vec3)> {
        let h = self.net().config.history;
        let mut hist = vec![0.0f32; h * MOTION_DIM];
        let mut anchor = Vec3::ZERO;
        if let Some(last) = previous.last() {
            anchor = Vec3::new(last[TRANSLATION], 0.0, last[TRANSLATION + 2]);
            let take = previous.len().min(h);
            for (k, row) in previous[previous.len() - take..].iter().enumerate() {
                let dst = &mut hist[(h - take + k) * MOTION_DIM..][..MOTION_DIM];
                dst.copy_from_slice(row);
                dst[TRANSLATION] -= anchor.x;
                dst[TRANSLATION + 2] -= anchor.z;
            }
        }
        Ok((
            Tensor::from_vec(hist, (h, 1, MOTION_DIM), &self.device())?,
            anchor,
        ))
    }

    /// Samples one window; returns its rows with absolute roots.
    fn window(
        &self,
        w: &WindowInputs,
        settings: &SampleSettings,
    ) -> Result<(Vec<[f32; MOTION_DIM]>, Tensor)> {
        let (rows, cond) = self.window_trusting(w, settings, None)?;
        if !settings.noise_aware || settings.lambda == 0.0 {
            return Ok((rows, cond));
        }
        // ranges with noise that reads short: the window again, those pairs trusted less
        let posed: Vec<_> = rows.iter().map(|r| self.posed_distances(r)).collect();
        let trust = window_trust(w.frames, &posed);
        if trust.iter().all(|t| *t >= RESAMPLE_BELOW) {
            return Ok((rows, cond));
        }
        self.window_trusting(w, settings, Some(&trust))
    }

    /// One window sampled with each pair's distance term weighed by `trust` (`None`: whole).
    fn window_trusting(
        &self,
        w: &WindowInputs,
        settings: &SampleSettings,
        trust: Option<&[f32; NUM_PAIRS]>,
    ) -> Result<(Vec<[f32; MOTION_DIM]>, Tensor)> {
        let frames = w.frames;
        let t = frames.len();
        let cond = self.condition(w.x_imu, w.layout, t)?;
        let (history, anchor) = self.history(w.previous)?;
        let settings = &settings.for_orientation_noise(OrientationNoise::of(frames));
        let guide = Guidance::new(
            &self.skeleton,
            &self.sites,
            frames,
            self.net()
                .config
                .ablation
                .uses_uwb()
                .then_some(trust.unwrap_or(&WHOLE_TRUST)),
            settings,
            self.net().config.window,
            self.net().config.joint_rotations,
        );
        let model = WindowModel {
            net: self.net(),
            prefix: self.net().denoiser.window_prefix(&cond, &history)?,
        };
        let x0 = sample(
            &model,
            guide.as_ref().map(|g| g as &dyn Guide),
            &[t, 1, MOTION_DIM],
            self.net().config.diffusion_steps,
            settings,
            &self.device(),
        )?;
        let flat = x0.flatten_all()?.to_vec1::<f32>()?;
        let rows = flat
            .chunks_exact(MOTION_DIM)
            .map(|c| {
                let mut r: [f32; MOTION_DIM] = c.try_into().expect("row");
                r[TRANSLATION] += anchor.x;
                r[TRANSLATION + 2] += anchor.z;
                r
            })
            .collect();
        Ok((rows, cond))
    }

    /// The offline driver over a whole recording.
    pub fn pose_sequence(
        &self,
        frames: &[SensorFrame],
        settings: &SampleSettings,
        hooks: Hooks,
    ) -> std::result::Result<PosedSequence, PoseError> {
        let start = std::time::Instant::now();
        let n = frames.len();
        let window = self.net().config.window.max(1);
        let mut stream = SequencePoser::new(self, settings.clone());
        let mut posed = Vec::with_capacity(n);
        for (i, f) in frames.iter().enumerate() {
            if i % window == 0 {
                if hooks.cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
                    return Err(PoseError::Cancelled);
                }
                if i > 0
                    && let Some(p) = hooks.progress
                {
                    p(i, n);
                }
            }
            posed.extend(stream.push(f)?);
        }
        let imu_only_frames = stream.imu_only_frames;
        posed.extend(stream.finish()?);
        if let Some(p) = hooks.progress {
            p(n, n);
        }
        let (rots, roots) = posed
            .iter()
            .map(|p| (p.pose.local_rot, p.pose.root))
            .unzip();
        Ok(PosedSequence {
            motion: Motion::new(MODEL_FPS, rots, roots),
            contacts: posed.iter().map(|p| p.pose.contacts).collect(),
            layouts: posed.iter().map(|p| p.layout).collect(),
            oriented: posed.iter().map(|p| p.oriented).collect(),
            imu_only_frames,
            seconds: start.elapsed().as_secs_f64(),
        })
    }
}

/// One posed frame, from either driver: its pose, and the layouts it was posed from (what the
/// app's layout panel and the live view draw).
#[derive(Clone, Copy, Debug)]
pub struct PosedFrame {
    /// The frame it poses, counted from the driver's first.
    pub frame: usize,
    pub pose: FramePose,
    /// The canonical MDS layout and its mirror (`None` without UWB).
    pub layout: Option<LayoutPair>,
    /// The Rotation Estimator's oriented layout P (pelvis-relative, world axes).
    pub oriented: [Vec3; NUM_SENSORS],
}

/// One window's inputs: its frames, their network inputs and the sampled rows before it.
struct WindowInputs<'a> {
    frames: &'a [SensorFrame],
    x_imu: &'a [f32],
    layout: &'a [f32],
    previous: &'a [[f32; MOTION_DIM]],
}

/// A sampled row waiting for the smoothing to see the rows after it.
struct Sampled {
    row: [f32; MOTION_DIM],
    layout: Option<LayoutPair>,
    oriented: [Vec3; NUM_SENSORS],
    inference_ms: f32,
}

/// The offline driver on a stream: frames go in as they arrive and come out posed once their
/// window has been sampled and the final smoothing has seen the frames after them (at most a
/// window plus the smoothing radius later). Memory is bounded by a window, whatever the length
/// of the sequence, and the result is the same as posing the whole sequence at once.
pub struct SequencePoser<'a> {
    poser: &'a Poser,
    settings: SampleSettings,
    tracker: LayoutTracker,
    /// The window being filled: sanitized frames and their network inputs.
    frames: Vec<SensorFrame>,
    x_imu: Vec<f32>,
    layout: Vec<f32>,
    pairs: Vec<Option<LayoutPair>>,
    /// Index of the first frame of the window being filled.
    window_start: usize,
    /// The last sampled rows (absolute roots): the next window's history.
    history: Vec<[f32; MOTION_DIM]>,
    /// Sampled rows from `sampled_start` on: the ones not yet emitted and the smoothing radius
    /// before them.
    sampled: std::collections::VecDeque<Sampled>,
    sampled_start: usize,
    emitted: usize,
    weights: Vec<f32>,
    /// The root's steps from the feet in contact, over the emitted poses.
    contact_root: ContactRoot,
    /// Frames that had no UWB pair at all, so the poser ran on the IMUs alone.
    pub imu_only_frames: usize,
    /// The limb sensors' heading drift, learned from each window's poses for the next.
    heading: HeadingDrift,
}

impl<'a> SequencePoser<'a> {
    pub fn new(poser: &'a Poser, settings: SampleSettings) -> Self {
        SequencePoser {
            poser,
            settings,
            tracker: LayoutTracker::default(),
            frames: Vec::new(),
            x_imu: Vec::new(),
            layout: Vec::new(),
            pairs: Vec::new(),
            window_start: 0,
            history: Vec::new(),
            sampled: Default::default(),
            sampled_start: 0,
            emitted: 0,
            weights: gaussian_weights(SMOOTHING_SIGMA),
            contact_root: ContactRoot::default(),
            imu_only_frames: 0,
            heading: HeadingDrift::new(&poser.skeleton),
        }
    }

    /// Takes the next frame; returns the frames that are now posed (often none).
    pub fn push(&mut self, frame: &SensorFrame) -> Result<Vec<PosedFrame>> {
        let cfg = &self.poser.net().config;
        // bad numbers are marked invalid here, before anything (guidance included) reads them
        let (mut f, _) = frame.sanitized();
        if self.settings.heading_drift {
            f = self.heading.correct(&f);
        }
        let inp = inputs(std::slice::from_ref(&f), cfg, &mut self.tracker, None);
        self.imu_only_frames += inp.imu_only;
        self.frames.push(f);
        self.x_imu.extend_from_slice(&inp.x_imu);
        self.layout.extend_from_slice(&inp.layout);
        self.pairs.push(inp.pairs[0]);
        if self.frames.len() == cfg.window.max(1) {
            self.sample_window()?;
        }
        Ok(self.drain(false))
    }

    /// Poses what is left; the end of the sequence is known now.
    pub fn finish(mut self) -> Result<Vec<PosedFrame>> {
        if !self.frames.is_empty() {
            self.sample_window()?;
        }
        if self.imu_only_frames > 0 {
            tracing::warn!(
                "{} of {} frames have no valid UWB pair: the poser uses the IMUs alone there",
                self.imu_only_frames,
                self.emitted + self.sampled.len()
            );
        }
        Ok(self.drain(true))
    }

    fn sample_window(&mut self) -> Result<()> {
        let start = std::time::Instant::now();
        let mut settings = self.settings.clone();
        settings.seed = settings.seed.wrapping_add(self.window_start as u64);
        let inputs = WindowInputs {
            frames: &self.frames,
            x_imu: &self.x_imu,
            layout: &self.layout,
            previous: &self.history,
        };
        let (rows, cond) = self.poser.window(&inputs, &settings)?;
        let t = self.frames.len();
        let ms = (start.elapsed().as_secs_f64() * 1000.0 / t as f64) as f32;
        if self.settings.heading_drift {
            for (row, f) in rows.iter().zip(&self.frames) {
                let (local_rot, root, _) = self.poser.decode(row);
                let pose = crate::body::forward_kinematics(&self.poser.skeleton, &local_rot, root);
                self.heading.observe(f, &pose);
            }
        }
        let h = self.poser.net().config.history;
        self.history.extend_from_slice(&rows);
        let excess = self.history.len().saturating_sub(h);
        self.history.drain(..excess);
        for ((row, layout), oriented) in rows
            .into_iter()
            .zip(self.pairs.drain(..))
            .zip(oriented_layouts(&cond)?)
        {
            self.sampled.push_back(Sampled {
                row,
                layout,
                oriented,
                inference_ms: ms,
            });
        }
        self.window_start += t;
        self.frames.clear();
        self.x_imu.clear();
        self.layout.clear();
        Ok(())
    }

    /// Emits every sampled frame whose smoothing neighbourhood is complete (all of them at the
    /// end), smoothed exactly as `smooth_channels` smooths a whole sequence.
    fn drain(&mut self, at_end: bool) -> Vec<PosedFrame> {
        let r = self.weights.len() / 2;
        let total = self.sampled_start + self.sampled.len();
        // before the end the sequence goes on: only the start reflects
        let n = if at_end { total } else { total + 2 * r };
        let mut out = Vec::new();
        while self.emitted < total && (at_end || self.emitted + r < total) {
            let f = self.emitted;
            let here = &self.sampled[f - self.sampled_start];
            let mut row = here.row;
            if total >= 2 {
                for (c, v) in row.iter_mut().enumerate().take(CONTACT) {
                    *v = self
                        .weights
                        .iter()
                        .enumerate()
                        .map(|(k, w)| {
                            let i = reflect(f as isize + k as isize - r as isize, n);
                            w * self.sampled[i - self.sampled_start].row[c]
                        })
                        .sum();
                }
            }
            let (local_rot, root, contacts) = self.poser.decode(&row);
            let root = self
                .contact_root
                .apply(&self.poser.skeleton, &local_rot, contacts, root);
            out.push(PosedFrame {
                frame: f,
                pose: FramePose {
                    local_rot,
                    root,
                    contacts,
                    inference_ms: here.inference_ms,
                },
                layout: here.layout,
                oriented: here.oriented,
            });
            self.emitted += 1;
        }
        // keep the smoothing radius (and one more) before the next frame to emit
        while self.sampled_start + r + 1 < self.emitted {
            self.sampled.pop_front();
            self.sampled_start += 1;
        }
        out
    }
}

/// The Rotation Estimator's oriented layout P from a condition (T, 1, 178).
fn oriented_layouts(cond: &Tensor) -> Result<Vec<[Vec3; NUM_SENSORS]>> {
    let c = cond.flatten_to(1)?.to_vec2::<f32>()?;
    Ok(c.iter()
        .map(|row| {
            std::array::from_fn(|s| {
                Vec3::new(
                    row[IMU_DIM + s],
                    row[IMU_DIM + 12 + s],
                    row[IMU_DIM + 24 + s],
                )
            })
        })
        .collect())
}
