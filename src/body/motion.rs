//! `Motion`: a sequence of SMPL poses at a fixed frame rate.

use super::fk::{Pose, forward_kinematics};
use super::rotation::mirror_x;
use super::skeleton::{MIRROR, NUM_JOINTS, Skeleton};
use glam::{Quat, Vec3};

/// The frame rate of the poser and of every synthesized signal.
pub const MODEL_FPS: f32 = 60.0;

/// SMPL motion: per frame, 24 local joint rotations (joint 0 = global root orientation, Y-up)
/// and the root translation in metres.
#[derive(Clone, Debug, PartialEq)]
pub struct Motion {
    pub fps: f32,
    pub local_rot: Vec<[Quat; NUM_JOINTS]>,
    pub root: Vec<Vec3>,
    pub betas: [f32; 10],
}

impl Motion {
    pub fn new(fps: f32, local_rot: Vec<[Quat; NUM_JOINTS]>, root: Vec<Vec3>) -> Self {
        assert_eq!(local_rot.len(), root.len(), "one root position per frame");
        Motion {
            fps,
            local_rot,
            root,
            betas: [0.0; 10],
        }
    }

    pub fn len(&self) -> usize {
        self.root.len()
    }

    pub fn is_empty(&self) -> bool {
        self.root.is_empty()
    }

    pub fn duration_s(&self) -> f32 {
        self.len() as f32 / self.fps
    }

    pub fn pose(&self, skel: &Skeleton, frame: usize) -> Pose {
        forward_kinematics(skel, &self.local_rot[frame], self.root[frame])
    }

    pub fn poses(&self, skel: &Skeleton) -> Vec<Pose> {
        (0..self.len()).map(|f| self.pose(skel, f)).collect()
    }

    /// The motion repeated to `frames` frames; each repeat starts where the previous one ended
    /// (x, z).
    pub fn looped(&self, frames: usize) -> Motion {
        let mut out = self.clone();
        let mut shift = Vec3::ZERO;
        while out.len() < frames && !self.is_empty() {
            shift += (self.root[self.len() - 1] - self.root[0]) * Vec3::new(1.0, 0.0, 1.0);
            let take = (frames - out.len()).min(self.len());
            out.local_rot.extend_from_slice(&self.local_rot[..take]);
            out.root
                .extend(self.root[..take].iter().map(|&p| p + shift));
        }
        out
    }

    pub fn slice(&self, range: std::ops::Range<usize>) -> Motion {
        Motion {
            fps: self.fps,
            local_rot: self.local_rot[range.clone()].to_vec(),
            root: self.root[range].to_vec(),
            betas: self.betas,
        }
    }

    /// The body reflected through the YZ plane (x → −x) with left and right swapped.
    pub fn mirrored(&self) -> Motion {
        Motion {
            fps: self.fps,
            local_rot: self
                .local_rot
                .iter()
                .map(|r| std::array::from_fn(|j| mirror_x(r[MIRROR[j]])))
                .collect(),
            root: self
                .root
                .iter()
                .map(|p| Vec3::new(-p.x, p.y, p.z))
                .collect(),
            betas: self.betas,
        }
    }

    /// The whole motion turned about the vertical axis through the origin.
    pub fn rotated(&self, yaw: Quat) -> Motion {
        Motion {
            fps: self.fps,
            local_rot: self
                .local_rot
                .iter()
                .map(|r| {
                    let mut r = *r;
                    r[0] = (yaw * r[0]).normalize();
                    r
                })
                .collect(),
            root: self.root.iter().map(|&p| yaw * p).collect(),
            betas: self.betas,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::rotation::axis_angle_to_quat;

    fn wavy(n: usize) -> Motion {
        let rots = (0..n)
            .map(|f| {
                std::array::from_fn(|j| {
                    axis_angle_to_quat(
                        Vec3::new(0.1 * j as f32, 0.02 * f as f32, -0.05 * j as f32).fract() * 0.8,
                    )
                })
            })
            .collect();
        let root = (0..n)
            .map(|f| Vec3::new(0.01 * f as f32, 0.9, 0.3))
            .collect();
        Motion::new(60.0, rots, root)
    }

    #[test]
    fn mirroring_reflects_joint_positions_with_sides_swapped() {
        // a left/right-symmetric skeleton, so the reflection is exact
        let base = Skeleton::smpl_male().rest_joints();
        let sym = Skeleton::from_rest_joints(std::array::from_fn(|j| {
            let (a, b) = (base[j], base[MIRROR[j]]);
            Vec3::new(0.5 * (a.x - b.x), 0.5 * (a.y + b.y), 0.5 * (a.z + b.z))
        }));
        let m = wavy(5);
        let mm = m.mirrored();
        for f in 0..m.len() {
            let (p, q) = (m.pose(&sym, f), mm.pose(&sym, f));
            for j in 0..NUM_JOINTS {
                let a = p.joints[j];
                let b = q.joints[MIRROR[j]];
                assert!((Vec3::new(-a.x, a.y, a.z) - b).length() < 1e-5, "joint {j}");
            }
        }
        assert_eq!(mm.mirrored().root, m.root);
    }

    #[test]
    fn yaw_rotation_turns_every_joint() {
        let skel = Skeleton::smpl_male();
        let m = wavy(3);
        let yaw = Quat::from_rotation_y(0.9);
        let r = m.rotated(yaw);
        for f in 0..3 {
            let (p, q) = (m.pose(skel, f), r.pose(skel, f));
            for j in 0..NUM_JOINTS {
                assert!((yaw * p.joints[j] - q.joints[j]).length() < 1e-5);
            }
        }
    }
}

/// One frame's pose, as the poser makes it and a recording stores it (a prediction or the
/// ground truth): what record, eval, live and the app carry.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FramePose {
    pub local_rot: [Quat; NUM_JOINTS],
    pub root: Vec3,
    pub contacts: [f32; 4],
    /// Time spent posing it, ms (offline: its window's, shared over the window's frames; 0 for
    /// ground truth).
    pub inference_ms: f32,
}

impl Default for FramePose {
    fn default() -> Self {
        FramePose {
            local_rot: [Quat::IDENTITY; NUM_JOINTS],
            root: Vec3::ZERO,
            contacts: [0.0; 4],
            inference_ms: 0.0,
        }
    }
}
