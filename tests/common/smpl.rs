//! A synthetic SMPL model file with known structure (no SMPL data is shipped).

use glam::Vec3;
use ultrapose::body::Skeleton;
use ultrapose::body::npz::{NpzArray, NpzData, write_npz};
use ultrapose::body::skeleton::{NUM_JOINTS, PARENTS};

pub const V: usize = 6890;

/// Vertex v belongs to joint v % 24; joint j's rest position is the mean of its vertices.
/// `with_faces`: also write `f`, small triangles joining vertices of the same joint.
pub fn write_model(path: &std::path::Path, with_faces: bool) {
    let skel = Skeleton::smpl_male();
    let mut vt = vec![0.0f64; V * 3];
    for v in 0..V {
        let j = v % NUM_JOINTS;
        let p = skel.rest_joints()[j]
            + Vec3::new(
                ((v * 7) % 11) as f32 * 0.001 - 0.005,
                ((v * 3) % 13) as f32 * 0.001 - 0.006,
                0.0,
            );
        vt[3 * v..3 * v + 3].copy_from_slice(&[p.x as f64, p.y as f64, p.z as f64]);
    }
    // β₀ stretches everything vertically by 1 cm per unit
    let mut sd = vec![0.0f64; V * 3 * 10];
    for v in 0..V {
        sd[(v * 3 + 1) * 10] = vt[3 * v + 1] * 0.01;
    }
    let mut jr = vec![0.0f64; NUM_JOINTS * V];
    let per_joint = V / NUM_JOINTS;
    for v in 0..per_joint * NUM_JOINTS {
        jr[(v % NUM_JOINTS) * V + v] = 1.0 / per_joint as f64;
    }
    let mut w = vec![0.0f64; V * NUM_JOINTS];
    for v in 0..V {
        w[v * NUM_JOINTS + v % NUM_JOINTS] = 1.0;
    }
    let kt: Vec<f64> = (0..NUM_JOINTS)
        .map(|j| PARENTS[j].map_or(4294967295.0, |p| p as f64))
        .chain((0..NUM_JOINTS).map(|j| j as f64))
        .collect();
    let faces: Vec<f64> = (0..V - 2 * NUM_JOINTS)
        .flat_map(|v| [v, v + NUM_JOINTS, v + 2 * NUM_JOINTS])
        .map(|i| i as f64)
        .collect();
    let mut arrays = vec![
        NpzArray {
            name: "v_template",
            shape: vec![V, 3],
            data: NpzData::F64(&vt),
        },
        NpzArray {
            name: "shapedirs",
            shape: vec![V, 3, 10],
            data: NpzData::F64(&sd),
        },
        NpzArray {
            name: "J_regressor",
            shape: vec![NUM_JOINTS, V],
            data: NpzData::F64(&jr),
        },
        NpzArray {
            name: "weights",
            shape: vec![V, NUM_JOINTS],
            data: NpzData::F64(&w),
        },
        NpzArray {
            name: "kintree_table",
            shape: vec![2, NUM_JOINTS],
            data: NpzData::F64(&kt),
        },
    ];
    if with_faces {
        arrays.push(NpzArray {
            name: "f",
            shape: vec![faces.len() / 3, 3],
            data: NpzData::F64(&faces),
        });
    }
    write_npz(path, &arrays).unwrap();
}
