//! Key geometry as Foxglove's well-known messages, so Foxglove draws a recording without
//! plugins: joint frames (`FrameTransforms`), sensor poses (`PosesInFrame`) and skeletons and UWB
//! pairs as lines and spheres (`SceneUpdate`). Everything lives in the frame "world" (Y up).

use crate::body::fk::Pose;
use crate::body::sensors::{NUM_SENSORS, PAIRS};
use crate::body::skeleton::{JOINT_NAMES, NUM_JOINTS, PARENTS};
use foxglove::schemas::{
    Color, FrameTransform, FrameTransforms, LinePrimitive, Point3, Pose as FgPose, PosesInFrame,
    Quaternion, SceneEntity, SceneUpdate, SpherePrimitive, Timestamp, Vector3,
};
use glam::{Quat, Vec3};

pub const WORLD: &str = "world";

pub fn timestamp(ns: u64) -> Timestamp {
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

fn v3(v: Vec3) -> Vector3 {
    Vector3 {
        x: v.x as f64,
        y: v.y as f64,
        z: v.z as f64,
    }
}

fn p3(v: Vec3) -> Point3 {
    Point3 {
        x: v.x as f64,
        y: v.y as f64,
        z: v.z as f64,
    }
}

fn quat(q: Quat) -> Quaternion {
    Quaternion {
        x: q.x as f64,
        y: q.y as f64,
        z: q.z as f64,
        w: q.w as f64,
    }
}

fn pose(p: Vec3, q: Quat) -> FgPose {
    FgPose {
        position: Some(v3(p)),
        orientation: Some(quat(q)),
    }
}

pub fn rgba(r: f32, g: f32, b: f32, a: f32) -> Color {
    Color {
        r: r as f64,
        g: g as f64,
        b: b as f64,
        a: a as f64,
    }
}

/// Joint frames `<body>/<joint>` chained from "world".
pub fn joint_transforms(
    body: &str,
    local: &[Quat; NUM_JOINTS],
    root: Vec3,
    bones: &[Vec3; NUM_JOINTS],
    ns: u64,
) -> FrameTransforms {
    let transforms = (0..NUM_JOINTS)
        .map(|j| {
            let (parent, t) = match PARENTS[j] {
                None => (WORLD.to_owned(), root),
                Some(p) => (format!("{body}/{}", JOINT_NAMES[p]), bones[j]),
            };
            FrameTransform {
                timestamp: Some(timestamp(ns)),
                parent_frame_id: parent,
                child_frame_id: format!("{body}/{}", JOINT_NAMES[j]),
                translation: Some(v3(t)),
                rotation: Some(quat(local[j])),
            }
        })
        .collect();
    FrameTransforms { transforms }
}

/// The six sensors as poses in "world" (orientation as measured, position on the body).
pub fn sensor_poses(
    positions: &[Vec3; NUM_SENSORS],
    orientations: &[Quat; NUM_SENSORS],
    ns: u64,
) -> PosesInFrame {
    PosesInFrame {
        timestamp: Some(timestamp(ns)),
        frame_id: WORLD.into(),
        poses: (0..NUM_SENSORS)
            .map(|s| pose(positions[s], orientations[s]))
            .collect(),
    }
}

/// A skeleton as one entity: bones as a line list, the pelvis as a sphere.
pub fn skeleton_scene(id: &str, p: &Pose, color: Color, ns: u64) -> SceneUpdate {
    let mut points = Vec::new();
    for j in 1..NUM_JOINTS {
        points.push(p3(p.joints[PARENTS[j].unwrap()]));
        points.push(p3(p.joints[j]));
    }
    let line = LinePrimitive {
        r#type: foxglove::schemas::line_primitive::Type::LineList as i32,
        pose: Some(pose(Vec3::ZERO, Quat::IDENTITY)),
        thickness: 0.02,
        scale_invariant: false,
        points,
        color: Some(color),
        ..Default::default()
    };
    let spheres = vec![SpherePrimitive {
        pose: Some(pose(p.joints[0], Quat::IDENTITY)),
        size: Some(v3(Vec3::splat(0.06))),
        color: Some(color),
    }];
    SceneUpdate {
        deletions: vec![],
        entities: vec![SceneEntity {
            timestamp: Some(timestamp(ns)),
            frame_id: WORLD.into(),
            id: id.into(),
            frame_locked: false,
            lines: vec![line],
            spheres,
            ..Default::default()
        }],
    }
}

/// UWB pairs as lines between sensor sites, coloured green → red by |d̂ − d| up to `scale_m`.
pub fn uwb_pairs_scene(
    sites: &[Vec3; NUM_SENSORS],
    violation_m: &[Option<f32>; crate::body::sensors::NUM_PAIRS],
    scale_m: f32,
    ns: u64,
) -> SceneUpdate {
    let mut points = Vec::new();
    let mut colors = Vec::new();
    for (k, &(i, j)) in PAIRS.iter().enumerate() {
        let Some(v) = violation_m[k] else { continue };
        let a = (v / scale_m).clamp(0.0, 1.0);
        let c = rgba(a, 1.0 - a, 0.2, 1.0);
        points.extend([p3(sites[i]), p3(sites[j])]);
        colors.extend([c, c]);
    }
    SceneUpdate {
        deletions: vec![],
        entities: vec![SceneEntity {
            timestamp: Some(timestamp(ns)),
            frame_id: WORLD.into(),
            id: "uwb_pairs".into(),
            lines: vec![LinePrimitive {
                r#type: foxglove::schemas::line_primitive::Type::LineList as i32,
                pose: Some(pose(Vec3::ZERO, Quat::IDENTITY)),
                thickness: 0.01,
                points,
                colors,
                ..Default::default()
            }],
            ..Default::default()
        }],
    }
}
