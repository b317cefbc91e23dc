//! `ultrapose infer` streams: what it writes equals posing the recording in memory, it keeps
//! everything else the file held (frames, ground truth, gaps, metadata), and `-o` may name the
//! input.

mod common;

use std::path::Path;
use std::process::Command;
use ultrapose::poser::drive::offline::Poser;
use ultrapose::poser::model::LoadedModel;
use ultrapose::record::recording::GapMark;
use ultrapose::record::write_recording;
use ultrapose::record::{Recording, read_recording};

const MODEL: &str = "assets/models/udp-compact";

/// Runs `ultrapose infer ARGS` in `dir`; it must succeed.
fn infer_in(dir: &Path, args: &[&str]) {
    common::ultrapose_in(Some(dir), &[&["infer"], args].concat());
}

#[test]
fn infer_in_place_matches_posing_in_memory_and_keeps_the_rest() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let clip = ultrapose::motion_io::import(
        &common::fixture("cmu/bvh_iclone/06/06_12.bvh.gz"),
        &Default::default(),
    )
    .unwrap();
    // two and a half windows, so the last one is short
    let motion = clip.motion.slice(0..430);
    let noise = "uip".parse().unwrap();
    let mut rec = Recording::synthesized(&motion, &noise, 3, &[("source", "06_12".into())]);
    rec.gaps.push(GapMark {
        frame: 200,
        sensor_time: rec.frames[200].time,
        frames: 4,
        what: "imu".into(),
    });
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("take.mcap");
    write_recording(&file, &rec).unwrap();

    let f = file.to_str().unwrap();
    infer_in(root, &[f, "-o", f]);
    assert!(
        !dir.path().join("take.mcap.partial").exists(),
        "the temporary file is moved over the output"
    );

    let (back, _) = read_recording(&file).unwrap();
    assert_eq!(back.frames, rec.frames);
    assert_eq!(back.ground_truth, rec.ground_truth);
    assert_eq!(back.gaps, rec.gaps);
    assert_eq!(back.meta("provenance", "source"), Some("06_12"));
    assert_eq!(back.meta("model", "name"), Some("udp-compact"));
    let pred = back.prediction.as_ref().expect("a prediction");
    assert_eq!(pred.driver, ultrapose::settings::DriverKind::Offline);
    assert_eq!(back.scores.len(), rec.frames.len());

    // the same poses as the in-memory driver, frame for frame
    let model = LoadedModel::load(&root.join(MODEL)).unwrap();
    let settings = model.info.sampling.clone();
    let poser = Poser::new(model);
    let whole = ultrapose::eval::predict(
        &poser,
        &rec.frames,
        &settings,
        ultrapose::poser::drive::frame_driver::Driver::Offline,
    )
    .unwrap();
    assert_eq!(pred.motion.len(), whole.motion.len());
    for f in 0..whole.motion.len() {
        assert!(
            (pred.motion.root[f] - whole.motion.root[f]).length() < 1e-5,
            "frame {f}: root {} vs {}",
            pred.motion.root[f],
            whole.motion.root[f]
        );
        for j in 0..24 {
            let (a, b) = (pred.motion.local_rot[f][j], whole.motion.local_rot[f][j]);
            assert!(a.dot(b).abs() > 1.0 - 1e-6, "frame {f} joint {j}");
        }
    }
    // the stored per-frame scores are the ones the metrics module gives for these poses
    let skel = ultrapose::body::Skeleton::smpl_male();
    let sites = ultrapose::body::SensorSites::from_offsets(skel);
    let expect = ultrapose::eval::per_frame(
        &whole.motion,
        rec.ground_truth.as_ref(),
        Some(&rec.frames),
        skel,
        &sites,
    );
    for (f, (a, b)) in back.scores.iter().zip(&expect).enumerate() {
        assert!(
            (a.jpe_cm - b.jpe_cm).abs() < 1e-3
                && (a.sip_deg - b.sip_deg).abs() < 1e-2
                && (a.uwb_violation_cm - b.uwb_violation_cm).abs() < 1e-3,
            "frame {f}: {a:?} vs {b:?}"
        );
    }
}

#[test]
fn the_binary_finds_its_model_and_demo_from_any_directory() {
    // as after `cargo install --path .`: the README's headless commands, run elsewhere
    let dir = tempfile::tempdir().unwrap();
    infer_in(dir.path(), &["recordings/demo.mcap", "-o", "posed.mcap"]);
    let (rec, _) = read_recording(&dir.path().join("posed.mcap")).unwrap();
    assert!(rec.prediction.is_some() && rec.frames.len() > 300);
    // a shipped path that is nowhere still fails with one line naming it
    let out = Command::new(env!("CARGO_BIN_EXE_ultrapose"))
        .current_dir(dir.path())
        .args(["infer", "recordings/none.mcap", "-o", "x.mcap"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("recordings/none.mcap"),
        "{err}"
    );
}
