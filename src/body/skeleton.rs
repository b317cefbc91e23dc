//! The SMPL 24-joint kinematic tree and its rest skeleton.

use glam::{Quat, Vec3};
use std::sync::OnceLock;

pub const NUM_JOINTS: usize = 24;

pub const JOINT_NAMES: [&str; NUM_JOINTS] = [
    "pelvis",
    "left_hip",
    "right_hip",
    "spine1",
    "left_knee",
    "right_knee",
    "spine2",
    "left_ankle",
    "right_ankle",
    "spine3",
    "left_foot",
    "right_foot",
    "neck",
    "left_collar",
    "right_collar",
    "head",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hand",
    "right_hand",
];

/// Parent of each joint; the pelvis (root) has none. Parents always precede children.
pub const PARENTS: [Option<usize>; NUM_JOINTS] = {
    const P: [i8; NUM_JOINTS] = [
        -1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21,
    ];
    let mut out = [None; NUM_JOINTS];
    let mut i = 0;
    while i < NUM_JOINTS {
        if P[i] >= 0 {
            out[i] = Some(P[i] as usize);
        }
        i += 1;
    }
    out
};

/// Named joint indices used across the project.
pub mod joint {
    pub const PELVIS: usize = 0;
    pub const L_HIP: usize = 1;
    pub const R_HIP: usize = 2;
    pub const SPINE1: usize = 3;
    pub const L_KNEE: usize = 4;
    pub const R_KNEE: usize = 5;
    pub const SPINE2: usize = 6;
    pub const L_ANKLE: usize = 7;
    pub const R_ANKLE: usize = 8;
    pub const SPINE3: usize = 9;
    pub const L_FOOT: usize = 10;
    pub const R_FOOT: usize = 11;
    pub const NECK: usize = 12;
    pub const L_COLLAR: usize = 13;
    pub const R_COLLAR: usize = 14;
    pub const HEAD: usize = 15;
    pub const L_SHOULDER: usize = 16;
    pub const R_SHOULDER: usize = 17;
    pub const L_ELBOW: usize = 18;
    pub const R_ELBOW: usize = 19;
    pub const L_WRIST: usize = 20;
    pub const R_WRIST: usize = 21;
    pub const L_HAND: usize = 22;
    pub const R_HAND: usize = 23;
}

/// Left/right counterpart of every joint (itself for the spine), for mirror augmentation.
pub const MIRROR: [usize; NUM_JOINTS] = [
    0, 2, 1, 3, 5, 4, 6, 8, 7, 9, 11, 10, 12, 14, 13, 15, 17, 16, 19, 18, 21, 20, 23, 22,
];

/// The hinge joints: (limb joint, its hinge child, the child's child, the way the child flexes in
/// the rest pose): thighs over knees that bend backwards, upper arms over elbows that bend
/// forwards. A child bends about `(bone × flexion)` of its limb's rest frame.
pub const HINGES: [(usize, usize, usize, Vec3); 4] = [
    (joint::L_HIP, joint::L_KNEE, joint::L_ANKLE, Vec3::NEG_Z),
    (joint::R_HIP, joint::R_KNEE, joint::R_ANKLE, Vec3::NEG_Z),
    (joint::L_SHOULDER, joint::L_ELBOW, joint::L_WRIST, Vec3::Z),
    (joint::R_SHOULDER, joint::R_ELBOW, joint::R_WRIST, Vec3::Z),
];

/// A hinge's directions, all unit, from the rest joints.
#[derive(Clone, Copy, Debug)]
pub struct HingeAxes {
    /// The limb's bone (hip → knee, shoulder → elbow).
    pub bone: Vec3,
    /// The hinge axis, in the limb's rest frame.
    pub axis: Vec3,
    /// The child's bone (knee → ankle, elbow → wrist).
    pub child_bone: Vec3,
    /// The shortest swing of the child's rest bone into the plane normal to the axis: SMPL's
    /// rest shanks and forearms sit 5-9° out of it, so a joint that only bends is this swing
    /// and then the bend about the axis.
    into_plane: Quat,
    /// Where the axis lies in the child's rest frame when the joint only bends.
    pub axis_in_child: Vec3,
}

impl HingeAxes {
    pub fn new(
        rest: &[Vec3; NUM_JOINTS],
        (j, c, end, flexion): (usize, usize, usize, Vec3),
    ) -> Self {
        let bone = (rest[c] - rest[j]).normalize();
        let axis = bone.cross(flexion).normalize();
        let child_bone = (rest[end] - rest[c]).normalize();
        let into_plane = Quat::from_rotation_arc(
            child_bone,
            (child_bone - axis * axis.dot(child_bone)).normalize(),
        );
        HingeAxes {
            bone,
            axis,
            child_bone,
            into_plane,
            axis_in_child: into_plane.inverse() * axis,
        }
    }

    /// The child's rotation in the limb's frame when the joint only bends, by `angle` (rad).
    pub fn bent(&self, angle: f32) -> Quat {
        Quat::from_axis_angle(self.axis, angle) * self.into_plane
    }
}

/// Foot joints whose contact the poser predicts (L_ankle, L_foot, R_ankle, R_foot).
pub const CONTACT_JOINTS: [usize; 4] = [7, 10, 8, 11];

/// Heights of the ankle and foot (toe-base) joints above the sole when standing, for putting
/// motion on the floor. Read off the SMPL template: the sole lies ~8 cm below the ankle joint.
pub const ANKLE_HEIGHT: f32 = 0.08;
pub const FOOT_HEIGHT: f32 = 0.02;

/// A foot's sole height from its ankle and toe-base joints: the lower of the two less its height
/// above the sole when standing.
pub fn sole_height(ankle: Vec3, toe: Vec3) -> f32 {
    (ankle.y - ANKLE_HEIGHT).min(toe.y - FOOT_HEIGHT)
}

/// Rest-pose joint positions for one body shape, with the pelvis at the origin (articulate
/// convention: the root joint sits exactly at the root translation).
#[derive(Clone, Debug, PartialEq)]
pub struct Skeleton {
    rest: [Vec3; NUM_JOINTS],
}

#[derive(serde::Deserialize)]
struct RestJointsFile {
    joint_names: Vec<String>,
    parents: Vec<i32>,
    rest_joints: Vec<[f32; 3]>,
}

const SMPL_MALE_JSON: &str = include_str!("../../assets/body/smpl_male_rest_joints.json");

impl Skeleton {
    /// The shipped mean-shape SMPL male skeleton (the model UIP/PIP/TransPose use).
    pub fn smpl_male() -> &'static Skeleton {
        static SKEL: OnceLock<Skeleton> = OnceLock::new();
        SKEL.get_or_init(|| {
            let file: RestJointsFile =
                serde_json::from_str(SMPL_MALE_JSON).expect("shipped skeleton JSON is valid");
            assert_eq!(file.joint_names, JOINT_NAMES, "shipped joint names");
            let parents: Vec<Option<usize>> = file
                .parents
                .iter()
                .map(|&p| usize::try_from(p).ok())
                .collect();
            assert_eq!(parents, PARENTS, "shipped parents");
            let mut j = [Vec3::ZERO; NUM_JOINTS];
            for (dst, src) in j.iter_mut().zip(&file.rest_joints) {
                *dst = Vec3::from_array(*src);
            }
            Skeleton::from_rest_joints(j)
        })
    }

    /// Builds a skeleton from absolute rest joints (any origin); shifts the pelvis to the origin.
    pub fn from_rest_joints(joints: [Vec3; NUM_JOINTS]) -> Self {
        let root = joints[0];
        Skeleton {
            rest: joints.map(|p| p - root),
        }
    }

    /// Rest position of every joint, pelvis at the origin.
    pub fn rest_joints(&self) -> &[Vec3; NUM_JOINTS] {
        &self.rest
    }

    /// Bone vector from the parent joint to `j` in the rest pose (zero for the root).
    pub fn bone(&self, j: usize) -> Vec3 {
        match PARENTS[j] {
            Some(p) => self.rest[j] - self.rest[p],
            None => Vec3::ZERO,
        }
    }

    /// Pelvis height above the floor when standing in the rest pose.
    pub fn standing_root_height(&self) -> f32 {
        let l = self.rest[joint::L_ANKLE].y - ANKLE_HEIGHT;
        let r = self.rest[joint::R_ANKLE].y - ANKLE_HEIGHT;
        -l.min(r)
    }

    /// Leg length (hip→knee→ankle), the reference for scaling source translations.
    pub fn leg_length(&self) -> f32 {
        let l = self.bone(joint::L_KNEE).length() + self.bone(joint::L_ANKLE).length();
        let r = self.bone(joint::R_KNEE).length() + self.bone(joint::R_ANKLE).length();
        0.5 * (l + r)
    }
}

/// Children of joint `j` in the kinematic tree.
pub fn children(j: usize) -> impl Iterator<Item = usize> {
    (0..NUM_JOINTS).filter(move |&c| PARENTS[c] == Some(j))
}

/// Whether joint `a` is `b` or one of its descendants.
pub fn is_descendant_or_self(a: usize, b: usize) -> bool {
    let mut cur = Some(a);
    while let Some(c) = cur {
        if c == b {
            return true;
        }
        cur = PARENTS[c];
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parents_precede_children_and_match_notes() {
        let want = [
            -1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21,
        ];
        for (j, p) in PARENTS.iter().enumerate() {
            assert_eq!(p.map_or(-1, |p| p as i32), want[j]);
            if let Some(p) = p {
                assert!(*p < j);
            }
        }
    }

    #[test]
    fn mirror_is_an_involution_that_swaps_sides() {
        for j in 0..NUM_JOINTS {
            assert_eq!(MIRROR[MIRROR[j]], j);
            let (a, b) = (JOINT_NAMES[j], JOINT_NAMES[MIRROR[j]]);
            assert_eq!(a.replace("left", "right"), b.replace("left", "right"));
        }
    }

    #[test]
    fn shipped_skeleton_is_the_male_mean_shape() {
        let s = Skeleton::smpl_male();
        assert_eq!(s.rest_joints()[0], Vec3::ZERO);
        // left hip of the male model, relative to its pelvis
        let lhip = s.rest_joints()[1];
        assert!((lhip - Vec3::new(0.0586, -0.0823, -0.0177)).length() < 1e-4);
        assert!((s.standing_root_height() - 0.976).abs() < 0.01);
    }
}
