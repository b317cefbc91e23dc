//! Turning a stream of sensor frames into motion: the offline driver (170-frame windows after 30
//! frames of history, translation carried across windows, Gaussian smoothing at the end) and the
//! online driver (one pose per incoming frame, no lookahead, constant cost per frame).
//!
//! Unlike the reference code, which zeroes the embedded history (so windows see only an "has
//! history" flag), the previous window's last 30 frames really condition the next window: their
//! rotations as predicted, their translation shifted so the last history frame sits at x = z = 0.
//! The model was trained that way (see `train`), so continuity across windows comes from the
//! network and not only from stitching.

use super::config::MOTION_DIM;
use super::features::{self, CONTACT, TRANSLATION, decode_frame};
use super::guidance::Guidance;
use super::model::LoadedModel;
use super::networks::{BETA_DIM, LAYOUT_DIM, PoserNet};
use super::sampler::{Guide, SampleSettings, WarmStart, X0Model, sample};
use super::smoothing::{SMOOTHING_SIGMA, gaussian_weights, reflect};
use crate::body::motion::{MODEL_FPS, Motion};
use crate::body::sensors::{NUM_SENSORS, SensorSites};
use crate::body::skeleton::{NUM_JOINTS, Skeleton};
use crate::layout::{LayoutPair, LayoutTracker};
use crate::signals::SensorFrame;
use crate::signals::synth::site_distances;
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

struct WindowModel<'a> {
    net: &'a PoserNet,
    cond: &'a Tensor,
    history: &'a Tensor,
}

impl X0Model for WindowModel<'_> {
    fn predict_x0(&self, x_t: &Tensor, step: usize) -> Result<Tensor> {
        let steps = Tensor::new(&[step as u32], x_t.device())?;
        self.net
            .denoiser
            .forward(x_t, self.cond, self.history, &steps, false)
    }
}

/// Per-frame network inputs of a frame sequence: x_imu (T·108), layout (T·36), layouts.
struct Inputs {
    x_imu: Vec<f32>,
    layout: Vec<f32>,
    pairs: Vec<Option<LayoutPair>>,
    imu_only: usize,
}

/// `frames` must be sanitized.
fn inputs(
    frames: &[SensorFrame],
    use_uwb: bool,
    tracker: &mut LayoutTracker,
    predicted: Option<&[f32; 15]>,
) -> Inputs {
    let mut out = Inputs {
        x_imu: Vec::with_capacity(frames.len() * 108),
        layout: Vec::with_capacity(frames.len() * LAYOUT_DIM),
        pairs: Vec::with_capacity(frames.len()),
        imu_only: 0,
    };
    for f in frames {
        out.x_imu
            .extend_from_slice(&features::imu_features(&f, use_uwb));
        let pair = if use_uwb {
            tracker.push(&f.dist, &f.uwb_valid, predicted).layouts
        } else {
            None
        };
        if f.valid_pairs() == 0 {
            out.imu_only += 1;
        }
        out.layout
            .extend_from_slice(&features::layout_features(pair.as_ref()));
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

    fn device(&self) -> Device {
        Device::Cpu
    }

    /// Condition (T, 1, 154) for `t` frames of inputs.
    fn condition(&self, x_imu: &[f32], layout: &[f32], t: usize) -> Result<Tensor> {
        let dev = self.device();
        let xi = Tensor::from_slice(x_imu, (t, 1, 108), &dev)?;
        let la = Tensor::from_slice(layout, (t, 1, LAYOUT_DIM), &dev)?;
        let be = Tensor::zeros((t, 1, BETA_DIM), DType::F32, &dev)?;
        self.net().condition(&xi, &la, &be, false)
    }

    /// History tokens (H, 1, 151) from previous outputs (absolute roots), anchored at the last.
    fn history(&self, previous: &[[f32; MOTION_DIM]]) -> Result<(Tensor, Vec3)> {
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

    /// Samples one window (from `warm`, rows relative to the history's last frame, where given);
    /// returns its rows with absolute roots.
    fn window(
        &self,
        frames: &[SensorFrame],
        x_imu: &[f32],
        layout: &[f32],
        previous: &[[f32; MOTION_DIM]],
        settings: &SampleSettings,
        warm: Option<WarmStart>,
    ) -> Result<(Vec<[f32; MOTION_DIM]>, Tensor)> {
        let t = frames.len();
        let cond = self.condition(x_imu, layout, t)?;
        let (history, anchor) = self.history(previous)?;
        let guide = Guidance::new(
            &self.skeleton,
            &self.sites,
            frames,
            self.net().config.use_uwb,
            settings,
            self.net().config.window,
        );
        let model = WindowModel {
            net: self.net(),
            cond: &cond,
            history: &history,
        };
        let x0 = sample(
            &model,
            guide.as_ref().map(|g| g as &dyn Guide),
            &[t, 1, MOTION_DIM],
            self.net().config.diffusion_steps,
            settings,
            &self.device(),
            warm,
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
        let (rots, roots) = posed.iter().map(|p| (p.local_rot, p.root)).unzip();
        Ok(PosedSequence {
            motion: Motion::new(MODEL_FPS, rots, roots),
            contacts: posed.iter().map(|p| p.contacts).collect(),
            layouts: posed.iter().map(|p| p.layout).collect(),
            oriented: posed.iter().map(|p| p.oriented).collect(),
            imu_only_frames,
            seconds: start.elapsed().as_secs_f64(),
        })
    }
}

/// One frame posed by the offline driver.
#[derive(Clone, Copy, Debug)]
pub struct PosedFrame {
    pub local_rot: [Quat; NUM_JOINTS],
    pub root: Vec3,
    pub contacts: [f32; 4],
    /// The canonical MDS layout and its mirror (`None` without UWB).
    pub layout: Option<LayoutPair>,
    /// The Rotation Estimator's oriented layout P (pelvis-relative, world axes).
    pub oriented: [Vec3; NUM_SENSORS],
    /// Sampling time of this frame's window, shared over its frames, ms.
    pub inference_ms: f32,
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
    /// Frames that had no UWB pair at all, so the poser ran on the IMUs alone.
    pub imu_only_frames: usize,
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
            imu_only_frames: 0,
        }
    }

    /// Takes the next frame; returns the frames that are now posed (often none).
    pub fn push(&mut self, frame: &SensorFrame) -> Result<Vec<PosedFrame>> {
        let cfg = &self.poser.net().config;
        // bad numbers are marked invalid here, before anything (guidance included) reads them
        let (f, _) = frame.sanitized();
        let inp = inputs(
            std::slice::from_ref(&f),
            cfg.use_uwb,
            &mut self.tracker,
            None,
        );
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
        let (rows, cond) = self.poser.window(
            &self.frames,
            &self.x_imu,
            &self.layout,
            &self.history,
            &settings,
            None,
        )?;
        let t = self.frames.len();
        let ms = (start.elapsed().as_secs_f64() * 1000.0 / t as f64) as f32;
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
            let (local_rot, root, contacts) = decode_frame(&row, Vec3::ZERO);
            out.push(PosedFrame {
                local_rot,
                root,
                contacts,
                layout: here.layout,
                oriented: here.oriented,
                inference_ms: here.inference_ms,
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

/// The Rotation Estimator's oriented layout P from a condition (T, 1, 154).
fn oriented_layouts(cond: &Tensor) -> Result<Vec<[Vec3; NUM_SENSORS]>> {
    let c = cond.flatten_to(1)?.to_vec2::<f32>()?;
    Ok(c.iter()
        .map(|row| {
            std::array::from_fn(|s| Vec3::new(row[108 + s], row[108 + 12 + s], row[108 + 24 + s]))
        })
        .collect())
}

/// Settings of the online driver.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OnlineSettings {
    /// Frames sampled per incoming frame (the pose of the last one is emitted).
    pub window: usize,
    pub sample: SampleSettings,
    /// Weight of the newly sampled joint rotations against the previous emitted pose's (a causal
    /// exponential smoother; 1 = none). Its lag is (1 − w)/w frames: one frame at 0.5.
    #[serde(default = "default_online_smoothing")]
    pub smoothing: f32,
    /// Diffusion steps each window runs when it starts from the previous window shifted by the
    /// frames since (warm start); 0 = every window from pure noise with all `sample.steps`.
    #[serde(default = "default_online_warm_steps")]
    pub warm_steps: usize,
}

fn default_online_smoothing() -> f32 {
    ONLINE_SMOOTHING
}

fn default_online_warm_steps() -> usize {
    ONLINE_WARM_STEPS
}

/// The online policy's warm start: each window runs the last two of the five diffusion steps from
/// the previous window shifted by a frame. On clean validation it poses as well as five steps
/// from noise (docs/method.md) at 2.5× fewer network passes.
pub const ONLINE_WARM_STEPS: usize = 2;

/// The online policy's pose smoothing: on clean validation it takes the jitter from 2.2× ground
/// truth's to 1.2× at the cost of a frame's lag (docs/method.md).
pub const ONLINE_SMOOTHING: f32 = 0.5;

impl Default for OnlineSettings {
    fn default() -> Self {
        OnlineSettings::for_model(&SampleSettings::default())
    }
}

impl OnlineSettings {
    /// The online policy, in one place for `live`, the app's live source, `eval --online`,
    /// `infer --online` and `bench`: a model's sampling settings (λ, guidance, seed) with fewer
    /// diffusion and refinement steps, since one pose per frame must keep up with 60 Hz. The
    /// refinement of a 30-frame window is cheap beside the network: 20 steps cost about 1 ms a
    /// frame more than 10 on one core and take the clean validation JPE from 8.29 to 7.20 cm;
    /// 30 and 60 reach 6.95 and 6.24 cm but leave too little of the 16.7 ms a frame has (the live
    /// bench then fell behind on up to 15 % of the frames).
    pub fn for_model(model: &SampleSettings) -> Self {
        OnlineSettings {
            window: 30,
            sample: SampleSettings {
                steps: 5,
                refine_steps: 20,
                ..model.clone()
            },
            smoothing: ONLINE_SMOOTHING,
            warm_steps: ONLINE_WARM_STEPS,
        }
    }
}

/// The causal smoother of the emitted poses: `row`'s joint rotations (6D) move towards `prev`'s
/// with weight 1 − `weight`. The root translation is left alone (it continues by the window's
/// steps; smoothing it would only add lag). The smoothed pose is also the next windows' history,
/// so the sampled windows themselves stay coherent.
fn smooth_pose(row: &mut [f32; MOTION_DIM], prev: &[f32; MOTION_DIM], weight: f32) {
    let w = weight.clamp(0.0, 1.0);
    for (r, p) in row[..TRANSLATION].iter_mut().zip(&prev[..TRANSLATION]) {
        *r = w * *r + (1.0 - w) * p;
    }
}

/// One emitted pose.
#[derive(Clone, Copy, Debug)]
pub struct OnlinePose {
    pub local_rot: [Quat; NUM_JOINTS],
    pub root: Vec3,
    pub contacts: [f32; 4],
    pub layout: Option<LayoutPair>,
    pub seconds: f64,
}

/// Moves the x/z root translation of `rows` so that they continue from `posed` (the pose emitted
/// for the frame before them) by the window's own per-frame steps; `estimate` is the window's
/// estimate of that frame. Each window's translation is only known relative to its anchor, and
/// windows one frame apart disagree there: taking a root as the anchor's plus the window's
/// displacement would chain every frame to the frame a window earlier, 30 interleaved chains
/// that drift apart (and, fed back as jagged history, diverge).
fn continue_translation(
    rows: &mut [[f32; MOTION_DIM]],
    estimate: &[f32; MOTION_DIM],
    posed: &[f32; MOTION_DIM],
) {
    for c in [TRANSLATION, TRANSLATION + 2] {
        let shift = posed[c] - estimate[c];
        for r in rows.iter_mut() {
            r[c] += shift;
        }
    }
}

/// The next window's start from the last one: `prev` (absolute roots) began at frame
/// `prev_first`, the new window of `len` frames begins at `first`. Its rows are the last window's
/// for the same frames, the newest repeated for frames it did not cover; with a history, the
/// translation is taken relative to the frame before `first` (the anchor), else (the first
/// windows, which start at frame 0) as it is.
fn warm_guess(
    prev: &[[f32; MOTION_DIM]],
    prev_first: usize,
    first: usize,
    len: usize,
    with_history: bool,
) -> Option<Vec<f32>> {
    let shift = first.checked_sub(prev_first)?;
    if shift >= prev.len() {
        return None;
    }
    let anchor = match (with_history, shift) {
        (false, _) => [0.0; MOTION_DIM],
        (true, 0) => return None,
        (true, s) => prev[s - 1],
    };
    let mut out = Vec::with_capacity(len * MOTION_DIM);
    for i in 0..len {
        let mut row = prev[(i + shift).min(prev.len() - 1)];
        row[TRANSLATION] -= anchor[TRANSLATION];
        row[TRANSLATION + 2] -= anchor[TRANSLATION + 2];
        out.extend_from_slice(&row);
    }
    Some(out)
}

/// The online driver: for each new frame it samples the last `window` frames (after the
/// emitted poses before them as history) and emits the pose of the newest frame only, its root
/// continuing from the previous emitted one by the window's last step.
pub struct OnlinePoser<'a> {
    poser: &'a Poser,
    settings: OnlineSettings,
    tracker: LayoutTracker,
    frames: std::collections::VecDeque<SensorFrame>,
    x_imu: std::collections::VecDeque<[f32; 108]>,
    layout: std::collections::VecDeque<[f32; LAYOUT_DIM]>,
    emitted: std::collections::VecDeque<[f32; MOTION_DIM]>,
    last_distances: Option<[f32; 15]>,
    count: usize,
    /// Frames taken by `observe` since the last pose; their rows in `emitted` are placeholders.
    unposed: usize,
    /// The newest frame's layouts.
    last_layout: Option<LayoutPair>,
    /// Rows the last `push` sampled for frames taken by `observe` before it, oldest first.
    filled: Vec<[f32; MOTION_DIM]>,
    /// The last window as sampled (absolute roots) and its first frame: the next window's warm
    /// start.
    last_window: Option<(Vec<[f32; MOTION_DIM]>, usize)>,
}

impl<'a> OnlinePoser<'a> {
    pub fn new(poser: &'a Poser, settings: OnlineSettings) -> Self {
        OnlinePoser {
            poser,
            settings,
            tracker: LayoutTracker::default(),
            frames: Default::default(),
            x_imu: Default::default(),
            layout: Default::default(),
            emitted: Default::default(),
            last_distances: None,
            count: 0,
            unposed: 0,
            last_layout: None,
            filled: Vec::new(),
            last_window: None,
        }
    }

    /// New sampling settings (λ, steps, refinement, …) for the frames from the next one on; the
    /// window and what it holds stay.
    pub fn set_sample_settings(&mut self, sample: SampleSettings) {
        self.settings.sample = sample;
    }

    /// Takes a frame without posing it, for a caller that is behind real time: the frame joins
    /// the window, and the next `push` fills in its pose from the window it samples.
    pub fn observe(&mut self, frame: &SensorFrame) {
        self.ingest(frame);
        let hold = self.emitted.back().copied().unwrap_or([0.0; MOTION_DIM]);
        self.emitted.push_back(hold);
        self.unposed += 1;
        self.trim();
    }

    /// The poses the last `push` gave the frames `observe` took before it (the newest of them,
    /// as many as its window covered), oldest first: local rotations, root, contacts.
    pub fn take_filled(&mut self) -> Vec<([Quat; NUM_JOINTS], Vec3, [f32; 4])> {
        self.filled
            .drain(..)
            .map(|row| decode_frame(&row, Vec3::ZERO))
            .collect()
    }

    /// A frame's network inputs into the window.
    fn ingest(&mut self, frame: &SensorFrame) {
        let cfg = &self.poser.net().config;
        let (f, _) = frame.sanitized();
        let inp = inputs(
            std::slice::from_ref(&f),
            cfg.use_uwb,
            &mut self.tracker,
            self.last_distances
                .as_ref()
                .filter(|_| f.valid_pairs() < 15),
        );
        self.frames.push_back(f);
        self.x_imu.push_back(inp.x_imu[..].try_into().expect("108"));
        self.layout
            .push_back(inp.layout[..].try_into().expect("36"));
        self.last_layout = inp.pairs[0];
        self.count += 1;
    }

    /// Keeps the window and the emitted rows bounded.
    fn trim(&mut self) {
        let bound = self.settings.window.max(1) + self.poser.net().config.history;
        while self.frames.len() > bound {
            self.frames.pop_front();
            self.x_imu.pop_front();
            self.layout.pop_front();
        }
        while self.emitted.len() > bound {
            self.emitted.pop_front();
        }
    }

    pub fn push(&mut self, frame: &SensorFrame) -> Result<OnlinePose> {
        let start = std::time::Instant::now();
        let (k, h) = (self.settings.window.max(1), self.poser.net().config.history);
        self.ingest(frame);
        self.trim();
        // until enough poses exist for a full history, sample from the first frame on
        let bound = k + h;
        let with_history = self.count >= bound;
        let span = if with_history { k } else { self.frames.len() };
        let first = self.frames.len() - span;
        let frames: Vec<SensorFrame> = self.frames.iter().skip(first).copied().collect();
        let x_imu: Vec<f32> = self.x_imu.iter().skip(first).flatten().copied().collect();
        let layout: Vec<f32> = self.layout.iter().skip(first).flatten().copied().collect();
        let previous: Vec<[f32; MOTION_DIM]> = if with_history {
            let e = self.emitted.len();
            // the emitted poses that precede the window's first frame
            self.emitted.iter().take(e - (k - 1)).copied().collect()
        } else {
            Vec::new()
        };
        // the same noise for every window: consecutive windows then differ only by their inputs,
        // so the emitted poses do not carry fresh sampling noise each frame
        let warm_steps = self.settings.warm_steps;
        let guess = self
            .last_window
            .as_ref()
            .filter(|_| warm_steps > 0)
            .and_then(|(prev, prev_first)| {
                warm_guess(prev, *prev_first, self.count - span, span, with_history)
            });
        let warm = guess.as_deref().map(|x0| WarmStart {
            x0,
            from: warm_steps - 1,
        });
        let (mut rows, _) = self.poser.window(
            &frames,
            &x_imu,
            &layout,
            &previous,
            &self.settings.sample,
            warm,
        )?;
        self.last_window = Some((rows.clone(), self.count - span));
        // frames observed without a pose take theirs from this window
        let e = self.emitted.len();
        let fill = self.unposed.min(rows.len() - 1).min(e);
        let first_new = rows.len() - 1 - fill;
        // the window's own estimate of the frame before the first new row: the row before it,
        // or the history's last frame (the anchor)
        let estimate = match first_new {
            0 => previous.last(),
            i => Some(&rows[i - 1]),
        };
        // the new rows continue from the pose emitted before them: the root by the window's own
        // steps, the rotations through the causal smoother
        if let Some(mut prev) = e.checked_sub(fill + 1).map(|p| self.emitted[p]) {
            if let Some(est) = estimate.copied() {
                continue_translation(&mut rows[first_new..], &est, &prev);
            }
            for row in &mut rows[first_new..] {
                smooth_pose(row, &prev, self.settings.smoothing);
                prev = *row;
            }
        }
        let last = *rows.last().expect("one frame at least");
        self.filled.clear();
        for i in 0..fill {
            let row = rows[first_new + i];
            self.emitted[e - fill + i] = row;
            self.filled.push(row);
        }
        self.unposed = 0;
        self.emitted.push_back(last);
        let (local_rot, root, contacts) = decode_frame(&last, Vec3::ZERO);
        let pose = crate::body::forward_kinematics(&self.poser.skeleton, &local_rot, root);
        self.last_distances = Some(site_distances(&self.poser.sites.positions(&pose)));
        Ok(OnlinePose {
            local_rot,
            root,
            contacts,
            layout: self.last_layout,
            seconds: start.elapsed().as_secs_f64(),
        })
    }
}
