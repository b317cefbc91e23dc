use super::*;
use crate::body::fk::forward_kinematics;
use rand::{Rng, SeedableRng, rngs::StdRng};
use std::collections::HashMap;

fn hex(s: &str) -> Vec<u8> {
    s.split_whitespace()
        .map(|b| u8::from_str_radix(b, 16).unwrap())
        .collect()
}

fn random_pose(seed: u64) -> FramePose {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut pose = FramePose::default();
    for q in pose.local_rot.iter_mut() {
        let axis = Vec3::new(rng.random(), rng.random(), rng.random()) - 0.5;
        *q = Quat::from_axis_angle(axis.normalize(), rng.random_range(-1.2..1.2));
    }
    pose.root = Vec3::new(0.3, 0.95, -1.2);
    pose
}

/// What a receiver reads: the bundle's bytes decoded, each bone's local position and rotation.
fn received(bytes: &[u8]) -> HashMap<String, (Vec3, Quat)> {
    let (rest, OscPacket::Bundle(b)) = rosc::decoder::decode_udp(bytes).unwrap() else {
        panic!("not a bundle")
    };
    assert!(rest.is_empty());
    let mut bones = HashMap::new();
    for p in b.content {
        let OscPacket::Message(m) = p else { panic!() };
        if m.addr != "/VMC/Ext/Bone/Pos" {
            continue;
        }
        let OscType::String(name) = &m.args[0] else {
            panic!()
        };
        let f: Vec<f32> = m.args[1..]
            .iter()
            .map(|a| a.clone().float().unwrap())
            .collect();
        let v = (
            Vec3::new(f[0], f[1], f[2]),
            Quat::from_xyzw(f[3], f[4], f[5], f[6]),
        );
        bones.insert(name.clone(), v);
    }
    bones
}

/// Each bone's world position and rotation as a Unity receiver builds them from the locals
/// (the humanoid tree is SMPL's), in Unity's frame.
fn unity_world(bones: &HashMap<String, (Vec3, Quat)>) -> Vec<(Vec3, Quat)> {
    let mut world: Vec<(Vec3, Quat)> = Vec::new();
    for (j, name) in UNITY_BONES.iter().enumerate() {
        let (p, q) = bones[*name];
        world.push(match PARENTS[j] {
            None => (p, q),
            Some(parent) => {
                let (pp, pq) = world[parent];
                (pp + pq * p, pq * q)
            }
        });
    }
    world
}

#[test]
fn a_pose_sent_and_received_has_the_same_joints_in_the_world() {
    let skel = Skeleton::smpl_male();
    for seed in 0..5 {
        let pose = random_pose(seed);
        let bytes =
            rosc::encoder::encode(&OscPacket::Bundle(frame_bundle(skel, &pose, 1.0))).unwrap();
        let world = unity_world(&received(&bytes));
        let fk = forward_kinematics(skel, &pose.local_rot, pose.root);
        for (j, (p, q)) in world.iter().enumerate() {
            let back = unity_position(*p);
            assert!((back - fk.joints[j]).length() < 1e-4, "joint {j}");
            // the bone's axes, turned back into ultrapose's frame, are FK's
            let q = unity_rotation(*q);
            for axis in [Vec3::X, Vec3::Y, Vec3::Z] {
                assert!((q * axis - fk.global_rot[j] * axis).length() < 1e-4);
            }
        }
    }
}

#[test]
fn in_unity_the_left_arm_points_to_minus_x_and_a_bent_elbow_forward() {
    let skel = Skeleton::smpl_male();
    let mut pose = FramePose::default();
    let bytes = |p: &FramePose| {
        rosc::encoder::encode(&OscPacket::Bundle(frame_bundle(skel, p, 0.0))).unwrap()
    };
    let w = unity_world(&received(&bytes(&pose)));
    let (elbow, wrist) = (18, 20);
    let arm = (w[wrist].0 - w[elbow].0).normalize();
    assert!(arm.x < -0.99, "the T-pose's left forearm in Unity: {arm}");
    // the left elbow bent so the forearm points forward (ultrapose +z): forward in Unity too
    pose.local_rot[elbow] = Quat::from_rotation_y(-std::f32::consts::FRAC_PI_2);
    let w = unity_world(&received(&bytes(&pose)));
    let arm = (w[wrist].0 - w[elbow].0).normalize();
    assert!(arm.z > 0.99, "a forearm bent forward in Unity: {arm}");
}

#[test]
fn messages_are_laid_out_as_the_vmc_protocol_examples() {
    let bone = message(
        "/VMC/Ext/Bone/Pos",
        pose_args("Hips", Vec3::new(0.0, 0.9, 0.0), Quat::IDENTITY),
    );
    let want = hex(
        "2F 56 4D 43 2F 45 78 74 2F 42 6F 6E 65 2F 50 6F 73 00 00 00  2C 73 66 66 66 66 66 66 66 00
         00 00  48 69 70 73 00 00 00 00  00 00 00 00  3F 66 66 66  00 00 00 00  00 00 00 00 00 00
         00 00 00 00 00 00  3F 80 00 00",
    );
    assert_eq!(rosc::encoder::encode(&bone).unwrap(), want);
    let b = frame_bundle(Skeleton::smpl_male(), &FramePose::default(), 12.5);
    let sizes: Vec<usize> = b.content[..2]
        .iter()
        .map(|m| rosc::encoder::encode(m).unwrap().len())
        .collect();
    assert_eq!(sizes, [36, 20], "OK with four ints, T with one float");
    let bytes = rosc::encoder::encode(&OscPacket::Bundle(b)).unwrap();
    assert!(bytes.starts_with(b"#bundle\0\0\0\0\0\0\0\0\x01"));
    assert_eq!(received(&bytes).len(), UNITY_BONES.len());
}
