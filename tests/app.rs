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

/// Steps the app until its file jobs (opening, saving, exporting) are done.
fn wait_for_files(h: &mut Harness<'_, UltraposeApp>) {
    let start = Instant::now();
    h.step();
    while !h.state().jobs.idle() {
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "a file job did not finish"
        );
        std::thread::sleep(Duration::from_millis(10));
        h.step();
    }
    h.run_steps(2);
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
    wait_for_files(&mut h);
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
    wait_for_files(&mut h);
    let before = h.state().state.frames();
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("broken.mcap");
    std::fs::write(&bad, b"\x89MCAP0\r\n garbage").unwrap();
    h.state_mut().open(&bad);
    wait_for_files(&mut h);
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
    wait_for_files(&mut h);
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
    wait_for_files(&mut h);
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
    wait_for_files(&mut h);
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
    wait_for_files(&mut h);
    assert!(
        h.state().state.error.is_none(),
        "{:?}",
        h.state().state.error
    );
    common::python(".ci/check_rrd.py", &[rrd.to_str().unwrap()], &["rerun"]);
}

#[test]
fn the_window_keeps_drawing_while_a_ten_minute_recording_opens() {
    let (demo, _) =
        ultrapose::record::read_recording(std::path::Path::new("recordings/demo.mcap")).unwrap();
    let motion = demo.ground_truth.unwrap().looped(36_000);
    let rec = ultrapose::record::Recording::synthesized(
        &motion,
        &ultrapose::signals::NoiseModel::clean(),
        0,
        &[],
    );
    let dir = tempfile::tempdir().unwrap();
    let long = dir.path().join("ten-minutes.mcap");
    ultrapose::record::write_recording(&long, &rec).unwrap();

    let mut h = harness(options());
    wait_for_files(&mut h);
    h.state_mut().open(&long);
    let start = Instant::now();
    h.step();
    h.get_by_label_contains("opening ten-minutes.mcap");
    let (mut drawn, mut slowest) = (0, Duration::ZERO);
    while !h.state().jobs.idle() {
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "the open did not finish"
        );
        let t = Instant::now();
        h.step();
        slowest = slowest.max(t.elapsed());
        drawn += 1;
    }
    let took = start.elapsed();
    h.run_steps(1);
    println!(
        "opening took {took:.2?}: {drawn} frames drawn meanwhile, the slowest in {slowest:.2?}"
    );
    // the poser's run on the new recording is not this test's
    h.state_mut().worker.as_mut().unwrap().cancel();
    assert_eq!(h.state().state.frames(), 36_000);
    assert!(
        h.state().state.error.is_none(),
        "{:?}",
        h.state().state.error
    );
    assert!(
        drawn >= 3,
        "the window drew {drawn} frames in the {took:.2?} the open took"
    );
}

#[test]
fn main_view_snapshot() {
    let mut o = options();
    o.frame = Some(240);
    o.layout_panel = true;
    let mut h = harness(o);
    wait_for_files(&mut h);
    h.run_steps(1);
    h.snapshot("main_view");
}

/// A replay for the live tests: six seconds standing still in a T-pose, with the sensors strapped
/// on at odd angles and the wearer facing −x, then ten seconds of the demo's motion.
fn tpose_start() -> ultrapose::record::Recording {
    use glam::{Quat, Vec3};
    use ultrapose::body::Motion;
    let (demo, _) =
        ultrapose::record::read_recording(std::path::Path::new("recordings/demo.mcap")).unwrap();
    let gt = demo.ground_truth.unwrap().slice(0..600);
    let still = 360;
    let mut rots = vec![[Quat::IDENTITY; 24]; still];
    rots.extend_from_slice(&gt.local_rot);
    let mut roots = vec![gt.root[0]; still];
    roots.extend_from_slice(&gt.root);
    let motion = Motion::new(gt.fps, rots, roots)
        .rotated(Quat::from_rotation_y(-std::f32::consts::FRAC_PI_2));
    let mut rec = ultrapose::record::Recording::synthesized(
        &motion,
        &ultrapose::signals::NoiseModel::clean(),
        0,
        &[],
    );
    for f in &mut rec.frames {
        for (s, o) in f.ori.iter_mut().enumerate() {
            let mount = Quat::from_scaled_axis(Vec3::new(0.3 * s as f32, -0.5, 0.2));
            *o = (*o * mount.inverse()).normalize();
        }
    }
    rec
}

fn free_address() -> std::net::SocketAddr {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
}

/// Steps the app until `done` holds (or fails the test, saying `what`).
fn step_until(h: &mut Harness<'_, UltraposeApp>, what: &str, done: impl Fn(&UltraposeApp) -> bool) {
    let start = Instant::now();
    while !done(h.state()) {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "waited for {what}"
        );
        h.step();
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn the_live_panel_calibrates_and_its_settings_reach_the_live_poser() {
    use prost::Message;
    use ultrapose::live::calibration::CalibrationPose;
    use ultrapose::live::replay::{Impairments, replay};
    use ultrapose::live::session::{LiveOptions, run};
    use ultrapose::poser::drive::offline::Poser;
    use ultrapose::poser::drive::online::OnlineSettings;
    use ultrapose::poser::model::{DEFAULT_MODEL, LoadedModel};
    let rec = tpose_start();

    // the command line's calibration (`live --calibrate t-pose`) on the same replay
    let listen = free_address();
    let opts = LiveOptions {
        listen,
        record: None,
        duration_s: Some(60.0),
        idle_timeout_s: 1.0,
        online: OnlineSettings::default(),
        calibrate: Some(CalibrationPose::TPose),
        fuser: Default::default(),
        status_every_s: 1e9,
        slimevr: None,
        admission: Default::default(),
        without_uwb: None,
    };
    let poser = Poser::new(LoadedModel::load(std::path::Path::new(DEFAULT_MODEL)).unwrap());
    let stop = std::sync::atomic::AtomicBool::new(false);
    let mut still = rec.clone();
    still.frames.truncate(330);
    let cli = std::thread::scope(|s| {
        let session = s.spawn(|| run(&poser, &opts, Default::default(), &stop).unwrap());
        std::thread::sleep(Duration::from_millis(300));
        replay(&still, listen, 1.0, 3, &Impairments::default()).unwrap();
        session.join().unwrap()
    })
    .calibration
    .expect("the command line calibrated");

    // the app: a live session recording to a file; the panel's T-pose button before the replay
    let listen = free_address();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("live.mcap");
    let mut h = harness(AppOptions {
        live: Some(listen),
        live_record: Some(out.clone()),
        ..options()
    });
    h.run_steps(2);
    h.get_by_label("calibrate T-pose").click();
    h.run_steps(2);
    let (lambda0, seen) = std::thread::scope(|s| {
        let sender = s.spawn(|| replay(&rec, listen, 1.0, 3, &Impairments::default()).unwrap());
        step_until(&mut h, "the app's calibration", |a| {
            a.live_view().unwrap().calibrated.is_some()
        });
        let app = h.state().live_view().unwrap().calibrated.unwrap();
        for s in 0..6 {
            let d = app.sensor_to_bone[s].angle_between(cli.sensor_to_bone[s]);
            assert!(
                d < 0.5f32.to_radians(),
                "sensor {s}: {d} rad from the CLI's"
            );
        }
        assert!(app.heading.angle_between(cli.heading) < 0.5f32.to_radians());
        h.get_by_label_contains("calibrated (TPose); acceleration spread while still");

        // a second of posed motion after the still start, then λ to 0 on the panel's slider
        step_until(&mut h, "posed motion", |a| {
            a.live_view().unwrap().index > 420
        });
        let lambda0 = h.state().state.model.settings.lambda;
        assert!(lambda0 > 0.0);
        h.get_by_role_and_label(egui::accesskit::Role::Slider, "guidance λ")
            .set_value_accesskit(0.0);
        h.step();
        assert_eq!(h.state().state.model.settings.lambda, 0.0);
        let seen = h.state().live_view().unwrap().index;
        step_until(&mut h, "the new settings in the live status", |a| {
            a.live_view()
                .unwrap()
                .settings
                .as_ref()
                .is_some_and(|(_, s)| s.lambda == 0.0)
        });
        let (applied, _) = h.state().live_view().unwrap().settings.clone().unwrap();
        assert!(
            applied <= seen + 2,
            "the change was sent at frame {seen} and reached the poser at frame {applied}"
        );
        h.get_by_label_contains("posing since frame");
        // the heading-drift estimate is shown (nothing to take off before the 30th second)
        h.get_by_label_contains("heading drift: none taken off yet");
        // and each pair's ranging noise as the session reads it
        h.get_by_label_contains("ranging noise");
        // another second of posing with the new settings, then stop
        step_until(&mut h, "posed motion", |a| {
            a.live_view().unwrap().index > applied + 60
        });
        h.get_by_label("Stop live").click();
        step_until(&mut h, "the session's end", |a| a.live_view().is_none());
        sender.join().unwrap();
        (lambda0, applied)
    });

    // the recording: the change event at its frame, the poses' settings changing there, and the
    // poses after it no longer pulled onto the measured distances
    let (back, _) = ultrapose::record::read_recording(&out).unwrap();
    let drift: std::collections::BTreeMap<String, f32> =
        serde_json::from_str(&back.metadata["capture"]["heading_drift_deg"]).unwrap();
    assert_eq!(
        drift.len(),
        6,
        "each sensor's heading drift taken off: {drift:?}"
    );
    // the estimates, every half second of the session, are in the recording too
    assert!(
        back.estimates.len() > 4,
        "{} estimates",
        back.estimates.len()
    );
    let change = back
        .settings_changes
        .iter()
        .find(|c| c.settings.lambda == 0.0)
        .expect("the change event");
    assert_eq!(change.frame, seen);
    // the first pose carries the settings it started with; the change is its own event
    let mut carried = Vec::new();
    ultrapose::record::mcap_read::for_each_message(
        &out,
        |topic, _, _, data| {
            if topic == "/pred/pose" {
                let p = ultrapose::record::proto::BodyPose::decode(data).unwrap();
                carried.extend(p.settings.map(|s| (p.frame, s)));
            }
            Ok(())
        },
        |_| {},
    )
    .unwrap();
    assert_eq!(carried.len(), 1, "settings on the first pose only");
    let first = ultrapose::record::pose_settings::pose_source(&carried[0].1).unwrap();
    assert!(carried[0].0 < seen);
    assert_eq!(first.settings.lambda, lambda0);
    assert_eq!(back.prediction.as_ref().unwrap().settings.lambda, lambda0);
    let sites = ultrapose::body::SensorSites::from_offsets(ultrapose::body::Skeleton::smpl_male());
    let violation = |range: std::ops::Range<usize>| {
        let pred = back.prediction.as_ref().unwrap();
        let v: Vec<f32> = range
            .filter(|&f| back.frames[f].valid_pairs() == 15)
            .map(|f| {
                let pose = pred.motion.pose(ultrapose::body::Skeleton::smpl_male(), f);
                let d = ultrapose::body::sensors::site_distances(&sites.positions(&pose));
                (0..15)
                    .map(|k| (d[k] - back.frames[f].dist[k]).abs())
                    .sum::<f32>()
                    / 15.0
            })
            .collect();
        v.iter().sum::<f32>() / v.len() as f32
    };
    let s = seen as usize;
    let (before, after) = (violation(s - 60..s), violation(s + 5..s + 60));
    eprintln!(
        "λ {lambda0} → 0 at frame {seen}: mean UWB violation {:.2} cm before, {:.2} cm after",
        before * 100.0,
        after * 100.0
    );
    assert!(
        after > 1.5 * before,
        "without guidance the UWB violation grows: {before} m before, {after} m after"
    );
}

/// A real partial set (Xsens DOT, MTw: pelvis and shanks, no UWB), imported from the files:
/// the app opens it, poses it from what is there, plays it, and says what is missing.
#[test]
fn real_sensor_files_open_play_and_mark_the_missing_sites() {
    use ultrapose::live::file_import::assemble;
    use ultrapose::record::sensor_files::{assign_sites, parse_map_entry, read_track};
    let dir = tempfile::tempdir().unwrap();
    let sets: [(&str, &[&str]); 2] = [
        ("xsens-dot", &[]),
        ("xsens-mtw", &["00B42279=root", "00B421ED=lk"]),
    ];
    for (set, map) in sets {
        let files: Vec<PathBuf> = std::fs::read_dir(common::real_fixture(set))
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .filter(|p| !p.display().to_string().contains("LICENSE"))
            .collect();
        let tracks: Vec<_> = files.iter().map(|f| read_track(f).unwrap()).collect();
        let map: Vec<_> = map.iter().map(|m| parse_map_entry(m).unwrap()).collect();
        let (sites, _) = assign_sites(&tracks, &map).unwrap();
        let rec = assemble(&tracks, &sites, None).unwrap().recording;
        let path = dir.path().join(format!("{set}.mcap"));
        ultrapose::record::write_recording(&path, &rec).unwrap();

        let mut h = harness(AppOptions {
            recording: Some(path.clone()),
            ..options()
        });
        wait_for_files(&mut h);
        assert!(
            h.state().state.error.is_none(),
            "{:?}",
            h.state().state.error
        );
        assert_eq!(h.state().state.frames(), rec.frames.len());
        // both fixtures hold the pelvis and the left shank
        h.get_by_label_contains("No sensor at lw, rw, rk, head and no UWB");
        wait_for_run(&mut h);
        h.get_by_label("play").click();
        for _ in 0..10 {
            h.step();
            std::thread::sleep(Duration::from_millis(10));
        }
        assert!(h.state().state.timeline.frame > 0, "{set} plays");
        let run = h.state().state.current.as_ref().unwrap();
        assert!(
            run.motion
                .local_rot
                .iter()
                .all(|p| p.iter().all(|q| q.is_finite()))
        );
        assert!(run.motion.root.iter().all(|r| r.is_finite()));
    }
}

/// Navigation as in other players: G and a typed frame, a loop set with `[` and `]`.
#[test]
fn go_to_frame_and_loop_a_range() {
    let mut h = harness(options());
    wait_for_files(&mut h);
    h.key_press(egui::Key::G);
    h.run_steps(2);
    h.get_by_role(egui::accesskit::Role::TextInput)
        .type_text("123");
    h.run_steps(1);
    h.key_press(egui::Key::Enter);
    h.run_steps(2);
    assert_eq!(h.state().state.timeline.frame, 123);
    // loop 100..=110 and play across its end
    h.state_mut().state.timeline.seek(100, 10_000);
    h.run_steps(1);
    h.key_press(egui::Key::OpenBracket);
    h.run_steps(1);
    h.state_mut().state.timeline.seek(110, 10_000);
    h.run_steps(1);
    h.key_press(egui::Key::CloseBracket);
    h.run_steps(1);
    assert_eq!(h.state().state.timeline.loop_range, Some((100, 110)));
    h.get_by_label("loop 100–110");
    h.get_by_label("play").click();
    let mut seen = std::collections::BTreeSet::new();
    for _ in 0..40 {
        h.step();
        std::thread::sleep(Duration::from_millis(10));
        seen.insert(h.state().state.timeline.frame);
    }
    assert!(seen.iter().all(|f| (100..=110).contains(f)), "{seen:?}");
    assert!(
        seen.len() > 3 && seen.contains(&100),
        "it wrapped: {seen:?}"
    );
}

/// A UWB pair picked from the list: its measured distance, the prediction's and the ground
/// truth's at the cursor are the recording's own, and the prediction's sites' (checked here
/// from the run's motion through the library's FK).
#[test]
fn a_chosen_pair_shows_its_three_distances() {
    use ultrapose::body::sensors::{SensorSites, site_distances};
    let mut h = harness(options());
    wait_for_files(&mut h);
    h.get_by_role_and_label(egui::accesskit::Role::ComboBox, "UWB pair")
        .click();
    h.run_steps(2);
    h.get_by_label("lw–head").click();
    h.run_steps(1);
    let k = ultrapose::body::sensors::pair_index(0, 4);
    assert_eq!(h.state().state.pair, Some(k));
    h.state_mut().state.timeline.seek(240, 10_000);
    h.run_steps(2);
    let s = &h.state().state;
    let l = s.loaded.as_ref().unwrap();
    let skel = ultrapose::body::Skeleton::smpl_male();
    let sites = SensorSites::from_offsets(skel);
    let d = |p: &ultrapose::body::Pose| site_distances(&sites.positions(p))[k];
    let measured = l.frames[240].dist[k];
    let truth = d(&l.gt_pose(240).unwrap());
    let predicted = d(&s.current.as_ref().unwrap().pose(240));
    assert!(l.frames[240].uwb_valid[k]);
    assert!(
        (predicted - truth).abs() > 1e-4,
        "the three are different numbers"
    );
    h.get_by_label(&format!(
        "lw–head at frame 240: measured {measured:.3} m, prediction {predicted:.3} m, ground truth {truth:.3} m"
    ));
}

/// Two runs of one recording (the demo's shipped λ 20 prediction, then a λ 0 run): A, B and both, with
/// each run's curves in the plot strip.
#[test]
fn two_runs_are_shown_toggled_and_plotted() {
    use ultrapose::app::state::RunsShown;
    let mut h = harness(options());
    wait_for_files(&mut h);
    h.state_mut().state.timeline.seek(240, 10_000);
    h.state_mut().state.model.settings.lambda = 0.0;
    h.get_by_label("re-run").click();
    wait_for_run(&mut h);
    let lambda =
        |h: &Harness<'_, UltraposeApp>| h.state().state.shown_runs().0.map(|r| r.settings.lambda);
    assert_eq!(lambda(&h), Some(0.0), "A is the new run");
    let a_triangles = h.state().drawn_triangles;
    assert!(
        h.query_by_label("JPE A (cm)").is_none(),
        "one run: its curves unnamed"
    );
    h.key_press(egui::Key::B);
    h.run_steps(2);
    assert_eq!(h.state().state.view.runs, RunsShown::B);
    assert_eq!(lambda(&h), Some(20.0), "B is the shipped run");
    h.key_press(egui::Key::A);
    h.run_steps(2);
    assert_eq!(lambda(&h), Some(0.0));
    h.get_by_label("A and B").click();
    h.run_steps(2);
    assert!(
        h.state().drawn_triangles > a_triangles,
        "B's body drawn too"
    );
    h.get_by_label("JPE A (cm)");
    h.get_by_label("JPE B (cm)");
}

/// The per-joint heatmap: a click on it seeks to the frame under the pointer.
#[test]
fn the_joint_heatmap_seeks_on_click() {
    let mut h = harness(options());
    wait_for_files(&mut h);
    h.get_by_label("joints").click();
    h.run_steps(2);
    let n = h.state().state.frames();
    h.get_by_label("per-joint error").click();
    h.run_steps(2);
    let f = h.state().state.timeline.frame as f32;
    // the node's centre: the middle frame, within one column of the texture
    assert!(
        (f - n as f32 / 2.0).abs() < n as f32 / 100.0 + 2.0,
        "{f} of {n}"
    );
    let errs = h.state().state.current.as_ref().unwrap().joint_errors(
        h.state()
            .state
            .loaded
            .as_ref()
            .unwrap()
            .ground_truth
            .as_ref()
            .unwrap(),
    );
    assert_eq!(errs.len(), n);
    assert!(
        errs.iter().all(|e| e.is_some_and(|e| e[0] < 1e-3)),
        "the root is aligned"
    );
}

/// A folder of posed recordings as a table with the metrics `ultrapose metrics` prints for each;
/// sorted by a column; a click on a name opens the recording.
#[test]
fn the_folder_table_lists_recordings_with_their_metrics() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::copy("recordings/demo.mcap", d.join("demo.mcap")).unwrap();
    let second = d.join("second.mcap");
    common::ultrapose_in(
        None,
        &[
            "infer",
            "recordings/demo.mcap",
            "-o",
            second.to_str().unwrap(),
            "--lambda",
            "0",
        ],
    );
    let files = [d.join("demo.mcap"), second.clone()];
    let printed = common::ultrapose_in(
        None,
        &[
            "metrics",
            files[0].to_str().unwrap(),
            files[1].to_str().unwrap(),
        ],
    );
    // `metrics` prints: sequence frames SIP angle JPE …
    let jpe_of = |name: &str| -> String {
        let line = printed.lines().find(|l| l.starts_with(name)).unwrap();
        line.split_whitespace().nth(4).unwrap().to_string()
    };
    let mut h = harness(options());
    wait_for_files(&mut h);
    h.state_mut().open_folder(d);
    wait_for_files(&mut h);
    let rows: Vec<(String, String)> = h
        .state()
        .folder
        .rows
        .iter()
        .map(|r| {
            (
                r.name.clone(),
                format!("{:.2}", r.metrics.as_ref().unwrap().jpe_cm),
            )
        })
        .collect();
    assert_eq!(rows.len(), 2);
    for (name, jpe) in &rows {
        assert_eq!(
            *jpe,
            jpe_of(name),
            "{name}: the table's JPE is what `metrics` prints"
        );
        h.get_by_label(name);
    }
    // sorted by JPE, ascending, then descending
    h.get_by_label("JPE cm").click();
    h.run_steps(1);
    let jpes = |h: &Harness<'_, UltraposeApp>| -> Vec<f64> {
        h.state()
            .folder
            .rows
            .iter()
            .map(|r| r.metrics.as_ref().unwrap().jpe_cm)
            .collect()
    };
    assert!(jpes(&h)[0] <= jpes(&h)[1]);
    h.get_by_label("JPE cm").click();
    h.run_steps(1);
    assert!(jpes(&h)[0] >= jpes(&h)[1]);
    h.get_by_label("second.mcap").click();
    wait_for_files(&mut h);
    let s = &h.state().state;
    let path = &s.loaded.as_ref().unwrap().path;
    assert!(path.ends_with("second.mcap"), "{path:?} {:?}", s.error);
}

/// The app's "Export video…" writes what `ultrapose render` writes.
#[test]
fn the_app_exports_its_viewport_as_video() {
    let mut h = harness(options());
    wait_for_files(&mut h);
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("viewport.mp4");
    h.state_mut().export_video(&out);
    wait_for_files(&mut h);
    assert!(
        h.state().state.error.is_none(),
        "{:?}",
        h.state().state.error
    );
    let bytes = std::fs::read(&out).unwrap();
    // an MP4: its first box is `ftyp`, and the H.264 track's configuration box is there
    assert_eq!(&bytes[4..8], b"ftyp");
    assert!(bytes.windows(4).any(|w| w == b"avcC"));
}

/// Camera bookmarks (Ctrl+1 keeps the view, 1 returns to it) and the top-down trajectory of the
/// truth and the prediction.
#[test]
fn camera_bookmarks_and_the_trajectory_view() {
    let mut h = harness(options());
    wait_for_files(&mut h);
    h.state_mut().state.view.follow_root = false;
    h.state_mut().camera.yaw = 1.25;
    h.run_steps(1);
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::Num1);
    h.run_steps(1);
    let kept = h.state().camera;
    h.state_mut().camera.yaw = -0.5;
    h.state_mut().camera.distance = 9.0;
    h.run_steps(1);
    h.key_press(egui::Key::Num1);
    h.run_steps(1);
    assert_eq!(h.state().camera, kept);
    h.get_by_label("top-down trajectory").click();
    h.state_mut().state.timeline.seek(240, 10_000);
    h.run_steps(2);
    h.get_by_label("ground truth (m)");
    h.get_by_label("prediction (m)");
}

#[test]
fn a_slimevr_session_in_the_app_lists_its_trackers_with_their_sites() {
    use ultrapose::live::slimevr::replay::SlimeReplayer;
    let (demo, _) =
        ultrapose::record::read_recording(std::path::Path::new("recordings/demo.mcap")).unwrap();
    let listen = free_address();
    let mut h = harness(AppOptions {
        live: Some(listen),
        live_slimevr: true,
        ..options()
    });
    h.run_steps(2);
    std::thread::scope(|s| {
        let sender = s.spawn(|| {
            let mut r = SlimeReplayer::connect(listen, 1.0, None).unwrap();
            for f in &demo.frames[..240] {
                r.push(f).unwrap();
            }
        });
        step_until(&mut h, "six trackers posed", |a| {
            let v = a.live_view().unwrap();
            v.trackers.len() == 6 && v.pose.is_some()
        });
        // each on the site its body position gave, listed by site, with its battery
        let trackers = h.state().live_view().unwrap().trackers.clone();
        for (k, t) in trackers.iter().enumerate() {
            assert_eq!(t.site, Some(k), "{t:?}");
            assert_eq!(t.battery_percent, Some(80));
        }
        h.run_steps(2);
        h.get_by_label("02:55:50:00:00:02/0");
        sender.join().unwrap();
    });
}

/// The Hips' rotation (x, y, z, w) in each VMC bundle received within `wait`.
fn vmc_hips(rx: &std::net::UdpSocket, wait: Duration) -> Vec<[f32; 4]> {
    rx.set_read_timeout(Some(wait)).unwrap();
    let mut got = Vec::new();
    let mut buf = [0u8; 65536];
    while let Ok(n) = rx.recv(&mut buf) {
        let (_, packet) = rosc::decoder::decode_udp(&buf[..n]).unwrap();
        let rosc::OscPacket::Bundle(bundle) = packet else {
            panic!("a VMC frame is one bundle");
        };
        let hips = bundle.content.iter().find_map(|p| match p {
            rosc::OscPacket::Message(m)
                if m.addr == "/VMC/Ext/Bone/Pos"
                    && m.args.first() == Some(&rosc::OscType::String("Hips".into())) =>
            {
                Some(std::array::from_fn(|i| {
                    m.args[4 + i].clone().float().unwrap()
                }))
            }
            _ => None,
        });
        got.push(hips.expect("the bundle has the hips"));
    }
    got
}

/// "Stream to VMC…": the frames the timeline shows reach a VMC receiver as they come up, once
/// each, as the prediction's pose of that frame; stopping stops them.
#[test]
fn the_poses_shown_stream_to_vmc() {
    let rx = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut h = harness(AppOptions {
        vmc: Some(rx.local_addr().unwrap()),
        ..options()
    });
    wait_for_files(&mut h);
    let _ = vmc_hips(&rx, Duration::from_millis(300));
    let before = h.state().vmc.sent().unwrap();
    for f in [10, 11, 11, 12] {
        h.state_mut().state.timeline.seek(f, 10_000);
        h.run_steps(2);
    }
    let got = vmc_hips(&rx, Duration::from_millis(500));
    assert_eq!(got.len(), 3, "frames 10, 11 and 12 once each");
    let run = h.state().state.current.as_ref().unwrap();
    for (q, f) in got.iter().zip([10, 11, 12]) {
        let want = ultrapose::live::vmc::unity_rotation(run.motion.local_rot[f][0].normalize());
        let got = glam::Quat::from_array(*q);
        assert!(got.angle_between(want) < 1e-4, "frame {f}");
    }
    assert_eq!(h.state().vmc.sent(), Some(before + 3));
    h.get_by_label_contains("Stop VMC").click();
    h.run_steps(2);
    h.state_mut().state.timeline.seek(20, 10_000);
    h.run_steps(2);
    assert!(vmc_hips(&rx, Duration::from_millis(300)).is_empty());
    h.get_by_label("Stream to VMC…");
}
