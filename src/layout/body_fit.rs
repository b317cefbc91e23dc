//! The layout in the root's frame, from the body: the rotation of a canonical MDS layout that
//! puts each sensor where the mean skeleton and the sensors' measured orientations allow. A knee
//! sensor's knee lies a thigh's length from its hip, a wrist sensor's elbow an upper arm's length
//! from its shoulder, and the head sensor's head atop a spine bent as far as the head is turned.
//! The hips are fixed in the root's frame; the shoulders and the head follow the spine's guess,
//! so those terms are looser. The canonical frame leaves one turn about the pelvis–head axis to
//! a limb sensor; this fit takes it from all four.
//!
//! A fitted layout also says which way the thighs and upper arms point: from the hip or shoulder
//! to the knee or elbow its sensor implies. With the knee or elbow a hinge (`skeleton::HINGES`)
//! the measured shank or forearm fixes the limb's twist about that bone, so the fit gives each
//! limb's whole rotation ([`BodyFit::limbs`]), the rotations no sensor measures.

use super::{HEAD, LEFT_WRIST, Layout};
use crate::body::sensors::{NUM_SENSORS, ROOT_SENSOR, SENSOR_OFFSETS};
use crate::body::skeleton::{HINGES, HingeAxes, Skeleton, joint};
use glam::{Mat3, Quat, Vec3};

const RIGHT_WRIST: usize = 1;
const LEFT_KNEE: usize = 2;
const RIGHT_KNEE: usize = 3;
/// The spine's joints above the pelvis, to the head.
const SPINE: [usize; 5] = [
    joint::SPINE1,
    joint::SPINE2,
    joint::SPINE3,
    joint::NECK,
    joint::HEAD,
];
/// Azimuths tried about the pelvis–head axis before the Gauss–Newton steps.
const AZIMUTHS: usize = 16;
const STEPS: usize = 8;
/// Weight of the head's three residuals against the limbs' (its spine is a guess).
const HEAD_WEIGHT: f32 = 0.5;
/// Weight of the knees' residuals: their hips are fixed in the root's frame, exactly.
const KNEE_WEIGHT: f32 = 4.0;

/// A thigh or upper arm of the mean skeleton, in the order of `skeleton::HINGES`: what a frame's
/// fit takes as given.
struct RestLimb {
    /// The knee or wrist sensor on the child bone.
    sensor: usize,
    /// The limb's length.
    radius: f32,
    /// The limb's rest bone, hinge axis and their cross product, as columns.
    frame: Mat3,
    /// The hinge axis in the child's rest frame when the joint only bends.
    axis_in_child: Vec3,
}

fn rest_limbs() -> &'static [RestLimb; 4] {
    static LIMBS: std::sync::OnceLock<[RestLimb; 4]> = std::sync::OnceLock::new();
    LIMBS.get_or_init(|| {
        let skel = Skeleton::smpl_male();
        let sensors = [LEFT_KNEE, RIGHT_KNEE, LEFT_WRIST, RIGHT_WRIST];
        std::array::from_fn(|k| {
            let axes = HingeAxes::new(skel.rest_joints(), HINGES[k]);
            RestLimb {
                sensor: sensors[k],
                radius: skel.bone(HINGES[k].1).length(),
                frame: frame(axes.bone, axes.axis),
                axis_in_child: axes.axis_in_child,
            }
        })
    })
}

/// A thigh or upper arm in one frame: the sphere its child joint (knee, elbow) lies on, and
/// what turns it about its bone.
struct Limb {
    rest: &'static RestLimb,
    /// The hip or shoulder.
    centre: Vec3,
    /// The hinge axis in the root's frame, where the measured child bone holds it.
    hinge: Vec3,
}

/// The fit cost (m²) at which [`limb_trust`] halves: between what clean sensors' layouts cost
/// and what noisy ones do, whose limbs are far off (`cargo run --release --example body_fit [--
/// --uip]` prints both spreads; docs/experiments.md, "The limbs from the layout").
pub const LIMB_TRUST_COST: f32 = 0.02;

/// How much of the limbs a layout fitted at `cost` (m²) gives ([`BodyFit::limbs`]):
/// `1 / (1 + (cost / c)²)`, c = [`LIMB_TRUST_COST`]: nearly all at clean sensors' costs, little
/// at noisy ones'.
pub fn limb_trust(cost: f32) -> f32 {
    1.0 / (1.0 + (cost / LIMB_TRUST_COST).powi(2))
}

/// Where one frame's sensors' joints should lie, in the root's frame relative to the pelvis
/// sensor; made once a frame and fitted to each candidate layout.
pub struct BodyFit {
    /// Sensor site minus its joint, `O_s·o_s`, per sensor.
    offset: [Vec3; NUM_SENSORS],
    /// Knees and wrists: the limbs their joints hang from.
    limbs: [Limb; 4],
    /// The head joint's guessed position.
    head: Vec3,
    /// Which residuals count (the sensor has an orientation).
    valid: [bool; NUM_SENSORS],
}

impl BodyFit {
    /// From the sensors' root-relative orientations `ori` (the root's own entry is not used) and
    /// which of them are `valid`.
    pub fn new(ori: &[Mat3; NUM_SENSORS], valid: &[bool; NUM_SENSORS]) -> BodyFit {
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
        // each spine joint's position: its bone turned by the share of the joint below it
        let mut spine = [pelvis + skel.bone(SPINE[0]); 5];
        for k in 1..SPINE.len() {
            spine[k] = spine[k - 1] + share(k) * skel.bone(SPINE[k]);
        }
        let (spine3, spine3_turn) = (spine[2], share(3));
        let shoulder = |collar: usize, shoulder: usize| {
            spine3 + spine3_turn * (skel.bone(collar) + skel.bone(shoulder))
        };
        let hip = |j: usize| pelvis + skel.bone(j);
        let centres = [
            hip(joint::L_HIP),
            hip(joint::R_HIP),
            shoulder(joint::L_COLLAR, joint::L_SHOULDER),
            shoulder(joint::R_COLLAR, joint::R_SHOULDER),
        ];
        let limbs = std::array::from_fn(|k| {
            let rest = &rest_limbs()[k];
            Limb {
                rest,
                centre: centres[k],
                hinge: ori[rest.sensor] * rest.axis_in_child,
            }
        });
        BodyFit {
            offset,
            limbs,
            head: spine[4],
            valid: *valid,
        }
    }

    /// Weighted residuals of the layout `x` turned by `r`.
    fn residuals(&self, x: &Layout, r: Quat) -> [f32; 7] {
        let mut out = [0.0f32; 7];
        for (k, l) in self.limbs.iter().enumerate() {
            let s = l.rest.sensor;
            if self.valid[s] {
                let w = if k < 2 { KNEE_WEIGHT } else { 1.0 };
                out[k] = w * ((r * x[s] - self.offset[s] - l.centre).length() - l.rest.radius);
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

    /// The canonical layout `x` (pelvis sensor at the origin) turned into the root's frame, and
    /// the fit's remaining cost (m²).
    pub fn turn(&self, x: &Layout) -> (Layout, f32) {
        // start with the head where the spine puts it, then take the best turn about that axis
        let expected_head = self.head + self.offset[HEAD];
        let up = if x[HEAD].length() > 1e-6 {
            Quat::from_rotation_arc(x[HEAD].normalize(), expected_head.normalize())
        } else {
            Quat::IDENTITY
        };
        let axis = expected_head.normalize();
        let (mut cost, mut r) = (0..AZIMUTHS)
            .map(|k| {
                let turn =
                    Quat::from_axis_angle(axis, std::f32::consts::TAU * k as f32 / AZIMUTHS as f32);
                let r = turn * up;
                (self.cost(x, r), r)
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .unwrap_or((self.cost(x, Quat::IDENTITY), Quat::IDENTITY));
        // Gauss–Newton on a small rotation ω applied before r, numerical Jacobian, damped; a step
        // that does not lower the cost ends it
        const H: f32 = 1e-3;
        for _ in 0..STEPS {
            let r0 = self.residuals(x, r);
            let cols: [[f32; 7]; 3] = std::array::from_fn(|c| {
                let mut w = Vec3::ZERO;
                w[c] = H;
                let rc = self.residuals(x, Quat::from_scaled_axis(w) * r);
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
            let next = (Quat::from_scaled_axis(-(jtj.inverse() * jtr)) * r).normalize();
            let next_cost = self.cost(x, next);
            if next_cost >= cost {
                break;
            }
            (cost, r) = (next_cost, next);
        }
        (x.map(|p| r * p), cost)
    }

    /// The thighs' and upper arms' rotations in the root's frame (root-relative rows, in the
    /// order of `skeleton::HINGES`) that the `fitted` layout (from [`Self::turn`]) implies: each
    /// bone points from its hip or shoulder to the knee or elbow its sensor puts there, turned
    /// about it so the measured shank or forearm bends about the limb's hinge axis. `None` where
    /// the sensor has no orientation or the bone lies along the hinge axis.
    pub fn limbs(&self, fitted: &Layout) -> [Option<Mat3>; 4] {
        self.limbs.each_ref().map(|l| {
            let s = l.rest.sensor;
            if !self.valid[s] {
                return None;
            }
            let bone = fitted[s] - self.offset[s] - l.centre;
            // the bone as the hinge allows it: normal to the axis
            let normal = bone - l.hinge * l.hinge.dot(bone);
            (normal.length() > 0.1 * bone.length() && bone.length() > 1e-6)
                .then(|| frame(normal.normalize(), l.hinge) * l.rest.frame.transpose())
        })
    }
}

/// The right-handed frame whose columns are the unit `bone`, the unit `axis` normal to it and
/// their cross product.
fn frame(bone: Vec3, axis: Vec3) -> Mat3 {
    Mat3::from_cols(bone, axis, bone.cross(axis))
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
            .map(|c| BodyFit::new(&ori, &[true; NUM_SENSORS]).turn(&c))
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

    #[test]
    fn the_fitted_layout_gives_the_limbs_whole_rotations_when_knees_and_elbows_only_bend() {
        let skel = Skeleton::smpl_male();
        let sites = SensorSites::from_offsets(skel);
        let mut local = [Quat::IDENTITY; NUM_JOINTS];
        local[0] = Quat::from_euler(glam::EulerRot::YXZ, -2.1, 0.1, 0.05);
        // thighs and upper arms swung and twisted about their bones: what no sensor measures
        let limbs = [
            (-0.9, 0.2, 0.4),
            (0.4, -0.1, -0.3),
            (-0.3, 0.5, -0.9),
            (0.6, 0.8, 0.7),
        ];
        let bends = [0.9, 0.3, 1.1, 0.6];
        for (k, h) in HINGES.iter().enumerate() {
            let (x, y, z) = limbs[k];
            local[h.0] = Quat::from_euler(glam::EulerRot::XYZ, x, y, z);
            local[h.1] = HingeAxes::new(skel.rest_joints(), *h).bent(bends[k]);
        }
        let pose = forward_kinematics(skel, &local, Vec3::new(0.0, 0.9, 0.0));
        let p = sites.positions(&pose);
        let root = pose.global_rot[0].inverse();
        let ori = orientations(&pose).map(|q| Mat3::from_quat(root * q));
        let d = std::array::from_fn(|i| std::array::from_fn(|j| p[i].distance(p[j])));
        let canonical = canonicalize(&mds(&d));
        let fit = BodyFit::new(&ori, &[true; NUM_SENSORS]);
        let (fitted, _) = [canonical, crate::layout::mirror_z(&canonical)]
            .map(|c| fit.turn(&c))
            .into_iter()
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap();
        for (k, limb) in fit.limbs(&fitted).into_iter().enumerate() {
            let j = HINGES[k].0;
            let truth = root * pose.global_rot[j];
            let got = Quat::from_mat3(&limb.expect("every sensor has an orientation"));
            let deg = got.angle_between(truth).to_degrees();
            assert!(deg < 5.0, "joint {j}: {deg}°");
        }
        // a limb whose sensor has no orientation has none
        let mut valid = [true; NUM_SENSORS];
        valid[LEFT_KNEE] = false;
        assert!(BodyFit::new(&ori, &valid).limbs(&fitted)[0].is_none());
    }
}
