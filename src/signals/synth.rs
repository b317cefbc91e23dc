//! Sensor synthesis from motion, as the reference does it: orientation = global rotation of the
//! sensor's joint, acceleration = second difference of the sensor site (with the n = 4 smoothing),
//! UWB = distances between sites.

use super::frame::SensorFrame;
use crate::body::motion::Motion;
use crate::body::sensors::{NUM_PAIRS, NUM_SENSORS, SensorSites, orientations, site_distances};
use crate::body::skeleton::Skeleton;
use glam::Vec3;

/// Kinematic acceleration of a trajectory sampled at `fps`: the 1-step stencil
/// `(v[k−1] + v[k+1] − 2v[k])·fps²`, overwritten by the smoothed 4-step stencil
/// `(v[k−4] + v[k+4] − 2v[k])·fps²/16` where it fits; zero at both ends.
pub fn site_acceleration(v: &[Vec3], fps: f32) -> Vec<Vec3> {
    let n = v.len();
    let f2 = fps * fps;
    let mut acc = vec![Vec3::ZERO; n];
    for k in 1..n.saturating_sub(1) {
        acc[k] = (v[k - 1] + v[k + 1] - 2.0 * v[k]) * f2;
    }
    for k in 4..n.saturating_sub(4) {
        acc[k] = (v[k - 4] + v[k + 4] - 2.0 * v[k]) * (f2 / 16.0);
    }
    acc
}

/// Clean sensor frames for every frame of `motion` (time starts at 0).
pub fn synthesize(motion: &Motion, skel: &Skeleton, sites: &SensorSites) -> Vec<SensorFrame> {
    let poses = motion.poses(skel);
    let positions: Vec<[Vec3; NUM_SENSORS]> = poses.iter().map(|p| sites.positions(p)).collect();
    let accs: Vec<Vec<Vec3>> = (0..NUM_SENSORS)
        .map(|s| {
            let traj: Vec<Vec3> = positions.iter().map(|p| p[s]).collect();
            site_acceleration(&traj, motion.fps)
        })
        .collect();
    poses
        .iter()
        .enumerate()
        .map(|(f, pose)| {
            let p = &positions[f];
            SensorFrame {
                time: f as f64 / motion.fps as f64,
                ori: orientations(pose),
                acc: std::array::from_fn(|s| accs[s][f]),
                imu_valid: [true; NUM_SENSORS],
                dist: site_distances(p),
                uwb_valid: [true; NUM_PAIRS],
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::rotation::axis_angle_to_quat;
    use crate::body::{NUM_JOINTS, PAIRS};
    use glam::Quat;

    #[test]
    fn acceleration_matches_notes() {
        let v: Vec<Vec3> = (0..12)
            .map(|k| Vec3::splat((k as f32 / 60.0).powi(4)))
            .collect();
        let want = [
            0.0, 0.003889, 0.013889, 0.030556, 0.062222, 0.092222, 0.128889, 0.172222, 0.213889,
            0.270556, 0.333889, 0.0,
        ];
        for (a, w) in site_acceleration(&v, 60.0).iter().zip(want) {
            assert!((a.x - w).abs() < 2e-6, "{} vs {w}", a.x);
        }
    }

    fn posed(n: usize, root: impl Fn(f32) -> Vec3) -> Motion {
        let r: [Quat; NUM_JOINTS] =
            std::array::from_fn(|j| axis_angle_to_quat(Vec3::new(0.1, -0.2, 0.05 * j as f32)));
        Motion::new(
            60.0,
            vec![r; n],
            (0..n).map(|f| root(f as f32 / 60.0)).collect(),
        )
    }

    #[test]
    fn stationary_pose_has_zero_acceleration() {
        let skel = Skeleton::smpl_male();
        let frames = synthesize(
            &posed(30, |_| Vec3::new(0.2, 0.9, 0.1)),
            skel,
            &SensorSites::from_offsets(skel),
        );
        for f in &frames {
            for a in f.acc {
                assert!(a.length() < 1e-3);
            }
        }
    }

    #[test]
    fn constant_root_acceleration_reaches_every_site_and_distances_match_fk() {
        let skel = Skeleton::smpl_male();
        let sites = SensorSites::from_offsets(skel);
        let a = Vec3::new(1.5, -0.5, 2.0);
        let m = posed(40, |t| Vec3::new(0.0, 1.0, 0.0) + 0.5 * a * t * t);
        let frames = synthesize(&m, skel, &sites);
        for f in 1..39 {
            for s in 0..NUM_SENSORS {
                assert!(
                    (frames[f].acc[s] - a).length() < 0.02,
                    "frame {f} sensor {s}: {:?}",
                    frames[f].acc[s]
                );
            }
        }
        let p = sites.positions(&m.pose(skel, 7));
        for (k, &(i, j)) in PAIRS.iter().enumerate() {
            assert!((frames[7].dist[k] - (p[i] - p[j]).length()).abs() < 1e-6);
        }
    }
}
