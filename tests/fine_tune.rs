//! Fine-tuning on recordings with measured sensors, end to end from the CLI: a stand-in for real
//! data (recordings synthesized from real mocap with `uip` noise), a tiny model, a few steps; the
//! validation loss must fall and the new model must say what it learned from.

mod common;

use std::process::Command;
use ultrapose::poser::model::LoadedModel;
use ultrapose::poser::model::config::PoserConfig;
use ultrapose::record::Recording;
use ultrapose::record::write_recording;
use ultrapose::settings::SampleSettings;

#[test]
fn fine_tuning_on_recordings_lowers_their_validation_loss() {
    let dir = tempfile::tempdir().unwrap();
    let clip = ultrapose::motion_io::import(
        &common::fixture("cmu/bvh_iclone/06/06_12.bvh.gz"),
        &Default::default(),
    )
    .unwrap()
    .motion;
    let noise = "uip".parse().unwrap();
    let third = clip.len() / 3;
    let mut files = Vec::new();
    for k in 0..3 {
        let part = clip.slice(k * third..(k + 1) * third);
        let rec = Recording::synthesized(&part, &noise, k as u64, &[]);
        let f = dir.path().join(format!("take{k}.mcap"));
        write_recording(&f, &rec).unwrap();
        files.push(f.to_str().unwrap().to_owned());
    }
    let base = dir.path().join("base");
    LoadedModel::init("base", PoserConfig::tiny(), SampleSettings::default())
        .unwrap()
        .save(&base)
        .unwrap();
    let out = dir.path().join("tuned");
    let status = Command::new(env!("CARGO_BIN_EXE_ultrapose"))
        .args(["train", "--resume", base.to_str().unwrap(), "--recordings"])
        .args(&files[..2])
        .args(["--validation-recordings", &files[2]])
        .args([
            "--epochs",
            "4",
            "--steps-per-epoch",
            "25",
            "--batch",
            "8",
            "--lr",
            "3e-3",
        ])
        .args(["-o", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let log = std::fs::read_to_string(out.join("train_log.jsonl")).unwrap();
    let val: Vec<f64> = log
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            v["validation"]["total"].as_f64().unwrap()
        })
        .collect();
    assert_eq!(val.len(), 4, "{log}");
    assert!(
        val[3] < 0.8 * val[0],
        "validation loss {val:?} should fall by a fifth at least"
    );
    let tuned = LoadedModel::load(&out).unwrap();
    let base_lambda = LoadedModel::load(&base).unwrap().info.sampling.lambda;
    assert_eq!(
        tuned.info.sampling.lambda, base_lambda,
        "λ kept from the base model"
    );
    assert!(
        tuned.info.training.corpus.contains("on 2 recordings")
            && tuned.info.training.corpus.contains("take0.mcap"),
        "{}",
        tuned.info.training.corpus
    );
}
