#![cfg(feature = "app")]
//! The real app, driven offscreen by egui_kittest with the wgpu renderer (software Vulkan in CI):
//! open the demo recording, play, scrub, change λ, and watch the worker's new prediction change
//! the metric labels; plus a snapshot of the main view.

mod common;

use egui_kittest::Harness;
use egui_kittest::kittest::Queryable;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use ultrapose::app::{AppOptions, UltraposeApp};

/// Relative paths (tests run in the crate root), so the snapshot shows no machine's folders.
fn options() -> AppOptions {
    AppOptions {
        recording: Some(PathBuf::from("recordings/demo.mcap")),
        model: PathBuf::from(ultrapose::poser::model::DEFAULT_MODEL),
        ..Default::default()
    }
}

fn harness(options: AppOptions) -> Harness<'static, UltraposeApp> {
    Harness::builder()
        .with_size([1400.0, 860.0])
        .wgpu()
        .build_eframe(move |cc| UltraposeApp::new(cc, options))
}

/// Steps the app until the worker has delivered a complete run (or fails the test).
fn wait_for_run(h: &mut Harness<'_, UltraposeApp>) {
    let start = Instant::now();
    loop {
        h.step();
        let s = &h.state().state;
        if s.model.running.is_none()
            && s.current
                .as_ref()
                .is_some_and(|r| r.posed.iter().all(|p| *p))
        {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "the poser did not finish"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    h.run_steps(2);
}

#[test]
fn play_scrub_and_rerun_with_a_new_lambda() {
    let mut h = harness(options());
    h.run_steps(2);
    let n = h.state().state.frames();
    assert!(n > 300, "demo recording opened ({n} frames)");
    assert!(
        h.state().state.error.is_none(),
        "{:?}",
        h.state().state.error
    );
    // the demo ships with a prediction: its metrics show without running the poser
    let jpe0 = h
        .state()
        .state
        .current
        .as_ref()
        .unwrap()
        .summary
        .as_ref()
        .unwrap()
        .jpe_cm;
    h.get_by_label(&format!("{jpe0:.2}"));

    // play for a while, then pause
    h.get_by_label("play").click();
    for _ in 0..20 {
        h.step();
        std::thread::sleep(Duration::from_millis(10));
    }
    h.get_by_label("pause").click();
    h.run_steps(1);
    let played = h.state().state.timeline.frame;
    assert!(played > 0, "playback advanced the timeline");
    // scrub with the keyboard as aitviewer users do
    h.key_press(egui::Key::End);
    h.run_steps(1);
    assert_eq!(h.state().state.timeline.frame, n - 1);
    h.key_press(egui::Key::Comma);
    h.run_steps(1);
    assert_eq!(h.state().state.timeline.frame, n - 2);
    h.key_press(egui::Key::Home);
    h.run_steps(1);
    assert_eq!(h.state().state.timeline.frame, 0);

    // a new λ and a re-run: the worker answers and the metrics move to "previous"
    h.state_mut().state.model.settings.lambda = 0.0;
    h.state_mut().state.model.settings.seed = 3;
    h.get_by_label("re-run").click();
    wait_for_run(&mut h);
    let s = &h.state().state;
    let cur = s.current.as_ref().unwrap().summary.clone().unwrap();
    let prev = s.previous.as_ref().unwrap().summary.clone().unwrap();
    assert_eq!(s.current.as_ref().unwrap().settings.lambda, 0.0);
    assert!(
        (prev.jpe_cm - jpe0).abs() < 1e-9,
        "the shipped run is now the previous one"
    );
    assert_ne!(cur.jpe_cm, prev.jpe_cm, "a new prediction");
    h.get_by_label(&format!("{:.2}", cur.jpe_cm));
    h.get_by_label(&format!("{:.2}", prev.jpe_cm));
}

#[test]
fn a_corrupt_file_shows_an_error_and_changes_nothing() {
    let mut h = harness(options());
    h.run_steps(2);
    let before = h.state().state.frames();
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("broken.mcap");
    std::fs::write(&bad, b"\x89MCAP0\r\n garbage").unwrap();
    h.state_mut().open(&bad);
    h.run_steps(2);
    let s = &h.state().state;
    assert_eq!(s.frames(), before);
    assert!(
        s.loaded
            .as_ref()
            .unwrap()
            .path
            .ends_with("recordings/demo.mcap")
    );
    let err = s.error.clone().unwrap();
    assert!(err.contains("broken.mcap"), "{err}");
    h.get_by_label_contains("broken.mcap");
    let foreign = dir.path().join("photo.png");
    std::fs::write(&foreign, b"png").unwrap();
    h.state_mut().open(&foreign);
    h.run_steps(1);
    assert!(
        h.state()
            .state
            .error
            .as_ref()
            .unwrap()
            .contains("unsupported file type")
    );
    assert_eq!(h.state().state.frames(), before);
}

#[test]
fn an_smpl_model_file_draws_the_skinned_bodies() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("smpl.npz");
    common::smpl::write_model(&model, true);
    let faces = common::smpl::V - 2 * 24;
    let mut h = harness(AppOptions {
        smpl_model: Some(model),
        ..options()
    });
    h.run_steps(3);
    assert!(h.state().state.error.is_none());
    // ground truth and prediction, each the whole mesh
    assert!(h.state().drawn_triangles >= 2 * faces);
    h.get_by_label("body mesh").click();
    h.run_steps(2);
    assert!(!h.state().state.view.show_mesh);
    let bones = h.state().drawn_triangles;
    assert!(bones < faces, "bones only: {bones} triangles");

    // a model file without faces is refused; the loaded one stays
    let bare = dir.path().join("no_faces.npz");
    common::smpl::write_model(&bare, false);
    h.state_mut().open_smpl_model(&bare);
    h.run_steps(1);
    let err = h.state().state.error.clone().unwrap();
    assert!(
        err.contains("no_faces.npz") && err.contains("faces"),
        "{err}"
    );
    assert!(h.state().state.body_mesh.is_some());
}

#[test]
fn the_annotated_recording_exports_to_rerun() {
    let mut h = harness(options());
    wait_for_run(&mut h);
    let dir = tempfile::tempdir().unwrap();
    let rrd = dir.path().join("from-app.rrd");
    h.state_mut().export_rerun(&rrd);
    h.run_steps(1);
    assert!(
        h.state().state.error.is_none(),
        "{:?}",
        h.state().state.error
    );
    common::python(".ci/check_rrd.py", &[rrd.to_str().unwrap()], &["rerun"]);
}

#[test]
fn main_view_snapshot() {
    let mut o = options();
    o.frame = Some(240);
    o.layout_panel = true;
    let mut h = harness(o);
    h.run_steps(3);
    h.snapshot("main_view");
}
