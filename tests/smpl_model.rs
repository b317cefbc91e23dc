//! The optional SMPL model file: a synthetic model with known structure loads, regresses its
//! joints for a shape, and skins vertices (sensor sites included) exactly.

use glam::{Quat, Vec3};
use ultrapose::body::npz::{NpzArray, NpzData, write_npz};
use ultrapose::body::sensors::SENSOR_VERTICES;
use ultrapose::body::skeleton::NUM_JOINTS;
use ultrapose::body::smpl_model::SmplModel;
use ultrapose::body::{Skeleton, forward_kinematics};

mod common;
use common::smpl::{V, write_model};

#[test]
fn a_model_file_gives_exact_joints_and_skinned_vertices() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("smpl.npz");
    write_model(&path, false);
    let model = SmplModel::load(&path).unwrap();
    assert_eq!(model.num_vertices(), V);
    let body = model.body(&[0.0; 10]);
    // the regressed joints are the shipped skeleton (up to the ±5 mm vertex jitter's mean)
    for j in 0..NUM_JOINTS {
        let d = body.skeleton.rest_joints()[j] - Skeleton::smpl_male().rest_joints()[j];
        assert!(d.length() < 1e-3, "joint {j} off by {d:?}");
    }
    let tall = model.body(&[2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let (h0, h1) = (
        body.skeleton.rest_joints()[15].y,
        tall.skeleton.rest_joints()[15].y,
    );
    assert!(
        ((h1 - h0) - 0.02 * h0).abs() < 1e-4,
        "β stretches the skeleton by 2 %: {h0} → {h1}"
    );
    // skinning the rest pose returns the rest vertices; a rotated elbow carries its vertices
    let rest = forward_kinematics(&body.skeleton, &[Quat::IDENTITY; NUM_JOINTS], Vec3::ZERO);
    let verts = model.skin(&body, &rest);
    assert!(
        verts
            .iter()
            .zip(&body.rest_vertices)
            .all(|(a, b)| (*a - *b).length() < 1e-5)
    );
    let mut local = [Quat::IDENTITY; NUM_JOINTS];
    local[18] = Quat::from_rotation_y(-1.2);
    let bent = forward_kinematics(&body.skeleton, &local, Vec3::new(0.1, 0.9, 0.0));
    let verts = model.skin(&body, &bent);
    let sites = body.sites.positions(&bent);
    for (s, &v) in SENSOR_VERTICES.iter().enumerate() {
        assert!(
            (sites[s] - verts[v]).length() < 1e-5,
            "sensor {s} sits on vertex {v}"
        );
    }
    let v = 20; // belongs to joint 20 (left wrist), below the bent elbow
    let expect = bent.joints[20]
        + bent.global_rot[20] * (body.rest_vertices[v] - body.skeleton.rest_joints()[20]);
    assert!((verts[v] - expect).length() < 1e-5);
}

#[test]
fn a_wrong_model_file_is_refused_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.npz");
    write_npz(
        &path,
        &[NpzArray {
            name: "v_template",
            shape: vec![10, 3],
            data: NpzData::F64(&[0.0; 30]),
        }],
    )
    .unwrap();
    let e = SmplModel::load(&path).unwrap_err().to_string();
    assert!(e.contains("bad.npz") && e.contains("v_template"), "{e}");
    std::fs::write(&path, b"not a zip").unwrap();
    let e = SmplModel::load(&path).unwrap_err().to_string();
    assert!(e.contains("not a readable .npz"), "{e}");
}
