//! The metrics on motions made to measure: the reference notes' numbers, masks, minutes.

use super::*;

fn still(n: usize) -> Motion {
    let r: [Quat; NUM_JOINTS] = std::array::from_fn(|j| Quat::from_rotation_z(0.05 * j as f32));
    Motion::new(60.0, vec![r; n], vec![Vec3::new(0.0, 0.9, 0.0); n])
}

fn eval(p: &Motion, t: &Motion) -> SequenceMetrics {
    let skel = Skeleton::smpl_male();
    evaluate_sequence("t", p, t, None, skel, &SensorSites::from_offsets(skel))
}

#[test]
fn measured_only_scores_leave_out_frames_with_made_up_samples() {
    use crate::signals::{SampleOrigin, SampleOrigins};
    let gt = still(6);
    let mut pred = gt.clone();
    let mut origins = vec![SampleOrigins::default(); 6];
    for f in [2, 3] {
        pred.local_rot[f][1] *= Quat::from_rotation_x(0.3);
        origins[f].imu[2] = SampleOrigin::Interpolated;
    }
    let skel = Skeleton::smpl_male();
    let sites = SensorSites::from_offsets(skel);
    let frames = vec![SensorFrame::empty(0.0); 6];
    let (n, m) = measured_frames_score(&pred, &gt, &frames, &origins, skel, &sites).unwrap();
    assert_eq!(n, 4);
    assert!(m.jpe_cm < 1e-4 && m.sip_deg < 0.05, "{m:?}");
    assert!(
        eval(&pred, &gt).jpe_cm > 0.1,
        "the frames left out are the wrong ones"
    );
    assert!(measured_frames_score(&pred, &gt, &frames, &[], skel, &sites).is_none());
}

#[test]
fn identical_motions_score_zero() {
    let m = still(30);
    let r = eval(&m, &m);
    assert!(
        r.jpe_cm < 1e-4 && r.sip_deg < 0.05 && r.angle_deg < 0.05,
        "{r:?}"
    );
    assert!(r.jitter < 1e-3, "float noise only: {}", r.jitter);
}

#[test]
fn ten_degrees_at_the_left_hip_gives_the_notes_numbers() {
    let gt = still(20);
    let mut pred = gt.clone();
    for r in pred.local_rot.iter_mut() {
        r[1] *= Quat::from_rotation_x(10f32.to_radians());
    }
    let m = eval(&pred, &gt);
    assert!((m.sip_deg - 2.5).abs() < 0.01, "{}", m.sip_deg);
    assert!((m.angle_deg - 40.0 / 24.0).abs() < 0.01, "{}", m.angle_deg);
    assert!(m.jpe_cm > 1.0);
}

#[test]
fn the_error_of_each_minute_is_its_own() {
    // 2.5 minutes: the left hip 10° off in the second minute only
    let gt = still(9000);
    let mut pred = gt.clone();
    for r in &mut pred.local_rot[3600..7200] {
        r[1] *= Quat::from_rotation_x(10f32.to_radians());
    }
    let m = eval(&pred, &gt);
    let [a, b, c] = m.jpe_by_minute_cm[..] else {
        panic!("{:?}", m.jpe_by_minute_cm)
    };
    assert!(a < 1e-6 && c < 1e-6 && b > 1.0, "{a} {b} {c}");
    assert!((m.jpe_cm - b * 3600.0 / 9000.0).abs() < 1e-6);
    assert!(
        eval(&gt, &still(3600)).jpe_by_minute_cm.is_empty(),
        "a minute or less: none"
    );
}

#[test]
fn ten_degrees_at_a_shoulder_gives_the_expected_sip() {
    let gt = still(10);
    let mut pred = gt.clone();
    for r in pred.local_rot.iter_mut() {
        r[16] *= Quat::from_rotation_y(10f32.to_radians());
    }
    let m = eval(&pred, &gt);
    // joints 16, 18, 20, 22 inherit the 10°; SIP sees only joint 16 of its four
    assert!((m.sip_deg - 2.5).abs() < 0.01);
    assert!((m.angle_deg - 40.0 / 24.0).abs() < 0.01);
    // joint by joint: the 10° on the left arm's chain, the positions moved below the shoulder
    for j in 0..NUM_JOINTS {
        let on_arm = [16, 18, 20, 22].contains(&j);
        assert_eq!(
            m.joint_deg[j] > 9.9,
            on_arm,
            "joint {j}: {}°",
            m.joint_deg[j]
        );
        assert_eq!(
            m.joint_cm[j] > 0.1,
            on_arm && j != 16,
            "joint {j}: {} cm",
            m.joint_cm[j]
        );
    }
    let jpe = m.joint_cm.iter().sum::<f64>() / NUM_JOINTS as f64;
    assert!((jpe - m.jpe_cm).abs() < 1e-9);
}

#[test]
fn a_constant_offset_is_invisible_to_jpe_and_te() {
    let gt = still(20);
    let mut pred = gt.clone();
    for p in pred.root.iter_mut() {
        *p += Vec3::new(0.01, 0.0, 0.0);
    }
    let m = eval(&pred, &gt);
    assert!(m.jpe_cm < 1e-4);
    let walk: Vec<Vec3> = (0..601)
        .map(|n| Vec3::new(n as f32 / 60.0, 0.9, 0.0))
        .collect();
    let shifted: Vec<Vec3> = walk
        .iter()
        .map(|p| *p + Vec3::new(0.01, 0.0, 0.0))
        .collect();
    assert!(translation_error(&walk, &shifted, 2.0).unwrap() < 1e-6);
}

#[test]
fn jitter_and_translation_error_match_the_notes() {
    // p(t) = t³: third difference × 60³ = 6 m/s³ everywhere → 0.006 km/s³
    let skel = Skeleton::smpl_male();
    let mut m = still(40);
    for (n, p) in m.root.iter_mut().enumerate() {
        let t = n as f32 / 60.0;
        *p = Vec3::new(t * t * t, 0.9, 0.0);
    }
    let j = jerk(&protocol_poses(&m, skel), 60.0) / 1000.0;
    assert!((j - 0.006).abs() < 2e-4, "{j}");
    let gt: Vec<Vec3> = (0..601)
        .map(|n| Vec3::new(n as f32 / 60.0, 0.0, 0.0))
        .collect();
    let pred: Vec<Vec3> = gt.iter().map(|p| *p * 0.9).collect();
    assert!((translation_error(&gt, &pred, 2.0).unwrap() - 0.2).abs() < 1e-4);
    assert!((translation_error(&gt, &pred, 5.0).unwrap() - 0.5).abs() < 1e-4);
}
