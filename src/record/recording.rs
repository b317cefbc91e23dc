//! A recording in memory: sensor frames, optional ground-truth and predicted motion, gaps,
//! per-frame scores and capture metadata.

use crate::body::motion::Motion;
use crate::body::sensors::{NUM_PAIRS, NUM_SENSORS};
use crate::settings::{DriverKind, SampleSettings};
use crate::signals::{SampleOrigins, SensorFrame};
use std::collections::BTreeMap;

/// MCAP metadata records by name (`capture`, `provenance`, `model`, …), each a string map.
pub type Metadata = BTreeMap<String, BTreeMap<String, String>>;

#[derive(Clone, Debug, PartialEq)]
pub struct Prediction {
    pub motion: Motion,
    pub contacts: Vec<[f32; 4]>,
    pub model: String,
    pub settings: SampleSettings,
    pub driver: DriverKind,
    pub inference_ms: Vec<f32>,
}

impl Prediction {
    /// What made it.
    pub fn source(&self) -> PoseSource {
        PoseSource {
            model: self.model.clone(),
            driver: self.driver,
            settings: self.settings.clone(),
        }
    }
}

/// What made a predicted pose: the model, the driver and the sampling settings.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PoseSource {
    pub model: String,
    pub driver: DriverKind,
    pub settings: SampleSettings,
}

#[derive(Clone, Debug, PartialEq)]
pub struct GapMark {
    pub frame: u64,
    pub sensor_time: f64,
    pub frames: u32,
    pub what: String,
}

/// The sampling settings changed while posing: the poses from `frame` on were made with
/// `settings` by `model` (a live session's model panel moved, or a stream without UWB went to
/// the IMU-only model).
#[derive(Clone, Debug, PartialEq)]
pub struct SettingsChange {
    pub frame: u64,
    pub sensor_time: f64,
    pub model: String,
    pub settings: SampleSettings,
}

/// What a live session's estimators had learnt of its sensors by `frame`: the heading drift
/// taken off each sensor (degrees, by site; `None` with the correction off) and each pair's
/// ranging noise as the session read it (cm, by pair).
#[derive(Clone, Debug, PartialEq)]
pub struct SensorEstimates {
    pub frame: u64,
    pub sensor_time: f64,
    pub heading_drift_deg: Option<[f32; NUM_SENSORS]>,
    pub pair_noise_cm: [f32; NUM_PAIRS],
}

/// From the first frame's start to the last frame's end.
pub fn duration_s(frames: &[SensorFrame], fps: f32) -> f64 {
    match (frames.first(), frames.last()) {
        (Some(a), Some(b)) => b.time - a.time + 1.0 / fps as f64,
        _ => 0.0,
    }
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct Recording {
    pub metadata: Metadata,
    pub frames: Vec<SensorFrame>,
    pub ground_truth: Option<Motion>,
    pub prediction: Option<Prediction>,
    pub scores: Vec<FrameMetrics>,
    pub gaps: Vec<GapMark>,
    pub settings_changes: Vec<SettingsChange>,
    /// What a live session's estimators learnt of the sensors as it went, by frame.
    pub estimates: Vec<SensorEstimates>,
    /// Receive time of each frame (ns), where it differs from the capture time (live capture).
    pub receive_ns: Vec<u64>,
    /// How each frame's samples were made (live capture); empty where the file does not say.
    pub origins: Vec<SampleOrigins>,
}

impl Recording {
    pub fn fps(&self) -> f32 {
        self.ground_truth
            .as_ref()
            .map_or(crate::body::motion::MODEL_FPS, |m| m.fps)
    }

    pub fn duration_s(&self) -> f64 {
        duration_s(&self.frames, self.fps())
    }

    pub fn set_meta(&mut self, record: &str, key: &str, value: impl Into<String>) {
        self.metadata
            .entry(record.to_owned())
            .or_default()
            .insert(key.to_owned(), value.into());
    }

    pub fn meta(&self, record: &str, key: &str) -> Option<&str> {
        self.metadata
            .get(record)
            .and_then(|m| m.get(key))
            .map(|s| s.as_str())
    }
}

impl Recording {
    /// A recording synthesized from motion: clean sensor frames from the SMPL body, the chosen
    /// noise model applied with `seed`, the motion as ground truth, and the metadata that says so.
    pub fn synthesized(
        motion: &Motion,
        noise: &crate::signals::NoiseModel,
        seed: u64,
        provenance: &[(&str, String)],
    ) -> Recording {
        use crate::body::sensors::{SENSOR_JOINTS, SENSOR_NAMES, SENSOR_OFFSETS, SensorSites};
        use crate::body::skeleton::Skeleton;
        let skel = Skeleton::smpl_male();
        let sites = SensorSites::from_offsets(skel);
        let mut frames = crate::signals::synthesize(motion, skel, &sites);
        if !noise.is_clean() {
            let poses = motion.poses(skel);
            let pos: Vec<_> = poses.iter().map(|p| sites.positions(p)).collect();
            noise.apply(&mut frames, &poses, &pos, seed);
        }
        let mut rec = Recording {
            frames,
            ground_truth: Some(motion.clone()),
            ..Default::default()
        };
        let map: Vec<String> = (0..crate::body::sensors::NUM_SENSORS)
            .map(|s| {
                format!(
                    "{{\"sensor\":\"{}\",\"joint\":{},\"offset_m\":{:?}}}",
                    SENSOR_NAMES[s],
                    SENSOR_JOINTS[s],
                    SENSOR_OFFSETS[s].to_array()
                )
            })
            .collect();
        rec.set_meta("capture", "sensor_map", format!("[{}]", map.join(",")));
        rec.set_meta("capture", "body_shape", "SMPL male, mean shape (beta = 0)");
        rec.set_meta(
            "capture",
            "calibration",
            "none (synthesized: sensors are exactly aligned with their bones)",
        );
        rec.set_meta("capture", "noise_model", noise.to_string());
        rec.set_meta("capture", "seed", seed.to_string());
        rec.set_meta("capture", "fps", motion.fps.to_string());
        rec.set_meta("capture", "source", "synthesized");
        for (k, v) in provenance {
            rec.set_meta("provenance", k, v.clone());
        }
        rec
    }
}

/// A frame's scores as a recording keeps them for plots (the evaluation computes them).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FrameMetrics {
    pub jpe_cm: f32,
    pub sip_deg: f32,
    /// Mean |d̂ − d| over the frame's valid pairs, cm (0 without pairs).
    pub uwb_violation_cm: f32,
}
