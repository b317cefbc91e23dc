//! Retargeting a source skeleton onto the SMPL 24 joints.
//!
//! Every SMPL bone is turned to point where the matching source bone points (global bone
//! directions), so the pose's shape is the source's whatever the proportions. The twist about
//! each bone, which positions cannot tell, comes from the source joint's own rotation after a
//! constant rest alignment: the one that makes the bone's twist relative to its parent zero on
//! average over the clip's frames where the bone is near its rest direction (far from it, a
//! twist-free swing is no anatomical zero). That alignment needs no rest pose, which matters
//! because several rigs (Bandai-Namco, iClone) have a zero pose that is no posture at all. The
//! pelvis and the chest are fit to two directions each (up the spine, across the hips /
//! shoulders); the SMPL spine joints are placed along the source spine at SMPL's proportions.

use super::source::SourceClip;
use super::twist::{hinge_twists, twist_alignment};
use crate::body::fk::{forward_kinematics, global_to_local};
use crate::body::motion::Motion;
use crate::body::rotation::angle_between;
use crate::body::skeleton::{
    ANKLE_HEIGHT, FOOT_HEIGHT, JOINT_NAMES, NUM_JOINTS, PARENTS, Skeleton, joint,
};
use crate::motion_io::Malformed;
use glam::{Mat3, Quat, Vec3};

/// Which source joint sits at each SMPL joint, for one family of rigs.
#[derive(Clone, Copy, Debug)]
pub struct Rig {
    pub name: &'static str,
    /// (SMPL joint, source joint name). Spine1–3 are never listed: they are placed on the spine.
    pub joints: &'static [(usize, &'static str)],
}

/// SMPL joints every rig must provide.
const REQUIRED: [usize; 17] = [0, 1, 2, 4, 5, 7, 8, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21];

pub const RIGS: [Rig; 4] = [
    Rig {
        name: "Acclaim ASF (CMU, HDM05)",
        joints: &[
            (0, "root"),
            (1, "lfemur"),
            (2, "rfemur"),
            (4, "ltibia"),
            (5, "rtibia"),
            (7, "lfoot"),
            (8, "rfoot"),
            (10, "ltoes"),
            (11, "rtoes"),
            (12, "lowerneck"),
            (13, "lclavicle"),
            (14, "rclavicle"),
            (15, "head"),
            (16, "lhumerus"),
            (17, "rhumerus"),
            (18, "lradius"),
            (19, "rradius"),
            (20, "lwrist"),
            (21, "rwrist"),
            (22, "lhand"),
            (23, "rhand"),
        ],
    },
    Rig {
        name: "Second-Life BVH (CMU salsa)",
        joints: &[
            (0, "hip"),
            (1, "lThigh"),
            (2, "rThigh"),
            (4, "lShin"),
            (5, "rShin"),
            (7, "lFoot"),
            (8, "rFoot"),
            (10, "lFoot_end"),
            (11, "rFoot_end"),
            (12, "neck"),
            (13, "lCollar"),
            (14, "rCollar"),
            (15, "head"),
            (16, "lShldr"),
            (17, "rShldr"),
            (18, "lForeArm"),
            (19, "rForeArm"),
            (20, "lHand"),
            (21, "rHand"),
            (22, "lMid1"),
            (23, "rMid1"),
        ],
    },
    Rig {
        name: "iClone CC_Base BVH",
        joints: &[
            (0, "CC_Base_Hip"),
            (1, "CC_Base_L_Thigh"),
            (2, "CC_Base_R_Thigh"),
            (4, "CC_Base_L_Calf"),
            (5, "CC_Base_R_Calf"),
            (7, "CC_Base_L_Foot"),
            (8, "CC_Base_R_Foot"),
            (10, "CC_Base_L_ToeBase"),
            (11, "CC_Base_R_ToeBase"),
            (12, "CC_Base_NeckTwist01"),
            (13, "CC_Base_L_Clavicle"),
            (14, "CC_Base_R_Clavicle"),
            (15, "CC_Base_Head"),
            (16, "CC_Base_L_Upperarm"),
            (17, "CC_Base_R_Upperarm"),
            (18, "CC_Base_L_Forearm"),
            (19, "CC_Base_R_Forearm"),
            (20, "CC_Base_L_Hand"),
            (21, "CC_Base_R_Hand"),
            (22, "CC_Base_L_Mid1"),
            (23, "CC_Base_R_Mid1"),
        ],
    },
    Rig {
        name: "Bandai-Namco BVH",
        joints: &[
            (0, "Hips"),
            (1, "UpperLeg_L"),
            (2, "UpperLeg_R"),
            (4, "LowerLeg_L"),
            (5, "LowerLeg_R"),
            (7, "Foot_L"),
            (8, "Foot_R"),
            (10, "Toes_L"),
            (11, "Toes_R"),
            (12, "Neck"),
            (13, "Shoulder_L"),
            (14, "Shoulder_R"),
            (15, "Head"),
            (16, "UpperArm_L"),
            (17, "UpperArm_R"),
            (18, "LowerArm_L"),
            (19, "LowerArm_R"),
            (20, "Hand_L"),
            (21, "Hand_R"),
        ],
    },
];

/// Picks the rig whose required joints the skeleton has; otherwise says what the closest one
/// lacks.
pub fn detect_rig(names: &[String]) -> Result<&'static Rig, Malformed> {
    let has = |n: &str| names.iter().any(|m| m == n);
    let mut best: Option<(&Rig, Vec<&str>)> = None;
    for rig in &RIGS {
        let missing: Vec<&str> = rig
            .joints
            .iter()
            .filter(|(j, n)| REQUIRED.contains(j) && !has(n))
            .map(|(_, n)| *n)
            .collect();
        if missing.is_empty() {
            return Ok(rig);
        }
        if best.as_ref().is_none_or(|(_, m)| missing.len() < m.len()) {
            best = Some((rig, missing));
        }
    }
    let (rig, missing) = best.expect("at least one rig");
    let shown: Vec<&str> = names.iter().take(8).map(|s| s.as_str()).collect();
    Err(format!(
        "unknown skeleton (joints {}{}): closest known rig is {}, which needs {}",
        shown.join(", "),
        if names.len() > 8 { ", …" } else { "" },
        rig.name,
        missing.join(", ")
    )
    .into())
}

/// How faithfully the SMPL pose follows the source.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RetargetQuality {
    /// Mean angle between source and SMPL bone directions over mapped bones and frames, degrees.
    pub mean_deg: f32,
    /// The bone with the largest mean angle, and that angle.
    pub worst_bone: String,
    pub worst_deg: f32,
}

pub struct Retargeted {
    /// SMPL motion at the source frame rate, Y-up, metres, feet on the floor.
    pub motion: Motion,
    pub quality: RetargetQuality,
    /// Source-to-SMPL scale applied to positions (from leg lengths).
    pub scale: f32,
    /// The source axis that pointed up.
    pub up_axis: String,
}

/// Primary child of each SMPL joint, whose direction the joint's rotation must reproduce.
const PRIMARY_CHILD: [Option<usize>; NUM_JOINTS] = [
    None,
    Some(4),
    Some(5),
    Some(6),
    Some(7),
    Some(8),
    Some(9),
    Some(10),
    Some(11),
    None,
    None,
    None,
    Some(15),
    Some(16),
    Some(17),
    None,
    Some(18),
    Some(19),
    Some(20),
    Some(21),
    Some(22),
    Some(23),
    None,
    None,
];

/// Shortest rotation that makes `g·r` point along `u` on top of `g`; `g` if `u` is degenerate.
fn align(g: Quat, r: Vec3, u: Vec3) -> Quat {
    let (a, b) = ((g * r).normalize_or_zero(), u.normalize_or_zero());
    if a == Vec3::ZERO || b == Vec3::ZERO {
        return g;
    }
    (Quat::from_rotation_arc(a, b) * g).normalize()
}

/// Orthonormal frame whose first axis is `a` and whose second lies in the (a, b) plane.
fn frame(a: Vec3, b: Vec3) -> Mat3 {
    let e1 = a.normalize_or(Vec3::X);
    let e2 = (b - e1.dot(b) * e1).normalize_or(e1.any_orthonormal_vector());
    Mat3::from_cols(e1, e2, e1.cross(e2))
}

/// The rotation taking the rest pair (ra, rb) onto the observed pair (a, b).
fn fit_two(ra: Vec3, rb: Vec3, a: Vec3, b: Vec3) -> Quat {
    Quat::from_mat3(&(frame(a, b) * frame(ra, rb).transpose())).normalize()
}

fn snap_to_axis(v: Vec3) -> (Vec3, String) {
    let a = v.abs();
    let (axis, name) = if a.x >= a.y && a.x >= a.z {
        (Vec3::X * v.x.signum(), "x")
    } else if a.y >= a.z {
        (Vec3::Y * v.y.signum(), "y")
    } else {
        (Vec3::Z * v.z.signum(), "z")
    };
    let sign = if axis.max_element() > 0.0 { "+" } else { "-" };
    (axis, format!("{sign}{name}"))
}

/// The source clip seen in SMPL's frame: its joints for each SMPL joint, turned so its up axis
/// is +y and scaled to SMPL's leg length.
struct Source<'a> {
    clip: &'a SourceClip,
    /// The source joint of each SMPL joint the rig names.
    joint: [Option<usize>; NUM_JOINTS],
    scale: f32,
    to_y: Quat,
    up_axis: String,
}

impl Source<'_> {
    fn pos(&self, f: usize, k: usize) -> Vec3 {
        self.scale * (self.to_y * self.clip.position(f, k))
    }

    fn rot(&self, f: usize, k: usize) -> Quat {
        (self.to_y * self.clip.rotation(f, k)).normalize()
    }

    fn required(&self, j: usize) -> usize {
        self.joint[j].expect("required joint present")
    }
}

/// The source's up axis (neck above the ankles) and its scale (mean leg length), from geometry.
fn source<'a>(clip: &'a SourceClip, rig: &Rig, skel: &Skeleton) -> Result<Source<'a>, Malformed> {
    let nf = clip.num_frames();
    let mut joint: [Option<usize>; NUM_JOINTS] = [None; NUM_JOINTS];
    for &(j, name) in rig.joints {
        joint[j] = clip.skeleton.index(name);
    }
    let s = |j: usize| joint[j].expect("required joint present");
    let mut up_sum = Vec3::ZERO;
    let mut leg = 0.0;
    for f in 0..nf {
        let p = |j| clip.position(f, s(j));
        up_sum += p(joint::NECK) - 0.5 * (p(joint::L_ANKLE) + p(joint::R_ANKLE));
        leg += 0.5
            * ((p(1) - p(4)).length()
                + (p(4) - p(7)).length()
                + (p(2) - p(5)).length()
                + (p(5) - p(8)).length());
    }
    let leg = leg / nf as f32;
    if !(leg.is_finite() && leg > 0.0) {
        return Err("legs have zero length".into());
    }
    let (up, up_axis) = snap_to_axis(up_sum);
    Ok(Source {
        clip,
        joint,
        scale: skel.leg_length() / leg,
        to_y: Quat::from_rotation_arc(up, Vec3::Y),
        up_axis,
    })
}

/// Where every SMPL joint should be, per frame, and which joints that says anything about:
/// the rig's joints from the source, SMPL's three spine joints spaced along the source's
/// pelvis-to-neck chain as SMPL's spine bones are.
fn targets(src: &Source, skel: &Skeleton) -> (Vec<[Vec3; NUM_JOINTS]>, [bool; NUM_JOINTS]) {
    let clip = src.clip;
    let mut chain = vec![src.required(joint::NECK)];
    while let Some(p) = clip.skeleton.parents[*chain.last().unwrap()] {
        chain.push(p);
        if p == src.required(joint::PELVIS) {
            break;
        }
    }
    if *chain.last().unwrap() != src.required(joint::PELVIS) {
        chain.push(src.required(joint::PELVIS));
    }
    chain.reverse();
    let spine_len: Vec<f32> = [joint::SPINE1, joint::SPINE2, joint::SPINE3, joint::NECK]
        .iter()
        .map(|&j| skel.bone(j).length())
        .collect();
    let total: f32 = spine_len.iter().sum();
    let spine_frac = [
        spine_len[0] / total,
        (spine_len[0] + spine_len[1]) / total,
        (spine_len[0] + spine_len[1] + spine_len[2]) / total,
    ];
    let mut available = src.joint.map(|k| k.is_some());
    for j in [joint::SPINE1, joint::SPINE2, joint::SPINE3] {
        available[j] = true;
    }
    let mut targets = vec![[Vec3::ZERO; NUM_JOINTS]; clip.num_frames()];
    for (f, t) in targets.iter_mut().enumerate() {
        for j in 0..NUM_JOINTS {
            if let Some(k) = src.joint[j] {
                t[j] = src.pos(f, k);
            }
        }
        let pts: Vec<Vec3> = chain.iter().map(|&k| src.pos(f, k)).collect();
        let seg: Vec<f32> = pts.windows(2).map(|w| (w[1] - w[0]).length()).collect();
        let len: f32 = seg.iter().sum();
        for (i, &j) in [joint::SPINE1, joint::SPINE2, joint::SPINE3]
            .iter()
            .enumerate()
        {
            let mut d = spine_frac[i] * len;
            let mut p = pts[0];
            for (k, &l) in seg.iter().enumerate() {
                if d <= l || k == seg.len() - 1 {
                    p = pts[k].lerp(pts[k + 1], if l > 0.0 { (d / l).min(1.0) } else { 0.0 });
                    break;
                }
                d -= l;
            }
            t[j] = p;
        }
    }
    (targets, available)
}

/// Each SMPL joint's global rotation per frame. The torso is fitted to two directions; every
/// other joint takes the source rotation after a constant alignment, swung onto its child's
/// target direction; the head goes before the neck, whose twist is halfway between chest and
/// head.
fn global_rotations(
    src: &Source,
    targets: &[[Vec3; NUM_JOINTS]],
    available: &[bool; NUM_JOINTS],
    rest: &[Vec3; NUM_JOINTS],
) -> Vec<[Quat; NUM_JOINTS]> {
    let nf = targets.len();
    // a child at (almost) the same place as its joint gives no direction
    let mut has_dir = [false; NUM_JOINTS];
    for j in 0..NUM_JOINTS {
        if let Some(c) = PRIMARY_CHILD[j] {
            let mean: f32 = targets.iter().map(|t| (t[c] - t[j]).length()).sum::<f32>() / nf as f32;
            has_dir[j] = available[j] && available[c] && mean > 1e-3;
        }
    }
    let rest_dir = |j: usize| rest[PRIMARY_CHILD[j].unwrap()] - rest[j];
    let toward_child = |j: usize, f: usize, g: Quat| {
        let c = PRIMARY_CHILD[j].unwrap();
        align(g, rest_dir(j), targets[f][c] - targets[f][j])
    };
    let mut global = vec![[Quat::IDENTITY; NUM_JOINTS]; nf];
    for (f, t) in targets.iter().enumerate() {
        let g = &mut global[f];
        g[0] = fit_two(
            rest[joint::L_HIP] - rest[joint::R_HIP],
            rest[joint::SPINE3] - rest[0],
            t[joint::L_HIP] - t[joint::R_HIP],
            t[joint::SPINE3] - t[0],
        );
        g[joint::SPINE3] = fit_two(
            rest[joint::L_SHOULDER] - rest[joint::R_SHOULDER],
            rest[joint::NECK] - rest[joint::SPINE3],
            t[joint::L_SHOULDER] - t[joint::R_SHOULDER],
            t[joint::NECK] - t[joint::SPINE3],
        );
        for (j, a) in [(joint::SPINE1, 1.0 / 3.0), (joint::SPINE2, 2.0 / 3.0)] {
            g[j] = toward_child(j, f, g[0].slerp(g[joint::SPINE3], a));
        }
    }
    let mut order: Vec<usize> = vec![joint::HEAD];
    order.extend((0..NUM_JOINTS).filter(|&j| ![0, 3, 6, 9, joint::HEAD].contains(&j)));
    for j in order {
        let parent = if j == joint::HEAD {
            joint::SPINE3
        } else {
            PARENTS[j].unwrap()
        };
        let swing_only = |f: usize, g: &[Quat; NUM_JOINTS]| {
            if has_dir[j] {
                toward_child(j, f, g[parent])
            } else {
                g[parent]
            }
        };
        if j == joint::NECK {
            for (f, g) in global.iter_mut().enumerate() {
                g[j] = toward_child(j, f, g[joint::SPINE3].slerp(g[joint::HEAD], 0.5));
            }
            continue;
        }
        let Some(k) = src.joint[j] else {
            for (f, g) in global.iter_mut().enumerate() {
                g[j] = swing_only(f, g);
            }
            continue;
        };
        // (without a direction the swing-only frame is the parent's: no swing)
        let alignment = twist_alignment((0..nf).map(|f| {
            let swung = swing_only(f, &global[f]);
            (
                src.rot(f, k).inverse() * swung,
                angle_between(swung, global[f][parent]),
            )
        }));
        for (f, g) in global.iter_mut().enumerate() {
            let r = src.rot(f, k) * alignment;
            g[j] = if has_dir[j] {
                toward_child(j, f, r)
            } else {
                r.normalize()
            };
        }
    }
    global
}

/// How far the SMPL bones' directions are from the source's, mean and worst bone.
fn quality(
    motion: &Motion,
    targets: &[[Vec3; NUM_JOINTS]],
    available: &[bool; NUM_JOINTS],
    skel: &Skeleton,
) -> RetargetQuality {
    let nf = targets.len();
    let mut sum_bone = [0.0f64; NUM_JOINTS];
    let mut counted = [false; NUM_JOINTS];
    for (f, target) in targets.iter().enumerate() {
        let pose = motion.pose(skel, f);
        for j in 1..NUM_JOINTS {
            let p = PARENTS[j].unwrap();
            if !(available[j] && available[p]) {
                continue;
            }
            let a = (target[j] - target[p]).normalize_or_zero();
            let b = (pose.joints[j] - pose.joints[p]).normalize_or_zero();
            if a == Vec3::ZERO || b == Vec3::ZERO {
                continue;
            }
            counted[j] = true;
            sum_bone[j] += a.dot(b).clamp(-1.0, 1.0).acos().to_degrees() as f64;
        }
    }
    let bones: Vec<(usize, f32)> = (1..NUM_JOINTS)
        .filter(|&j| counted[j])
        .map(|j| (j, (sum_bone[j] / nf as f64) as f32))
        .collect();
    let mean_deg = bones.iter().map(|b| b.1).sum::<f32>() / bones.len().max(1) as f32;
    let (wj, worst_deg) = bones
        .iter()
        .copied()
        .fold((0, 0.0), |a, b| if b.1 > a.1 { b } else { a });
    RetargetQuality {
        mean_deg,
        worst_bone: format!(
            "{}→{}",
            JOINT_NAMES[PARENTS[wj].unwrap_or(0)],
            JOINT_NAMES[wj]
        ),
        worst_deg,
    }
}

pub fn retarget(clip: &SourceClip, rig: &Rig, skel: &Skeleton) -> Result<Retargeted, Malformed> {
    if clip.num_frames() == 0 {
        return Err("no frames".into());
    }
    let src = source(clip, rig, skel)?;
    let (targets, available) = targets(&src, skel);
    let mut global = global_rotations(&src, &targets, &available, &skel.rest_joints());
    hinge_twists(&mut global, &skel.rest_joints());
    let local: Vec<[Quat; NUM_JOINTS]> = global.iter().map(global_to_local).collect();
    let root: Vec<Vec3> = targets.iter().map(|t| t[0]).collect();
    let mut motion = Motion::new(clip.fps, local, root);
    let quality = quality(&motion, &targets, &available, skel);
    put_on_floor(&mut motion, skel);
    Ok(Retargeted {
        motion,
        quality,
        scale: src.scale,
        up_axis: src.up_axis,
    })
}

/// Shifts the motion vertically so the soles touch y = 0 (the 2nd percentile of the lowest sole
/// per frame, so a glitch or a jump does not decide it).
pub fn put_on_floor(motion: &mut Motion, skel: &Skeleton) {
    let mut lows: Vec<f32> = (0..motion.len())
        .map(|f| {
            let p = forward_kinematics(skel, &motion.local_rot[f], motion.root[f]).joints;
            [
                p[joint::L_ANKLE].y - ANKLE_HEIGHT,
                p[joint::R_ANKLE].y - ANKLE_HEIGHT,
                p[joint::L_FOOT].y - FOOT_HEIGHT,
                p[joint::R_FOOT].y - FOOT_HEIGHT,
            ]
            .into_iter()
            .fold(f32::INFINITY, f32::min)
        })
        .collect();
    if lows.is_empty() {
        return;
    }
    lows.sort_by(f32::total_cmp);
    let floor = lows[(lows.len() as f32 * 0.02) as usize];
    for r in &mut motion.root {
        r.y -= floor;
    }
}
