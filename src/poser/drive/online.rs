//! The online driver: one pose per incoming frame, no lookahead, a small constant cost per frame.
//!
//! It runs the offline driver's windows causally. Both networks are causal LSTMs, so a window's
//! row for frame i depends only on the frames up to i; the driver keeps, for every diffusion
//! step of the sampler, the denoiser's LSTM state after the window's frames so far
//! ([`crate::poser::model::stream`]), and samples each new frame as one more row of the current window:
//! the reverse chain runs over that row alone, each step advancing its own state by one token,
//! then the guidance refines it. A window starts every `window` frames (the model's 170) after
//! the last 30 rows as history, as offline; within a window the translation is one coherent
//! trajectory, so the root drifts no more than the offline driver's.
//!
//! What the offline driver does with later frames has causal stand-ins: the guidance gradient of
//! each diffusion step acts on the frame alone; the refinement's correction is smoothed over the
//! frames before ([`CORRECTION_SMOOTHING`]) instead of both sides; the final Gaussian smoothing
//! becomes a causal smoother of the joint rotations ([`ONLINE_SMOOTHING`]), both two-stage
//! exponential smoothers ([`Smoother`]) whose lag grows by 1/√trust for noisy orientations, as the
//! offline refinement's smoothing widens; and where a new window's first row lands off the
//! trajectory before it, the root blends over from one to the other instead of stepping.
//!
//! Noisy orientations are filtered before the network sees them
//! ([`crate::signals::orientation_filter`]): the offline driver's smoothing over both sides takes
//! their frame-to-frame noise out of its poses, and a causal smoother of the poses alone would
//! have to lag far behind to do as much.

use super::contact_root::ContactRoot;
use super::heading_drift::HeadingDrift;
use super::offline::{PosedFrame, Poser, inputs};
use crate::body::motion::FramePose;
use crate::body::sensors::site_distances;
use crate::body::sensors::{NUM_PAIRS, NUM_SENSORS};
use crate::layout::{LayoutPair, LayoutTracker};
use crate::poser::model::config::MOTION_DIM;
use crate::poser::model::features::{CONTACT, TRANSLATION};
use crate::poser::model::stream::{FrameCondition, FrameNet, LstmState};
use crate::poser::sampling::guidance::{Guidance, WHOLE_TRUST};
use crate::poser::sampling::range_trust::RangeTrust;
use crate::poser::sampling::sampler::{Guide, X0Model, refine, sample, schedule};
use crate::poser::sampling::smoothing::{SMOOTHING_SIGMA, gaussian_weights};
use crate::settings::SampleSettings;
use crate::signals::SensorFrame;
use crate::signals::estimate::OrientationNoise;
use crate::signals::orientation_filter::{OrientationFilter, TURN_CHANGE};
use candle_core::{Device, Result, Tensor};
use glam::Vec3;
use std::cell::RefCell;
use std::collections::VecDeque;

/// Settings of the online driver.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OnlineSettings {
    pub sample: SampleSettings,
    /// Weight of each new row's joint rotations in each of the two stages of the causal pose
    /// smoother ([`Smoother`]; 1 = none). Its lag is 2(1 − w)/w frames: 1.3 frames at 0.6.
    #[serde(default = "default_online_smoothing")]
    pub smoothing: f32,
    /// Frames a pose waits for the frames after it (0: none). With k > 0 the pose of frame t
    /// comes out with frame t + k, smoothed as the offline driver smooths (Gaussian, σ = 2
    /// frames) over the frames up to k on either side instead of the causal smoother: k/60 s
    /// more latency for less jitter.
    #[serde(default)]
    pub lookahead: usize,
}

fn default_online_smoothing() -> f32 {
    ONLINE_SMOOTHING
}

/// The online policy's pose smoothing (docs/method.md, "The online driver").
pub const ONLINE_SMOOTHING: f32 = 0.6;

/// Stage weight of the causal smoother of the refinement's correction: the stand-in for the
/// offline refinement's temporal smoothing of its correction, without which each frame fits its
/// own measurement noise (docs/method.md, "Where ultrapose differs from the reference code").
pub const CORRECTION_SMOOTHING: f32 = 0.6;

/// Per frame, the fraction of a new window's root offset that remains: after 30 frames 4 %.
const ROOT_OFFSET_DECAY: f32 = 0.9;

impl Default for OnlineSettings {
    fn default() -> Self {
        OnlineSettings::for_model(&SampleSettings::default())
    }
}

impl OnlineSettings {
    /// The online policy, in one place for `live`, the app's live source, `eval --online`,
    /// `infer --online` and `bench`: the model's own sampling settings (a frame costs one token
    /// per diffusion step, so the offline steps and refinement fit in a 60 Hz frame), smoothed.
    pub fn for_model(model: &SampleSettings) -> Self {
        OnlineSettings {
            sample: model.clone(),
            smoothing: ONLINE_SMOOTHING,
            lookahead: 0,
        }
    }
}

/// One diffusion step of the current window: its training-schedule step, its token e_t and the
/// denoiser's state after the window's frames so far at that step's noise level.
struct ChainStep {
    timestep: usize,
    e_t: Vec<f32>,
    state: LstmState,
}

/// The window being sampled.
struct Window {
    /// Frames taken so far.
    frames: usize,
    /// The root (x, z) its translation is relative to: the history's last frame.
    anchor: Vec3,
    steps: Vec<ChainStep>,
    estimator: Option<LstmState>,
}

/// The denoiser on one row: each call advances the state of the step it is asked for.
struct RowModel<'a> {
    net: &'a FrameNet,
    cond: &'a FrameCondition,
    steps: RefCell<&'a mut [ChainStep]>,
}

impl X0Model for RowModel<'_> {
    fn predict_x0(&self, x_t: &Tensor, step: usize) -> Result<Tensor> {
        let x = x_t.flatten_all()?.to_vec1::<f32>()?;
        let mut steps = self.steps.borrow_mut();
        let Some(s) = steps.iter_mut().find(|s| s.timestep == step) else {
            candle_core::bail!("online driver: no window state for diffusion step {step}");
        };
        let mut x0 = vec![0.0f32; MOTION_DIM];
        self.net
            .predict_x0(&mut s.state, &s.e_t, &x, self.cond, &mut x0);
        Tensor::from_vec(x0, x_t.shape(), x_t.device())
    }
}

/// The online driver (see the module's text).
pub struct OnlinePoser<'a> {
    poser: &'a Poser,
    net: FrameNet,
    settings: OnlineSettings,
    tracker: LayoutTracker,
    window: Option<Window>,
    /// The last sampled rows (absolute roots): the next window's history.
    history: VecDeque<[f32; MOTION_DIM]>,
    /// The smoother of the emitted poses' joint rotations (without lookahead).
    poses: Smoother,
    last_distances: Option<[f32; NUM_PAIRS]>,
    count: usize,
    /// The smoother of the refinement's correction.
    correction: Smoother,
    /// What the emitted root is moved by since the last window started (fading out).
    root_offset: [f32; 3],
    /// The lookahead's smoothing weights (the offline driver's final smoothing).
    weights: Vec<f32>,
    /// The orientations' per-frame noise over the last seconds (the noise-aware guidance).
    orientation_noise: OrientationNoise,
    /// The orientations filtered for their noise.
    orientation_filter: OrientationFilter,
    /// With a lookahead k: the last 2k + 1 rows before smoothing, with their layouts.
    recent: VecDeque<([f32; MOTION_DIM], Option<LayoutPair>, [Vec3; NUM_SENSORS])>,
    /// The root's steps from the feet in contact, over the emitted poses.
    contact_root: ContactRoot,
    /// How far each pair's ranges have been trusted (the noise-aware guidance).
    range_trust: RangeTrust,
    /// The limb sensors' heading drift, learned from the poses.
    heading: HeadingDrift,
}

impl<'a> OnlinePoser<'a> {
    pub fn new(poser: &'a Poser, settings: OnlineSettings) -> Result<Self> {
        Ok(OnlinePoser {
            poser,
            net: FrameNet::new(&poser.model.net)?,
            tracker: LayoutTracker::default(),
            window: None,
            history: VecDeque::new(),
            poses: Smoother::new(settings.smoothing, 0..TRANSLATION),
            last_distances: None,
            orientation_noise: OrientationNoise::default(),
            orientation_filter: Default::default(),
            count: 0,
            correction: Smoother::new(CORRECTION_SMOOTHING, 0..MOTION_DIM),
            root_offset: [0.0; 3],
            weights: gaussian_weights(SMOOTHING_SIGMA),
            recent: VecDeque::new(),
            contact_root: ContactRoot::default(),
            range_trust: RangeTrust::default(),
            heading: HeadingDrift::new(&poser.skeleton),
            settings,
        })
    }

    /// New sampling settings (λ, steps, refinement, …) from the next frame on. A change of the
    /// sampler's steps starts a new window there (its states are per step).
    /// Each sensor's heading correction so far, rad (`None` with the correction off).
    pub fn heading_corrections(&self) -> Option<[f32; NUM_SENSORS]> {
        self.settings
            .sample
            .heading_drift
            .then(|| self.heading.corrections())
    }

    /// Each pair's ranging noise as the session reads it, m ([`RangeTrust::noise_sigma`]).
    pub fn pair_noise(&self) -> [f32; NUM_PAIRS] {
        self.range_trust.noise_sigma()
    }

    pub fn settings(&self) -> &OnlineSettings {
        &self.settings
    }

    pub fn set_sample_settings(&mut self, sample: SampleSettings) {
        let steps =
            |s: &SampleSettings| schedule(s, self.poser.model.net.config.diffusion_steps).timesteps;
        if steps(&sample) != steps(&self.settings.sample) {
            self.window = None;
        }
        self.settings.sample = sample;
    }

    /// A new window after the last sampled rows, with a state for every step of the sampler.
    fn start_window(&self) -> Result<Window> {
        let cfg = &self.poser.model.net.config;
        let previous: Vec<[f32; MOTION_DIM]> = self.history.iter().copied().collect();
        let (history, anchor) = self.poser.history(&previous)?;
        let history = history.flatten_all()?.to_vec1::<f32>()?;
        let timesteps = schedule(&self.settings.sample, cfg.diffusion_steps).timesteps;
        let ids: Vec<u32> = timesteps.iter().map(|&t| t as u32).collect();
        let e = self
            .poser
            .model
            .net
            .denoiser
            .step_embedding(&Tensor::new(ids.as_slice(), &Device::Cpu)?, false)?
            .to_vec2::<f32>()?;
        let steps = timesteps
            .into_iter()
            .zip(e)
            .map(|(timestep, e_t)| ChainStep {
                state: self.net.start(&e_t, &history),
                timestep,
                e_t,
            })
            .collect();
        Ok(Window {
            frames: 0,
            anchor,
            steps,
            estimator: self.net.estimator_state(),
        })
    }

    /// Takes the next frame; returns its pose (with a lookahead k, the pose of the frame k
    /// before it, none for the first k frames).
    pub fn push(&mut self, frame: &SensorFrame) -> Result<Option<PosedFrame>> {
        let start = std::time::Instant::now();
        let cfg = &self.poser.model.net.config;
        let f = self.take(frame);
        let predicted = self.last_distances.filter(|_| f.valid_pairs() < NUM_PAIRS);
        let inp = inputs(
            std::slice::from_ref(&f),
            cfg,
            &mut self.tracker,
            predicted.as_ref(),
        );
        // a window ends after the model's window length; a new one starts after its rows
        let window = match self.window.take() {
            Some(w) if w.frames < cfg.window.max(1) => self.window.insert(w),
            _ => {
                let w = self.start_window()?;
                self.window.insert(w)
            }
        };
        let cond = self
            .net
            .condition(&inp.x_imu, &inp.layout, window.estimator.as_mut());
        let oriented = cond.oriented();
        let settings = SampleSettings {
            seed: self.settings.sample.seed.wrapping_add(self.count as u64),
            ..self.settings.sample.clone()
        };
        // noisier orientations: both smoothers over 1/√trust as long, as the offline
        // refinement smooths its correction
        let sigma = self.orientation_noise.sigma();
        let stretch = 1.0 / settings.orientation_trust(sigma).sqrt();
        // each frame is guided on its own: a distance held from the frame before is still the
        // newest evidence for it (the offline window counts each sample once)
        let trust = match settings.noise_aware {
            true => self.range_trust.trust(),
            false => WHOLE_TRUST,
        };
        let guide = Guidance::new(
            &self.poser.skeleton,
            &self.poser.sites,
            std::slice::from_ref(&f),
            cfg.ablation.uses_uwb().then_some(&trust),
            &settings.for_orientation_noise(sigma),
            cfg.window,
            cfg.joint_rotations,
        );
        let model = RowModel {
            net: &self.net,
            cond: &cond,
            steps: RefCell::new(&mut window.steps),
        };
        // the reverse chain over this frame's row; its refinement follows, smoothed
        let chain = SampleSettings {
            refine_steps: 0,
            ..settings.clone()
        };
        let x = sample(
            &model,
            guide.as_ref().map(|g| g as &dyn Guide),
            &[1, 1, MOTION_DIM],
            cfg.diffusion_steps,
            &chain,
            &Device::Cpu,
        )?;
        let mut row = [0.0f32; MOTION_DIM];
        row.copy_from_slice(&x.flatten_all()?.to_vec1::<f32>()?);
        if let Some(g) = guide.as_ref().filter(|_| settings.lambda != 0.0) {
            // a correction counts as far as the ranges it fits are trusted
            let weight = trust.iter().sum::<f32>() / NUM_PAIRS as f32;
            let steps = cfg.diffusion_steps;
            let smoother = (&mut self.correction, stretch);
            refine_row(g, &mut row, &settings, steps, smoother, weight);
        }
        // relative to the window's anchor → absolute
        row[TRANSLATION] += window.anchor.x;
        row[TRANSLATION + 2] += window.anchor.z;
        window.frames += 1;
        if window.frames == 1 {
            self.root_offset = self.continuation_gap(&row);
        }
        self.history.push_back(row);
        while self.history.len() > cfg.history {
            self.history.pop_front();
        }
        for (c, o) in (TRANSLATION..CONTACT).zip(&mut self.root_offset) {
            row[c] += *o;
            *o *= ROOT_OFFSET_DECAY;
        }
        self.count += 1;
        // the newest pose fills the pairs the next frame misses
        let (local_rot, root, _) = self.poser.decode(&row);
        let pose = crate::body::forward_kinematics(&self.poser.skeleton, &local_rot, root);
        if self.settings.sample.heading_drift {
            self.heading.observe(&f, &pose);
        }
        let posed = site_distances(&self.poser.sites.positions(&pose));
        self.last_distances = Some(posed);
        self.range_trust.push(&f, &posed);
        let k = self.settings.lookahead;
        if k == 0 {
            self.poses.apply(&mut row, stretch);
            let frame = self.count - 1;
            let posed = emit(self.poser, frame, &row, (inp.pairs[0], oriented), start);
            return Ok(Some(self.held(posed)));
        }
        self.recent.push_back((row, inp.pairs[0], oriented));
        if self.recent.len() > 2 * k + 1 {
            self.recent.pop_front();
        }
        Ok(self.count.checked_sub(k + 1).map(|centre| {
            let posed = self.centred(centre, start);
            self.held(posed)
        }))
    }

    /// A new frame as the driver reads it: sanitized, its headings corrected, its orientation
    /// noise counted and filtered.
    fn take(&mut self, frame: &SensorFrame) -> SensorFrame {
        let (mut f, _) = frame.sanitized();
        if self.settings.sample.heading_drift {
            f = self.heading.correct(&f);
        }
        self.orientation_noise.push(&f);
        if self.settings.sample.orientation_filter {
            let sigma = self.orientation_noise.sigma();
            self.orientation_filter.apply(&mut f, sigma, TURN_CHANGE);
        }
        f
    }

    /// `posed` with its root on the path of the feet in contact ([`ContactRoot`]).
    fn held(&mut self, mut posed: PosedFrame) -> PosedFrame {
        let p = &mut posed.pose;
        p.root = self
            .contact_root
            .apply(&self.poser.skeleton, &p.local_rot, p.contacts, p.root);
        posed
    }

    /// The poses still waiting for frames after them: the sequence has ended.
    pub fn finish(&mut self) -> Vec<PosedFrame> {
        let start = std::time::Instant::now();
        let k = self.settings.lookahead;
        let first = self.count.saturating_sub(k);
        let out = (first..self.count)
            .map(|c| {
                let posed = self.centred(c, start);
                self.held(posed)
            })
            .collect();
        self.recent.clear();
        out
    }

    /// The pose of frame `centre` (one of `recent`), smoothed over the rows up to the lookahead
    /// on either side that exist.
    fn centred(&self, centre: usize, start: std::time::Instant) -> PosedFrame {
        let half = self.weights.len() / 2;
        let r = half.min(self.settings.lookahead);
        let first = self.count - self.recent.len();
        let rows = centre.saturating_sub(r).max(first)..(centre + r + 1).min(self.count);
        let (mut row, layout, oriented) = self.recent[centre - first];
        let mut sum = [0.0f32; CONTACT];
        let mut total = 0.0;
        for f in rows {
            let w = self.weights[half + f - centre];
            for (s, v) in sum.iter_mut().zip(&self.recent[f - first].0) {
                *s += w * v;
            }
            total += w;
        }
        for (x, s) in row.iter_mut().zip(sum) {
            *x = s / total;
        }
        emit(self.poser, centre, &row, (layout, oriented), start)
    }

    /// How far a window's first row (absolute root) lands from where the rows before it were
    /// heading (the last one plus its step): the emitted root carries this offset, fading out, so
    /// that a new window does not show as a step of the root.
    fn continuation_gap(&self, first: &[f32; MOTION_DIM]) -> [f32; 3] {
        let n = self.history.len();
        if n < 2 {
            return [0.0; 3];
        }
        let (a, b) = (&self.history[n - 2], &self.history[n - 1]);
        std::array::from_fn(|i| {
            let c = TRANSLATION + i;
            b[c] + (b[c] - a[c]) - first[c]
        })
    }
}

/// The posed frame of `poser`'s row, with its layouts (canonical pair, oriented) and the time
/// since `start`.
fn emit(
    poser: &Poser,
    frame: usize,
    row: &[f32; MOTION_DIM],
    (layout, oriented): (Option<LayoutPair>, [Vec3; NUM_SENSORS]),
    start: std::time::Instant,
) -> PosedFrame {
    let (local_rot, root, contacts) = poser.decode(row);
    PosedFrame {
        frame,
        pose: FramePose {
            local_rot,
            root,
            contacts,
            inference_ms: (start.elapsed().as_secs_f64() * 1000.0) as f32,
        },
        layout,
        oriented,
    }
}

/// The guidance's refinement of a sampled row over `steps` diffusion steps: its correction
/// smoothed over the rows before (by `smoother`, `stretch` times its design's lag) and added at
/// `weight`: on noisy ranges the correction shakes the pose more than it fixes it, so it is
/// weighed by the ranges' trust.
fn refine_row(
    guide: &Guidance,
    row: &mut [f32; MOTION_DIM],
    settings: &SampleSettings,
    steps: usize,
    (smoother, stretch): (&mut Smoother, f32),
    weight: f32,
) {
    let mut correction = *row;
    refine(guide, &mut correction, 1, settings, steps);
    for (c, x) in correction.iter_mut().zip(row.iter()) {
        *c -= x;
    }
    smoother.apply(&mut correction, stretch);
    for (x, c) in row.iter_mut().zip(&correction) {
        *x += weight * c;
    }
}

/// A causal second-order smoother: two exponential stages of weight `w` over the `channels` of
/// each row (lag 2(1 − w)/w frames). At the lag of one stage it passes far less of the
/// frame-to-frame noise (at the highest frequency (w/(2 − w))² against w/(2 − w)); on 60
/// validation clips with `uip` noise the online jitter fell by a quarter for the same JPE.
struct Smoother {
    w: f32,
    channels: std::ops::Range<usize>,
    stages: Option<[[f32; MOTION_DIM]; 2]>,
}

impl Smoother {
    fn new(w: f32, channels: std::ops::Range<usize>) -> Self {
        Smoother {
            w: w.clamp(0.0, 1.0),
            channels,
            stages: None,
        }
    }

    /// Takes the next row and writes it smoothed, over `stretch` (≥ 1) times the design's lag;
    /// the first row passes as it is.
    fn apply(&mut self, row: &mut [f32; MOTION_DIM], stretch: f32) {
        // (1 − w′)/w′ = stretch · (1 − w)/w
        let w = self.w / (self.w + stretch * (1.0 - self.w));
        let [a, b] = self.stages.get_or_insert([*row, *row]);
        for c in self.channels.clone() {
            a[c] = w * row[c] + (1.0 - w) * a[c];
            b[c] = w * a[c] + (1.0 - w) * b[c];
            row[c] = b[c];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_smoother_keeps_a_constant_and_damps_frame_to_frame_noise_to_its_design() {
        let w = ONLINE_SMOOTHING;
        let mut s = Smoother::new(w, 0..2);
        let mut last = 0.0;
        for n in 0..200 {
            // channel 0 alternates ±1 (the highest frequency), channel 1 stays, channel 2 is
            // outside the smoothed channels
            let mut row = [0.0f32; MOTION_DIM];
            row[0] = if n % 2 == 0 { 1.0 } else { -1.0 };
            row[1] = 0.7;
            row[2] = n as f32;
            s.apply(&mut row, 1.0);
            assert!((row[1] - 0.7).abs() < 1e-6 && row[2] == n as f32);
            last = row[0];
        }
        let design = (w / (2.0 - w)).powi(2);
        assert!((last.abs() - design).abs() < 1e-3, "{last} vs {design}");
    }

    #[test]
    fn a_stretched_smoother_lags_a_ramp_by_the_stretch_times_the_design() {
        let w = ONLINE_SMOOTHING;
        for stretch in [1.0, 1.8] {
            let mut s = Smoother::new(w, 0..1);
            let mut lag = 0.0;
            for n in 0..400 {
                let mut row = [0.0f32; MOTION_DIM];
                row[0] = n as f32;
                s.apply(&mut row, stretch);
                lag = n as f32 - row[0];
            }
            let design = stretch * 2.0 * (1.0 - w) / w;
            assert!(
                (lag - design).abs() < 1e-3,
                "stretch {stretch}: lag {lag} vs {design}"
            );
        }
    }
}
