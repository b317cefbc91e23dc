//! Logging recordings to Rerun (a `.rrd` file, a spawned viewer or a running one). The entity
//! tree mirrors the MCAP topics: `/world/{gt,pred}/skeleton` (keypoints of a static annotation
//! context), `/world/sensors` with their orientation axes, `/world/uwb/pairs` coloured by
//! |d̂ − d|, `/world/mds/{layout,mirrored}`, `/plots/…` scalars and `/events` text. Every row
//! carries the `frame` and `sensor_time` timelines. Offline export sends whole columns at once;
//! live logging sends one frame at a time through the same per-frame content.

use super::recording::FrameMetrics;
use super::recording::{GapMark, Recording, SensorEstimates, SettingsChange};
use crate::body::fk::Pose;
use crate::body::sensors::{NUM_PAIRS, NUM_SENSORS, PAIRS, SENSOR_NAMES, SensorSites};
use crate::body::skeleton::{JOINT_NAMES, NUM_JOINTS, PARENTS, Skeleton};
use crate::layout::{LayoutPair, LayoutTracker};
use crate::signals::SensorFrame;
mod columns;

use columns::content;
use glam::Vec3;
use rerun::{Arrows3D, LineStrips3D, Points3D, Rgba32, Scalars, TextLog};
use std::path::PathBuf;

pub mod entity {
    pub const WORLD: &str = "/world";
    pub const GT_SKELETON: &str = "/world/gt/skeleton";
    pub const PRED_SKELETON: &str = "/world/pred/skeleton";
    pub const SENSORS: &str = "/world/sensors";
    pub const SENSOR_AXES: &str = "/world/sensors/axes";
    pub const UWB_PAIRS: &str = "/world/uwb/pairs";
    pub const MDS_LAYOUT: &str = "/world/mds/layout";
    pub const MDS_MIRRORED: &str = "/world/mds/mirrored";
    pub const METRICS: &str = "/plots/metrics";
    pub const DISTANCE: &str = "/plots/distance";
    pub const INFERENCE_MS: &str = "/plots/inference_ms";
    pub const LAMBDA: &str = "/plots/lambda";
    pub const ESTIMATES: &str = "/plots/estimates";
    pub const EVENTS: &str = "/events";
}

/// What went wrong logging to Rerun: the target could not be opened, or the stream refused a
/// row.
#[derive(Debug, thiserror::Error)]
pub enum RerunError {
    #[error("{}: cannot write Rerun recording: {reason}", file.display())]
    File { file: PathBuf, reason: String },
    #[error("cannot spawn a Rerun viewer (is `rerun` on PATH?): {0}")]
    Spawn(rerun::RecordingStreamError),
    #[error("cannot connect to a Rerun viewer: {0}")]
    Connect(rerun::RecordingStreamError),
    #[error("logging to Rerun: {0}")]
    Stream(#[from] rerun::RecordingStreamError),
    #[error("logging to Rerun: {0}")]
    Serialize(#[from] rerun::SerializationError),
    #[error("flushing the Rerun stream: {0}")]
    Flush(String),
}

pub const FRAME_TIMELINE: &str = "frame";
pub const SENSOR_TIMELINE: &str = "sensor_time";

const GT_CLASS: u16 = 0;
const PRED_CLASS: u16 = 1;
/// The MDS layouts are drawn this far to the side of the world origin, so they do not sit
/// inside the body.
const MDS_OFFSET: Vec3 = Vec3::new(-1.5, 1.0, 0.0);

pub enum Target {
    File(PathBuf),
    /// Spawn a viewer (the `rerun` executable on PATH).
    Spawn,
    /// Connect to a running viewer (default address when `None`).
    Connect(Option<String>),
}

/// Frames per block of columns.
pub const BLOCK_FRAMES: usize = 3600;

/// What block-wise logging carries from one block to the next.
#[derive(Default)]
pub struct BlockState {
    tracker: LayoutTracker,
    next_frame: usize,
    outage_start: Option<(usize, f64)>,
    /// (frame, sensor time, frames) of each UWB outage.
    outages: Vec<(usize, f64, usize)>,
    prediction_note: Option<(f64, String)>,
}

fn pair_name(k: usize) -> String {
    let (i, j) = PAIRS[k];
    format!("{}-{}", SENSOR_NAMES[i], SENSOR_NAMES[j])
}

fn heat(v: f32, scale: f32) -> Rgba32 {
    let t = (v / scale).clamp(0.0, 1.0);
    let (r, g) = if t < 0.5 {
        (2.0 * t, 0.85)
    } else {
        (1.0, 0.85 * (2.0 - 2.0 * t))
    };
    Rgba32::from_rgb((r * 255.0) as u8, (g * 255.0) as u8, 50)
}

pub struct RerunLogger {
    pub rec: rerun::RecordingStream,
    sites: SensorSites,
    skel: Skeleton,
    /// A file's final name, while the log goes to its temporary (after the stream, so the
    /// stream closes the file before an unfinished one is removed).
    staged: Option<crate::staged::Staged>,
}

impl RerunLogger {
    pub fn new(target: Target) -> Result<Self, RerunError> {
        let b = rerun::RecordingStreamBuilder::new("ultrapose");
        let staged = match &target {
            Target::File(p) => Some(crate::staged::Staged::new(p)),
            _ => None,
        };
        let rec = match target {
            Target::File(p) => {
                b.save(crate::staged::temporary(&p))
                    .map_err(|e| RerunError::File {
                        file: p.clone(),
                        reason: e.to_string(),
                    })?
            }
            Target::Spawn => b.spawn().map_err(RerunError::Spawn)?,
            Target::Connect(addr) => match addr {
                Some(a) => b.connect_grpc_opts(a).map_err(RerunError::Connect)?,
                None => b.connect_grpc().map_err(RerunError::Connect)?,
            },
        };
        let logger = RerunLogger {
            rec,
            sites: SensorSites::from_offsets(Skeleton::smpl_male()),
            skel: Skeleton::smpl_male().clone(),
            staged,
        };
        logger.statics()?;
        Ok(logger)
    }

    fn statics(&self) -> Result<(), RerunError> {
        let rec = &self.rec;
        rec.log_static("/", &rerun::ViewCoordinates::RIGHT_HAND_Y_UP())?;
        let keypoints: Vec<rerun::AnnotationInfo> = JOINT_NAMES
            .iter()
            .enumerate()
            .map(|(i, n)| (i as u16, *n).into())
            .collect();
        let connections: Vec<rerun::KeypointPair> = (1..NUM_JOINTS)
            .map(|j| (PARENTS[j].unwrap() as u16, j as u16).into())
            .collect();
        let class = |id: u16, name: &str, color: Rgba32| rerun::ClassDescription {
            info: (id, name, color).into(),
            keypoint_annotations: keypoints.clone(),
            keypoint_connections: connections.clone(),
        };
        rec.log_static(
            entity::WORLD,
            &rerun::AnnotationContext::new([
                class(GT_CLASS, "ground truth", Rgba32::from_rgb(77, 199, 107)),
                class(PRED_CLASS, "prediction", Rgba32::from_rgb(250, 148, 41)),
            ]),
        )?;
        use rerun::blueprint::{
            Blueprint, BlueprintActivation, Horizontal, Spatial3DView, TextLogView, TimeSeriesView,
            Vertical,
        };
        let bp = Blueprint::new(Horizontal::new([
            Spatial3DView::new("body").with_origin(entity::WORLD).into(),
            Vertical::new([
                TimeSeriesView::new("errors")
                    .with_origin(entity::METRICS)
                    .into(),
                TimeSeriesView::new("UWB distances")
                    .with_origin(entity::DISTANCE)
                    .into(),
                TimeSeriesView::new("inference time")
                    .with_origin(entity::INFERENCE_MS)
                    .into(),
                TimeSeriesView::new("sensor estimates")
                    .with_origin(entity::ESTIMATES)
                    .into(),
                TextLogView::new("events")
                    .with_origin(entity::EVENTS)
                    .into(),
            ])
            .into(),
        ]));
        bp.send(
            rec,
            BlueprintActivation {
                make_active: true,
                make_default: true,
            },
        )?;
        Ok(())
    }

    fn set_time(&self, frame: usize, t: f64) {
        self.rec.set_time_sequence(FRAME_TIMELINE, frame as i64);
        self.rec.set_duration_secs(SENSOR_TIMELINE, t);
    }

    /// An entry in `/events`.
    pub fn event(&self, frame: usize, t: f64, text: &str, warn: bool) -> Result<(), RerunError> {
        self.set_time(frame, t);
        let level = if warn {
            rerun::TextLogLevel::WARN
        } else {
            rerun::TextLogLevel::INFO
        };
        self.rec
            .log(entity::EVENTS, &TextLog::new(text).with_level(level))?;
        Ok(())
    }

    /// What a live session's estimators had learnt of the sensors by `e.frame`: each sensor's
    /// heading drift taken off (degrees) and each pair's ranging noise (cm), as scalars.
    pub fn log_estimates(&self, e: &SensorEstimates) -> Result<(), RerunError> {
        self.set_time(e.frame as usize, e.sensor_time);
        for (s, deg) in e.heading_drift_deg.iter().flatten().enumerate() {
            let path = format!(
                "{}/heading_drift_deg/{}",
                entity::ESTIMATES,
                SENSOR_NAMES[s]
            );
            self.rec.log(path, &Scalars::single(*deg as f64))?;
        }
        for (k, cm) in e.pair_noise_cm.iter().enumerate() {
            let path = format!("{}/pair_noise_cm/{}", entity::ESTIMATES, pair_name(k));
            self.rec.log(path, &Scalars::single(*cm as f64))?;
        }
        Ok(())
    }

    /// One live frame (the app's and live capture's path).
    #[allow(clippy::too_many_arguments)]
    pub fn log_frame(
        &self,
        index: usize,
        frame: &SensorFrame,
        gt: Option<&Pose>,
        pred: Option<&Pose>,
        layout: Option<LayoutPair>,
        metrics: Option<FrameMetrics>,
        inference_ms: Option<f32>,
        lambda: Option<f32>,
    ) -> Result<(), RerunError> {
        let c = content(frame, gt, pred, layout, metrics, &self.sites);
        self.set_time(index, frame.time);
        let rec = &self.rec;
        if let Some(j) = c.gt {
            rec.log(entity::GT_SKELETON, &skeleton_points(&j, GT_CLASS))?;
        }
        if let Some(j) = c.pred {
            rec.log(entity::PRED_SKELETON, &skeleton_points(&j, PRED_CLASS))?;
        }
        if let Some(s) = c.sensors {
            rec.log(entity::SENSORS, &sensor_points(&s))?;
        }
        rec.log(
            entity::SENSOR_AXES,
            &Arrows3D::from_vectors(c.axes.iter().map(|a| a.1.to_array()))
                .with_origins(c.axes.iter().map(|a| a.0.to_array()))
                .with_colors(c.axes.iter().map(|a| a.2)),
        )?;
        rec.log(
            entity::UWB_PAIRS,
            &LineStrips3D::new(c.pairs.iter().map(|p| p.0.map(|v| v.to_array())))
                .with_colors(c.pairs.iter().map(|p| p.1)),
        )?;
        if let Some(l) = c.layout {
            rec.log(
                entity::MDS_LAYOUT,
                &layout_points(&l.resolved, Rgba32::from_rgb(90, 150, 255)),
            )?;
            rec.log(
                entity::MDS_MIRRORED,
                &layout_points(&l.mirrored, Rgba32::from_rgb(150, 150, 150)),
            )?;
        }
        if let Some(m) = c.metrics {
            rec.log(
                format!("{}/jpe_cm", entity::METRICS),
                &Scalars::single(m.jpe_cm as f64),
            )?;
            rec.log(
                format!("{}/sip_deg", entity::METRICS),
                &Scalars::single(m.sip_deg as f64),
            )?;
            rec.log(
                format!("{}/uwb_violation_cm", entity::METRICS),
                &Scalars::single(m.uwb_violation_cm as f64),
            )?;
        }
        for k in 0..NUM_PAIRS {
            if let Some(d) = c.measured[k] {
                rec.log(
                    format!("{}/{}/measured", entity::DISTANCE, pair_name(k)),
                    &Scalars::single(d as f64),
                )?;
            }
            if let Some(d) = c.predicted[k] {
                rec.log(
                    format!("{}/{}/predicted", entity::DISTANCE, pair_name(k)),
                    &Scalars::single(d as f64),
                )?;
            }
        }
        if let Some(ms) = inference_ms {
            rec.log(entity::INFERENCE_MS, &Scalars::single(ms as f64))?;
        }
        if let Some(l) = lambda {
            rec.log(entity::LAMBDA, &Scalars::single(l as f64))?;
        }
        Ok(())
    }

    /// A whole recording, as columns, a block of frames at a time (memory stays bounded by the
    /// block, not the recording's length).
    pub fn log_recording(&self, rec: &Recording) -> Result<(), RerunError> {
        let mut state = BlockState::default();
        for start in (0..rec.frames.len()).step_by(BLOCK_FRAMES) {
            let end = (start + BLOCK_FRAMES).min(rec.frames.len());
            self.log_block(rec, start..end, &mut state)?;
        }
        self.log_events(&state, &rec.gaps, &rec.settings_changes)?;
        rec.estimates.iter().try_for_each(|e| self.log_estimates(e))
    }

    /// Frames `range` of `rec` as columns; `state` carries the layout tracking, the frame
    /// numbering and the events across blocks (a streamed recording arrives as many `rec`s).
    pub fn log_block(
        &self,
        rec: &Recording,
        range: std::ops::Range<usize>,
        state: &mut BlockState,
    ) -> Result<(), RerunError> {
        let base = state.next_frame;
        state.next_frame += range.len();
        if state.prediction_note.is_none()
            && let Some(p) = &rec.prediction
        {
            state.prediction_note = Some((
                rec.frames.first().map_or(0.0, |f| f.time),
                format!(
                    "prediction by {} ({} driver, {} {} steps, λ {})",
                    p.model, p.driver, p.settings.sampler, p.settings.steps, p.settings.lambda
                ),
            ));
        }
        for f in range.clone() {
            let frame = &rec.frames[f];
            match (frame.valid_pairs() == 0, state.outage_start) {
                (true, None) => state.outage_start = Some((base + f - range.start, frame.time)),
                (false, Some((s, t))) => {
                    state.outages.push((s, t, base + f - range.start - s));
                    state.outage_start = None;
                }
                _ => {}
            }
        }
        self.log_columns(rec, range, base, &mut state.tracker)
    }

    /// The recording's events: who predicted it, where its settings changed, its gaps and its
    /// UWB outages.
    pub fn log_events(
        &self,
        state: &BlockState,
        gaps: &[GapMark],
        changes: &[SettingsChange],
    ) -> Result<(), RerunError> {
        if let Some((t, note)) = &state.prediction_note {
            self.event(0, *t, note, false)?;
        }
        for c in changes {
            self.event(
                c.frame as usize,
                c.sensor_time,
                &format!(
                    "settings from here on: {}, {}",
                    c.model,
                    c.settings.summary()
                ),
                false,
            )?;
        }
        for g in gaps {
            self.event(
                g.frame as usize,
                g.sensor_time,
                &format!("gap: {} frames, {}", g.frames, g.what),
                true,
            )?;
        }
        for &(s, t, len) in &state.outages {
            self.event(
                s,
                t,
                &format!("no UWB for {len} frames: IMU-only posing"),
                true,
            )?;
        }
        Ok(())
    }

    /// Frames `range` of `rec`, numbered from `base` on the frame timeline, as whole columns.
    fn log_columns(
        &self,
        rec: &Recording,
        range: std::ops::Range<usize>,
        base: usize,
        tracker: &mut LayoutTracker,
    ) -> Result<(), RerunError> {
        let pose = |m: Option<&crate::body::Motion>, f: usize| -> Option<Pose> {
            m.filter(|m| f < m.len()).map(|m| m.pose(&self.skel, f))
        };
        let contents = range
            .clone()
            .map(|f| {
                let frame = &rec.frames[f];
                let layout = tracker.push(&frame.dist, &frame.uwb_valid, None).layouts;
                content(
                    frame,
                    pose(rec.ground_truth.as_ref(), f).as_ref(),
                    pose(rec.prediction.as_ref().map(|p| &p.motion), f).as_ref(),
                    layout,
                    rec.scores.get(f).copied(),
                    &self.sites,
                )
            })
            .collect();
        columns::Block {
            stream: &self.rec,
            rec,
            range,
            base,
            contents,
        }
        .send()
    }

    pub fn flush(&self) -> Result<(), RerunError> {
        self.rec
            .flush_blocking()
            .map_err(|e| RerunError::Flush(e.to_string()))
    }

    /// Flushes and closes the log; a file is renamed into place only now, complete.
    pub fn finish(self) -> Result<(), RerunError> {
        self.flush()?;
        let RerunLogger { rec, staged, .. } = self;
        // the stream closes its file here
        drop(rec);
        if let Some(s) = staged {
            let file = s.path().to_owned();
            s.commit().map_err(|e| RerunError::File {
                file,
                reason: e.to_string(),
            })?;
        }
        Ok(())
    }
}

fn skeleton_points(j: &[Vec3; NUM_JOINTS], class: u16) -> Points3D {
    Points3D::new(j.iter().map(|v| v.to_array()))
        .with_class_ids([class])
        .with_keypoint_ids(0..NUM_JOINTS as u16)
        .with_radii([0.025])
}

fn sensor_points(s: &[Vec3; NUM_SENSORS]) -> Points3D {
    Points3D::new(s.iter().map(|v| v.to_array()))
        .with_labels(SENSOR_NAMES)
        .with_radii([0.03])
        .with_colors([Rgba32::from_rgb(90, 150, 255)])
}

fn layout_points(l: &[Vec3; NUM_SENSORS], color: Rgba32) -> Points3D {
    Points3D::new(l.iter().map(|v| (*v + MDS_OFFSET).to_array()))
        .with_colors([color])
        .with_radii([0.03])
}
