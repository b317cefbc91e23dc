//! Live VMC output: each posed frame sent as one OSC bundle in the VMC protocol (V3.1, the
//! performer's side: protocol.vmc.info), so VSeeFace, VMagicMirror, Unity (EVMC4U), Unreal
//! (VMC4UE) and Blender (VMC4B) receivers animate an avatar with it. A bundle holds
//! `/VMC/Ext/OK` (loaded, calibrated, normal mode, tracking), `/VMC/Ext/T` (seconds since the
//! first frame), `/VMC/Ext/Root/Pos` (the model root, at the origin) and one
//! `/VMC/Ext/Bone/Pos` per SMPL joint that is a Unity humanoid bone: its local rotation and its
//! local position (SMPL's rest offset, so a receiver that sets bone positions keeps a body).
//!
//! SMPL's rest pose is a T-pose with every joint frame on the world axes, as a VRM-normalised
//! avatar's is, so a local rotation means the same on both sides once the handedness changes:
//! ultrapose's world is right-handed (y up, the body facing +z, its left at +x), Unity's is
//! left-handed (y up, the avatar facing +z, its left at −x). The change is the mirror of x,
//! `p ↦ (−x, y, z)`, `q = (x, y, z, w) ↦ (x, −y, −z, w)`, the same for every bone.

use crate::body::motion::FramePose;
use crate::body::skeleton::{NUM_JOINTS, PARENTS, Skeleton};
use crate::live::clock::unix_ns;
use crate::live::session::LiveFrame;
use glam::{Quat, Vec3};
use rosc::{OscBundle, OscMessage, OscPacket, OscTime, OscType};
use std::net::{SocketAddr, UdpSocket};
use std::time::Instant;

/// The port VMC receivers ("marionettes") listen on.
pub const PORT: u16 = 39539;

/// The Unity `HumanBodyBones` name of SMPL joints 0–21 (SMPL's hands, 22 and 23, are no
/// humanoid bone; Unity's parents of these bones are SMPL's).
pub const UNITY_BONES: [&str; 22] = [
    "Hips",
    "LeftUpperLeg",
    "RightUpperLeg",
    "Spine",
    "LeftLowerLeg",
    "RightLowerLeg",
    "Chest",
    "LeftFoot",
    "RightFoot",
    "UpperChest",
    "LeftToes",
    "RightToes",
    "Neck",
    "LeftShoulder",
    "RightShoulder",
    "Head",
    "LeftUpperArm",
    "RightUpperArm",
    "LeftLowerArm",
    "RightLowerArm",
    "LeftHand",
    "RightHand",
];

const _: () = assert!(UNITY_BONES.len() + 2 == NUM_JOINTS);

/// "Immediately", the time tag VMC senders use.
const IMMEDIATE: OscTime = OscTime {
    seconds: 0,
    fractional: 1,
};

/// A position in Unity's frame from ultrapose's (and back: the mirror is its own inverse).
pub fn unity_position(p: Vec3) -> Vec3 {
    Vec3::new(-p.x, p.y, p.z)
}

/// A rotation in Unity's frame from ultrapose's (and back).
pub fn unity_rotation(q: Quat) -> Quat {
    Quat::from_xyzw(q.x, -q.y, -q.z, q.w)
}

fn message(addr: &str, args: Vec<OscType>) -> OscPacket {
    OscPacket::Message(OscMessage {
        addr: addr.into(),
        args,
    })
}

/// A name, a position and a rotation (x, y, z, w), as Root/Pos and Bone/Pos carry them.
fn pose_args(name: &str, p: Vec3, q: Quat) -> Vec<OscType> {
    let mut args = vec![OscType::String(name.into())];
    args.extend([p.x, p.y, p.z, q.x, q.y, q.z, q.w].map(OscType::Float));
    args
}

/// The bundle of one posed frame, `t` seconds into the stream.
pub fn frame_bundle(skel: &Skeleton, pose: &FramePose, t: f32) -> OscBundle {
    let mut content = vec![
        // loaded; calibrated (3); normal mode (0, not mixed reality); tracking
        message(
            "/VMC/Ext/OK",
            vec![
                OscType::Int(1),
                OscType::Int(3),
                OscType::Int(0),
                OscType::Int(1),
            ],
        ),
        message("/VMC/Ext/T", vec![OscType::Float(t)]),
        message(
            "/VMC/Ext/Root/Pos",
            pose_args("root", Vec3::ZERO, Quat::IDENTITY),
        ),
    ];
    for (j, name) in UNITY_BONES.iter().enumerate() {
        // the hips' local pose is the pelvis' world pose (the root stays at the origin)
        let p = match PARENTS[j] {
            None => pose.root,
            Some(_) => skel.bone(j),
        };
        content.push(message(
            "/VMC/Ext/Bone/Pos",
            pose_args(
                name,
                unity_position(p),
                unity_rotation(pose.local_rot[j].normalize()),
            ),
        ));
    }
    OscBundle {
        timetag: IMMEDIATE,
        content,
    }
}

/// Sends posed frames to a VMC receiver.
pub struct VmcSender {
    sock: UdpSocket,
    to: SocketAddr,
    skel: &'static Skeleton,
    start: Option<Instant>,
    pub sent: u64,
}

impl VmcSender {
    pub fn new(to: SocketAddr, skel: &'static Skeleton) -> std::io::Result<Self> {
        let sock = UdpSocket::bind(if to.is_ipv4() { "0.0.0.0:0" } else { "[::]:0" })?;
        Ok(VmcSender {
            sock,
            to,
            skel,
            start: None,
            sent: 0,
        })
    }

    /// Where it sends.
    pub fn to(&self) -> SocketAddr {
        self.to
    }

    /// Sends `pose` as one datagram. A receiver that is not there loses the frame, nothing
    /// else: a send error is returned for the caller to count.
    pub fn send(&mut self, pose: &FramePose) -> std::io::Result<()> {
        let t = self.start.get_or_insert_with(Instant::now).elapsed();
        let bundle = frame_bundle(self.skel, pose, t.as_secs_f32());
        let bytes = rosc::encoder::encode(&OscPacket::Bundle(bundle))
            .map_err(|e| std::io::Error::other(format!("OSC: {e}")))?;
        self.sock.send_to(&bytes, self.to)?;
        self.sent += 1;
        Ok(())
    }

    /// Sends a live session's frame where it was posed: how long after its pose was ready the
    /// datagram went, ms (`None`: a frame without a pose).
    pub fn send_frame(&mut self, f: &LiveFrame) -> std::io::Result<Option<f64>> {
        let (Some(p), Some(ready)) = (&f.pose, f.ready_ns) else {
            return Ok(None);
        };
        self.send(&p.pose)?;
        Ok(Some(unix_ns().saturating_sub(ready) as f64 / 1e6))
    }
}

#[cfg(test)]
mod tests;
