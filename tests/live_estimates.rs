//! What a live session learns of its stream, and what it does with it: the demo replayed over
//! loopback UDP, with its ranges and without; the session's estimates of the sensors go into its
//! recording every half second, and a stream without UWB goes on with the IMU-only model.

mod common;

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use ultrapose::body::sensors::NUM_PAIRS;
use ultrapose::live::replay::replay;
use ultrapose::live::session::without_uwb::NO_UWB_FRAMES;
use ultrapose::live::session::{LiveOptions, LiveReport, run};
use ultrapose::poser::drive::offline::Poser;
use ultrapose::poser::model::{DEFAULT_MODEL, IMU_ONLY_MODEL, LoadedModel};
use ultrapose::record::{Recording, read_recording};

/// Replays `clip` into a session of the shipped model that may go on with the IMU-only one,
/// recording to `out`.
fn session(clip: &Recording, out: &Path) -> LiveReport {
    let listen = common::free_udp_addr();
    let opts = LiveOptions {
        without_uwb: Some(PathBuf::from(IMU_ONLY_MODEL)),
        ..common::recording_session(listen, out)
    };
    let poser = Poser::new(LoadedModel::load(Path::new(DEFAULT_MODEL)).unwrap());
    let stop = AtomicBool::new(false);
    std::thread::scope(|s| {
        let session = s.spawn(|| run(&poser, &opts, Default::default(), &stop).unwrap());
        std::thread::sleep(std::time::Duration::from_millis(300));
        replay(clip, listen, 1.0, 3, &Default::default()).unwrap();
        session.join().unwrap()
    })
}

#[test]
fn a_stream_without_uwb_goes_on_with_the_imu_only_model_and_the_recording_says_so() {
    let (demo, _) = read_recording(Path::new("recordings/demo.mcap")).unwrap();
    let mut clip = demo.clone();
    clip.frames.truncate(150);
    let dir = tempfile::tempdir().unwrap();
    // with its ranges the demo stays with the shipped model
    let with = dir.path().join("with-uwb.mcap");
    let report = session(&clip, &with);
    assert_eq!(report.without_uwb, None);
    let (rec, _) = read_recording(&with).unwrap();
    assert!(rec.settings_changes.is_empty());
    // the session's estimates are in its recording, every half second
    let frames: Vec<u64> = rec.estimates.iter().map(|e| e.frame).collect();
    assert_eq!(frames, [0, 30, 60, 90, 120]);
    let last = rec.estimates.last().unwrap();
    assert!(last.heading_drift_deg.is_some(), "{last:?}");
    assert!(
        last.pair_noise_cm
            .iter()
            .all(|cm| cm.is_finite() && *cm >= 0.0)
    );
    // without them, a second in, the IMU-only model
    for f in &mut clip.frames {
        f.uwb_valid = [false; NUM_PAIRS];
    }
    let without = dir.path().join("without-uwb.mcap");
    let report = session(&clip, &without);
    let line = report.without_uwb.expect("the session saw no UWB");
    assert!(line.contains("udp-compact-imu"), "{line}");
    let (rec, _) = read_recording(&without).unwrap();
    assert_eq!(rec.prediction.as_ref().unwrap().model, "udp-compact");
    let [change] = &rec.settings_changes[..] else {
        panic!("one change: {:?}", rec.settings_changes)
    };
    assert_eq!(change.model, "udp-compact-imu");
    let decided = NO_UWB_FRAMES as u64 - 1;
    assert!((decided..decided + 5).contains(&change.frame), "{change:?}");
    assert_eq!(rec.meta("capture", "without_uwb"), Some(line.as_str()));
    // every frame is posed, before the change and after
    let pred = rec.prediction.as_ref().unwrap();
    assert_eq!(rec.frames.len(), clip.frames.len());
    assert!(pred.inference_ms.iter().all(|ms| *ms > 0.0));
}
