//! Offline export's column logging: a block of frames goes to Rerun as whole columns, one
//! `send_columns` per entity, with rows only at the frames where the entity has data.

use super::{
    FRAME_TIMELINE, GT_CLASS, MDS_OFFSET, PRED_CLASS, SENSOR_TIMELINE, entity, heat, pair_name,
};
use crate::body::fk::Pose;
use crate::body::sensors::{
    NUM_PAIRS, NUM_SENSORS, PAIRS, SENSOR_NAMES, SensorSites, site_distances,
};
use crate::body::skeleton::NUM_JOINTS;
use crate::layout::LayoutPair;
use crate::record::recording::{FrameMetrics, Recording};
use crate::signals::SensorFrame;
use glam::Vec3;
use rerun::{Arrows3D, LineStrips3D, Points3D, Rgba32, Scalars, TimeColumn};
use std::ops::Range;

/// What one frame contributes to each entity.
pub(super) struct FrameContent {
    pub(super) gt: Option<[Vec3; NUM_JOINTS]>,
    pub(super) pred: Option<[Vec3; NUM_JOINTS]>,
    pub(super) sensors: Option<[Vec3; NUM_SENSORS]>,
    pub(super) axes: Vec<(Vec3, Vec3, Rgba32)>,
    pub(super) pairs: Vec<([Vec3; 2], Rgba32)>,
    pub(super) layout: Option<LayoutPair>,
    pub(super) metrics: Option<FrameMetrics>,
    pub(super) measured: [Option<f32>; NUM_PAIRS],
    pub(super) predicted: [Option<f32>; NUM_PAIRS],
}

pub(super) fn content(
    frame: &SensorFrame,
    gt: Option<&Pose>,
    pred: Option<&Pose>,
    layout: Option<LayoutPair>,
    metrics: Option<FrameMetrics>,
    sites: &SensorSites,
) -> FrameContent {
    let body = pred.or(gt);
    let s = body.map(|p| sites.positions(p));
    let mut axes = Vec::new();
    if let Some(s) = &s {
        for k in 0..NUM_SENSORS {
            if frame.imu_valid[k] {
                let q = frame.ori[k];
                axes.push((s[k], q * Vec3::X * 0.1, Rgba32::from_rgb(240, 60, 60)));
                axes.push((s[k], q * Vec3::Y * 0.1, Rgba32::from_rgb(60, 240, 60)));
                axes.push((s[k], q * Vec3::Z * 0.1, Rgba32::from_rgb(70, 110, 255)));
            }
        }
    }
    let predicted_d = pred.map(|p| site_distances(&sites.positions(p)));
    let mut pairs = Vec::new();
    if let Some(s) = &s {
        for (k, &(i, j)) in PAIRS.iter().enumerate() {
            if !frame.uwb_valid[k] {
                continue;
            }
            let color = match &predicted_d {
                Some(d) => heat((d[k] - frame.dist[k]).abs(), 0.10),
                None => Rgba32::from_rgb(150, 150, 150),
            };
            pairs.push(([s[i], s[j]], color));
        }
    }
    FrameContent {
        gt: gt.map(|p| p.joints),
        pred: pred.map(|p| p.joints),
        sensors: s,
        axes,
        pairs,
        layout,
        metrics,
        measured: std::array::from_fn(|k| frame.uwb_valid[k].then_some(frame.dist[k])),
        predicted: std::array::from_fn(|k| predicted_d.map(|d| d[k])),
    }
}

/// Frames `range` of a recording with their contents, numbered from `base` on the frame
/// timeline.
pub(super) struct Block<'a> {
    pub stream: &'a rerun::RecordingStream,
    pub rec: &'a Recording,
    pub range: Range<usize>,
    pub base: usize,
    pub contents: Vec<FrameContent>,
}

impl Block<'_> {
    pub fn send(&self) -> Result<(), super::RerunError> {
        self.skeletons()?;
        self.sensors()?;
        self.axes_and_pairs()?;
        self.layouts()?;
        self.scores()?;
        self.distances()?;
        self.inference()
    }

    fn content(&self, f: usize) -> &FrameContent {
        &self.contents[f - self.range.start]
    }

    /// The frames whose content has `what`.
    fn rows(&self, what: impl Fn(&FrameContent) -> bool) -> Vec<usize> {
        self.range
            .clone()
            .filter(|&f| what(self.content(f)))
            .collect()
    }

    fn times(&self, rows: &[usize]) -> [TimeColumn; 2] {
        let start = self.range.start;
        [
            TimeColumn::new_sequence(
                FRAME_TIMELINE,
                rows.iter().map(|&f| (self.base + f - start) as i64),
            ),
            TimeColumn::new_duration_secs(
                SENSOR_TIMELINE,
                rows.iter().map(|&f| self.rec.frames[f].time),
            ),
        ]
    }

    fn scalar(
        &self,
        path: String,
        rows: &[usize],
        values: Vec<f64>,
    ) -> Result<(), super::RerunError> {
        if !rows.is_empty() {
            self.stream.send_columns(
                path,
                self.times(rows),
                Scalars::new(values).columns_of_unit_batches()?,
            )?;
        }
        Ok(())
    }

    /// The ground-truth and predicted skeletons, as keypoints of the annotation context.
    fn skeletons(&self) -> Result<(), super::RerunError> {
        for (path, class, gt) in [
            (entity::GT_SKELETON, GT_CLASS, true),
            (entity::PRED_SKELETON, PRED_CLASS, false),
        ] {
            let joints = |c: &FrameContent| if gt { c.gt } else { c.pred };
            let rows = self.rows(|c| joints(c).is_some());
            if rows.is_empty() {
                continue;
            }
            let n = rows.len() * NUM_JOINTS;
            let pts: Vec<[f32; 3]> = rows
                .iter()
                .flat_map(|&f| joints(self.content(f)).expect("a row has joints"))
                .map(|v| v.to_array())
                .collect();
            let cols = Points3D::update_fields()
                .with_positions(pts)
                .with_class_ids(std::iter::repeat_n(class, n))
                .with_keypoint_ids((0..n).map(|k| (k % NUM_JOINTS) as u16))
                .with_radii(std::iter::repeat_n(0.025f32, n))
                .columns(std::iter::repeat_n(NUM_JOINTS, rows.len()))?;
            self.stream.send_columns(path, self.times(&rows), cols)?;
        }
        Ok(())
    }

    /// The sensors at their sites on the body drawn, labelled.
    fn sensors(&self) -> Result<(), super::RerunError> {
        let rows = self.rows(|c| c.sensors.is_some());
        if rows.is_empty() {
            return Ok(());
        }
        let n = rows.len() * NUM_SENSORS;
        let pts: Vec<[f32; 3]> = rows
            .iter()
            .flat_map(|&f| self.content(f).sensors.expect("a row has sensors"))
            .map(|v| v.to_array())
            .collect();
        let cols = Points3D::update_fields()
            .with_positions(pts)
            .with_radii(std::iter::repeat_n(0.03f32, n))
            .with_colors(std::iter::repeat_n(Rgba32::from_rgb(90, 150, 255), n))
            .with_labels((0..n).map(|k| SENSOR_NAMES[k % NUM_SENSORS]))
            .columns(std::iter::repeat_n(NUM_SENSORS, rows.len()))?;
        self.stream
            .send_columns(entity::SENSORS, self.times(&rows), cols)?;
        Ok(())
    }

    /// Each sensor's orientation axes and the UWB pairs coloured by |d̂ − d|, at every frame.
    fn axes_and_pairs(&self) -> Result<(), super::RerunError> {
        let all: Vec<usize> = self.range.clone().collect();
        let c = &self.contents;
        let cols = Arrows3D::update_fields()
            .with_origins(c.iter().flat_map(|c| c.axes.iter().map(|a| a.0.to_array())))
            .with_vectors(c.iter().flat_map(|c| c.axes.iter().map(|a| a.1.to_array())))
            .with_colors(c.iter().flat_map(|c| c.axes.iter().map(|a| a.2)))
            .columns(c.iter().map(|c| c.axes.len()))?;
        self.stream
            .send_columns(entity::SENSOR_AXES, self.times(&all), cols)?;
        let cols = LineStrips3D::update_fields()
            .with_strips(
                c.iter()
                    .flat_map(|c| c.pairs.iter().map(|p| p.0.map(|v| v.to_array()))),
            )
            .with_colors(c.iter().flat_map(|c| c.pairs.iter().map(|p| p.1)))
            .columns(c.iter().map(|c| c.pairs.len()))?;
        self.stream
            .send_columns(entity::UWB_PAIRS, self.times(&all), cols)?;
        Ok(())
    }

    /// The MDS layout and its mirrored candidate, beside the body.
    fn layouts(&self) -> Result<(), super::RerunError> {
        let rows = self.rows(|c| c.layout.is_some());
        if rows.is_empty() {
            return Ok(());
        }
        let n = rows.len() * NUM_SENSORS;
        for (path, mirrored, color) in [
            (entity::MDS_LAYOUT, false, Rgba32::from_rgb(90, 150, 255)),
            (entity::MDS_MIRRORED, true, Rgba32::from_rgb(150, 150, 150)),
        ] {
            let pts: Vec<[f32; 3]> = rows
                .iter()
                .flat_map(|&f| {
                    let l = self.content(f).layout.expect("a row has a layout");
                    if mirrored { l.mirrored } else { l.resolved }
                })
                .map(|v| (v + MDS_OFFSET).to_array())
                .collect();
            let cols = Points3D::update_fields()
                .with_positions(pts)
                .with_colors(std::iter::repeat_n(color, n))
                .with_radii(std::iter::repeat_n(0.03f32, n))
                .columns(std::iter::repeat_n(NUM_SENSORS, rows.len()))?;
            self.stream.send_columns(path, self.times(&rows), cols)?;
        }
        Ok(())
    }

    /// The per-frame metrics the recording carries.
    fn scores(&self) -> Result<(), super::RerunError> {
        let scores = &self.rec.scores;
        let rows: Vec<usize> = self.range.clone().filter(|&f| f < scores.len()).collect();
        let metric = |name: &str, value: fn(&FrameMetrics) -> f32| {
            self.scalar(
                format!("{}/{name}", entity::METRICS),
                &rows,
                rows.iter().map(|&f| value(&scores[f]) as f64).collect(),
            )
        };
        metric("jpe_cm", |m| m.jpe_cm)?;
        metric("sip_deg", |m| m.sip_deg)?;
        metric("uwb_violation_cm", |m| m.uwb_violation_cm)
    }

    /// Each pair's measured distance and the one the predicted pose implies.
    fn distances(&self) -> Result<(), super::RerunError> {
        for k in 0..NUM_PAIRS {
            for (which, predicted) in [("measured", false), ("predicted", true)] {
                let value = |c: &FrameContent| {
                    if predicted {
                        c.predicted[k]
                    } else {
                        c.measured[k]
                    }
                };
                let rows = self.rows(|c| value(c).is_some());
                let values = rows
                    .iter()
                    .filter_map(|&f| value(self.content(f)).map(f64::from))
                    .collect();
                self.scalar(
                    format!("{}/{}/{which}", entity::DISTANCE, pair_name(k)),
                    &rows,
                    values,
                )?;
            }
        }
        Ok(())
    }

    /// The poser's time per frame and its λ.
    fn inference(&self) -> Result<(), super::RerunError> {
        let Some(p) = &self.rec.prediction else {
            return Ok(());
        };
        let rows: Vec<usize> = self
            .range
            .clone()
            .filter(|&f| f < p.inference_ms.len())
            .collect();
        self.scalar(
            entity::INFERENCE_MS.into(),
            &rows,
            rows.iter().map(|&f| p.inference_ms[f] as f64).collect(),
        )?;
        self.scalar(
            entity::LAMBDA.into(),
            &rows,
            vec![p.settings.lambda as f64; rows.len()],
        )
    }
}
