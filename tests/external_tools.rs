//! Files ultrapose writes, checked by the real tools of other ecosystems (`.ci/run` installs
//! them; elsewhere these tests say what is missing and pass only when
//! `ULTRAPOSE_REQUIRE_TOOLS` is unset).

mod common;

use common::python;
use std::path::Path;

fn ultrapose(args: &[&str]) {
    common::ultrapose_in(None, args);
}

#[test]
fn recordings_open_with_the_python_mcap_reader_and_foxglove_schemas() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("walk.mcap");
    let clip = common::fixture("cmu/asfamc/02/02_01.amc.gz");
    ultrapose(&[
        "synth",
        clip.to_str().unwrap(),
        "--noise",
        "uip+dropout",
        "--seed",
        "3",
        "-o",
        rec.to_str().unwrap(),
    ]);
    python(
        ".ci/check_recording.py",
        &[rec.to_str().unwrap()],
        &["mcap", "foxglove_schemas_protobuf", "google.protobuf"],
    );
    let demo = Path::new(env!("CARGO_MANIFEST_DIR")).join("recordings/demo.mcap");
    python(
        ".ci/check_recording.py",
        &[demo.to_str().unwrap(), "--prediction"],
        &["mcap", "foxglove_schemas_protobuf", "google.protobuf"],
    );
}

#[test]
fn a_recovered_damaged_recording_opens_in_the_python_mcap_reader_with_its_indexes() {
    let dir = tempfile::tempdir().unwrap();
    let demo = Path::new(env!("CARGO_MANIFEST_DIR")).join("recordings/demo.mcap");
    let mut bytes = std::fs::read(&demo).unwrap();
    let chunks = common::mcap_chunks(&bytes);
    for c in [3, chunks.len() / 2] {
        common::damage_chunk(&mut bytes, chunks[c]);
    }
    let (bad, out) = (
        dir.path().join("damaged.mcap"),
        dir.path().join("recovered.mcap"),
    );
    std::fs::write(&bad, &bytes).unwrap();
    ultrapose(&[
        "recover",
        bad.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    python(
        ".ci/check_recording.py",
        &[out.to_str().unwrap(), "--prediction"],
        &["mcap", "foxglove_schemas_protobuf", "google.protobuf"],
    );
}

#[test]
fn exports_open_in_rerun_numpy_and_a_pypi_bvh_parser() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n).to_str().unwrap().to_owned();
    let demo = Path::new(env!("CARGO_MANIFEST_DIR")).join("recordings/demo.mcap");
    ultrapose(&[
        "export",
        demo.to_str().unwrap(),
        "--rrd",
        &d("demo.rrd"),
        "--bvh",
        &d("demo.bvh"),
        "--npz",
        &d("demo.npz"),
        "--csv",
        &d("demo"),
    ]);
    let skeleton =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/body/smpl_male_rest_joints.json");
    python(
        ".ci/check_exports.py",
        &[
            &d("demo.bvh"),
            &d("demo.npz"),
            &d("demo_joints.csv"),
            skeleton.to_str().unwrap(),
        ],
        &["numpy", "bvh"],
    );
    python(".ci/check_rrd.py", &[&d("demo.rrd")], &["rerun"]);
}
