//! Heading-drift correction on a session long enough for the drift to grow: the fixture walk
//! (CMU 06_01) looped to three minutes, each sensor's heading drifting (`drift`), posed offline
//! by the shipped model with the correction and without. The correction starts at the 30th
//! second; by the third minute it must have taken a good part of the drift's error away.

use std::path::Path;
use ultrapose::body::{SensorSites, Skeleton};
use ultrapose::eval::{evaluate_sequence, predict};
use ultrapose::motion_io::{ImportOptions, import};
use ultrapose::poser::drive::frame_driver::Driver;
use ultrapose::poser::drive::offline::Poser;
use ultrapose::poser::model::{DEFAULT_MODEL, LoadedModel};
use ultrapose::record::Recording;

#[test]
fn the_third_minutes_error_from_drift_is_mostly_corrected() {
    let clip = import(
        Path::new("tests/data/motion/cmu/bvh_iclone/06/06_01.bvh.gz"),
        &ImportOptions::default(),
    )
    .unwrap();
    let mut gt = clip.motion;
    if gt.fps != 60.0 {
        gt = ultrapose::motion_io::resample::resample(&gt, 60.0);
    }
    let gt = gt.looped(3 * 3600);
    let rec = Recording::synthesized(&gt, &"drift".parse().unwrap(), 1, &[]);
    let poser = Poser::new(LoadedModel::load(Path::new(DEFAULT_MODEL)).unwrap());
    let (skel, sites) = (
        Skeleton::smpl_male(),
        SensorSites::from_offsets(Skeleton::smpl_male()),
    );
    let minute = |heading_drift: bool| {
        let settings = ultrapose::settings::SampleSettings {
            heading_drift,
            ..poser.model.info.sampling.clone()
        };
        let pred = predict(&poser, &rec.frames, &settings, Driver::Offline).unwrap();
        let m = evaluate_sequence("walk", &pred.motion, &gt, Some(&rec.frames), skel, &sites);
        m.jpe_by_minute_cm
    };
    let (with, without) = (minute(true), minute(false));
    eprintln!("JPE by minute, corrected {with:.2?}, uncorrected {without:.2?}");
    // the first minute: the same poses but for the correction's first half minute
    assert!(
        (with[0] - without[0]).abs() < 0.1 * without[0],
        "{with:?} {without:?}"
    );
    let (drift_with, drift_without) = (with[2] - with[0], without[2] - without[0]);
    assert!(
        drift_with < 0.6 * drift_without,
        "the third minute's error grew {drift_with:.2} cm over the first's corrected, {drift_without:.2} uncorrected"
    );
}
