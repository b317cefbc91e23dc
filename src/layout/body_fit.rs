//! The layout in the root's frame, from the body: the rotation of a canonical MDS layout that
//! puts each sensor where the mean skeleton and the sensors' measured orientations allow. A knee
//! sensor's knee lies a thigh's length from its hip, a wrist sensor's elbow an upper arm's length
//! from its shoulder, and the head sensor's head atop a spine bent as far as the head is turned.
//! The hips are fixed in the root's frame; the shoulders and the head follow the spine's guess,
//! so those terms are looser. The canonical frame leaves one turn about the pelvis–head axis to
//! a limb sensor; this fit takes it from all four.

use super::Layout;
use crate::body::sensors::{NUM_SENSORS, ROOT_SENSOR, SENSOR_OFFSETS};
use crate::body::skeleton::Skeleton;
use glam::{Mat3, Quat, Vec3};

const LEFT_WRIST: usize = 0;
const RIGHT_WRIST: usize = 1;
const LEFT_KNEE: usize = 2;
const RIGHT_KNEE: usize = 3;
const HEAD: usize = 4;
/// The spine's joints from the pelvis to the head (spine1, spine2, spine3, neck, head).
const SPINE: [usize; 5] = [3, 6, 9, 12, 15];
/// Azimuths tried about the pelvis–head axis before the Gauss–Newton steps.
const AZIMUTHS: usize = 16;
const STEPS: usize = 8;
/// Weight of the head's three residuals against the limbs' (its spine is a guess).
const HEAD_WEIGHT: f32 = 0.5;
/// Weight of the knees' residuals: their hips are fixed in the root's frame, exactly.
const KNEE_WEIGHT: f32 = 4.0;

/// Where the sensors' joints should lie, in the root's frame relative to the pelvis sensor.
struct Anchors {
    /// Sensor site minus its joint, `O_s·o_s`, per sensor.
    offset: [Vec3; NUM_SENSORS],
    /// Knees and wrists: the centre and radius of the sphere their joint lies on.
    sphere: [(usize, Vec3, f32); 4],
    /// The head joint's guessed position.
    head: Vec3,
    /// Which residuals count (the sensor has an orientation).
    valid: [bool; NUM_SENSORS],
}

impl Anchors {
    fn new(ori: &[Mat3; NUM_SENSORS], valid: &[bool; NUM_SENSORS]) -> Anchors {
        let skel = Skeleton::smpl_male();
        let offset: [Vec3; NUM_SENSORS] = std::array::from_fn(|s| {
            if s == ROOT_SENSOR {
                SENSOR_OFFSETS[s]
            } else {
                ori[s] * SENSOR_OFFSETS[s]
            }
        });
        let pelvis = -offset[ROOT_SENSOR];
        // the head's turn relative to the pelvis spread evenly over the spine's five joints
        let head_turn = if valid[HEAD] {
            Quat::from_mat3(&ori[HEAD]).normalize()
        } else {
            Quat::IDENTITY
        };
        let share = |k: usize| Quat::IDENTITY.slerp(head_turn, k as f32 / SPINE.len() as f32);
        let mut joint = pelvis + skel.bone(SPINE[0]);
        let mut spine3 = Vec3::ZERO;
        for (k, &j) in SPINE.iter().enumerate().skip(1) {
            joint += share(k) * skel.bone(j);
            if j == 9 {
                spine3 = joint;
            }
        }
        let spine3_turn = share(3);
        let shoulder = |collar: usize, shoulder: usize| {
            spine3 + spine3_turn * (skel.bone(collar) + skel.bone(shoulder))
        };
        Anchors {
            offset,
            sphere: [
                (LEFT_KNEE, pelvis + skel.bone(1), skel.bone(4).length()),
                (RIGHT_KNEE, pelvis + skel.bone(2), skel.bone(5).length()),
                (LEFT_WRIST, shoulder(13, 16), skel.bone(18).length()),
                (RIGHT_WRIST, shoulder(14, 17), skel.bone(19).length()),
            ],
            head: joint,
            valid: *valid,
        }
    }

    /// Weighted residuals of the layout `x` turned by `r`.
    fn residuals(&self, x: &Layout, r: Quat) -> [f32; 7] {
        let mut out = [0.0f32; 7];
        for (k, &(s, centre, radius)) in self.sphere.iter().enumerate() {
            if self.valid[s] {
                let w = if k < 2 { KNEE_WEIGHT } else { 1.0 };
                out[k] = w * ((r * x[s] - self.offset[s] - centre).length() - radius);
            }
        }
        if self.valid[HEAD] {
            let d = (r * x[HEAD] - self.offset[HEAD] - self.head) * HEAD_WEIGHT;
            out[4..].copy_from_slice(&d.to_array());
        }
        out
    }

    fn cost(&self, x: &Layout, r: Quat) -> f32 {
        self.residuals(x, r).iter().map(|v| v * v).sum()
    }
}

/// The canonical layout `x` (pelvis sensor at the origin) turned into the root's frame, given
/// the sensors' root-relative orientations `ori` (the root's own entry is not used) and which of
/// them are `valid`; also the fit's remaining cost (m²).
pub fn to_root_frame(
    x: &Layout,
    ori: &[Mat3; NUM_SENSORS],
    valid: &[bool; NUM_SENSORS],
) -> (Layout, f32) {
    let a = Anchors::new(ori, valid);
    // start with the head where the spine puts it, then take the best turn about that axis
    let expected_head = a.head + a.offset[HEAD];
    let up = if x[HEAD].length() > 1e-6 {
        Quat::from_rotation_arc(x[HEAD].normalize(), expected_head.normalize())
    } else {
        Quat::IDENTITY
    };
    let axis = expected_head.normalize();
    let mut r = (0..AZIMUTHS)
        .map(|k| {
            let turn =
                Quat::from_axis_angle(axis, std::f32::consts::TAU * k as f32 / AZIMUTHS as f32);
            turn * up
        })
        .min_by(|p, q| a.cost(x, *p).total_cmp(&a.cost(x, *q)))
        .unwrap_or(Quat::IDENTITY);
    // Gauss–Newton on a small rotation ω applied before r, numerical Jacobian, damped
    const H: f32 = 1e-3;
    for _ in 0..STEPS {
        let r0 = a.residuals(x, r);
        let cols: [[f32; 7]; 3] = std::array::from_fn(|c| {
            let mut w = Vec3::ZERO;
            w[c] = H;
            let rc = a.residuals(x, Quat::from_scaled_axis(w) * r);
            std::array::from_fn(|i| (rc[i] - r0[i]) / H)
        });
        let dot = |u: &[f32; 7], v: &[f32; 7]| u.iter().zip(v).map(|(p, q)| p * q).sum::<f32>();
        let jtj = Mat3::from_cols_array_2d(&std::array::from_fn(|i| {
            std::array::from_fn(|j| dot(&cols[i], &cols[j]))
        })) + Mat3::from_diagonal(Vec3::splat(1e-4));
        let jtr = Vec3::new(dot(&cols[0], &r0), dot(&cols[1], &r0), dot(&cols[2], &r0));
        if jtj.determinant().abs() < 1e-12 {
            break;
        }
        let step = -(jtj.inverse() * jtr);
        let next = (Quat::from_scaled_axis(step) * r).normalize();
        if a.cost(x, next) >= a.cost(x, r) {
            break;
        }
        r = next;
    }
    (x.map(|p| r * p), a.cost(x, r))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::fk::forward_kinematics;
    use crate::body::sensors::{SensorSites, orientations};
    use crate::body::skeleton::NUM_JOINTS;
    use crate::layout::{canonicalize, mds};

    #[test]
    fn a_canonical_layout_is_turned_back_into_the_root_frame() {
        let skel = Skeleton::smpl_male();
        let sites = SensorSites::from_offsets(skel);
        let mut local = [Quat::IDENTITY; NUM_JOINTS];
        local[0] = Quat::from_euler(glam::EulerRot::YXZ, 1.3, 0.2, 0.1);
        local[1] = Quat::from_rotation_x(-0.9); // left hip flexed
        local[2] = Quat::from_rotation_x(0.3);
        local[4] = Quat::from_rotation_x(0.8);
        local[16] = Quat::from_rotation_z(-1.1); // left arm down
        local[17] = Quat::from_rotation_y(0.8);
        local[18] = Quat::from_rotation_y(0.7);
        let pose = forward_kinematics(skel, &local, Vec3::new(0.4, 0.9, -1.0));
        let p = sites.positions(&pose);
        let root = pose.global_rot[0].inverse();
        let truth: Layout = p.map(|v| root * (v - p[ROOT_SENSOR]));
        let ori = orientations(&pose).map(|q| Mat3::from_quat(root * q));
        let d = std::array::from_fn(|i| std::array::from_fn(|j| p[i].distance(p[j])));
        let canonical = canonicalize(&mds(&d));
        // the canonical layout or its reflection, whichever the body fits
        let (fitted, cost) = [canonical, crate::layout::mirror_z(&canonical)]
            .map(|c| to_root_frame(&c, &ori, &[true; NUM_SENSORS]))
            .into_iter()
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap();
        let worst = fitted
            .iter()
            .zip(&truth)
            .map(|(a, b)| a.distance(*b))
            .fold(0.0f32, f32::max);
        assert!(
            worst < 0.05,
            "{worst} m (cost {cost}): {fitted:?} vs {truth:?}"
        );
    }
}
