//! Faults the poser and the live path meet in practice: each gives a clear error or a marked gap,
//! never a panic, and never lets a bad number into the poser.

use glam::{Quat, Vec3};
use std::path::Path;
use ultrapose::live::fuser::{Fuser, FuserConfig, SLOT_NS};
use ultrapose::live::protocol::{ImuSample, Packet, Payload};
use ultrapose::poser::drive::offline::{Hooks, Poser};
use ultrapose::poser::model::{DEFAULT_MODEL, LoadedModel};
use ultrapose::record::read_recording;
use ultrapose::settings::SampleSettings;

fn demo_frames(n: usize) -> Vec<ultrapose::signals::SensorFrame> {
    let (rec, _) = read_recording(Path::new("recordings/demo.mcap")).unwrap();
    rec.frames[..n].to_vec()
}

fn finite(m: &ultrapose::body::Motion) -> bool {
    m.local_rot.iter().all(|r| r.iter().all(|q| q.is_finite()))
        && m.root.iter().all(|p| p.is_finite())
}

#[test]
fn nan_inf_and_absurd_values_in_sensor_frames_never_reach_the_poser() {
    let poser = Poser::new(LoadedModel::load(Path::new(DEFAULT_MODEL)).unwrap());
    let mut frames = demo_frames(200);
    for (k, f) in frames.iter_mut().enumerate().skip(20).step_by(7) {
        f.acc[k % 6] = Vec3::new(f32::NAN, 0.0, 0.0);
        f.ori[(k + 1) % 6] = Quat::from_xyzw(f32::INFINITY, 0.0, 0.0, 1.0);
        f.dist[k % 15] = f32::NAN;
        f.dist[(k + 3) % 15] = 1e9;
        f.dist[(k + 5) % 15] = -2.0;
    }
    let out = poser
        .pose_sequence(&frames, &SampleSettings::default(), Hooks::default())
        .unwrap();
    assert_eq!(out.motion.len(), 200);
    assert!(finite(&out.motion), "no NaN in the output");
    let (f, rejected) = frames[20].sanitized();
    assert!(
        rejected && !f.imu_valid[20 % 6] && f.acc[20 % 6] == Vec3::ZERO,
        "marked invalid and zeroed"
    );
    assert!(!f.uwb_valid[20 % 15] && !f.uwb_valid[23 % 15] && !f.uwb_valid[25 % 15]);
}

#[test]
fn a_stretch_without_any_uwb_falls_back_to_the_imus_and_says_so() {
    let poser = Poser::new(LoadedModel::load(Path::new(DEFAULT_MODEL)).unwrap());
    let mut frames = demo_frames(300);
    for f in &mut frames[100..220] {
        f.uwb_valid = [false; 15];
        f.dist = [0.0; 15];
    }
    let out = poser
        .pose_sequence(&frames, &SampleSettings::default(), Hooks::default())
        .unwrap();
    assert_eq!(
        out.imu_only_frames, 120,
        "the fallback is reported frame by frame"
    );
    assert!(finite(&out.motion));
    // the layout exists before the outage, is held from the last measurement during it
    assert!(out.layouts[50].is_some() && out.layouts[150].is_some());
    let all_gone: Vec<_> = frames
        .iter()
        .map(|f| {
            let mut g = *f;
            g.uwb_valid = [false; 15];
            g
        })
        .collect();
    let out = poser
        .pose_sequence(&all_gone, &SampleSettings::default(), Hooks::default())
        .unwrap();
    assert_eq!(out.imu_only_frames, 300);
    assert!(
        out.layouts.iter().all(|l| l.is_none()),
        "no layout is invented"
    );
    assert!(finite(&out.motion));
}

fn imu(seq: u32, t: u64, sensors: std::ops::Range<u8>) -> Packet {
    Packet {
        device: 1,
        epoch: 0,
        sequence: seq,
        capture_ns: t,
        payload: Payload::Imu {
            flags: 0,
            samples: sensors
                .map(|s| ImuSample {
                    sensor: s,
                    status: 0,
                    orientation: Quat::IDENTITY,
                    acceleration: Vec3::ZERO,
                    gyro: None,
                    battery_percent: None,
                })
                .collect(),
        },
    }
}

#[test]
fn a_sensor_that_goes_silent_is_marked_and_the_rest_keeps_flowing() {
    let mut f = Fuser::new(FuserConfig::default());
    let mut out = Vec::new();
    for k in 0..120u64 {
        // the head sensor (4) stops after one second
        let sensors = if k < 60 { 0..6 } else { 0..4 };
        f.push(&imu(k as u32, k * SLOT_NS, sensors), k * SLOT_NS);
        if k >= 60 {
            f.push(&imu(100_000 + k as u32, k * SLOT_NS, 5..6), k * SLOT_NS);
        }
        out.extend(f.ready());
    }
    out.extend(f.finish());
    assert_eq!(out.len(), 120);
    assert!(out[30].frame.imu_valid[4]);
    assert!(
        out[100]
            .frame
            .imu_valid
            .iter()
            .enumerate()
            .all(|(s, v)| *v == (s != 4)),
        "only the silent sensor is missing"
    );
    assert!(out[100].gap.is_none(), "one silent sensor is not a gap");
}

/// A sender's clock that steps (a reboot to zero, a leap a year ahead) is re-anchored on once no
/// packet on the old clock has come for a quarter second; until then its packets are off the
/// clock. Frames follow receive time: no step makes more of them than the time that passed.
#[test]
fn clocks_that_jump_are_counted_and_never_flood_the_stream() {
    let mut f = Fuser::new(FuserConfig::default());
    let mut out = Vec::new();
    let mut seq = 0u32;
    // received at 60 Hz on the receiver's clock, whatever the capture times say
    let mut send = |f: &mut Fuser, out: &mut Vec<_>, t: u64| {
        f.push(&imu(seq, t, 0..6), 5_000_000_000 + seq as u64 * SLOT_NS);
        seq += 1;
        out.extend(f.ready());
    };
    let base = 10_000 * SLOT_NS;
    for k in 0..60u64 {
        send(&mut f, &mut out, base + k * SLOT_NS);
    }
    // a small step back: late packets, counted and ignored
    for k in 50..55u64 {
        send(&mut f, &mut out, base + k * SLOT_NS - 10 * SLOT_NS);
    }
    assert!(f.devices[&1].late >= 4, "{:?}", f.devices[&1]);
    // the sender's clock resets to zero (a reboot), later it leaps a year ahead
    for k in 0..60u64 {
        send(&mut f, &mut out, k * SLOT_NS);
    }
    for k in 0..60u64 {
        send(&mut f, &mut out, 365 * 86_400 * 1_000_000_000 + k * SLOT_NS);
    }
    out.extend(f.finish());
    let d = &f.devices[&1];
    assert_eq!(d.clock_jumps, 2, "{d:?}");
    // each step waits out a quarter second (15 packets) before the new clock is taken; those
    // packets arrived: not lost
    assert_eq!((d.off_clock, d.lost), (2 * 15, 0), "{d:?}");
    assert!(out.len() <= 245, "no flood of empty frames: {}", out.len());
    assert!(
        out.windows(2).all(|w| w[1].index == w[0].index + 1),
        "frame numbers only grow"
    );
    assert!(out.iter().filter(|o| o.gap.is_none()).count() >= 140);
}
