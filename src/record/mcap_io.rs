//! Writing recordings as MCAP: chunked, zstd-compressed, indexed, protobuf messages with their
//! schemas embedded. `log_time` is the receive time and `publish_time` the capture time (ns),
//! both non-decreasing. The writer can be fed frame by frame and flushed (a finished chunk reaches
//! the disk), so a process that dies leaves every flushed chunk readable (`mcap_read` reads it).

use super::foxglove_geometry as geo;
use super::latched::{Failure, Latched};
use super::proto;
use super::recording::FrameMetrics;
use super::recording::{GapMark, Metadata};
use super::topics;
use crate::body::fk::forward_kinematics;
use crate::body::motion::FramePose;
use crate::body::sensors::SensorSites;
use crate::body::skeleton::{NUM_JOINTS, Skeleton};
use crate::signals::{SampleOrigins, SensorFrame};
use foxglove::Encode;
use glam::{Quat, Vec3};
use prost::Message;
use std::collections::BTreeMap;
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("{file}: {msg}")]
    Io { file: PathBuf, msg: String },
    #[error("{file}: not a readable recording: {msg}")]
    Corrupt { file: PathBuf, msg: String },
    /// Readable, but without what the caller needs of it.
    #[error("{file}: {msg}")]
    Lacks { file: PathBuf, msg: String },
    #[error("{file}: channel {topic}: message {index} does not decode as {schema}: {msg}")]
    Message {
        file: PathBuf,
        topic: String,
        index: usize,
        schema: String,
        msg: String,
    },
}

pub fn ns(seconds: f64) -> u64 {
    (seconds.max(0.0) * 1e9).round() as u64
}

fn quat_wxyz(q: Quat) -> [f32; 4] {
    [q.w, q.x, q.y, q.z]
}

pub(super) fn wxyz_quat(v: &[f32]) -> Quat {
    Quat::from_xyzw(v[1], v[2], v[3], v[0])
}

struct Channels {
    imu: u16,
    uwb: u16,
    gt_pose: u16,
    pred_pose: u16,
    score: u16,
    gaps: u16,
    settings: u16,
    estimates: u16,
    tf: u16,
    gt_skeleton: u16,
    pred_skeleton: u16,
    sensors: u16,
    uwb_pairs: u16,
    raw: u16,
}

/// Writes a recording incrementally.
pub struct RecordingWriter<W: Write + Seek> {
    w: Option<mcap::Writer<Latched<W>>>,
    /// The first I/O error under the writer, until it is reported.
    failure: Failure,
    ch: Channels,
    seq: u32,
    skel: Skeleton,
    sites: SensorSites,
    bones: [Vec3; NUM_JOINTS],
    /// Last sensor frame written, for the sensor poses and UWB lines drawn with each pose.
    last_frame: Option<SensorFrame>,
    /// The caller's frame number that is this file's frame 0 (a live recording resumed into a
    /// new file continues the session's numbering; the file counts from 0).
    first_frame: u64,
    /// Whether a predicted pose has carried the settings yet (the first does; changes come as
    /// their own messages).
    settings_written: bool,
}

impl RecordingWriter<BufWriter<std::fs::File>> {
    pub fn create(path: &Path, metadata: &Metadata) -> Result<Self, RecordError> {
        let f = std::fs::File::create(path).map_err(|e| RecordError::Io {
            file: path.to_owned(),
            msg: format!("cannot create: {e}"),
        })?;
        Self::new(BufWriter::new(f), metadata).map_err(|e| match e {
            RecordError::Io { msg, .. } => RecordError::Io {
                file: path.to_owned(),
                msg,
            },
            other => other,
        })
    }
}

/// A write error, with its causes (a full disk shows as the OS error under the writer's own).
/// An I/O error of a writer; the caller names the file.
impl From<std::io::Error> for RecordError {
    fn from(e: std::io::Error) -> Self {
        io_err(e)
    }
}

fn io_err(e: impl std::error::Error) -> RecordError {
    let mut msg = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        msg = format!("{msg}: {c}");
        cause = c.source();
    }
    RecordError::Io {
        file: PathBuf::new(),
        msg,
    }
}

impl<W: Write + Seek> RecordingWriter<W> {
    pub fn new(out: W, metadata: &Metadata) -> Result<Self, RecordError> {
        let failure = Failure::default();
        let out = Latched::new(out, failure.clone());
        let mut w = mcap::WriteOptions::new()
            .profile("ultrapose")
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(256 * 1024))
            .create(out)
            .map_err(io_err)?;
        let ours = |w: &mut mcap::Writer<Latched<W>>, name: &str| {
            w.add_schema(name, "protobuf", proto::DESCRIPTOR)
                .map_err(io_err)
        };
        let fox = |w: &mut mcap::Writer<Latched<W>>, s: Option<foxglove::Schema>| {
            let s = s.expect("foxglove schemas are known");
            w.add_schema(&s.name, &s.encoding, &s.data).map_err(io_err)
        };
        let s_imu = ours(&mut w, "ultrapose.ImuFrame")?;
        let s_uwb = ours(&mut w, "ultrapose.UwbMatrix")?;
        let s_pose = ours(&mut w, "ultrapose.BodyPose")?;
        let s_score = ours(&mut w, "ultrapose.FrameScore")?;
        let s_gap = ours(&mut w, "ultrapose.Gap")?;
        let s_settings = ours(&mut w, "ultrapose.SettingsChange")?;
        let s_estimates = ours(&mut w, "ultrapose.SensorEstimates")?;
        let s_raw = ours(&mut w, "ultrapose.RawPacket")?;
        let s_tf = fox(&mut w, foxglove::schemas::FrameTransforms::get_schema())?;
        let s_scene = fox(&mut w, foxglove::schemas::SceneUpdate::get_schema())?;
        let s_poses = fox(&mut w, foxglove::schemas::PosesInFrame::get_schema())?;
        let empty = BTreeMap::new();
        let mut chan = |schema: u16, topic: &str| {
            w.add_channel(schema, topic, "protobuf", &empty)
                .map_err(io_err)
        };
        let ch = Channels {
            imu: chan(s_imu, topics::IMU)?,
            uwb: chan(s_uwb, topics::UWB)?,
            gt_pose: chan(s_pose, topics::GT_POSE)?,
            pred_pose: chan(s_pose, topics::PRED_POSE)?,
            score: chan(s_score, topics::PRED_SCORE)?,
            gaps: chan(s_gap, topics::GAPS)?,
            settings: chan(s_settings, topics::SETTINGS)?,
            estimates: chan(s_estimates, topics::ESTIMATES)?,
            tf: chan(s_tf, topics::TF)?,
            gt_skeleton: chan(s_scene, topics::GT_SKELETON)?,
            pred_skeleton: chan(s_scene, topics::PRED_SKELETON)?,
            sensors: chan(s_poses, topics::SENSORS)?,
            uwb_pairs: chan(s_scene, topics::UWB_PAIRS)?,
            raw: chan(s_raw, topics::RAW_PACKETS)?,
        };
        for (name, map) in metadata {
            w.write_metadata(&mcap::records::Metadata {
                name: name.clone(),
                metadata: map.clone(),
            })
            .map_err(io_err)?;
        }
        let skel = Skeleton::smpl_male().clone();
        let sites = SensorSites::from_offsets(&skel);
        let bones = std::array::from_fn(|j| skel.bone(j));
        // a file that could not take the header's records fails here
        checked(&failure, ())?;
        Ok(RecordingWriter {
            w: Some(w),
            failure,
            ch,
            seq: 0,
            skel,
            sites,
            bones,
            last_frame: None,
            first_frame: 0,
            settings_written: false,
        })
    }

    /// This file starts at the caller's frame `frame`: every frame number given is written less
    /// `frame`.
    pub fn continuing_from(mut self, frame: u64) -> Self {
        self.first_frame = frame;
        self
    }

    /// A caller's frame number as this file counts it.
    fn frame(&self, index: u64) -> u64 {
        index.saturating_sub(self.first_frame)
    }

    fn put(
        &mut self,
        channel: u16,
        log_ns: u64,
        publish_ns: u64,
        data: &[u8],
    ) -> Result<(), RecordError> {
        self.seq += 1;
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: self.seq,
            log_time: log_ns,
            publish_time: publish_ns,
        };
        let put = self.writer().write_to_known_channel(&header, data);
        checked(&self.failure, put.map_err(io_err)?)
    }

    fn writer(&mut self) -> &mut mcap::Writer<Latched<W>> {
        self.w.as_mut().expect("writer open")
    }

    fn put_fox(
        &mut self,
        channel: u16,
        log_ns: u64,
        publish_ns: u64,
        msg: &impl Encode,
    ) -> Result<(), RecordError> {
        let mut buf = Vec::new();
        msg.encode(&mut buf).map_err(io_err)?;
        self.put(channel, log_ns, publish_ns, &buf)
    }

    /// One sensor frame (IMU block and UWB matrix), with how each sample was made where known.
    /// `receive_ns` = when it arrived.
    pub fn write_frame(
        &mut self,
        index: u64,
        f: &SensorFrame,
        origins: Option<&SampleOrigins>,
        receive_ns: u64,
    ) -> Result<(), RecordError> {
        let t = ns(f.time);
        let index = self.frame(index);
        let imu = proto::ImuFrame {
            frame: index,
            sensor_time: f.time,
            orientation_wxyz: f.ori.iter().flat_map(|q| quat_wxyz(*q)).collect(),
            acceleration: f.acc.iter().flat_map(|a| a.to_array()).collect(),
            valid: f.imu_valid.to_vec(),
            origin: origins.map_or(Vec::new(), |o| o.imu.map(|x| x as u8).to_vec()),
        };
        let uwb = proto::UwbMatrix {
            frame: index,
            sensor_time: f.time,
            distance: f.dist.to_vec(),
            valid: f.uwb_valid.to_vec(),
            origin: origins.map_or(Vec::new(), |o| o.uwb.map(|x| x as u8).to_vec()),
        };
        self.put(self.ch.imu, receive_ns, t, &imu.encode_to_vec())?;
        self.put(self.ch.uwb, receive_ns, t, &uwb.encode_to_vec())?;
        self.last_frame = Some(*f);
        Ok(())
    }

    /// The pose message; `p` is the pose's forward kinematics.
    fn body_pose(
        index: u64,
        time: f64,
        local: &[Quat; NUM_JOINTS],
        root: Vec3,
        p: &crate::body::fk::Pose,
    ) -> proto::BodyPose {
        proto::BodyPose {
            frame: index,
            sensor_time: time,
            local_rotation_wxyz: local.iter().flat_map(|q| quat_wxyz(*q)).collect(),
            root_position: root.to_array().to_vec(),
            joint_position: p.joints.iter().flat_map(|j| j.to_array()).collect(),
            ..Default::default()
        }
    }

    /// A ground-truth pose, with its joint frames and skeleton for Foxglove.
    pub fn write_ground_truth(
        &mut self,
        index: u64,
        time: f64,
        receive_ns: u64,
        local: &[Quat; NUM_JOINTS],
        root: Vec3,
    ) -> Result<(), RecordError> {
        let t = ns(time);
        let p = forward_kinematics(&self.skel, local, root);
        let msg = Self::body_pose(self.frame(index), time, local, root, &p);
        self.put(self.ch.gt_pose, receive_ns, t, &msg.encode_to_vec())?;
        self.put_fox(
            self.ch.tf,
            receive_ns,
            t,
            &geo::joint_transforms("gt", local, root, &self.bones, t),
        )?;
        self.put_fox(
            self.ch.gt_skeleton,
            receive_ns,
            t,
            &geo::skeleton_scene("gt", &p, geo::rgba(0.2, 0.8, 0.3, 1.0), t),
        )?;
        if let Some(f) = self.last_frame {
            let sites = self.sites.positions(&p);
            self.put_fox(
                self.ch.sensors,
                receive_ns,
                t,
                &geo::sensor_poses(&sites, &f.ori, t),
            )?;
        }
        Ok(())
    }

    /// A predicted pose with the time that produced it (and, the file's first, the settings), its
    /// skeleton, and the UWB pairs coloured by how far the pose's sensor distances are from the measured ones.
    #[allow(clippy::too_many_arguments)]
    pub fn write_prediction(
        &mut self,
        index: u64,
        time: f64,
        receive_ns: u64,
        pose: &FramePose,
        settings: &proto::PoseSettings,
    ) -> Result<(), RecordError> {
        let t = ns(time);
        let (local, root) = (&pose.local_rot, pose.root);
        let p = forward_kinematics(&self.skel, local, root);
        let mut msg = Self::body_pose(self.frame(index), time, local, root, &p);
        msg.contact = pose.contacts.to_vec();
        if !std::mem::replace(&mut self.settings_written, true) {
            msg.settings = Some(settings.clone());
        }
        msg.inference_ms = pose.inference_ms;
        self.put(self.ch.pred_pose, receive_ns, t, &msg.encode_to_vec())?;
        self.put_fox(
            self.ch.tf,
            receive_ns,
            t,
            &geo::joint_transforms("pred", local, root, &self.bones, t),
        )?;
        self.put_fox(
            self.ch.pred_skeleton,
            receive_ns,
            t,
            &geo::skeleton_scene("pred", &p, geo::rgba(1.0, 0.55, 0.1, 1.0), t),
        )?;
        if let Some(f) = self.last_frame {
            let sites = self.sites.positions(&p);
            let viol = f.uwb_violations(&sites);
            self.put_fox(
                self.ch.uwb_pairs,
                receive_ns,
                t,
                &geo::uwb_pairs_scene(&sites, &viol, 0.10, t),
            )?;
        }
        Ok(())
    }

    pub fn write_score(
        &mut self,
        index: u64,
        time: f64,
        receive_ns: u64,
        s: &FrameMetrics,
    ) -> Result<(), RecordError> {
        let msg = proto::FrameScore {
            frame: self.frame(index),
            sensor_time: time,
            jpe_cm: s.jpe_cm,
            sip_deg: s.sip_deg,
            uwb_violation_cm: s.uwb_violation_cm,
        };
        self.put(self.ch.score, receive_ns, ns(time), &msg.encode_to_vec())
    }

    pub fn write_gap(&mut self, gap: &GapMark, receive_ns: u64) -> Result<(), RecordError> {
        let msg = proto::Gap {
            frame: self.frame(gap.frame),
            sensor_time: gap.sensor_time,
            frames: gap.frames,
            what: gap.what.clone(),
        };
        self.put(
            self.ch.gaps,
            receive_ns,
            ns(gap.sensor_time),
            &msg.encode_to_vec(),
        )
    }

    /// A live datagram as it arrived (`receive_ns`, from `source`, in the session's `batch`),
    /// before fusion.
    pub fn write_raw(
        &mut self,
        receive_ns: u64,
        source: &str,
        (device, sequence, batch): (u16, u32, u64),
        datagram: &[u8],
    ) -> Result<(), RecordError> {
        let msg = proto::RawPacket {
            receive_ns,
            source: source.to_owned(),
            device: device as u32,
            sequence,
            datagram: datagram.to_vec(),
            batch,
        };
        self.put(self.ch.raw, receive_ns, receive_ns, &msg.encode_to_vec())
    }

    /// A metadata record written mid-file (a calibration made during a live session): readers
    /// keep the last record of a name, so this one replaces what the header said.
    pub fn write_metadata(
        &mut self,
        name: &str,
        map: &BTreeMap<String, String>,
    ) -> Result<(), RecordError> {
        let written = self.writer().write_metadata(&mcap::records::Metadata {
            name: name.to_owned(),
            metadata: map.clone(),
        });
        checked(&self.failure, written.map_err(io_err)?)
    }

    /// The poses from `frame` on are made with `settings`.
    pub fn write_settings_change(
        &mut self,
        frame: u64,
        sensor_time: f64,
        receive_ns: u64,
        settings: &proto::PoseSettings,
    ) -> Result<(), RecordError> {
        let msg = proto::SettingsChange {
            frame: self.frame(frame),
            sensor_time,
            settings: Some(settings.clone()),
        };
        self.put(
            self.ch.settings,
            receive_ns,
            ns(sensor_time),
            &msg.encode_to_vec(),
        )
    }

    /// What the session's estimators had learnt of the sensors by `e.frame`.
    pub fn write_estimates(
        &mut self,
        e: &super::recording::SensorEstimates,
        receive_ns: u64,
    ) -> Result<(), RecordError> {
        let msg = proto::SensorEstimates {
            frame: self.frame(e.frame),
            sensor_time: e.sensor_time,
            heading_drift_deg: e.heading_drift_deg.map_or(Vec::new(), |d| d.to_vec()),
            pair_noise_cm: e.pair_noise_cm.to_vec(),
        };
        self.put(
            self.ch.estimates,
            receive_ns,
            ns(e.sensor_time),
            &msg.encode_to_vec(),
        )
    }

    /// Ends the current chunk and pushes it to the file: everything written so far survives a
    /// crash.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        let flushed = self.writer().flush();
        checked(&self.failure, flushed.map_err(io_err)?)
    }

    /// Writes the summary (indexes, statistics) and the footer.
    pub fn finish(mut self) -> Result<W, RecordError> {
        let mut w = self.w.take().expect("writer open");
        w.finish().map_err(io_err)?;
        // the footer may still sit in the file's buffer
        let mut out = w.into_inner();
        out.flush().map_err(io_err)?;
        checked(&self.failure, ())?;
        Ok(out.inner)
    }
}

/// `ok`, unless the file under the writer failed ([`Latched`]): then that error.
fn checked<T>(failure: &Failure, ok: T) -> Result<T, RecordError> {
    match failure.lock().expect("not poisoned").take() {
        Some(e) => Err(io_err(e)),
        None => Ok(ok),
    }
}
