//! The six body-worn sensors: their order, the joint each one's orientation follows, where each one
//! sits on the body, and the 15 UWB pairs between them.

use super::fk::Pose;
use super::skeleton::{NUM_JOINTS, Skeleton};
use glam::{Quat, Vec3};

pub const NUM_SENSORS: usize = 6;
pub const NUM_PAIRS: usize = 15;

/// Sensor order used everywhere: left wrist, right wrist, left knee, right knee, head, pelvis.
pub const SENSOR_NAMES: [&str; NUM_SENSORS] = ["lw", "rw", "lk", "rk", "head", "root"];

/// Index of the pelvis (root) sensor, the reference of the root-relative normalisation.
pub const ROOT_SENSOR: usize = 5;

/// The SMPL joint whose global rotation each sensor reports (forearm, forearm, shank, shank,
/// head, pelvis).
pub const SENSOR_JOINTS: [usize; NUM_SENSORS] = [18, 19, 4, 5, 15, 0];

/// SMPL mesh vertices where the sensors sit (TransPose/PIP convention); used when the user
/// supplies an SMPL model file.
pub const SENSOR_VERTICES: [usize; NUM_SENSORS] = [1961, 5424, 1176, 4662, 411, 3021];

/// Without a model file, each sensor sits at this offset from its orientation joint, given in the
/// rest pose (metres; +x left, +y up, +z forward). The offsets approximate the vertices above on
/// the mean male shape: wrists on the back of the forearm just before the wrist joint, knees on the
/// shin just below the kneecap, head on the forehead, pelvis on the lower back.
pub const SENSOR_OFFSETS: [Vec3; NUM_SENSORS] = [
    Vec3::new(0.239, 0.036, -0.007),
    Vec3::new(-0.242, 0.031, -0.005),
    Vec3::new(0.0, -0.06, 0.055),
    Vec3::new(0.0, -0.06, 0.055),
    Vec3::new(0.0, 0.10, 0.08),
    Vec3::new(0.0, 0.02, -0.09),
];

/// Sensor left/right counterparts, for mirror augmentation.
pub const SENSOR_MIRROR: [usize; NUM_SENSORS] = [1, 0, 3, 2, 4, 5];

/// UWB pairs: the strict upper triangle in row-major order, (0,1) (0,2) … (4,5).
pub const PAIRS: [(usize, usize); NUM_PAIRS] = {
    let mut out = [(0, 0); NUM_PAIRS];
    let (mut i, mut k) = (0, 0);
    while i < NUM_SENSORS {
        let mut j = i + 1;
        while j < NUM_SENSORS {
            out[k] = (i, j);
            k += 1;
            j += 1;
        }
        i += 1;
    }
    out
};

/// The distance of every pair of sensors at site positions `p` (the order of [`PAIRS`]).
pub fn site_distances(p: &[Vec3; NUM_SENSORS]) -> [f32; NUM_PAIRS] {
    std::array::from_fn(|k| {
        let (i, j) = PAIRS[k];
        p[i].distance(p[j])
    })
}

/// Index into [`PAIRS`] of the unordered pair {i, j}, i ≠ j.
pub fn pair_index(i: usize, j: usize) -> usize {
    let (a, b) = if i < j { (i, j) } else { (j, i) };
    debug_assert!(a != b && b < NUM_SENSORS);
    // rows before a contribute (5 + 4 + …) pairs
    a * (2 * NUM_SENSORS - a - 1) / 2 + (b - a - 1)
}

/// Where one sensor sits: a rest-pose position skinned by a few joints (linear blend skinning).
#[derive(Clone, Debug, PartialEq)]
pub struct Site {
    pub rest: Vec3,
    pub weights: Vec<(usize, f32)>,
}

/// The six sensor sites of one body.
#[derive(Clone, Debug, PartialEq)]
pub struct SensorSites {
    pub sites: [Site; NUM_SENSORS],
    /// Rest joints the skinning is relative to.
    pub rest_joints: [Vec3; NUM_JOINTS],
}

impl SensorSites {
    /// Sites from [`SENSOR_OFFSETS`], each rigidly attached to its orientation joint.
    pub fn from_offsets(skel: &Skeleton) -> Self {
        let rest_joints = *skel.rest_joints();
        let sites = std::array::from_fn(|s| {
            let j = SENSOR_JOINTS[s];
            Site {
                rest: rest_joints[j] + SENSOR_OFFSETS[s],
                weights: vec![(j, 1.0)],
            }
        });
        SensorSites { sites, rest_joints }
    }

    /// World positions of the six sensors for a posed body (LBS without pose blend shapes).
    pub fn positions(&self, pose: &Pose) -> [Vec3; NUM_SENSORS] {
        std::array::from_fn(|s| {
            let site = &self.sites[s];
            site.weights
                .iter()
                .map(|&(j, w)| {
                    w * (pose.joints[j] + pose.global_rot[j] * (site.rest - self.rest_joints[j]))
                })
                .sum()
        })
    }
}

/// Global orientations of the six sensors for a posed body.
pub fn orientations(pose: &Pose) -> [Quat; NUM_SENSORS] {
    SENSOR_JOINTS.map(|j| pose.global_rot[j])
}

/// The sensors' bone orientations of a body standing facing +z, arms out to the sides (SMPL's
/// rest pose, a T-pose) or hanging down (an N-pose).
pub fn standing_orientations(arms_down: bool) -> [Quat; NUM_SENSORS] {
    // left arm +x → down: −90° about z; right arm −x → down: +90°
    let arm = |s: f32| match arms_down {
        false => Quat::IDENTITY,
        true => Quat::from_rotation_z(-s * std::f32::consts::FRAC_PI_2),
    };
    let mut q = [Quat::IDENTITY; NUM_SENSORS];
    q[0] = arm(1.0);
    q[1] = arm(-1.0);
    q
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::forward_kinematics;

    #[test]
    fn pair_order_is_strict_upper_triangle() {
        assert_eq!(PAIRS[0], (0, 1));
        assert_eq!(PAIRS[4], (0, 5));
        assert_eq!(PAIRS[5], (1, 2));
        assert_eq!(PAIRS[14], (4, 5));
        for (k, &(i, j)) in PAIRS.iter().enumerate() {
            assert_eq!(pair_index(i, j), k);
            assert_eq!(pair_index(j, i), k);
        }
    }

    #[test]
    fn offset_sites_follow_their_joint() {
        let skel = Skeleton::smpl_male();
        let sites = SensorSites::from_offsets(skel);
        let mut local = [Quat::IDENTITY; NUM_JOINTS];
        let rest = sites.positions(&forward_kinematics(skel, &local, Vec3::ZERO));
        for s in 0..NUM_SENSORS {
            let j = SENSOR_JOINTS[s];
            assert!((rest[s] - skel.rest_joints()[j] - SENSOR_OFFSETS[s]).length() < 1e-6);
        }
        // bending the left elbow by 90° about y swings the left wrist sensor forward
        local[18] = Quat::from_rotation_y(-std::f32::consts::FRAC_PI_2);
        let pose = forward_kinematics(skel, &local, Vec3::ZERO);
        let p = sites.positions(&pose);
        let elbow = pose.joints[18];
        assert!((p[0] - elbow).z > 0.2, "{:?}", p[0] - elbow);
        assert!((p[1] - rest[1]).length() < 1e-6);
    }

    #[test]
    fn sensor_mirror_matches_names() {
        for s in 0..NUM_SENSORS {
            let a = SENSOR_NAMES[s].replace('l', "x").replace('r', "x");
            let b = SENSOR_NAMES[SENSOR_MIRROR[s]]
                .replace('l', "x")
                .replace('r', "x");
            assert_eq!(a, b);
        }
    }
}
