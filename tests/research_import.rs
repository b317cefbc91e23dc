//! DIP-IMU and TotalCapture files in: the fixtures (tests/data/research/make_fixtures.py) are read
//! exactly, and a wrong sensor order, wrong units and a truncated file are each named.

use glam::{Mat3, Quat, Vec3};
use std::path::{Path, PathBuf};
use std::process::Command;
use ultrapose::record::research::{AccUnit, ResearchFormat, ResearchOptions, import_research};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/research")
        .join(name)
}

fn opts(format: ResearchFormat) -> ResearchOptions {
    ResearchOptions {
        format,
        sensor_order: None,
        acc_unit: AccUnit::MetresPerSecond2,
    }
}

fn expected() -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(fixture("expected.json")).unwrap()).unwrap()
}

fn vec3(v: &serde_json::Value) -> Vec3 {
    let a: Vec<f32> = serde_json::from_value(v.clone()).unwrap();
    Vec3::from_slice(&a)
}

/// Every sample of expected.json appears in the recording at `frame - trim` (the accelerations
/// only where the format keeps them as stored, without the bias correction).
fn check_samples(rec: &ultrapose::record::Recording, trim: usize, acc_as_stored: bool) {
    let gt = rec.ground_truth.as_ref().unwrap();
    for s in expected()["samples"].as_array().unwrap() {
        let f = s["frame"].as_u64().unwrap() as usize - trim;
        let k = s["sensor"].as_u64().unwrap() as usize;
        let acc = vec3(&s["acc"]);
        if acc_as_stored {
            assert!(
                (rec.frames[f].acc[k] - acc).length() < 1e-4,
                "frame {f} sensor {k}"
            );
        }
        let m: Vec<f32> = serde_json::from_value(s["ori_row_major"].clone()).unwrap();
        let q = Quat::from_mat3(&Mat3::from_cols_slice(&m).transpose());
        assert!(
            rec.frames[f].ori[k].dot(q).abs() > 1.0 - 1e-6,
            "frame {f} sensor {k}"
        );
        let aa = ultrapose::body::rotation::axis_angle_to_quat(vec3(&s["gt_axis_angle_joint_18"]));
        assert!(gt.local_rot[f][18].dot(aa).abs() > 1.0 - 1e-6, "frame {f}");
    }
}

#[test]
fn dip_imu_fixture_is_read_exactly_with_its_gaps_filled() {
    let imp = import_research(
        &fixture("dip_s_01_fixture.pkl"),
        &opts(ResearchFormat::DipImu),
    )
    .unwrap()
    .remove(0);
    let r = &imp.report;
    assert_eq!(r.frames, 120 - 12, "six frames dropped at each end");
    assert_eq!(r.sensor_order, [7, 8, 11, 12, 0, 2]);
    assert_eq!(r.filled_values, 1 + 2 * 3);
    assert_eq!(r.invalid_sensor_frames, 0);
    assert!(r.order_correlation.iter().all(|&c| c > 0.99), "{r:?}");
    check_samples(&imp.recording, 6, true);
    let rec = &imp.recording;
    assert_eq!(rec.meta("provenance", "dataset"), Some("DIP-IMU"));
    // UWB comes from the ground-truth body: every pair valid and plausible for a human
    assert!(rec.frames.iter().all(|f| f.valid_pairs() == 15));
    assert!(
        rec.frames
            .iter()
            .flat_map(|f| f.dist)
            .all(|d| (0.05..2.5).contains(&d))
    );
}

#[test]
fn totalcapture_fixture_is_truncated_to_its_shortest_array() {
    let imp = import_research(
        &fixture("totalcapture_fixture.pkl"),
        &opts(ResearchFormat::TotalCapture),
    )
    .unwrap()
    .remove(0);
    assert_eq!(
        imp.report.frames, 120,
        "acc has one frame more than ori and gt"
    );
    check_samples(&imp.recording, 0, false);
}

fn import_error(
    file: &Path,
    format: ResearchFormat,
    change: impl Fn(&mut ResearchOptions),
) -> String {
    let mut o = opts(format);
    change(&mut o);
    match import_research(file, &o) {
        Ok(_) => panic!("{} should not import", file.display()),
        Err(e) => e.to_string(),
    }
}

#[test]
fn wrong_order_wrong_units_and_truncation_are_named() {
    let tc = fixture("totalcapture_fixture.pkl");
    // the two conventions found in the wild for TotalCapture: the other one is refused, and the
    // message gives the order that fits
    let e = import_error(&tc, ResearchFormat::TotalCapture, |o| {
        o.sensor_order = Some([2, 3, 0, 1, 4, 5])
    });
    assert!(e.starts_with(&tc.display().to_string()), "{e}");
    assert!(e.contains("does not fit the ground truth"), "{e}");
    assert!(e.contains("--sensor-order 0,1,2,3,4,5 fits"), "{e}");
    // accelerations taken as g although they are m/s²
    let e = import_error(&tc, ResearchFormat::TotalCapture, |o| {
        o.acc_unit = AccUnit::G
    });
    assert!(e.contains("look like m/s² already"), "{e}");
    // a file of the other dataset names the keys it has
    let e = import_error(&tc, ResearchFormat::DipImu, |_| {});
    assert!(
        e.contains("no key `imu_acc`") && e.contains("\"ori\""),
        "{e}"
    );
    // a truncated file
    let dir = tempfile::tempdir().unwrap();
    let cut = dir.path().join("cut.pkl");
    let bytes = std::fs::read(fixture("dip_s_01_fixture.pkl")).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let e = import_error(&cut, ResearchFormat::DipImu, |_| {});
    assert!(
        e.contains("not a readable DIP-IMU pickle") && e.contains("ends early"),
        "{e}"
    );
}

#[test]
fn an_imported_take_is_posed_and_scored_from_the_cli() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("dip.mcap");
    let run = |args: &[&str]| {
        let out = ultrapose(args);
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).to_string()
    };
    let fx = fixture("dip_s_01_fixture.pkl");
    run(&[
        "import-dataset",
        fx.to_str().unwrap(),
        "--format",
        "dip-imu",
        "-o",
        rec.to_str().unwrap(),
    ]);
    run(&[
        "infer",
        rec.to_str().unwrap(),
        "-o",
        rec.to_str().unwrap(),
        "--steps",
        "5",
    ]);
    let json = dir.path().join("m.json");
    run(&[
        "metrics",
        rec.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let jpe = report["mean"]["jpe_cm"].as_f64().unwrap();
    assert!(jpe.is_finite() && jpe > 0.0, "{report}");
}

#[test]
fn uip_db_take_keeps_its_measured_uwb_in_our_sensor_order() {
    let imp = import_research(
        &fixture("uipdb_processed_fixture.pkl"),
        &opts(ResearchFormat::UipDb),
    )
    .unwrap()
    .remove(0);
    assert_eq!(imp.report.sensor_order, [1, 2, 4, 5, 3, 0]);
    let rec = &imp.recording;
    check_samples(rec, 0, false);
    let e = expected();
    // pair 0 is (lw, rw); frame 10 holds the 20 Hz sample taken at frame 9
    let d = e["uip_lw_rw_frame_10_m"].as_f64().unwrap() as f32;
    assert!(
        (rec.frames[10].dist[0] - d).abs() < 1e-5,
        "{} vs {d}",
        rec.frames[10].dist[0]
    );
    assert!(rec.frames.iter().all(|f| f.valid_pairs() == 15));
    let root = vec3(&e["uip_root_frame_60_m"]);
    let gt = rec.ground_truth.as_ref().unwrap();
    assert!(
        (gt.root[60] - root).length() < 1e-5,
        "translation relative to frame 0"
    );
    assert_eq!(rec.meta("provenance", "dataset"), Some("UIP-DB"));
}

#[test]
fn a_processed_torch_split_gives_one_recording_per_take() {
    let takes = import_research(
        &fixture("processed_split_fixture.pt"),
        &opts(ResearchFormat::ProcessedPt),
    )
    .unwrap();
    let names: Vec<&str> = takes.iter().map(|t| t.name.as_str()).collect();
    assert_eq!(names, ["s1_walk", "s1_turn"]);
    assert_eq!(takes[0].report.frames, 120);
    assert_eq!(takes[1].report.frames, 60);
    let rec = &takes[0].recording;
    check_samples(rec, 0, true);
    let d = expected()["split_lw_rw_frame_10_m"].as_f64().unwrap() as f32;
    assert!((rec.frames[10].dist[0] - d).abs() < 1e-5);
    assert_eq!(rec.meta("provenance", "take"), Some("0"));
    // a cut archive is refused with the file named
    let bytes = std::fs::read(fixture("processed_split_fixture.pt")).unwrap();
    let e = ultrapose::record::research::import_research_bytes(
        Path::new("cut.pt"),
        &bytes[..bytes.len() - 300],
        &opts(ResearchFormat::ProcessedPt),
    )
    .err()
    .expect("a cut archive fails")
    .to_string();
    assert!(e.starts_with("cut.pt: "), "{e}");
}

fn ultrapose(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_ultrapose"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(args)
        .output()
        .unwrap()
}

fn names_in(dir: &Path) -> Vec<String> {
    let mut n: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    n.sort();
    n
}

#[test]
fn a_dip_imu_test_split_is_imported_by_subject_and_a_bad_file_is_skipped_and_named() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("DIP_IMU");
    for (subject, take) in [
        ("s_08", "01"),
        ("s_09", "01"),
        ("s_10", "02"),
        ("s_10", "03"),
    ] {
        std::fs::create_dir_all(root.join(subject)).unwrap();
        std::fs::copy(
            fixture("dip_s_01_fixture.pkl"),
            root.join(subject).join(format!("{take}.pkl")),
        )
        .unwrap();
    }
    // s_10/03.pkl is cut short
    let path = root.join("s_10/03.pkl");
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let out = dir.path().join("dip-test");
    let o = ultrapose(&[
        "import-dataset",
        root.to_str().unwrap(),
        "--format",
        "dip-imu",
        "--split",
        "test",
        "-o",
        out.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(stderr.contains("03.pkl"), "{stderr}");
    assert!(
        stderr.contains("1 of 3 files of the test split"),
        "{stderr}"
    );
    // the validation subject s_08 is not in it; the good takes are, named by subject
    assert_eq!(names_in(&out), ["s_09_01.mcap", "s_10_02.mcap"]);
    let (rec, _) = ultrapose::record::read_recording(&out.join("s_09_01.mcap")).unwrap();
    assert_eq!(rec.meta("provenance", "split"), Some("test"));
}

#[test]
fn a_gip_db_split_imports_both_people_without_name_clashes() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("GIP-DB");
    for p in ["person1", "person2"] {
        let d = root.join("test").join(p);
        std::fs::create_dir_all(&d).unwrap();
        std::fs::copy(fixture("processed_split_fixture.pt"), d.join("test.pt")).unwrap();
    }
    let out = dir.path().join("gip-test");
    let o = ultrapose(&[
        "import-dataset",
        root.to_str().unwrap(),
        "--format",
        "processed-pt",
        "--split",
        "test",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        names_in(&out),
        [
            "test_person1_s1_turn.mcap",
            "test_person1_s1_walk.mcap",
            "test_person2_s1_turn.mcap",
            "test_person2_s1_walk.mcap"
        ]
    );
    // TotalCapture has no train split in the protocol: said in one line, nothing written
    let o = ultrapose(&[
        "import-dataset",
        root.to_str().unwrap(),
        "--format",
        "total-capture",
        "--split",
        "train",
        "-o",
        dir.path().join("tc").to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && stderr.contains("test set only"),
        "{stderr}"
    );
    assert!(!dir.path().join("tc").exists());
}
