//! The app's poser thread: frames that hold no UWB range are posed by the IMU-only model, and
//! the result says which model posed it.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};
use ultrapose::app::worker::{RunRequest, Worker, WorkerEvent};
use ultrapose::body::sensors::NUM_PAIRS;
use ultrapose::poser::model::{DEFAULT_MODEL, IMU_ONLY_MODEL, LoadedModel};
use ultrapose::record::read_recording;
use ultrapose::signals::SensorFrame;

/// The model the worker poses `frames` with.
fn posed_by(worker: &mut Worker, frames: Vec<SensorFrame>) -> String {
    worker.submit(RunRequest {
        frames: Arc::new(frames),
        ground_truth: None,
        settings: worker.default_settings.clone(),
        focus_frame: None,
    });
    let start = Instant::now();
    loop {
        for e in worker.poll() {
            match e {
                WorkerEvent::Result(r) if r.partial.is_none() => return r.model,
                WorkerEvent::Failed { error, .. } => panic!("poser failed: {error}"),
                _ => {}
            }
        }
        assert!(start.elapsed() < Duration::from_secs(120), "no result");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn frames_without_uwb_are_posed_by_the_imu_only_model() {
    let (demo, _) = read_recording(Path::new("recordings/demo.mcap")).unwrap();
    let frames = demo.frames[..200].to_vec();
    let model = LoadedModel::load(Path::new(DEFAULT_MODEL)).unwrap();
    let mut worker = Worker::spawn(model, Some(PathBuf::from(IMU_ONLY_MODEL)), || {});
    assert_eq!(posed_by(&mut worker, frames.clone()), "udp-compact");
    let unranged: Vec<SensorFrame> = frames
        .into_iter()
        .map(|mut f| {
            f.uwb_valid = [false; NUM_PAIRS];
            f
        })
        .collect();
    assert_eq!(posed_by(&mut worker, unranged.clone()), "udp-compact-imu");
    // without an IMU-only model the worker's own poses everything
    let model = LoadedModel::load(Path::new(DEFAULT_MODEL)).unwrap();
    let mut alone = Worker::spawn(model, None, || {});
    assert_eq!(posed_by(&mut alone, unranged), "udp-compact");
}
