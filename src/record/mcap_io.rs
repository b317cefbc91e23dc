//! Writing and reading recordings as MCAP: chunked, zstd-compressed, indexed, protobuf messages
//! with their schemas embedded. `log_time` is the receive time and `publish_time` the capture
//! time (ns), both non-decreasing. The writer can be fed frame by frame and flushed (a finished
//! chunk reaches the disk), so a process that dies leaves every flushed chunk readable; the reader
//! streams records without loading the file and recovers what such a file holds.

use super::foxglove_geometry as geo;
use super::proto;
use super::recording::FrameMetrics;
use super::recording::{GapMark, Metadata, Recording};
use super::topics;
use crate::body::fk::forward_kinematics;
use crate::body::sensors::SensorSites;
use crate::body::skeleton::{NUM_JOINTS, Skeleton};
use crate::poser::sampler::SampleSettings;
use crate::signals::SensorFrame;
use foxglove::Encode;
use glam::{Quat, Vec3};
use prost::Message;
use std::collections::{BTreeMap, HashMap};
use std::io::{BufWriter, Read, Seek, Write};
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("{file}: {msg}")]
    Io { file: PathBuf, msg: String },
    #[error("{file}: not a readable recording: {msg}")]
    Corrupt { file: PathBuf, msg: String },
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
    tf: u16,
    gt_skeleton: u16,
    pred_skeleton: u16,
    sensors: u16,
    uwb_pairs: u16,
}

/// Writes a recording incrementally.
pub struct RecordingWriter<W: Write + Seek> {
    w: Option<mcap::Writer<W>>,
    ch: Channels,
    seq: u32,
    skel: Skeleton,
    sites: SensorSites,
    bones: [Vec3; NUM_JOINTS],
    /// Last sensor frame written, for the sensor poses and UWB lines drawn with each pose.
    last_frame: Option<SensorFrame>,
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

fn io_err(e: impl std::fmt::Display) -> RecordError {
    RecordError::Io {
        file: PathBuf::new(),
        msg: e.to_string(),
    }
}

impl<W: Write + Seek> RecordingWriter<W> {
    pub fn new(out: W, metadata: &Metadata) -> Result<Self, RecordError> {
        let mut w = mcap::WriteOptions::new()
            .profile("ultrapose")
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(256 * 1024))
            .create(out)
            .map_err(io_err)?;
        let ours = |w: &mut mcap::Writer<W>, name: &str| {
            w.add_schema(name, "protobuf", proto::DESCRIPTOR)
                .map_err(io_err)
        };
        let fox = |w: &mut mcap::Writer<W>, s: Option<foxglove::Schema>| {
            let s = s.expect("foxglove schemas are known");
            w.add_schema(&s.name, &s.encoding, &s.data).map_err(io_err)
        };
        let s_imu = ours(&mut w, "ultrapose.ImuFrame")?;
        let s_uwb = ours(&mut w, "ultrapose.UwbMatrix")?;
        let s_pose = ours(&mut w, "ultrapose.BodyPose")?;
        let s_score = ours(&mut w, "ultrapose.FrameScore")?;
        let s_gap = ours(&mut w, "ultrapose.Gap")?;
        let s_settings = ours(&mut w, "ultrapose.SettingsChange")?;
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
            tf: chan(s_tf, topics::TF)?,
            gt_skeleton: chan(s_scene, topics::GT_SKELETON)?,
            pred_skeleton: chan(s_scene, topics::PRED_SKELETON)?,
            sensors: chan(s_poses, topics::SENSORS)?,
            uwb_pairs: chan(s_scene, topics::UWB_PAIRS)?,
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
        Ok(RecordingWriter {
            w: Some(w),
            ch,
            seq: 0,
            skel,
            sites,
            bones,
            last_frame: None,
        })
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
        self.w
            .as_mut()
            .expect("writer open")
            .write_to_known_channel(&header, data)
            .map_err(io_err)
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

    /// One sensor frame (IMU block and UWB matrix). `receive_ns` = when it arrived.
    pub fn write_frame(
        &mut self,
        index: u64,
        f: &SensorFrame,
        receive_ns: u64,
    ) -> Result<(), RecordError> {
        let t = ns(f.time);
        let imu = proto::ImuFrame {
            frame: index,
            sensor_time: f.time,
            orientation_wxyz: f.ori.iter().flat_map(|q| quat_wxyz(*q)).collect(),
            acceleration: f.acc.iter().flat_map(|a| a.to_array()).collect(),
            valid: f.imu_valid.to_vec(),
        };
        let uwb = proto::UwbMatrix {
            frame: index,
            sensor_time: f.time,
            distance: f.dist.to_vec(),
            valid: f.uwb_valid.to_vec(),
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
        let msg = Self::body_pose(index, time, local, root, &p);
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

    /// A predicted pose with the settings and time that produced it, its skeleton, and the UWB
    /// pairs coloured by how far the pose's sensor distances are from the measured ones.
    #[allow(clippy::too_many_arguments)]
    pub fn write_prediction(
        &mut self,
        index: u64,
        time: f64,
        receive_ns: u64,
        local: &[Quat; NUM_JOINTS],
        root: Vec3,
        contacts: [f32; 4],
        settings: &proto::PoseSettings,
        inference_ms: f32,
    ) -> Result<(), RecordError> {
        let t = ns(time);
        let p = forward_kinematics(&self.skel, local, root);
        let mut msg = Self::body_pose(index, time, local, root, &p);
        msg.contact = contacts.to_vec();
        msg.settings = Some(settings.clone());
        msg.inference_ms = inference_ms;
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
            frame: index,
            sensor_time: time,
            jpe_cm: s.jpe_cm,
            sip_deg: s.sip_deg,
            uwb_violation_cm: s.uwb_violation_cm,
        };
        self.put(self.ch.score, receive_ns, ns(time), &msg.encode_to_vec())
    }

    pub fn write_gap(&mut self, gap: &GapMark, receive_ns: u64) -> Result<(), RecordError> {
        let msg = proto::Gap {
            frame: gap.frame,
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

    /// A metadata record written mid-file (a calibration made during a live session): readers
    /// keep the last record of a name, so this one replaces what the header said.
    pub fn write_metadata(
        &mut self,
        name: &str,
        map: &BTreeMap<String, String>,
    ) -> Result<(), RecordError> {
        self.w
            .as_mut()
            .expect("writer open")
            .write_metadata(&mcap::records::Metadata {
                name: name.to_owned(),
                metadata: map.clone(),
            })
            .map_err(io_err)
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
            frame,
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

    /// Ends the current chunk and pushes it to the file: everything written so far survives a
    /// crash.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.w
            .as_mut()
            .expect("writer open")
            .flush()
            .map_err(io_err)
    }

    /// Writes the summary (indexes, statistics) and the footer.
    pub fn finish(mut self) -> Result<W, RecordError> {
        let mut w = self.w.take().expect("writer open");
        w.finish().map_err(io_err)?;
        Ok(w.into_inner())
    }
}

/// The settings a predicted pose carries: which model, driver and sampling produced it.
pub fn pose_settings(model: &str, driver: &str, s: &SampleSettings) -> proto::PoseSettings {
    proto::PoseSettings {
        model: model.to_owned(),
        sampler: s.sampler.to_string(),
        steps: s.steps as u32,
        lambda: s.lambda,
        guided_max_step: s.guided_max_step as u32,
        seed: s.seed,
        driver: driver.to_owned(),
        guidance_sigma: s.guidance_sigma,
        refine_steps: s.refine_steps as u32,
        orientation_weight: s.orientation_weight,
    }
}

/// Writes a whole recording, frame by frame.
pub fn write_recording(path: &Path, rec: &Recording) -> Result<(), RecordError> {
    let file = |e: RecordError| match e {
        RecordError::Io { msg, .. } => RecordError::Io {
            file: path.to_owned(),
            msg,
        },
        other => other,
    };
    let mut w = RecordingWriter::create(path, &rec.metadata)?;
    let (model, driver) = rec
        .prediction
        .as_ref()
        .map_or(("", ""), |p| (p.model.as_str(), p.driver.as_str()));
    let settings = rec
        .prediction
        .as_ref()
        .map(|p| pose_settings(model, driver, &p.settings));
    let mut gaps = rec.gaps.iter().peekable();
    let mut changes = rec.settings_changes.iter().peekable();
    for (i, f) in rec.frames.iter().enumerate() {
        let idx = i as u64;
        let recv = rec.receive_ns.get(i).copied().unwrap_or(ns(f.time));
        while let Some(g) = gaps.next_if(|g| g.frame <= idx) {
            w.write_gap(g, recv).map_err(file)?;
        }
        while let Some(c) = changes.next_if(|c| c.frame <= idx) {
            let s = pose_settings(model, driver, &c.settings);
            w.write_settings_change(c.frame, c.sensor_time, recv, &s)
                .map_err(file)?;
        }
        w.write_frame(idx, f, recv).map_err(file)?;
        if let Some(gt) = rec.ground_truth.as_ref().filter(|m| i < m.len()) {
            w.write_ground_truth(idx, f.time, recv, &gt.local_rot[i], gt.root[i])
                .map_err(file)?;
        }
        if let (Some(p), Some(s)) = (
            rec.prediction.as_ref().filter(|p| i < p.motion.len()),
            &settings,
        ) {
            let ms = p.inference_ms.get(i).copied().unwrap_or(0.0);
            w.write_prediction(
                idx,
                f.time,
                recv,
                &p.motion.local_rot[i],
                p.motion.root[i],
                p.contacts.get(i).copied().unwrap_or_default(),
                s,
                ms,
            )
            .map_err(file)?;
        }
        if let Some(s) = rec.scores.get(i) {
            w.write_score(idx, f.time, recv, s).map_err(file)?;
        }
    }
    for g in gaps {
        w.write_gap(g, ns(g.sensor_time)).map_err(file)?;
    }
    w.finish().map_err(file)?;
    Ok(())
}

/// One channel of a file, as `info` lists it.
#[derive(Clone, Debug, PartialEq)]
pub struct ChannelInfo {
    pub topic: String,
    pub schema: String,
    pub encoding: String,
    pub messages: usize,
}

/// What reading a file found besides its content.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ReadReport {
    pub channels: Vec<ChannelInfo>,
    pub messages: usize,
    pub bytes: u64,
    /// The file ends without its footer: the writer stopped early (crash, kill, full disk).
    /// Everything before the last complete chunk was recovered.
    pub truncated: bool,
    /// Damaged chunks skipped (they fail their CRC, do not decompress or do not parse): the log
    /// time range of each (ns, first and last message), and why. Every intact chunk is read.
    pub lost: Vec<LostChunk>,
    /// Messages skipped because the damaged chunks held their channel's definition.
    pub orphaned_messages: usize,
    pub first_log_ns: Option<u64>,
    pub last_log_ns: Option<u64>,
}

/// A damaged chunk the reader skipped.
#[derive(Clone, Debug, PartialEq)]
pub struct LostChunk {
    pub start_ns: u64,
    pub end_ns: u64,
    pub why: String,
}

impl ReadReport {
    /// One line for a warning: how much was lost and where, or `None` when nothing was.
    pub fn damage(&self) -> Option<String> {
        let (first, last) = (self.lost.first()?, self.lost.last()?);
        let mut line = format!(
            "{} damaged chunk{} skipped ({}), messages logged {:.3} s to {:.3} s lost",
            self.lost.len(),
            if self.lost.len() == 1 { "" } else { "s" },
            first.why,
            first.start_ns as f64 / 1e9,
            last.end_ns as f64 / 1e9
        );
        if self.orphaned_messages > 0 {
            line += &format!(
                "; {} later messages lost with their channel's definition",
                self.orphaned_messages
            );
        }
        Some(line)
    }
}

/// Our largest record (a chunk) is a few hundred kB; anything claiming more than this is damage.
const RECORD_LIMIT: usize = 64 << 20;

/// MCAP opcodes the reader looks at; every other record (indexes, statistics, the header) is
/// skipped unparsed.
const WANTED: [u8; 6] = [
    op::SCHEMA,
    op::CHANNEL,
    op::MESSAGE,
    op::CHUNK,
    op::FOOTER,
    op::METADATA,
];

mod op {
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const METADATA: u8 = 0x0C;
}

/// Whether every length prefix in a record fits in the record. The mcap crate reserves what a
/// prefix claims before reading it, so a damaged prefix (a fuzzer found one claiming 4 GB) would
/// exhaust memory instead of failing.
fn lengths_fit(opcode: u8, body: &[u8]) -> bool {
    struct Cur<'a>(&'a [u8]);
    impl Cur<'_> {
        fn skip(&mut self, n: usize) -> Option<()> {
            self.0 = self.0.get(n..)?;
            Some(())
        }
        fn len32(&mut self) -> Option<usize> {
            let v = u32::from_le_bytes(self.0.get(..4)?.try_into().ok()?) as usize;
            self.skip(4)?;
            Some(v)
        }
        fn string(&mut self) -> Option<()> {
            let n = self.len32()?;
            self.skip(n)
        }
        fn map(&mut self) -> Option<()> {
            let n = self.len32()?;
            let mut inner = Cur(self.0.get(..n)?);
            while !inner.0.is_empty() {
                inner.string()?;
                inner.string()?;
            }
            self.skip(n)
        }
    }
    let mut c = Cur(body);
    let ok = match opcode {
        op::SCHEMA => (|| {
            c.skip(2)?;
            c.string()?;
            c.string()?;
            c.string()
        })(),
        op::CHANNEL => (|| {
            c.skip(4)?;
            c.string()?;
            c.string()?;
            c.map()
        })(),
        op::METADATA => (|| {
            c.string()?;
            c.map()
        })(),
        op::CHUNK => (|| {
            c.skip(8 + 8 + 8 + 4)?;
            c.string()?;
            let n = u64::from_le_bytes(c.0.get(..8)?.try_into().ok()?);
            (n <= (c.0.len() as u64).saturating_sub(8)).then_some(())
        })(),
        _ => Some(()),
    };
    ok.is_some()
}

/// The records inside a chunk: decompressed here with a bounded output and checked against the
/// chunk's CRC. (The mcap crate's own streaming decompression can spin forever on a damaged
/// chunk, which a fuzzer found.)
fn chunk_records(
    header: &mcap::records::ChunkHeader,
    data: &[u8],
) -> Result<Vec<(u8, Vec<u8>)>, String> {
    let size = header.uncompressed_size;
    if size > RECORD_LIMIT as u64 {
        return Err(format!("a chunk claims {size} bytes uncompressed"));
    }
    let plain = match header.compression.as_str() {
        "" => data.to_vec(),
        "zstd" => zstd::bulk::decompress(data, size as usize)
            .map_err(|e| format!("a chunk does not decompress: {e}"))?,
        other => return Err(format!("unsupported chunk compression '{other}'")),
    };
    if plain.len() as u64 != size {
        return Err(format!(
            "a chunk holds {} bytes, its header says {size}",
            plain.len()
        ));
    }
    if header.uncompressed_crc != 0 && crc32fast::hash(&plain) != header.uncompressed_crc {
        return Err("a chunk fails its CRC check (the file is damaged)".into());
    }
    let mut out = Vec::new();
    let mut at = 0usize;
    while at < plain.len() {
        if plain.len() - at < 9 {
            return Err("a chunk ends inside a record header".into());
        }
        let op = plain[at];
        let len = u64::from_le_bytes(plain[at + 1..at + 9].try_into().unwrap());
        let end = (at as u64 + 9)
            .checked_add(len)
            .filter(|&e| e <= plain.len() as u64)
            .ok_or("a record runs past the end of its chunk")? as usize;
        out.push((op, plain[at + 9..end].to_vec()));
        at = end;
    }
    Ok(out)
}

/// Opens a recording to read; a shipped one (`recordings/demo.mcap`) from wherever the binary
/// runs (see `assets`).
pub(super) fn open(path: &Path) -> Result<std::fs::File, RecordError> {
    std::fs::File::open(crate::assets::resolve(path)).map_err(|e| RecordError::Io {
        file: path.to_owned(),
        msg: format!("cannot open: {e}"),
    })
}

/// Streams every message of a file in order: `(topic, schema name, log_time, data)`.
pub fn for_each_message(
    path: &Path,
    visit: impl FnMut(&str, &str, u64, &[u8]) -> Result<(), RecordError>,
    on_metadata: impl FnMut(mcap::records::Metadata),
) -> Result<ReadReport, RecordError> {
    for_each_message_in(open(path)?, path, visit, on_metadata)
}

/// As [`for_each_message`], from any byte source; `path` names it in errors.
pub fn for_each_message_in(
    mut file: impl Read,
    path: &Path,
    mut visit: impl FnMut(&str, &str, u64, &[u8]) -> Result<(), RecordError>,
    mut on_metadata: impl FnMut(mcap::records::Metadata),
) -> Result<ReadReport, RecordError> {
    let corrupt = |msg: String| RecordError::Corrupt {
        file: path.to_owned(),
        msg,
    };
    // chunks come out compressed and are opened here (see `chunk_records`)
    let mut reader = mcap::sans_io::linear_reader::LinearReader::new_with_options(
        mcap::sans_io::linear_reader::LinearReaderOptions::default()
            .with_emit_chunks(true)
            .with_record_length_limit(RECORD_LIMIT),
    );
    let mut report = ReadReport::default();
    let mut schemas: HashMap<u16, String> = HashMap::new();
    let mut channels: HashMap<u16, usize> = HashMap::new();
    let mut seen_footer = false;
    while let Some(event) = reader.next_event() {
        let event = match event {
            Ok(e) => e,
            Err(mcap::McapError::UnexpectedEof) => {
                report.truncated = true;
                break;
            }
            // a writer killed inside a chunk leaves that chunk's length as its placeholder
            // (all ones): the data before it is complete
            Err(mcap::McapError::RecordTooLarge { len: u64::MAX, .. }) if report.messages > 0 => {
                report.truncated = true;
                break;
            }
            Err(e) => {
                if report.messages == 0 {
                    return Err(corrupt(format!("{e}")));
                }
                return Err(corrupt(format!(
                    "{e} after {} readable messages",
                    report.messages
                )));
            }
        };
        match event {
            mcap::sans_io::linear_reader::LinearReadEvent::ReadRequest(need) => {
                let n =
                    file.read(reader.insert(need.max(64 * 1024)))
                        .map_err(|e| RecordError::Io {
                            file: path.to_owned(),
                            msg: e.to_string(),
                        })?;
                report.bytes += n as u64;
                reader.notify_read(n);
            }
            mcap::sans_io::linear_reader::LinearReadEvent::Record { opcode, data } => {
                let parse = |opcode: u8, data: &[u8]| -> Result<Option<mcap::records::Record<'static>>, RecordError> {
                    if !WANTED.contains(&opcode) {
                        return Ok(None);
                    }
                    if !lengths_fit(opcode, data) {
                        return Err(corrupt(format!("record 0x{opcode:02x} has a length field larger than the record")));
                    }
                    let r = mcap::parse_record(opcode, data).map_err(|e| corrupt(e.to_string()))?;
                    Ok(Some(r.into_owned()))
                };
                let Some(record) = parse(opcode, data)? else {
                    continue;
                };
                let records = match &record {
                    // a damaged chunk loses its own messages only: MCAP chunks are independent
                    mcap::records::Record::Chunk { header, data } => {
                        let opened = chunk_records(header, data).and_then(|records| {
                            records
                                .iter()
                                .map(|(op, body)| parse(*op, body).map_err(|e| e.to_string()))
                                .filter_map(Result::transpose)
                                .collect::<Result<Vec<_>, _>>()
                        });
                        match opened {
                            Ok(records) => records,
                            Err(why) => {
                                report.lost.push(LostChunk {
                                    start_ns: header.message_start_time,
                                    end_ns: header.message_end_time,
                                    why,
                                });
                                continue;
                            }
                        }
                    }
                    _ => vec![record],
                };
                for record in records {
                    match record {
                        mcap::records::Record::Schema { header, .. } => {
                            schemas.insert(header.id, header.name);
                        }
                        // the summary section repeats the data section's channels
                        mcap::records::Record::Channel(c) if !channels.contains_key(&c.id) => {
                            channels.insert(c.id, report.channels.len());
                            report.channels.push(ChannelInfo {
                                topic: c.topic,
                                schema: schemas.get(&c.schema_id).cloned().unwrap_or_default(),
                                encoding: c.message_encoding,
                                messages: 0,
                            });
                        }
                        mcap::records::Record::Message { header, data } => {
                            let Some(&ci) = channels.get(&header.channel_id) else {
                                if !report.lost.is_empty() {
                                    report.orphaned_messages += 1;
                                    continue;
                                }
                                return Err(corrupt(format!(
                                    "message on unknown channel {}",
                                    header.channel_id
                                )));
                            };
                            report.channels[ci].messages += 1;
                            report.messages += 1;
                            report.first_log_ns = Some(
                                report
                                    .first_log_ns
                                    .map_or(header.log_time, |t| t.min(header.log_time)),
                            );
                            report.last_log_ns = Some(
                                report
                                    .last_log_ns
                                    .map_or(header.log_time, |t| t.max(header.log_time)),
                            );
                            let c = &report.channels[ci];
                            let (topic, schema) = (c.topic.clone(), c.schema.clone());
                            visit(&topic, &schema, header.log_time, &data)?;
                        }
                        mcap::records::Record::Metadata(m) => on_metadata(m),
                        mcap::records::Record::Footer(_) => seen_footer = true,
                        _ => {}
                    }
                }
            }
        }
    }
    if !seen_footer {
        report.truncated = true;
    }
    if let Some(line) = report.damage() {
        tracing::warn!("{}: {line}", path.display());
    }
    if report.channels.is_empty() {
        return Err(corrupt("no channels (empty or not an MCAP file)".into()));
    }
    Ok(report)
}
