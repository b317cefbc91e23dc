//! Forward kinematics of x₀'s rotation rows as candle ops, so a loss on joint positions trains
//! through it: every joint's position relative to the root, in the root's frame, on the
//! mean-shape skeleton. The root's own orientation (row 0) does not move them, so they are what
//! the protocol's JPE compares once the roots are aligned and the measured root orientation
//! turns both alike.

use crate::body::skeleton::{NUM_JOINTS, PARENTS, Skeleton};
use crate::poser::model::config::JointRotations;
use crate::poser::model::features::TRANSLATION;
use crate::poser::model::rotations::rot6d_to_matrix;
use candle_core::{D, Device, Result, Tensor};

/// Joint positions (…, 24, 3) in metres of the motion rows `x` (…, 151) whose rotations are in
/// `rotations`' frame.
pub fn joint_positions(x: &Tensor, rotations: JointRotations) -> Result<Tensor> {
    let lead = x.dims()[..x.rank() - 1].to_vec();
    let n: usize = lead.iter().product();
    let dev = x.device();
    let six_d = x
        .narrow(D::Minus1, 0, TRANSLATION)?
        .reshape((n, NUM_JOINTS, 6))?;
    let rot = rot6d_to_matrix(&six_d)?;
    // each joint's rotation in the root's frame; the root's own is the identity there
    let eye = Tensor::eye(3, x.dtype(), dev)?.broadcast_as((n, 1, 3, 3))?;
    let in_root_frame = match rotations {
        JointRotations::RootRelative => {
            Tensor::cat(&[&eye, &rot.narrow(1, 1, NUM_JOINTS - 1)?], 1)?
        }
        JointRotations::Local => {
            let mut g: Vec<Tensor> = vec![eye.squeeze(1)?];
            for j in 1..NUM_JOINTS {
                let p = PARENTS[j].expect("a joint after the root has a parent");
                let local = rot.narrow(1, j, 1)?.squeeze(1)?;
                g.push(g[p].matmul(&local)?);
            }
            Tensor::stack(&g, 1)?
        }
    };
    let (parents, bones, ancestors) = skeleton_tensors();
    // bone j turned by its parent's rotation: (n, 23, 3, 3)·(23, 3, 1)
    let turned = in_root_frame
        .contiguous()?
        .index_select(&parents, 1)?
        .broadcast_matmul(&bones)?
        .squeeze(D::Minus1)?;
    // a joint is the sum of the bones from the root to it
    let joints = ancestors.broadcast_matmul(&turned)?;
    joints.reshape([lead, vec![NUM_JOINTS, 3]].concat())
}

/// The mean-shape skeleton as (CPU) tensors, made once: each non-root joint's parent (23) u32, its
/// rest bone (23, 3, 1), and which bones lead to each joint (24, 23).
fn skeleton_tensors() -> &'static (Tensor, Tensor, Tensor) {
    static TENSORS: std::sync::OnceLock<(Tensor, Tensor, Tensor)> = std::sync::OnceLock::new();
    TENSORS.get_or_init(|| make_skeleton_tensors(&Device::Cpu).expect("small CPU tensors"))
}

fn make_skeleton_tensors(dev: &Device) -> Result<(Tensor, Tensor, Tensor)> {
    let skel = Skeleton::smpl_male();
    let parents: Vec<u32> = (1..NUM_JOINTS)
        .map(|j| PARENTS[j].expect("non-root") as u32)
        .collect();
    let bones: Vec<f32> = (1..NUM_JOINTS)
        .flat_map(|j| skel.bone(j).to_array())
        .collect();
    let mut ancestors = vec![0f32; NUM_JOINTS * (NUM_JOINTS - 1)];
    for j in 1..NUM_JOINTS {
        let mut k = j;
        while k != 0 {
            ancestors[j * (NUM_JOINTS - 1) + k - 1] = 1.0;
            k = PARENTS[k].expect("non-root");
        }
    }
    Ok((
        Tensor::from_vec(parents, NUM_JOINTS - 1, dev)?,
        Tensor::from_vec(bones, (NUM_JOINTS - 1, 3, 1), dev)?,
        Tensor::from_vec(ancestors, (NUM_JOINTS, NUM_JOINTS - 1), dev)?,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::forward_kinematics;
    use crate::poser::model::config::MOTION_DIM;
    use crate::poser::model::features::encode_frame;
    use glam::{Quat, Vec3};

    #[test]
    fn they_are_the_forward_kinematics_of_the_pose_in_the_roots_frame() -> Result<()> {
        let skel = Skeleton::smpl_male();
        let poses: Vec<[Quat; NUM_JOINTS]> = (0..3)
            .map(|k| {
                std::array::from_fn(|j| {
                    let a = 0.3 + 0.1 * k as f32;
                    Quat::from_scaled_axis(Vec3::new(a * (j % 3) as f32, -0.4 * a, 0.05 * j as f32))
                })
            })
            .collect();
        for rotations in [JointRotations::Local, JointRotations::RootRelative] {
            let rows: Vec<f32> = poses
                .iter()
                .flat_map(|p| {
                    encode_frame(p, Vec3::new(0.3, 0.9, 0.1), Vec3::ZERO, [0.0; 4], rotations)
                })
                .collect();
            let x = Tensor::from_vec(rows, (3, MOTION_DIM), &Device::Cpu)?;
            let got = joint_positions(&x, rotations)?.to_vec3::<f32>()?;
            for (k, p) in poses.iter().enumerate() {
                let fk = forward_kinematics(skel, p, Vec3::ZERO);
                let root = fk.global_rot[0].conjugate();
                for j in 0..NUM_JOINTS {
                    let want = root * fk.joints[j];
                    let g = Vec3::from_slice(&got[k][j]);
                    assert!(
                        (g - want).length() < 1e-5,
                        "{rotations:?} pose {k} joint {j}: {g} vs {want}"
                    );
                }
            }
        }
        Ok(())
    }
}
