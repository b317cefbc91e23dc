//! Reading a recording frame by frame: messages are decoded as they are read and handed on in
//! frame order, so memory is bounded by a reorder window, not by the recording's length. Frame
//! numbers that never arrived become empty (invalid) frames with a gap mark.

use super::mcap_io::{RecordError, ns, wxyz_quat};
use super::mcap_read::{ReadReport, for_each_message_in, open};
use super::pose_settings::pose_source;
use super::proto;
use super::recording::FrameMetrics;
use super::recording::{GapMark, Metadata, PoseSource, SensorEstimates, SettingsChange};
use super::topics;
use crate::body::motion::FramePose;
use crate::body::motion::MODEL_FPS;
use crate::body::sensors::{NUM_PAIRS, NUM_SENSORS};
use crate::body::skeleton::NUM_JOINTS;
use crate::signals::{SampleOrigin, SampleOrigins, SensorFrame};
use glam::{Quat, Vec3};
use prost::Message;
use std::collections::{BTreeMap, HashMap};
use std::io::{Read, Seek};
use std::path::{Path, PathBuf};

/// One frame of a recording, with what the file holds for it.
#[derive(Clone, Debug)]
pub struct StreamedFrame {
    pub index: u64,
    /// Empty (every value invalid) where the file has no sensor data for this frame.
    pub sensor: SensorFrame,
    pub receive_ns: u64,
    pub ground_truth: Option<FramePose>,
    pub prediction: Option<FramePose>,
    pub score: Option<FrameMetrics>,
    /// The prediction's settings, on the first frame with a prediction.
    pub prediction_settings: Option<PoseSource>,
    /// How each sample was made, where the file says (live recordings).
    pub origins: Option<SampleOrigins>,
}

/// What a whole pass over a recording learned besides its frames.
#[derive(Clone, Debug, Default)]
pub struct StreamSummary {
    pub report: ReadReport,
    pub metadata: Metadata,
    /// The file's gap marks and the runs of missing frames, by frame.
    pub gaps: Vec<GapMark>,
    /// Where the sampling settings changed while posing, by frame.
    pub settings_changes: Vec<SettingsChange>,
    /// What a live session's estimators learnt as it went, by frame.
    pub estimates: Vec<SensorEstimates>,
    /// Settings of the first predicted pose.
    pub prediction_settings: Option<PoseSource>,
    pub frames: u64,
    pub has_ground_truth: bool,
    pub has_prediction: bool,
    /// Messages for frames already handed on (the file is out of frame order by more than the
    /// reorder window); they are skipped.
    pub late_messages: usize,
}

/// Frames are handed on once a sensor frame this much newer has arrived (10 s at 60 Hz): far
/// more than any writer of ours reorders.
pub const REORDER_FRAMES: u64 = 600;
/// Frame numbers beyond this are damage, not a recording (60 Hz for four days).
const MAX_FRAME: u64 = 60 * 3600 * 24 * 4;
/// At most an hour of frames may be missing in a row (each becomes an empty frame).
const MAX_MISSING_FRAMES: u64 = 60 * 3600;

#[derive(Default)]
struct Parts {
    imu: Option<(
        f64,
        [Quat; NUM_SENSORS],
        [Vec3; NUM_SENSORS],
        [bool; NUM_SENSORS],
        u64,
    )>,
    uwb: Option<(f64, [f32; NUM_PAIRS], [bool; NUM_PAIRS], u64)>,
    ground_truth: Option<FramePose>,
    prediction: Option<FramePose>,
    score: Option<FrameMetrics>,
    /// Per sensor and per pair, how the sample was made (empty: the file does not say).
    imu_origin: Vec<u8>,
    uwb_origin: Vec<u8>,
}

impl Parts {
    fn has_sensor(&self) -> bool {
        self.imu.is_some() || self.uwb.is_some()
    }
}

/// The reorder buffer and the bookkeeping of frames handed on.
struct Sequencer<F> {
    file: PathBuf,
    buffer: BTreeMap<u64, Parts>,
    next: u64,
    newest_sensor: Option<u64>,
    last_time: f64,
    missing_since: Option<u64>,
    missing_gaps: Vec<GapMark>,
    late: usize,
    /// Settings of the first prediction, until they are handed on with its frame.
    settings: Option<PoseSource>,
    settings_sent: bool,
    has_ground_truth: bool,
    has_prediction: bool,
    /// The file's own gap marks and settings changes, as read.
    file_gaps: Vec<GapMark>,
    settings_changes: Vec<SettingsChange>,
    estimates: Vec<SensorEstimates>,
    on_frame: F,
}

impl<F: FnMut(StreamedFrame) -> Result<(), RecordError>> Sequencer<F> {
    fn corrupt(&self, msg: String) -> RecordError {
        RecordError::Corrupt {
            file: self.file.clone(),
            msg,
        }
    }

    /// The buffered parts of `frame`, or `None` where that frame was already handed on.
    fn parts(&mut self, frame: u64, sensor: bool) -> Result<Option<&mut Parts>, RecordError> {
        let newest = self.newest_sensor.unwrap_or(0);
        if frame > MAX_FRAME || frame > newest + MAX_MISSING_FRAMES + REORDER_FRAMES {
            return Err(self.corrupt(format!(
                "frame number {frame} after frame {newest} (not a recording, or damaged)"
            )));
        }
        if frame < self.next {
            self.late += 1;
            return Ok(None);
        }
        if sensor {
            self.newest_sensor = Some(self.newest_sensor.map_or(frame, |n| n.max(frame)));
        }
        Ok(Some(self.buffer.entry(frame).or_default()))
    }

    /// Hands on every frame up to `upto` (inclusive).
    fn release(&mut self, upto: u64) -> Result<(), RecordError> {
        while self.next <= upto {
            let k = self.next;
            let parts = self.buffer.remove(&k).unwrap_or_default();
            let present = parts.has_sensor();
            let mut sensor = SensorFrame::empty(self.last_time + 1.0 / MODEL_FPS as f64);
            let mut receive = None;
            if let Some((time, ori, acc, valid, log)) = parts.imu {
                sensor.time = time;
                sensor.ori = ori;
                sensor.acc = acc;
                sensor.imu_valid = valid;
                receive = Some(log);
            }
            if let Some((time, dist, valid, log)) = parts.uwb {
                sensor.time = time;
                sensor.dist = dist;
                sensor.uwb_valid = valid;
                receive = receive.or(Some(log));
            }
            if !present && self.missing_since.is_none() {
                self.missing_since = Some(k);
            }
            if present && let Some(s) = self.missing_since.take() {
                self.missing_gaps.push(GapMark {
                    frame: s,
                    sensor_time: sensor.time,
                    frames: (k - s) as u32,
                    what: "frames missing from the file".into(),
                });
            }
            self.last_time = sensor.time;
            self.next += 1;
            self.has_ground_truth |= parts.ground_truth.is_some();
            self.has_prediction |= parts.prediction.is_some();
            let settings = if parts.prediction.is_some() && !self.settings_sent {
                self.settings_sent = true;
                self.settings.clone()
            } else {
                None
            };
            let origins =
                (!parts.imu_origin.is_empty() || !parts.uwb_origin.is_empty()).then(|| {
                    let at = |v: &[u8], i: usize| {
                        SampleOrigin::from_byte(v.get(i).copied().unwrap_or(0))
                    };
                    SampleOrigins {
                        imu: std::array::from_fn(|s| at(&parts.imu_origin, s)),
                        uwb: std::array::from_fn(|k| at(&parts.uwb_origin, k)),
                    }
                });
            (self.on_frame)(StreamedFrame {
                index: k,
                receive_ns: receive.unwrap_or(ns(sensor.time)),
                sensor,
                ground_truth: parts.ground_truth,
                prediction: parts.prediction,
                score: parts.score,
                prediction_settings: settings,
                origins,
            })?;
        }
        Ok(())
    }
}

impl<F: FnMut(StreamedFrame) -> Result<(), RecordError>> Sequencer<F> {
    /// Takes one message: a frame's part into the buffer, or a gap mark or settings change; `bad`
    /// makes the error for a message that does not decode.
    fn take(
        &mut self,
        topic: &str,
        data: &[u8],
        log: u64,
        bad: &dyn Fn(String) -> RecordError,
    ) -> Result<(), RecordError> {
        let decode_error = |e: prost::DecodeError| bad(e.to_string());
        match topic {
            topics::IMU | topics::UWB => self.take_sensors(topic, data, log, bad)?,
            topics::GT_POSE | topics::PRED_POSE => {
                let m = proto::BodyPose::decode(data).map_err(decode_error)?;
                if m.local_rotation_wxyz.len() != 4 * NUM_JOINTS || m.root_position.len() != 3 {
                    return Err(bad("wrong number of values in the pose".into()));
                }
                let mut contact = [0.0; 4];
                for (d, s) in contact.iter_mut().zip(&m.contact) {
                    *d = *s;
                }
                let pose = FramePose {
                    local_rot: std::array::from_fn(|j| wxyz_quat(&m.local_rotation_wxyz[4 * j..])),
                    root: Vec3::from_slice(&m.root_position),
                    contacts: contact,
                    inference_ms: m.inference_ms,
                };
                let gt = topic == topics::GT_POSE;
                if let (false, None, Some(s)) = (gt, &self.settings, &m.settings) {
                    self.settings = Some(pose_source(s).map_err(|e| bad(e.to_string()))?);
                }
                if let Some(p) = self.parts(m.frame, false)? {
                    if gt {
                        p.ground_truth = Some(pose);
                    } else {
                        p.prediction = Some(pose);
                    }
                }
            }
            topics::PRED_SCORE => {
                let m = proto::FrameScore::decode(data).map_err(decode_error)?;
                if let Some(p) = self.parts(m.frame, false)? {
                    p.score = Some(FrameMetrics {
                        jpe_cm: m.jpe_cm,
                        sip_deg: m.sip_deg,
                        uwb_violation_cm: m.uwb_violation_cm,
                    });
                }
            }
            topics::GAPS => {
                let m = proto::Gap::decode(data).map_err(decode_error)?;
                self.file_gaps.push(GapMark {
                    frame: m.frame,
                    sensor_time: m.sensor_time,
                    frames: m.frames,
                    what: m.what,
                });
            }
            topics::SETTINGS => {
                let m = proto::SettingsChange::decode(data).map_err(decode_error)?;
                let s = m.settings.ok_or_else(|| bad("no settings".into()))?;
                let source = pose_source(&s).map_err(|e| bad(e.to_string()))?;
                self.settings_changes.push(SettingsChange {
                    frame: m.frame,
                    sensor_time: m.sensor_time,
                    model: source.model,
                    settings: source.settings,
                });
            }
            topics::ESTIMATES => {
                let m = proto::SensorEstimates::decode(data).map_err(decode_error)?;
                let heading_drift_deg = match m.heading_drift_deg.len() {
                    0 => None,
                    _ => Some(m.heading_drift_deg.try_into().map_err(|_| {
                        bad(format!(
                            "heading drift for other than {NUM_SENSORS} sensors"
                        ))
                    })?),
                };
                let pair_noise_cm = m
                    .pair_noise_cm
                    .try_into()
                    .map_err(|_| bad(format!("ranging noise for other than {NUM_PAIRS} pairs")))?;
                self.estimates.push(SensorEstimates {
                    frame: m.frame,
                    sensor_time: m.sensor_time,
                    heading_drift_deg,
                    pair_noise_cm,
                });
            }
            _ => {}
        }
        Ok(())
    }

    /// An IMU block or a UWB matrix into its frame's parts.
    fn take_sensors(
        &mut self,
        topic: &str,
        data: &[u8],
        log: u64,
        bad: &dyn Fn(String) -> RecordError,
    ) -> Result<(), RecordError> {
        let decode_error = |e: prost::DecodeError| bad(e.to_string());
        let shape = |what: &str| bad(format!("wrong number of values in {what}"));
        if topic == topics::IMU {
            let m = proto::ImuFrame::decode(data).map_err(decode_error)?;
            if m.orientation_wxyz.len() != 4 * NUM_SENSORS
                || m.acceleration.len() != 3 * NUM_SENSORS
                || m.valid.len() != NUM_SENSORS
            {
                return Err(shape("the IMU block"));
            }
            if let Some(p) = self.parts(m.frame, true)? {
                p.imu = Some((
                    m.sensor_time,
                    std::array::from_fn(|s| wxyz_quat(&m.orientation_wxyz[4 * s..])),
                    std::array::from_fn(|s| Vec3::from_slice(&m.acceleration[3 * s..])),
                    std::array::from_fn(|s| m.valid[s]),
                    log,
                ));
                p.imu_origin = m.origin;
            }
        } else {
            let m = proto::UwbMatrix::decode(data).map_err(decode_error)?;
            if m.distance.len() != NUM_PAIRS || m.valid.len() != NUM_PAIRS {
                return Err(shape("the UWB matrix"));
            }
            if let Some(p) = self.parts(m.frame, true)? {
                p.uwb = Some((
                    m.sensor_time,
                    std::array::from_fn(|k| m.distance[k]),
                    std::array::from_fn(|k| m.valid[k]),
                    log,
                ));
                p.uwb_origin = m.origin;
            }
        }
        Ok(())
    }

    /// What the pass found, once every frame is handed on.
    fn summary(self, report: ReadReport, metadata: Metadata) -> StreamSummary {
        let mut gaps = self.file_gaps;
        for g in self.missing_gaps {
            if !gaps.iter().any(|f| f.frame == g.frame) {
                gaps.push(g);
            }
        }
        gaps.sort_by_key(|g| g.frame);
        let mut settings_changes = self.settings_changes;
        settings_changes.sort_by_key(|c| c.frame);
        let mut estimates = self.estimates;
        estimates.sort_by_key(|e| e.frame);
        StreamSummary {
            report,
            metadata,
            gaps,
            settings_changes,
            estimates,
            prediction_settings: self.settings,
            frames: self.next,
            has_ground_truth: self.has_ground_truth,
            has_prediction: self.has_prediction,
            late_messages: self.late,
        }
    }
}

/// Reads `source` and calls `on_frame` for every frame in frame order; `path` names it in errors.
pub fn stream_frames_from(
    source: impl Read + Seek,
    path: &Path,
    on_frame: impl FnMut(StreamedFrame) -> Result<(), RecordError>,
) -> Result<StreamSummary, RecordError> {
    let mut seq = Sequencer {
        file: path.to_owned(),
        buffer: BTreeMap::new(),
        next: 0,
        newest_sensor: None,
        last_time: 0.0,
        missing_since: None,
        missing_gaps: Vec::new(),
        late: 0,
        settings: None,
        settings_sent: false,
        has_ground_truth: false,
        has_prediction: false,
        file_gaps: Vec::new(),
        settings_changes: Vec::new(),
        estimates: Vec::new(),
        on_frame,
    };
    let mut counts: HashMap<String, usize> = HashMap::new();
    let mut metadata: Metadata = BTreeMap::new();
    let report = for_each_message_in(
        source,
        path,
        |topic, schema, log, data| {
            let index = {
                let c = counts.entry(topic.to_owned()).or_default();
                *c += 1;
                *c - 1
            };
            let bad = |msg: String| RecordError::Message {
                file: path.to_owned(),
                topic: topic.to_owned(),
                index,
                schema: schema.to_owned(),
                msg,
            };
            seq.take(topic, data, log, &bad)?;
            if let Some(upto) = seq
                .newest_sensor
                .and_then(|n| n.checked_sub(REORDER_FRAMES))
            {
                seq.release(upto)?;
            }
            Ok(())
        },
        |m| {
            metadata.insert(m.name, m.metadata);
        },
    )?;
    // the rest, up to the last frame with sensor data (poses after it have nothing to pose)
    if let Some(last) = seq.newest_sensor {
        seq.release(last)?;
    }
    Ok(seq.summary(report, metadata))
}

/// As [`stream_frames_from`], from a file; an error of `on_frame` stops the pass and is returned
/// as it is.
pub fn stream_frames<E: From<RecordError>>(
    path: &Path,
    mut on_frame: impl FnMut(StreamedFrame) -> Result<(), E>,
) -> Result<StreamSummary, E> {
    let file = open(path)?;
    let mut failure = None;
    let read = stream_frames_from(std::io::BufReader::new(file), path, |f| {
        on_frame(f).map_err(|e| {
            failure = Some(e);
            RecordError::Io {
                file: path.to_owned(),
                msg: "reading stopped".into(),
            }
        })
    });
    match failure {
        Some(e) => Err(e),
        None => Ok(read?),
    }
}

/// One pass over a file that only gathers its [`StreamSummary`].
pub fn scan_frames(path: &Path) -> Result<StreamSummary, RecordError> {
    stream_frames(path, |_| Ok::<_, RecordError>(()))
}
