//! The fuser on streams made to measure: loss, reordering, hostile times and values.

use super::*;
use crate::live::protocol::{ImuSample, UwbSample};

fn imu(seq: u32, t: u64, yaw: f32) -> Packet {
    Packet {
        device: 1,
        epoch: 0,
        sequence: seq,
        capture_ns: t,
        payload: Payload::Imu {
            flags: 0,
            samples: (0..crate::body::sensors::NUM_SENSORS as u8)
                .map(|s| ImuSample {
                    sensor: s,
                    status: 0,
                    orientation: Quat::from_rotation_y(yaw),
                    acceleration: Vec3::X * yaw,
                    gyro: None,
                    battery_percent: None,
                })
                .collect(),
        },
    }
}

fn uwb(seq: u32, t: u64, d: f32) -> Packet {
    Packet {
        device: 2,
        epoch: 0,
        sequence: seq,
        capture_ns: t,
        payload: Payload::Uwb {
            samples: vec![UwbSample {
                a: 0,
                b: 1,
                quality: 0,
                valid: true,
                distance_m: d,
            }],
        },
    }
}

#[test]
fn slots_interpolate_imu_hold_uwb_and_mark_gaps() {
    let mut f = Fuser::new(FuserConfig::default());
    let mut out = Vec::new();
    // IMU at 60 Hz with frames 3..=8 and 12 lost; UWB at 20 Hz
    for k in 0..30u64 {
        let t = k * SLOT_NS;
        if !(3..=8).contains(&k) && k != 12 {
            f.push(&imu(k as u32, t, 0.01 * k as f32), t);
        }
        if k % 3 == 0 {
            f.push(&uwb((k / 3) as u32, t, 0.5 + 0.01 * k as f32), t);
        }
        out.extend(f.ready());
    }
    out.extend(f.finish());
    assert_eq!(out.len(), 30, "every slot is produced");
    assert!(out.iter().enumerate().all(|(i, s)| s.index == i as u64));
    // slot 3 is within 60 ms of both neighbours (frames 2 and 9 are 116 ms apart): held from 2
    assert!(out[3].frame.imu_valid[0]);
    assert!(
        out[5].gap.is_some() && out[6].gap.is_some(),
        "the middle of a 116 ms hole is a gap"
    );
    assert_eq!(f.devices[&1].lost, 7);
    // UWB: slot 4 holds the sample of slot 3
    assert!(out[4].frame.uwb_valid[0] && (out[4].frame.dist[0] - 0.53).abs() < 1e-6);
    assert!(
        !out[4].frame.uwb_valid[1],
        "pairs never measured stay invalid"
    );
    // and each sample says how it was made
    use SampleOrigin::*;
    let imu: Vec<SampleOrigin> = out.iter().map(|s| s.origins.imu[0]).collect();
    assert_eq!(&imu[..4], &[Measured, Measured, Measured, Held]);
    assert_eq!((imu[5], imu[6], imu[9]), (Missing, Missing, Measured));
    assert_eq!(
        (imu[11], imu[12], imu[13]),
        (Measured, Interpolated, Measured)
    );
    let uwb: Vec<SampleOrigin> = out[3..7].iter().map(|s| s.origins.uwb[0]).collect();
    assert_eq!(uwb, [Measured, Held, Held, Measured]);
    assert_eq!(out[4].origins.uwb[1], Missing);
}

#[test]
fn reordered_packets_still_count() {
    let mut f = Fuser::new(FuserConfig::default());
    let mut out = Vec::new();
    let order = [0u64, 2, 1, 3, 5, 4, 6, 7, 8, 9];
    for &k in &order {
        f.push(&imu(k as u32, k * SLOT_NS, 0.1 * k as f32), k * SLOT_NS);
        out.extend(f.ready());
    }
    out.extend(f.finish());
    assert_eq!(out.len(), 10);
    // slot 1 arrived after slot 2 but before slot 1 was finished: exact, not interpolated
    assert!((out[1].frame.acc[0].x - 0.1).abs() < 1e-5);
    assert_eq!(f.devices[&1].lost, 0);
}

#[test]
fn a_slot_is_ready_once_its_packets_are_in_unless_one_before_them_is_missing() {
    let mut f = Fuser::new(FuserConfig::default());
    let ready = |f: &mut Fuser, k: u64| {
        f.push(&imu(k as u32, k * SLOT_NS, 0.1 * k as f32), k * SLOT_NS);
        f.ready().iter().map(|s| s.index).collect::<Vec<_>>()
    };
    // in order: each slot as soon as its packet is in, without waiting out the reorder window
    assert_eq!(ready(&mut f, 0), vec![0]);
    assert_eq!(ready(&mut f, 1), vec![1]);
    // packet 2 is late: slot 2 waits for it even though packet 3 covers it
    assert_eq!(ready(&mut f, 3), Vec::<u64>::new());
    assert_eq!(ready(&mut f, 2), vec![2, 3]);
    // packet 5 is lost: slot 5 waits until a packet 25 ms past it, then the rest follow
    assert_eq!(ready(&mut f, 4), vec![4]);
    assert_eq!(ready(&mut f, 6), Vec::<u64>::new());
    assert_eq!(ready(&mut f, 7), vec![5, 6, 7]);
    assert_eq!(ready(&mut f, 8), vec![8]);
    assert_eq!(f.devices[&1].lost, 1);
}

/// Item 1 of the hostile-input report, from its bytes: a UWB block with no entries captured
/// at `u64::MAX`, and one 1.99 s ahead every half second. Neither re-anchors the clock nor
/// finishes a slot early: every frame is as without them.
#[test]
fn capture_times_off_the_clock_are_refused_and_make_no_frames() {
    let run = |hostile: &dyn Fn(u64) -> Option<Packet>| {
        let mut f = Fuser::new(FuserConfig::default());
        let mut out = Vec::new();
        for k in 0..510u64 {
            let t = 1_000_000_000 + k * SLOT_NS;
            // received 2 ms after capture
            f.push(&imu(k as u32, t, 0.01 * k as f32), t + 2_000_000);
            if let Some(p) = hostile(k) {
                f.push(&p, t + 3_000_000);
                assert!(out.len() < 600, "frames beyond the stream");
            }
            out.extend(f.ready());
        }
        (out, f)
    };
    let (clean, _) = run(&|_| None);
    let empty = |capture_ns| Packet {
        capture_ns,
        payload: Payload::Uwb { samples: vec![] },
        ..uwb(0, 0, 0.0)
    };
    let far = |k: u64| (k == 100).then(|| empty(u64::MAX));
    let ahead = |k: u64| (k % 30 == 0).then(|| empty(1_000_000_000 + k * SLOT_NS + 1_990_000_000));
    for (name, hostile) in [
        ("u64::MAX", &far as &dyn Fn(u64) -> Option<Packet>),
        ("ahead", &ahead),
    ] {
        let (out, f) = run(hostile);
        assert_eq!(out, clean, "{name}: the frames are the stream's");
        assert_eq!(f.devices[&2].clock_jumps + f.devices[&1].clock_jumps, 0);
        assert_eq!(
            f.devices[&2].off_clock,
            if name == "ahead" { 17 } else { 1 }
        );
    }
}

/// Item 4: a zero or subnormal quaternion, or an acceleration of 3e38 g, is a missing
/// sample, counted; the frame is finite.
#[test]
fn samples_that_are_no_rotation_or_acceleration_are_missing() {
    let mut f = Fuser::new(FuserConfig::default());
    let mut out = Vec::new();
    for k in 0..10u64 {
        let mut p = imu(k as u32, k * SLOT_NS, 0.1);
        if let Payload::Imu { flags, samples } = &mut p.payload {
            *flags = 1 << crate::live::protocol::acc_flags::UNIT_SHIFT;
            samples[0].orientation = Quat::from_xyzw(0.0, 0.0, 0.0, 0.0);
            samples[1].orientation = Quat::from_xyzw(1e-40, 0.0, 0.0, 1e-40);
            samples[2].acceleration = Vec3::splat(3e38);
        }
        f.push(&p, k * SLOT_NS);
        out.extend(f.ready());
    }
    out.extend(f.finish());
    assert_eq!(f.devices[&1].invalid_samples, 30);
    for o in &out {
        assert_eq!(o.frame.imu_valid, [false, false, false, true, true, true]);
        assert_eq!(o.origins.imu[0], SampleOrigin::Missing);
        assert!(o.frame.ori.iter().all(|q| q.is_finite()));
        assert!(o.frame.acc.iter().all(|a| a.is_finite()));
    }
}
