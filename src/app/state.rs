//! The app's plain state: the open recording, the timeline, what to show, the model settings and
//! the runs. Panels read and change it; nothing here draws.

use super::body_mesh::BodyMesh;
use super::worker::RunResult;
use crate::body::fk::Pose;
use crate::body::motion::Motion;
use crate::body::sensors::NUM_PAIRS;
use crate::eval::{FrameMetrics, SequenceMetrics};
use crate::layout::{LayoutPair, LayoutTracker};
use crate::record::Recording;
use crate::settings::SampleSettings;
use crate::signals::SensorFrame;
use glam::Vec3;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// A recording as the app holds it: its frames and ground truth are shared with the worker, the
/// rest (metadata, gaps, a stored prediction) stays in `recording`. Poses are computed from the
/// motions when drawn (FK costs well under a microsecond), so memory per frame stays small.
pub struct Loaded {
    pub path: PathBuf,
    /// The recording without its frames and ground truth (they are the fields below).
    pub recording: Recording,
    pub frames: Arc<Vec<SensorFrame>>,
    pub ground_truth: Option<Arc<Motion>>,
    /// The MDS layouts of the measured distances, per frame (before any run).
    pub layouts: Vec<Option<LayoutPair>>,
    /// The runs of frames without any UWB distance (the timeline marks them).
    pub no_uwb: Vec<Range<usize>>,
    /// The runs of frames with an IMU sample the receiver made up (interpolated or held), where
    /// the recording says (the timeline marks them).
    pub filled_imu: Vec<Range<usize>>,
    /// What a partial sensor set lacks for the whole recording, said over the viewport: the
    /// sites with no IMU sample in any frame, and whether no frame has a UWB distance.
    pub missing: Option<String>,
    /// The UWB pairs' distances between the ground truth's sensor sites, per frame; made the
    /// first time a pair's curve is drawn.
    pub gt_site_distances: std::sync::OnceLock<Vec<Option<[f32; NUM_PAIRS]>>>,
}

impl Loaded {
    pub fn new(path: &Path, mut recording: Recording) -> Self {
        let mut tracker = LayoutTracker::default();
        let layouts = recording
            .frames
            .iter()
            .map(|f| tracker.push(&f.dist, &f.uwb_valid, None).layouts)
            .collect();
        let no_uwb = runs(recording.frames.iter().map(|f| f.valid_pairs() == 0));
        let filled_imu = runs(recording.origins.iter().map(|o| {
            use crate::signals::SampleOrigin::{Held, Interpolated};
            o.imu.iter().any(|x| matches!(x, Interpolated | Held))
        }));
        let missing = missing_banner(&recording.frames);
        Loaded {
            path: path.to_owned(),
            missing,
            gt_site_distances: Default::default(),
            frames: Arc::new(std::mem::take(&mut recording.frames)),
            ground_truth: recording.ground_truth.take().map(Arc::new),
            layouts,
            no_uwb,
            filled_imu,
            recording,
        }
    }

    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    pub fn fps(&self) -> f32 {
        self.ground_truth
            .as_ref()
            .map_or(crate::body::motion::MODEL_FPS, |m| m.fps)
    }

    pub fn duration_s(&self) -> f64 {
        crate::record::recording::duration_s(&self.frames, self.fps())
    }

    /// The ground-truth pose of frame `f`.
    pub fn gt_site_distances(&self) -> Option<&[Option<[f32; NUM_PAIRS]>]> {
        let gt = self.ground_truth.as_ref()?;
        Some(
            self.gt_site_distances
                .get_or_init(|| site_distances(gt, None)),
        )
    }

    pub fn gt_pose(&self, f: usize) -> Option<Pose> {
        self.ground_truth
            .as_ref()
            .filter(|m| f < m.len())
            .map(|m| m.pose(crate::body::Skeleton::smpl_male(), f))
    }

    /// The whole recording again (for saving).
    pub fn to_recording(&self) -> Recording {
        Recording {
            frames: self.frames.as_ref().clone(),
            ground_truth: self.ground_truth.as_deref().cloned(),
            ..self.recording.clone()
        }
    }
}

/// A finished (or partly finished) run of the poser, ready to draw.
#[derive(Clone)]
pub struct Run {
    /// The model that posed it.
    pub model: String,
    pub settings: SampleSettings,
    pub motion: Motion,
    /// Which frames hold a pose of this run (a preview covers only the focus window).
    pub posed: Vec<bool>,
    pub oriented: Vec<[Vec3; crate::body::sensors::NUM_SENSORS]>,
    pub per_frame: Vec<FrameMetrics>,
    pub summary: Option<SequenceMetrics>,
    pub seconds: f64,
    pub imu_only_frames: usize,
    /// The UWB pairs' distances between this run's sensor sites, per frame (None where not
    /// posed); made the first time a pair's curve is drawn.
    pub site_distances: std::sync::OnceLock<Vec<Option<[f32; NUM_PAIRS]>>>,
    /// Each joint's error against the ground truth (cm), per frame; made the first time the
    /// per-joint heatmap is drawn.
    pub joint_errors: std::sync::OnceLock<Vec<Option<[f32; crate::body::skeleton::NUM_JOINTS]>>>,
}

impl Run {
    /// The pose of frame `f`.
    pub fn pose(&self, f: usize) -> Pose {
        self.motion.pose(crate::body::Skeleton::smpl_male(), f)
    }

    /// Per frame, each joint's error against `truth` (cm), where this run posed the frame.
    pub fn joint_errors(
        &self,
        truth: &Motion,
    ) -> &[Option<[f32; crate::body::skeleton::NUM_JOINTS]>] {
        self.joint_errors.get_or_init(|| {
            let skel = crate::body::Skeleton::smpl_male();
            let m = &self.motion;
            (0..m.len().min(truth.len()))
                .map(|f| {
                    self.posed[f].then(|| {
                        crate::eval::metrics::frame_joint_errors_cm(
                            (&m.local_rot[f], m.root[f]),
                            (&truth.local_rot[f], truth.root[f]),
                            skel,
                        )
                    })
                })
                .collect()
        })
    }

    pub fn site_distances(&self) -> &[Option<[f32; NUM_PAIRS]>] {
        self.site_distances
            .get_or_init(|| site_distances(&self.motion, Some(&self.posed)))
    }

    pub fn from_result(r: RunResult, frames: usize, previous: Option<&Run>) -> Run {
        let seq = r.sequence;
        match r.partial {
            None => Run {
                model: r.model,
                posed: vec![true; seq.motion.len()],
                motion: seq.motion,
                oriented: seq.oriented,
                per_frame: r.per_frame,
                summary: r.summary,
                seconds: seq.seconds,
                imu_only_frames: seq.imu_only_frames,
                settings: r.settings,
                site_distances: Default::default(),
                joint_errors: Default::default(),
            },
            Some(range) => {
                // patch the preview window into the previous run (or into an empty one)
                let mut run = match previous.filter(|p| p.motion.len() == frames) {
                    Some(p) => Run {
                        model: r.model.clone(),
                        settings: r.settings.clone(),
                        motion: p.motion.clone(),
                        posed: p.posed.clone(),
                        oriented: p.oriented.clone(),
                        per_frame: p.per_frame.clone(),
                        summary: None,
                        seconds: seq.seconds,
                        imu_only_frames: p.imu_only_frames,
                        site_distances: Default::default(),
                        joint_errors: Default::default(),
                    },
                    None => Run {
                        model: r.model.clone(),
                        settings: r.settings.clone(),
                        motion: Motion::new(
                            60.0,
                            vec![[glam::Quat::IDENTITY; 24]; frames],
                            vec![Vec3::ZERO; frames],
                        ),
                        posed: vec![false; frames],
                        oriented: vec![[Vec3::ZERO; crate::body::sensors::NUM_SENSORS]; frames],
                        per_frame: vec![FrameMetrics::default(); frames],
                        summary: None,
                        seconds: seq.seconds,
                        imu_only_frames: 0,
                        site_distances: Default::default(),
                        joint_errors: Default::default(),
                    },
                };
                for (k, f) in range.enumerate() {
                    run.motion.local_rot[f] = seq.motion.local_rot[k];
                    run.motion.root[f] = seq.motion.root[k];
                    run.posed[f] = true;
                    run.oriented[f] = seq.oriented[k];
                    run.per_frame[f] = r.per_frame[k];
                }
                run
            }
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Timeline {
    pub frame: usize,
    pub playing: bool,
    pub speed: f32,
    /// Seconds of playback not yet turned into frames.
    pub carry: f64,
    /// Frames `[a, b]` that playback repeats (set with `[` and `]`).
    pub loop_range: Option<(usize, usize)>,
}

impl Default for Timeline {
    fn default() -> Self {
        Timeline {
            frame: 0,
            playing: false,
            speed: 1.0,
            carry: 0.0,
            loop_range: None,
        }
    }
}

impl Timeline {
    pub fn advance(&mut self, dt: f64, fps: f32, frames: usize) {
        if !self.playing || frames == 0 {
            return;
        }
        self.carry += dt * self.speed as f64 * fps as f64;
        let step = self.carry.floor() as usize;
        self.carry -= step as f64;
        self.frame = match self.loop_range {
            Some((a, b)) if a <= b && b < frames => {
                // from outside the loop playback jumps into it
                let from = if (a..=b).contains(&self.frame) {
                    self.frame
                } else {
                    a
                };
                a + (from - a + step) % (b - a + 1)
            }
            _ => (self.frame + step) % frames,
        };
    }

    pub fn seek(&mut self, frame: usize, frames: usize) {
        self.frame = frame.min(frames.saturating_sub(1));
        self.carry = 0.0;
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Arrangement {
    Overlaid,
    SideBySide,
}

#[derive(Clone, Debug, PartialEq)]
pub struct ViewOptions {
    pub show_gt: bool,
    pub show_pred: bool,
    pub arrangement: Arrangement,
    pub color_by_error: bool,
    pub show_sensors: bool,
    pub show_accel: bool,
    pub show_uwb: bool,
    /// |d̂ − d| drawn fully red and labelled from here on, cm.
    pub uwb_threshold_cm: f32,
    pub follow_root: bool,
    /// Draw the skinned SMPL body instead of the bones (when a model file is loaded).
    pub show_mesh: bool,
    /// Which runs the viewport and the plots show (keys A and B).
    pub runs: RunsShown,
    /// The top-down trajectory plot in the model panel.
    pub show_trajectory: bool,
}

/// Run A is the current run, B the one before it (another λ, another model).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum RunsShown {
    #[default]
    A,
    B,
    Both,
}

impl Default for ViewOptions {
    fn default() -> Self {
        ViewOptions {
            show_gt: true,
            show_pred: true,
            arrangement: Arrangement::SideBySide,
            color_by_error: true,
            show_sensors: true,
            show_accel: false,
            show_uwb: true,
            uwb_threshold_cm: 5.0,
            follow_root: true,
            show_mesh: true,
            runs: RunsShown::A,
            show_trajectory: false,
        }
    }
}

#[derive(Clone, Debug)]
pub struct ModelState {
    pub settings: SampleSettings,
    /// Re-run whenever a setting changes (the visible window first).
    pub live: bool,
    pub running: Option<u64>,
    pub progress: f32,
}

pub struct AppState {
    pub loaded: Option<Loaded>,
    pub timeline: Timeline,
    pub view: ViewOptions,
    pub model: ModelState,
    pub current: Option<Run>,
    /// The user's SMPL model, for drawing the skinned body.
    pub body_mesh: Option<BodyMesh>,
    /// The run before the current one, so a change of λ shows its effect in numbers.
    pub previous: Option<Run>,
    pub error: Option<String>,
    pub status: String,
    /// The UWB pair whose distances over time the timeline plots.
    pub pair: Option<usize>,
    /// Whether the timeline shows the per-joint error heatmap.
    pub joint_heatmap: bool,
}

impl AppState {
    /// The run the viewport draws as the prediction, and a second one drawn beside it when
    /// both are asked for (B falls back to A while there is no previous run).
    pub fn shown_runs(&self) -> (Option<&Run>, Option<&Run>) {
        let (a, b) = (self.current.as_ref(), self.previous.as_ref());
        match self.view.runs {
            RunsShown::A => (a, None),
            RunsShown::B => (b.or(a), None),
            RunsShown::Both => (a, b),
        }
    }

    pub fn new(settings: SampleSettings) -> Self {
        AppState {
            loaded: None,
            timeline: Timeline::default(),
            view: ViewOptions::default(),
            model: ModelState {
                settings,
                live: true,
                running: None,
                progress: 0.0,
            },
            current: None,
            body_mesh: None,
            previous: None,
            error: None,
            status: String::new(),
            pair: None,
            joint_heatmap: false,
        }
    }

    pub fn frames(&self) -> usize {
        self.loaded.as_ref().map_or(0, |l| l.len())
    }

    /// Replaces the open recording with one made ready by [`Opened::prepare`]; a recording that
    /// already holds a prediction shows it.
    pub fn open(&mut self, opened: Opened) {
        let Opened { loaded, run } = opened;
        self.current = run;
        self.previous = None;
        self.timeline = Timeline::default();
        self.status = format!("opened {} ({} frames)", loaded.path.display(), loaded.len());
        self.loaded = Some(loaded);
        self.error = None;
    }
}

/// A recording made ready to show: its layouts computed and, where it holds a prediction, that
/// prediction scored. The work is a file job's (seconds for a long recording), not the UI's.
pub struct Opened {
    loaded: Loaded,
    run: Option<Run>,
}

impl Opened {
    /// The run of the recording's stored prediction, if it has one.
    pub fn into_run(self) -> Option<Run> {
        self.run
    }

    pub fn prepare(path: &Path, recording: Recording) -> Self {
        let loaded = Loaded::new(path, recording);
        let run = loaded.recording.prediction.as_ref().map(|p| {
            let skel = crate::body::Skeleton::smpl_male();
            let sites = crate::body::SensorSites::from_offsets(skel);
            let per_frame = crate::eval::per_frame(
                &p.motion,
                loaded.ground_truth.as_deref(),
                Some(&loaded.frames),
                skel,
                &sites,
            );
            let summary = loaded.ground_truth.as_deref().map(|g| {
                crate::eval::evaluate_sequence(
                    "recording",
                    &p.motion,
                    g,
                    Some(&loaded.frames),
                    skel,
                    &sites,
                )
            });
            Run {
                model: p.model.clone(),
                settings: p.settings.clone(),
                posed: vec![true; p.motion.len()],
                motion: p.motion.clone(),
                oriented: vec![[Vec3::ZERO; crate::body::sensors::NUM_SENSORS]; p.motion.len()],
                per_frame,
                summary,
                seconds: p.inference_ms.iter().map(|&m| m as f64).sum::<f64>() / 1000.0,
                imu_only_frames: 0,
                site_distances: Default::default(),
                joint_errors: Default::default(),
            }
        });
        Opened { loaded, run }
    }
}

/// Per frame, the distances of the UWB pairs between a motion's sensor sites (the sites the
/// guidance and the evaluation use), where `posed` says the frame has a pose.
fn site_distances(motion: &Motion, posed: Option<&[bool]>) -> Vec<Option<[f32; NUM_PAIRS]>> {
    let skel = crate::body::Skeleton::smpl_male();
    let sites = crate::body::SensorSites::from_offsets(skel);
    (0..motion.len())
        .map(|f| {
            posed
                .is_none_or(|p| p.get(f).copied().unwrap_or(false))
                .then(|| {
                    crate::body::sensors::site_distances(&sites.positions(&motion.pose(skel, f)))
                })
        })
        .collect()
}

/// `"No sensor at lw, rw, head and no UWB: posed from the others (missing sensors grey)"`, or
/// `None` for a full set.
fn missing_banner(frames: &[SensorFrame]) -> Option<String> {
    use crate::body::sensors::{NUM_SENSORS, SENSOR_NAMES};
    if frames.is_empty() {
        return None;
    }
    let sites: Vec<&str> = (0..NUM_SENSORS)
        .filter(|&s| frames.iter().all(|f| !f.imu_valid[s]))
        .map(|s| SENSOR_NAMES[s])
        .collect();
    let no_uwb = frames.iter().all(|f| f.valid_pairs() == 0);
    let what = match (sites.is_empty(), no_uwb) {
        (true, false) => return None,
        (true, true) => "No UWB in this recording".to_string(),
        (false, false) => format!("No sensor at {}", sites.join(", ")),
        (false, true) => format!("No sensor at {} and no UWB", sites.join(", ")),
    };
    Some(format!(
        "{what}: posed from what is there (missing sensors grey); see docs/partial-sensor-sets.md for what each costs"
    ))
}

/// The runs of consecutive frames for which `flags` is true, so a marker is one rectangle per run.
fn runs(flags: impl Iterator<Item = bool>) -> Vec<Range<usize>> {
    let mut out: Vec<Range<usize>> = Vec::new();
    for (k, on) in flags.enumerate() {
        match out.last_mut() {
            Some(r) if on && r.end == k => r.end = k + 1,
            _ if on => out.push(k..k + 1),
            _ => {}
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn playback_wraps_inside_a_loop_and_jumps_into_it() {
        let mut t = Timeline {
            frame: 5,
            playing: true,
            loop_range: Some((10, 14)),
            ..Default::default()
        };
        t.advance(1.0 / 60.0, 60.0, 100);
        assert_eq!(t.frame, 11, "from outside the loop into it");
        for want in [12, 13, 14, 10, 11] {
            t.advance(1.0 / 60.0, 60.0, 100);
            assert_eq!(t.frame, want);
        }
        t.loop_range = None;
        t.frame = 99;
        t.advance(1.0 / 60.0, 60.0, 100);
        assert_eq!(t.frame, 0);
    }

    #[test]
    fn runs_merge_consecutive_frames() {
        let flags = [false, true, true, false, true, false, false, true];
        assert_eq!(runs(flags.into_iter()), vec![1..3, 4..5, 7..8]);
        assert!(runs([false; 3].into_iter()).is_empty());
    }

    #[test]
    fn frames_with_a_made_up_imu_sample_are_marked() {
        use crate::signals::{SampleOrigin, SampleOrigins, SensorFrame};
        let mut origins = vec![SampleOrigins::default(); 8];
        origins[2].imu[1] = SampleOrigin::Interpolated;
        origins[3].imu[4] = SampleOrigin::Held;
        origins[6].imu[0] = SampleOrigin::Missing; // a gap, not a made-up sample
        let rec = Recording {
            frames: vec![SensorFrame::empty(0.0); 8],
            origins,
            ..Default::default()
        };
        let loaded = Loaded::new(Path::new("live.mcap"), rec);
        assert_eq!(loaded.filled_imu, vec![2..4]);
        // a recording that does not say marks nothing
        let plain = Loaded::new(Path::new("synth.mcap"), Recording::default());
        assert!(plain.filled_imu.is_empty());
    }
}
