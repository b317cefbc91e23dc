//! Exports for the tools people already use: BVH (Blender, MotionBuilder, Unity), AMASS-style
//! `.npz` (Python notebooks) and CSV (spreadsheets, anything).

use crate::body::motion::Motion;
use crate::body::npz::{NpzArray, NpzData, NpzError, write_npz};
use crate::body::rotation::quat_to_axis_angle;
use crate::body::sensors::{NUM_PAIRS, NUM_SENSORS, PAIRS, SENSOR_NAMES};
use crate::body::skeleton::{NUM_JOINTS, PARENTS, Skeleton};
use crate::signals::SensorFrame;
use crate::staged::StagedFile;
use glam::{EulerRot, Quat, Vec3};
use std::fmt::Write as _;
use std::io::Write;
use std::path::Path;
use std::path::PathBuf;

/// SMPL joint names as SMPL-based BVH files spell them.
pub const BVH_JOINT_NAMES: [&str; NUM_JOINTS] = [
    "Pelvis",
    "L_Hip",
    "R_Hip",
    "Spine1",
    "L_Knee",
    "R_Knee",
    "Spine2",
    "L_Ankle",
    "R_Ankle",
    "Spine3",
    "L_Foot",
    "R_Foot",
    "Neck",
    "L_Collar",
    "R_Collar",
    "Head",
    "L_Shoulder",
    "R_Shoulder",
    "L_Elbow",
    "R_Elbow",
    "L_Wrist",
    "R_Wrist",
    "L_Hand",
    "R_Hand",
];

/// Why an export stopped, naming the file.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The recording reads, but holds nothing for the targets asked for.
    #[error("{}: {reason}", file.display())]
    Lacks { file: PathBuf, reason: &'static str },
    #[error("{}: {error}", file.display())]
    Write { file: PathBuf, error: String },
    #[error(transparent)]
    Record(#[from] super::mcap_io::RecordError),
    #[cfg(feature = "rerun")]
    #[error(transparent)]
    Rerun(#[from] super::rerun_log::RerunError),
    #[error("this build has no Rerun support (built without the `rerun` feature)")]
    NoRerun,
}

impl ExportError {
    pub(super) fn write(file: &Path, error: impl std::fmt::Display) -> Self {
        ExportError::Write {
            file: file.to_owned(),
            error: error.to_string(),
        }
    }

    pub(super) fn lacks(file: &Path, reason: &'static str) -> Self {
        ExportError::Lacks {
            file: file.to_owned(),
            reason,
        }
    }
}

/// BVH files are written in centimetres, the unit most mocap tools expect.
pub const BVH_UNITS_PER_METRE: f32 = 100.0;

/// BVH written as frames arrive: Y up, centimetres, ZYX Euler channels (R = Rz·Ry·Rx). Leaf
/// joints end in a short End Site along their parent bone. The header states the frame count, so
/// it is given up front.
pub struct BvhWriter<W: Write> {
    out: W,
    /// Channel order: the hierarchy, depth first.
    order: Vec<usize>,
}

impl<W: Write> BvhWriter<W> {
    pub fn new(mut out: W, skel: &Skeleton, frames: usize, fps: f32) -> std::io::Result<Self> {
        let s = BVH_UNITS_PER_METRE;
        let mut head = String::from("HIERARCHY\n");
        fn joint(out: &mut String, j: usize, depth: usize, skel: &Skeleton, s: f32) {
            let pad = "  ".repeat(depth);
            let b = skel.bone(j) * s;
            if j == 0 {
                writeln!(out, "ROOT {}", BVH_JOINT_NAMES[0]).ok();
            } else {
                writeln!(out, "{pad}JOINT {}", BVH_JOINT_NAMES[j]).ok();
            }
            writeln!(out, "{pad}{{").ok();
            writeln!(out, "{pad}  OFFSET {:.6} {:.6} {:.6}", b.x, b.y, b.z).ok();
            if j == 0 {
                writeln!(
                    out,
                    "{pad}  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation"
                )
                .ok();
            } else {
                writeln!(out, "{pad}  CHANNELS 3 Zrotation Yrotation Xrotation").ok();
            }
            let children: Vec<usize> = (0..NUM_JOINTS).filter(|&c| PARENTS[c] == Some(j)).collect();
            if children.is_empty() {
                let tip = skel.bone(j).normalize_or(Vec3::Y) * 0.05 * s;
                writeln!(
                    out,
                    "{pad}  End Site\n{pad}  {{\n{pad}    OFFSET {:.6} {:.6} {:.6}\n{pad}  }}",
                    tip.x, tip.y, tip.z
                )
                .ok();
            }
            for c in children {
                joint(out, c, depth + 1, skel, s);
            }
            writeln!(out, "{pad}}}").ok();
        }
        joint(&mut head, 0, 0, skel, s);
        writeln!(
            head,
            "MOTION\nFrames: {frames}\nFrame Time: {:.8}",
            1.0 / fps
        )
        .ok();
        out.write_all(head.as_bytes())?;
        let mut order = Vec::new();
        fn visit(j: usize, order: &mut Vec<usize>) {
            order.push(j);
            for c in (0..NUM_JOINTS).filter(|&c| PARENTS[c] == Some(j)) {
                visit(c, order);
            }
        }
        visit(0, &mut order);
        Ok(BvhWriter { out, order })
    }

    /// Appends the motion's frames.
    pub fn write(&mut self, m: &Motion) -> std::io::Result<()> {
        let s = BVH_UNITS_PER_METRE;
        let mut line = String::new();
        for f in 0..m.len() {
            line.clear();
            let p = m.root[f] * s;
            write!(line, "{:.6} {:.6} {:.6}", p.x, p.y, p.z).ok();
            for &j in &self.order {
                let (z, y, x) = m.local_rot[f][j].to_euler(EulerRot::ZYX);
                write!(
                    line,
                    " {:.6} {:.6} {:.6}",
                    z.to_degrees(),
                    y.to_degrees(),
                    x.to_degrees()
                )
                .ok();
            }
            line.push('\n');
            self.out.write_all(line.as_bytes())?;
        }
        Ok(())
    }

    pub fn finish(mut self) -> std::io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

/// Creates `path` for writing through a buffer, whole or not at all ([`StagedFile::commit`]
/// renames it into place); errors name the file.
pub fn create(path: &Path) -> Result<StagedFile, ExportError> {
    StagedFile::create(path).map_err(|e| ExportError::write(path, e))
}

/// ultrapose (x, y, z) Y-up → AMASS (x, −z, y) Z-up.
pub fn y_up_to_z_up() -> Quat {
    crate::motion_io::amass::z_up_to_y_up().inverse()
}

/// AMASS-style `.npz`: `poses` (N, 72) axis-angle of the 24 SMPL joints, `trans` (N, 3) the pelvis
/// position, `betas` (10), `mocap_framerate`. Z-up like AMASS unless `y_up`. The translation is the
/// pelvis position (the convention UDP and TransPose use, and that `ultrapose import` reads back);
/// the official SMPL layer adds the shape's pelvis offset J₀(β) to it.
pub fn write_amass_npz(path: &Path, m: &Motion, y_up: bool) -> Result<(), NpzError> {
    let turn = if y_up { Quat::IDENTITY } else { y_up_to_z_up() };
    let n = m.len();
    let mut poses = Vec::with_capacity(n * 72);
    let mut trans = Vec::with_capacity(n * 3);
    for f in 0..n {
        for j in 0..NUM_JOINTS {
            let q = if j == 0 {
                turn * m.local_rot[f][0]
            } else {
                m.local_rot[f][j]
            };
            poses.extend(quat_to_axis_angle(q).to_array().map(|v| v as f64));
        }
        trans.extend((turn * m.root[f]).to_array().map(|v| v as f64));
    }
    let betas: Vec<f64> = m.betas.iter().map(|&b| b as f64).collect();
    write_npz(
        path,
        &[
            NpzArray {
                name: "poses",
                shape: vec![n, 72],
                data: NpzData::F64(&poses),
            },
            NpzArray {
                name: "trans",
                shape: vec![n, 3],
                data: NpzData::F64(&trans),
            },
            NpzArray {
                name: "betas",
                shape: vec![10],
                data: NpzData::F64(&betas),
            },
            NpzArray {
                name: "mocap_framerate",
                shape: vec![],
                data: NpzData::F64(&[m.fps as f64]),
            },
        ],
    )
}

/// Joint positions per frame: `frame, time_s, <joint>_x, <joint>_y, <joint>_z, …` (metres, Y up),
/// written as frames arrive.
pub struct JointsCsv<W: Write> {
    out: W,
    next_frame: usize,
}

impl<W: Write> JointsCsv<W> {
    pub fn new(mut out: W) -> std::io::Result<Self> {
        let mut head = String::from("frame,time_s");
        for n in BVH_JOINT_NAMES {
            write!(head, ",{n}_x,{n}_y,{n}_z").ok();
        }
        head.push('\n');
        out.write_all(head.as_bytes())?;
        Ok(JointsCsv { out, next_frame: 0 })
    }

    pub fn write(&mut self, m: &Motion, skel: &Skeleton) -> std::io::Result<()> {
        let mut line = String::new();
        for f in 0..m.len() {
            line.clear();
            let k = self.next_frame + f;
            write!(line, "{k},{:.6}", k as f32 / m.fps).ok();
            for p in m.pose(skel, f).joints {
                write!(line, ",{:.6},{:.6},{:.6}", p.x, p.y, p.z).ok();
            }
            line.push('\n');
            self.out.write_all(line.as_bytes())?;
        }
        self.next_frame += m.len();
        Ok(())
    }

    pub fn finish(mut self) -> std::io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

/// Sensor signals per frame: orientation quaternions (w, x, y, z), accelerations (m/s², global,
/// gravity removed), IMU validity, then the 15 UWB distances (m) with their validity.
pub struct SensorsCsv<W: Write> {
    out: W,
    next_frame: usize,
}

impl<W: Write> SensorsCsv<W> {
    pub fn new(mut out: W) -> std::io::Result<Self> {
        let mut head = String::from("frame,time_s");
        for s in SENSOR_NAMES {
            write!(
                head,
                ",{s}_qw,{s}_qx,{s}_qy,{s}_qz,{s}_ax,{s}_ay,{s}_az,{s}_valid"
            )
            .ok();
        }
        for &(i, j) in PAIRS.iter() {
            let p = format!("{}-{}", SENSOR_NAMES[i], SENSOR_NAMES[j]);
            write!(head, ",{p}_m,{p}_valid").ok();
        }
        head.push('\n');
        out.write_all(head.as_bytes())?;
        Ok(SensorsCsv { out, next_frame: 0 })
    }

    pub fn write(&mut self, frames: &[SensorFrame]) -> std::io::Result<()> {
        let mut line = String::new();
        for (f, fr) in frames.iter().enumerate() {
            line.clear();
            write!(line, "{},{:.6}", self.next_frame + f, fr.time).ok();
            for s in 0..NUM_SENSORS {
                let (q, a) = (fr.ori[s], fr.acc[s]);
                write!(
                    line,
                    ",{:.6},{:.6},{:.6},{:.6},{:.5},{:.5},{:.5},{}",
                    q.w, q.x, q.y, q.z, a.x, a.y, a.z, fr.imu_valid[s] as u8
                )
                .ok();
            }
            for k in 0..NUM_PAIRS {
                write!(line, ",{:.5},{}", fr.dist[k], fr.uwb_valid[k] as u8).ok();
            }
            line.push('\n');
            self.out.write_all(line.as_bytes())?;
        }
        self.next_frame += frames.len();
        Ok(())
    }

    pub fn finish(mut self) -> std::io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::rotation::axis_angle_to_quat;
    use crate::motion_io::bvh::Bvh;

    #[test]
    fn bvh_export_reimports_to_the_same_joint_positions() {
        let skel = Skeleton::smpl_male();
        let n = 5;
        let m = Motion::new(
            60.0,
            (0..n)
                .map(|f| {
                    std::array::from_fn(|j| {
                        axis_angle_to_quat(Vec3::new(
                            0.3 - 0.02 * j as f32,
                            0.1 * f as f32,
                            0.05 * j as f32,
                        ))
                    })
                })
                .collect(),
            (0..n)
                .map(|f| Vec3::new(0.1 * f as f32, 0.95, -0.2))
                .collect(),
        );
        let mut w = BvhWriter::new(Vec::new(), skel, n, 60.0).unwrap();
        // in two pieces, as an export streams them
        w.write(&m.slice(0..2)).unwrap();
        w.write(&m.slice(2..n)).unwrap();
        let text = String::from_utf8(w.finish().unwrap()).unwrap();
        let clip = Bvh::parse(Path::new("x.bvh"), &text).unwrap().evaluate();
        assert!((clip.fps - 60.0).abs() < 1e-3);
        for f in 0..n {
            let pose = m.pose(skel, f);
            for (j, name) in BVH_JOINT_NAMES.iter().enumerate() {
                let k = clip.skeleton.index(name).unwrap();
                let p = clip.position(f, k) / BVH_UNITS_PER_METRE;
                assert!(
                    (p - pose.joints[j]).length() < 1e-4,
                    "frame {f} joint {name}: {p:?} vs {:?}",
                    pose.joints[j]
                );
            }
        }
    }
}
