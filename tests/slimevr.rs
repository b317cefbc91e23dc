//! A SlimeVR session end to end over loopback UDP: the demo recording sent as six SlimeVR trackers
//! (handshakes answered, sensors announced with their body positions, one bundle per frame, no
//! UWB), one tracker cut off for a second and back with a new handshake, into a live session that
//! is their server; its recording is then checked.

mod common;

use std::path::Path;
use std::sync::atomic::AtomicBool;
use ultrapose::body::{SensorSites, Skeleton};
use ultrapose::eval::per_frame;
use ultrapose::live::session::{LiveOptions, run};
use ultrapose::live::slimevr::replay::{Outage, SlimeReplayer};
use ultrapose::poser::drive::offline::Poser;
use ultrapose::poser::model::LoadedModel;
use ultrapose::record::read_recording;

#[test]
fn six_slimevr_trackers_are_posed_and_a_lost_one_is_marked() {
    let (demo, _) = read_recording(Path::new("recordings/demo.mcap")).unwrap();
    let frames = 240;
    let gt = demo.ground_truth.as_ref().unwrap().slice(0..frames);
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("slimevr.mcap");
    let listen = common::free_udp_addr();
    let opts = LiveOptions {
        listen,
        record: Some(out.clone()),
        duration_s: Some(120.0),
        idle_timeout_s: 1.5,
        online: Default::default(),
        calibrate: None,
        fuser: Default::default(),
        status_every_s: 0.5,
        slimevr: Some(vec![]),
        admission: Default::default(),
        without_uwb: None,
    };
    let model = ultrapose::poser::model::model_without_uwb(Path::new(
        ultrapose::poser::model::DEFAULT_MODEL,
    ));
    let poser = Poser::new(LoadedModel::load(&model).unwrap());
    let stop = AtomicBool::new(false);
    // the left knee's tracker is silent from the first second to 2.2 s
    let outage = Outage {
        site: 2,
        from_s: 1.0,
        to_s: 2.2,
    };
    let report = std::thread::scope(|s| {
        let session = s.spawn(|| run(&poser, &opts, Default::default(), &stop).unwrap());
        std::thread::sleep(std::time::Duration::from_millis(300));
        let mut sender = SlimeReplayer::connect(listen, 1.0, Some(outage)).unwrap();
        for f in &demo.frames[..frames] {
            sender.push(f).unwrap();
        }
        let stats = sender.finish();
        assert_eq!(stats.dropped, 72, "1.2 s of the knee's frames held back");
        session.join().unwrap()
    });
    assert_eq!(report.sources.len(), 6, "{:?}", report.sources);
    let (rec, file) = read_recording(&out).unwrap();
    assert!(!file.truncated);
    assert!(
        rec.frames.len() >= frames - 10,
        "{} frames",
        rec.frames.len()
    );
    assert!(
        rec.frames.iter().all(|f| !f.uwb_valid.iter().any(|v| *v)),
        "no UWB"
    );
    // the knee's samples are missing over the outage (less the fuser's hold), the others are there
    let knee_missing = rec.frames.iter().filter(|f| !f.imu_valid[2]).count();
    assert!(
        (60..=80).contains(&knee_missing),
        "{knee_missing} frames without the knee"
    );
    assert!(rec.frames.iter().all(|f| f.imu_valid[5] && f.imu_valid[0]));
    // and the loss is in the recording, over those frames
    let losses: serde_json::Value =
        serde_json::from_str(&rec.metadata["capture"]["tracker_losses"]).unwrap();
    let loss = &losses[0];
    assert!(
        loss["tracker"].as_str().unwrap().starts_with("lk "),
        "{losses}"
    );
    assert_eq!(loss["back"], true);
    let (first, n) = (
        loss["frame"].as_u64().unwrap(),
        loss["frames"].as_u64().unwrap(),
    );
    assert!(
        (55..=65).contains(&first) && (65..=80).contains(&n),
        "{losses}"
    );
    // every frame posed, from the IMUs alone, as accurately as that model poses
    let pred = rec.prediction.as_ref().expect("predictions");
    assert!(pred.inference_ms.iter().filter(|&&ms| ms > 0.0).count() >= rec.frames.len() - 5);
    let skel = Skeleton::smpl_male();
    let sites = SensorSites::from_offsets(skel);
    let n = rec.frames.len().min(frames);
    let m = per_frame(
        &pred.motion.slice(0..n),
        Some(&gt.slice(0..n)),
        None,
        skel,
        &sites,
    );
    let jpe = m.iter().map(|f| f.jpe_cm as f64).sum::<f64>() / n as f64;
    eprintln!(
        "slimevr: {} frames, knee missing in {knee_missing}, JPE {jpe:.2} cm with {}",
        rec.frames.len(),
        model.display()
    );
    assert!(jpe < 12.0, "JPE {jpe:.2} cm");
}
