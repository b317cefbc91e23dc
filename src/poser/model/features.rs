//! The model's per-frame vectors, in one place.
//!
//! * `x_imu` (132): root-relative accelerations (g, sensor-major xyz), root-relative orientations
//!   (row-major 3×3 each; the root's is global), the full 6×6 UWB matrix row-major (metres, zero
//!   diagonal, zero where a pair is invalid) and, for a model with
//!   [`PoserConfig::limb_fit_skip`], the thighs' and upper arms' root-relative rotations that the
//!   body's fit of the layout implies, scaled by how well the body fits the layout
//!   (`body_fit::limb_trust`; 6D each, zero otherwise and where the fit has none).
//! * layout (36): the resolved canonical MDS layout then its mirrored candidate, point-major.
//! * motion x₀ (151): 24 joint rotations in 6D (joint 0 = global root orientation; the others
//!   local or root-relative, the model's [`JointRotations`]), the root
//!   translation (x, z relative to the window's anchor frame, y = height above the floor), and four
//!   foot-contact values for joints 7, 10, 8, 11.

use super::config::{COND_DIM, IMU_DIM, JointRotations, LAYOUT_DIM, MOTION_DIM, PoserConfig};
use crate::body::fk::Pose;
use crate::body::rotation::{mat3_to_6d, quat_to_6d, rot6d_to_quat};
use crate::body::sensors::{NUM_SENSORS, PAIRS, ROOT_SENSOR, SENSOR_JOINTS};
use crate::body::skeleton::{CONTACT_JOINTS, HINGES, NUM_JOINTS, PARENTS};
use crate::layout::body_fit::{BodyFit, limb_trust};
use crate::layout::{Layout, LayoutPair, mirror_z};
use crate::signals::SensorFrame;
use crate::signals::normalize::{RootRelative, root_relative};
use glam::{Quat, Vec3};

pub const TRANSLATION: usize = 144;
pub const CONTACT: usize = 147;
/// Where x_imu's orientations (six row-major 3×3) and its UWB matrix start.
pub const ORIENTATION_OFFSET: usize = 18;
pub const UWB_OFFSET: usize = 72;
/// Where x_imu's fitted limb rows start: four 6D rows, the limbs of `skeleton::HINGES`.
pub const LIMB_OFFSET: usize = 108;

/// A foot joint is in contact when it moves less than this per frame (metres).
pub const CONTACT_SPEED: f32 = 0.0125;

/// x_imu of frame `f` but its fitted-limb block; `rel` is `f` relative to the root
/// (`signals::normalize::root_relative`).
pub fn imu_features(f: &SensorFrame, rel: &RootRelative, use_uwb: bool) -> [f32; IMU_DIM] {
    let mut x = [0.0f32; IMU_DIM];
    for s in 0..NUM_SENSORS {
        // a sensor without data contributes zeros, which training also shows the network
        if !f.imu_valid[s] {
            continue;
        }
        x[3 * s..3 * s + 3].copy_from_slice(&rel.acc[s].to_array());
        for r in 0..3 {
            for c in 0..3 {
                x[ORIENTATION_OFFSET + 9 * s + 3 * r + c] = rel.ori[s].col(c)[r];
            }
        }
    }
    if use_uwb {
        for (k, &(i, j)) in PAIRS.iter().enumerate() {
            if f.uwb_valid[k] {
                x[UWB_OFFSET + 6 * i + j] = f.dist[k];
                x[UWB_OFFSET + 6 * j + i] = f.dist[k];
            }
        }
    }
    x
}

/// One frame's x_imu and layout input for a model of `cfg`; `pair` is the reflection tracker's
/// layouts of the frame (none without UWB).
pub fn frame_inputs(
    f: &SensorFrame,
    pair: Option<&LayoutPair>,
    cfg: &PoserConfig,
) -> ([f32; IMU_DIM], [f32; LAYOUT_DIM]) {
    let rel = root_relative(f);
    let mut x_imu = imu_features(f, &rel, cfg.ablation.uses_uwb());
    // the limbs come from the layout, which the no-SPL ablation keeps from the network
    let limbs = cfg.limb_fit_skip && cfg.ablation.uses_layouts();
    let mut candidates = pair.map(|p| (p.resolved, p.mirrored));
    if let Some(p) = pair.filter(|_| cfg.body_fit_layout || limbs) {
        let fit = BodyFit::new(&rel.ori, &f.imu_valid);
        let (better, other, cost) = fitted_pair(&fit, p);
        if limbs {
            // a layout the body does not fit (noisy ranges) hands over less of its limbs
            let trust = limb_trust(cost);
            for (k, limb) in fit.limbs(&better).into_iter().enumerate() {
                if let Some(m) = limb {
                    x_imu[LIMB_OFFSET + 6 * k..][..6]
                        .copy_from_slice(&mat3_to_6d(m).map(|v| v * trust));
                }
            }
        }
        if cfg.body_fit_layout {
            candidates = Some((better, other));
        }
    }
    (x_imu, layout_features(candidates))
}

/// Both reflections of `pair`'s layout (the mirrored candidate and its own mirror, the
/// unresolved canonical layout: the resolved one is one of the two) turned into the root's frame
/// by the body's `fit`, the one the body fits better first, and its fit cost (m²). The
/// reflection tracker only keeps the first frame's reflection, right or wrong (wrong in 55 % of
/// the clean validation frames, and the fit's cost picks the right one in all of them: `cargo run
/// --release --example body_fit`).
fn fitted_pair(fit: &BodyFit, pair: &LayoutPair) -> (Layout, Layout, f32) {
    let (a, cost_a) = fit.turn(&mirror_z(&pair.mirrored));
    let (b, cost_b) = fit.turn(&pair.mirrored);
    if cost_b < cost_a {
        (b, a, cost_b)
    } else {
        (a, b, cost_a)
    }
}

/// The layout input from a frame's two candidate layouts, the one taken for right first (zero
/// without them).
fn layout_features(candidates: Option<(Layout, Layout)>) -> [f32; LAYOUT_DIM] {
    let mut x = [0.0f32; LAYOUT_DIM];
    if let Some((resolved, mirrored)) = candidates {
        for p in 0..NUM_SENSORS {
            x[3 * p..3 * p + 3].copy_from_slice(&resolved[p].to_array());
            x[18 + 3 * p..18 + 3 * p + 3].copy_from_slice(&mirrored[p].to_array());
        }
    }
    x
}

/// Width of [`root_frame_sites`]: six points × 3.
pub const SITES_DIM: usize = 3 * NUM_SENSORS;

/// The sensors' positions `sites` of a posed body relative to the pelvis sensor, in the root's
/// frame (the frame of x_imu's root-relative orientations), point-major: the layout the Rotation
/// Estimator should give when the distances are exact and the reflection resolved.
pub fn root_frame_sites(sites: &[Vec3; NUM_SENSORS], pose: &Pose) -> [f32; SITES_DIM] {
    let to_root = pose.global_rot[0].inverse();
    let mut x = [0.0f32; SITES_DIM];
    for (p, site) in sites.iter().enumerate() {
        let v = to_root * (*site - sites[ROOT_SENSOR]);
        x[3 * p..3 * p + 3].copy_from_slice(&v.to_array());
    }
    x
}

/// What [`PoserConfig::sensor_skip`] adds to x̂₀ from a condition row (its x_imu part): each
/// sensor's measured orientation (root-relative; the root's global) as its bone's 6D row, and
/// the fitted limb rows as the thighs' and upper arms' (zero unless the model has
/// [`PoserConfig::limb_fit_skip`]); zero where the sensor has no data and in every other channel.
pub fn add_measured_rows(cond: &[f32], x0: &mut [f32]) {
    for (s, &j) in SENSOR_JOINTS.iter().enumerate() {
        let m = &cond[ORIENTATION_OFFSET + 9 * s..][..9];
        // 6D = the first two columns of the row-major 3×3
        for (k, i) in [0, 3, 6, 1, 4, 7].into_iter().enumerate() {
            x0[6 * j + k] += m[i];
        }
    }
    for (k, (j, ..)) in HINGES.iter().enumerate() {
        for (x, c) in x0[6 * j..][..6]
            .iter_mut()
            .zip(&cond[LIMB_OFFSET + 6 * k..][..6])
        {
            *x += c;
        }
    }
}

/// [`add_measured_rows`] as a matrix (COND_DIM × MOTION_DIM, row-major): a condition row times
/// it is what the rows gain.
pub fn measured_rows_map() -> Vec<f32> {
    let mut map = vec![0.0f32; COND_DIM * MOTION_DIM];
    for (c, row) in map.chunks_exact_mut(MOTION_DIM).enumerate() {
        let mut unit = [0.0f32; COND_DIM];
        unit[c] = 1.0;
        add_measured_rows(&unit, row);
    }
    map
}

/// Contact labels from global joint positions: 1 where the joint moved less than
/// [`CONTACT_SPEED`] since the previous frame; frame 0 copies frame 1.
pub fn contact_labels(poses: &[Pose]) -> Vec<[f32; 4]> {
    let mut out: Vec<[f32; 4]> = (0..poses.len())
        .map(|n| {
            if n == 0 {
                return [0.0; 4];
            }
            CONTACT_JOINTS.map(|j| {
                ((poses[n].joints[j] - poses[n - 1].joints[j]).length() < CONTACT_SPEED) as u8
                    as f32
            })
        })
        .collect();
    if out.len() > 1 {
        out[0] = out[1];
    }
    out
}

/// Local rotations → root-relative ones (joint 0 keeps its global orientation): G_j = G_p L_j
/// down the tree, the root's own frame the identity.
fn root_relative_rotations(local: &[Quat; NUM_JOINTS]) -> [Quat; NUM_JOINTS] {
    let mut g = [Quat::IDENTITY; NUM_JOINTS];
    for j in 1..NUM_JOINTS {
        g[j] = g[PARENTS[j].expect("non-root")] * local[j];
    }
    g[0] = local[0];
    g
}

/// The inverse of [`root_relative_rotations`]: L_j = G_p⁻¹ G_j.
fn local_rotations(g: &[Quat; NUM_JOINTS]) -> [Quat; NUM_JOINTS] {
    std::array::from_fn(|j| match PARENTS[j] {
        None => g[0],
        Some(0) => g[j],
        Some(p) => (g[p].conjugate() * g[j]).normalize(),
    })
}

/// x₀ of one frame: rotations in the model's frame, root relative to `anchor` in x and z, and
/// contacts.
pub fn encode_frame(
    local: &[Quat; NUM_JOINTS],
    root: Vec3,
    anchor: Vec3,
    contact: [f32; 4],
    rotations: JointRotations,
) -> [f32; MOTION_DIM] {
    let mut x = [0.0f32; MOTION_DIM];
    let rot = match rotations {
        JointRotations::Local => *local,
        JointRotations::RootRelative => root_relative_rotations(local),
    };
    for j in 0..NUM_JOINTS {
        x[6 * j..6 * j + 6].copy_from_slice(&quat_to_6d(rot[j]));
    }
    x[TRANSLATION] = root.x - anchor.x;
    x[TRANSLATION + 1] = root.y;
    x[TRANSLATION + 2] = root.z - anchor.z;
    x[CONTACT..CONTACT + 4].copy_from_slice(&contact);
    x
}

/// Inverse of [`encode_frame`]: local rotations (Gram–Schmidt), absolute root, contact logits.
pub fn decode_frame(
    x: &[f32],
    anchor: Vec3,
    rotations: JointRotations,
) -> ([Quat; NUM_JOINTS], Vec3, [f32; 4]) {
    let rot = std::array::from_fn(|j| rot6d_to_quat(&x[6 * j..6 * j + 6]));
    let rot = match rotations {
        JointRotations::Local => rot,
        JointRotations::RootRelative => local_rotations(&rot),
    };
    let root = Vec3::new(
        x[TRANSLATION] + anchor.x,
        x[TRANSLATION + 1],
        x[TRANSLATION + 2] + anchor.z,
    );
    (
        rot,
        root,
        [x[CONTACT], x[CONTACT + 1], x[CONTACT + 2], x[CONTACT + 3]],
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::rotation::angle_between;

    #[test]
    fn motion_frames_round_trip() {
        let local: [Quat; NUM_JOINTS] =
            std::array::from_fn(|j| Quat::from_scaled_axis(Vec3::new(0.1 * j as f32, -0.3, 0.2)));
        let root = Vec3::new(1.5, 0.93, -2.0);
        let anchor = Vec3::new(1.0, 0.5, -1.0);
        for rotations in [JointRotations::Local, JointRotations::RootRelative] {
            let x = encode_frame(&local, root, anchor, [1.0, 0.0, 1.0, 0.0], rotations);
            assert_eq!(x[TRANSLATION..TRANSLATION + 3], [0.5, 0.93, -1.0]);
            let (r, p, c) = decode_frame(&x, anchor, rotations);
            assert!((p - root).length() < 1e-6);
            assert_eq!(c, [1.0, 0.0, 1.0, 0.0]);
            for j in 0..NUM_JOINTS {
                assert!(
                    angle_between(r[j], local[j]) < 1e-3,
                    "{rotations:?} joint {j}"
                );
            }
        }
    }

    #[test]
    fn root_relative_rows_of_the_sensor_bones_are_their_root_relative_orientations() {
        let local: [Quat; NUM_JOINTS] =
            std::array::from_fn(|j| Quat::from_scaled_axis(Vec3::new(0.2, 0.05 * j as f32, -0.1)));
        let pose = crate::body::forward_kinematics(
            crate::body::skeleton::Skeleton::smpl_male(),
            &local,
            Vec3::ZERO,
        );
        let x = encode_frame(
            &local,
            Vec3::ZERO,
            Vec3::ZERO,
            [0.0; 4],
            JointRotations::RootRelative,
        );
        for j in crate::body::sensors::SENSOR_JOINTS {
            let want = pose.global_rot[0].conjugate() * pose.global_rot[j];
            let got = rot6d_to_quat(&x[6 * j..6 * j + 6]);
            assert!(
                angle_between(got, if j == 0 { local[0] } else { want }) < 1e-3,
                "joint {j}"
            );
        }
    }

    #[test]
    fn imu_features_lay_out_the_uwb_matrix() {
        let mut f = SensorFrame::empty(0.0);
        f.imu_valid = [true; NUM_SENSORS];
        f.uwb_valid = [true; crate::body::sensors::NUM_PAIRS];
        f.dist = std::array::from_fn(|k| k as f32 * 0.1);
        f.uwb_valid[14] = false;
        let x = imu_features(&f, &root_relative(&f), true);
        // (lw, rw) → 1 and 6, (head, root) → 29 and 34 (invalid here)
        assert_eq!(x[UWB_OFFSET + 1], 0.0);
        assert_eq!(x[UWB_OFFSET + 2], 0.1);
        assert_eq!(x[UWB_OFFSET + 12], 0.1);
        assert_eq!(x[UWB_OFFSET + 29], 0.0);
        assert_eq!(x[18], 1.0, "identity orientation, row-major");
        assert!(
            imu_features(&f, &root_relative(&f), false)[UWB_OFFSET..]
                .iter()
                .all(|v| *v == 0.0)
        );
    }

    #[test]
    fn root_frame_sites_do_not_move_when_the_body_turns() {
        use crate::body::fk::forward_kinematics;
        use crate::body::sensors::SensorSites;
        use crate::body::skeleton::Skeleton;
        let skel = Skeleton::smpl_male();
        let sites = SensorSites::from_offsets(&skel);
        let mut local = [Quat::IDENTITY; NUM_JOINTS];
        local[1] = Quat::from_rotation_x(-0.6);
        local[18] = Quat::from_rotation_y(0.9);
        let at = |root_rot: Quat, root: Vec3| {
            let mut l = local;
            l[0] = root_rot;
            let pose = forward_kinematics(&skel, &l, root);
            root_frame_sites(&sites.positions(&pose), &pose)
        };
        let a = at(Quat::IDENTITY, Vec3::new(0.0, 0.9, 0.0));
        let b = at(
            Quat::from_euler(glam::EulerRot::YXZ, 2.0, 0.4, -0.3),
            Vec3::new(3.0, 1.0, -2.0),
        );
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() < 1e-5, "{a:?} vs {b:?}");
        }
        // the pelvis sensor is the origin; the head sensor is above it in an upright body
        assert_eq!(&a[3 * ROOT_SENSOR..][..3], &[0.0; 3]);
        assert!(a[3 * 4 + 1] > 0.4, "{a:?}");
    }

    /// A clean sensor frame of the body posed by `local` at standing height, and the pose.
    fn sensed(local: &[Quat; NUM_JOINTS]) -> (Pose, SensorFrame) {
        use crate::body::sensors::{SensorSites, orientations, site_distances};
        let skel = crate::body::skeleton::Skeleton::smpl_male();
        let pose = crate::body::fk::forward_kinematics(skel, local, Vec3::new(0.0, 0.9, 0.0));
        let mut f = SensorFrame::empty(0.0);
        f.ori = orientations(&pose);
        f.imu_valid = [true; NUM_SENSORS];
        f.dist = site_distances(&SensorSites::from_offsets(skel).positions(&pose));
        f.uwb_valid = [true; crate::body::sensors::NUM_PAIRS];
        (pose, f)
    }

    #[test]
    fn with_the_body_fit_the_candidate_the_body_fits_comes_first() {
        use crate::body::sensors::SensorSites;
        use crate::layout::{canonicalize, mds, mirror_z};
        let mut local = [Quat::IDENTITY; NUM_JOINTS];
        local[0] = Quat::from_rotation_y(2.2);
        local[1] = Quat::from_rotation_x(-1.0); // a knee raised in front
        local[17] = Quat::from_rotation_y(1.2); // the right arm forward
        let (pose, f) = sensed(&local);
        let at = SensorSites::from_offsets(crate::body::skeleton::Skeleton::smpl_male())
            .positions(&pose);
        let d = f.distance_matrix();
        let right = root_frame_sites(&at, &pose);
        let error = |x: &[f32]| -> f32 {
            (0..NUM_SENSORS)
                .map(|p| Vec3::from_slice(&x[3 * p..]).distance(Vec3::from_slice(&right[3 * p..])))
                .sum::<f32>()
                / NUM_SENSORS as f32
        };
        // whichever reflection the tracker holds (at odd parity both candidates are one layout)
        let canonical = canonicalize(&mds(&d));
        for mirrored in [canonical, mirror_z(&canonical)] {
            for resolved in [mirrored, mirror_z(&mirrored)] {
                let pair = LayoutPair { resolved, mirrored };
                let cfg = PoserConfig {
                    body_fit_layout: true,
                    ..PoserConfig::tiny()
                };
                let (_, x) = frame_inputs(&f, Some(&pair), &cfg);
                assert!(error(&x[..18]) < 0.05, "{}", error(&x[..18]));
                assert!(error(&x[18..]) > 0.1, "{}", error(&x[18..]));
            }
        }
        // without the fit the pair enters as it is
        let pair = LayoutPair {
            resolved: canonical,
            mirrored: mirror_z(&canonical),
        };
        assert_eq!(
            layout_features(Some((pair.resolved, pair.mirrored)))[..3],
            canonical[0].to_array()
        );
    }

    #[test]
    fn with_the_limb_skip_the_thighs_and_upper_arms_rows_start_from_the_body_fit() {
        use crate::body::skeleton::{HingeAxes, Skeleton};
        use crate::layout::LayoutTracker;
        let skel = Skeleton::smpl_male();
        let mut local = [Quat::IDENTITY; NUM_JOINTS];
        local[0] = Quat::from_rotation_y(0.7);
        for (k, h) in HINGES.iter().enumerate() {
            local[h.0] = Quat::from_euler(glam::EulerRot::XYZ, -0.5, 0.3 * k as f32, 0.4);
            local[h.1] = HingeAxes::new(skel.rest_joints(), *h).bent(0.8);
        }
        let (pose, f) = sensed(&local);
        let pair = LayoutTracker::default()
            .push(&f.dist, &f.uwb_valid, None)
            .layouts;
        let cfg = PoserConfig {
            joint_rotations: JointRotations::RootRelative,
            sensor_skip: true,
            limb_fit_skip: true,
            ..PoserConfig::tiny()
        };
        let (x_imu, _) = frame_inputs(&f, pair.as_ref(), &cfg);
        let mut cond = [0.0f32; COND_DIM];
        cond[..IMU_DIM].copy_from_slice(&x_imu);
        let mut x0 = [0.0f32; MOTION_DIM];
        add_measured_rows(&cond, &mut x0);
        // a network that adds nothing poses the unmeasured limbs as the fit does
        for (j, ..) in HINGES {
            let truth = pose.global_rot[0].conjugate() * pose.global_rot[j];
            let deg = angle_between(rot6d_to_quat(&x0[6 * j..6 * j + 6]), truth).to_degrees();
            assert!(deg < 5.0, "joint {j}: {deg}°");
        }
        // without the setting, or without distances, the rows are not there
        let plain = PoserConfig {
            limb_fit_skip: false,
            ..cfg.clone()
        };
        for x in [
            frame_inputs(&f, pair.as_ref(), &plain).0,
            frame_inputs(&f, None, &cfg).0,
        ] {
            assert!(x[LIMB_OFFSET..].iter().all(|v| *v == 0.0));
        }
    }
}
