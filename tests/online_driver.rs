//! The online driver over a long clip (the demo's motion looped, clean synthesized sensors): its
//! root moves frame to frame no more than the ground truth does, and its translation error grows
//! no faster than the offline driver's. A live session runs for minutes; short clips hide drift.

use std::path::Path;
use ultrapose::body::Motion;
use ultrapose::eval::predict;
use ultrapose::poser::drive::frame_driver::Driver;
use ultrapose::poser::drive::offline::Poser;
use ultrapose::poser::drive::online::OnlineSettings;
use ultrapose::poser::model::{DEFAULT_MODEL, LoadedModel};
use ultrapose::record::{Recording, read_recording};
use ultrapose::signals::NoiseModel;

/// 25 s at 60 Hz: long enough for windows one frame apart to have drifted apart many times over.
const FRAMES: usize = 1500;

/// Largest per-frame step of the root in x/z, m.
fn largest_step(m: &Motion) -> f32 {
    m.root
        .windows(2)
        .map(|w| (w[1] - w[0]).with_y(0.0).length())
        .fold(0.0, f32::max)
}

/// Mean x/z translation error over the last quarter of the clip, both roots taken relative to
/// their first frame, m.
fn late_translation_error(pred: &Motion, gt: &Motion) -> f32 {
    let n = pred.len().min(gt.len());
    let late = 3 * n / 4..n;
    late.clone()
        .map(|f| {
            ((pred.root[f] - pred.root[0]) - (gt.root[f] - gt.root[0]))
                .with_y(0.0)
                .length()
        })
        .sum::<f32>()
        / late.len() as f32
}

/// Poses the demo's motion looped to `frames` with both drivers: (largest root step of the
/// ground truth, of the online poses; late translation error online, offline).
fn drive(frames: usize) -> (f32, f32, f32, f32) {
    let (demo, _) = read_recording(Path::new("recordings/demo.mcap")).unwrap();
    let gt = demo.ground_truth.as_ref().unwrap().looped(frames);
    let rec = Recording::synthesized(&gt, &NoiseModel::clean(), 3, &[]);
    let poser = Poser::new(LoadedModel::load(Path::new(DEFAULT_MODEL)).unwrap());
    let offline_settings = poser.model.info.sampling.clone();
    let online_settings = OnlineSettings::for_model(&offline_settings).sample;
    let online = predict(
        &poser,
        &rec.frames,
        &online_settings,
        Driver::Online { lookahead: 0 },
    )
    .unwrap();
    let offline = predict(&poser, &rec.frames, &offline_settings, Driver::Offline).unwrap();
    let (step_gt, step_on) = (largest_step(&gt), largest_step(&online.motion));
    let (te_on, te_off) = (
        late_translation_error(&online.motion, &gt),
        late_translation_error(&offline.motion, &gt),
    );
    eprintln!(
        "{frames} frames: largest root step {step_on:.3} m online vs {step_gt:.3} m ground truth; late translation error online {te_on:.2} m, offline {te_off:.2} m"
    );
    (step_gt, step_on, te_on, te_off)
}

#[test]
fn online_root_translation_stays_coherent_on_a_long_clip() {
    let (step_gt, step_on, te_on, te_off) = drive(FRAMES);
    assert!(
        step_on <= step_gt + 0.05,
        "online root step {step_on:.3} m exceeds ground truth's {step_gt:.3} m + 5 cm"
    );
    // the online driver samples the offline driver's windows frame by frame, so its root
    // follows the same trajectory, within a tenth and 10 cm; the defect this guards against
    // (windows that each started their root afresh) drifted tens of metres in 20 s
    assert!(
        te_on <= 1.1 * te_off + 0.1,
        "online translation error {te_on:.2} m against offline {te_off:.2} m"
    );
}

/// Ten minutes, as a live session runs (about five minutes on two cores): the figures for the
/// notes, `cargo test --release --test online_driver -- --ignored --nocapture`.
#[test]
#[ignore]
fn online_root_translation_over_ten_minutes() {
    let (step_gt, step_on, te_on, te_off) = drive(600 * 60);
    assert!(step_on <= step_gt + 0.05);
    assert!(te_on.is_finite() && te_off.is_finite());
}

/// The demo's first frames and the shipped model.
fn demo_frames(n: usize) -> (Poser, Vec<ultrapose::signals::SensorFrame>) {
    let (demo, _) = read_recording(Path::new("recordings/demo.mcap")).unwrap();
    let poser = Poser::new(LoadedModel::load(Path::new(DEFAULT_MODEL)).unwrap());
    (poser, demo.frames[..n].to_vec())
}

#[test]
fn a_lookahead_delays_every_pose_by_its_frames_and_the_end_flushes_them() {
    use ultrapose::poser::drive::online::OnlinePoser;
    let (poser, frames) = demo_frames(40);
    let settings = OnlineSettings {
        lookahead: 5,
        ..OnlineSettings::for_model(&poser.model.info.sampling)
    };
    let mut online = OnlinePoser::new(&poser, settings).unwrap();
    let mut posed = Vec::new();
    for (i, f) in frames.iter().enumerate() {
        let p = online.push(f).unwrap();
        assert_eq!(p.is_some(), i >= 5, "frame {i}");
        posed.extend(p);
    }
    posed.extend(online.finish());
    let order: Vec<usize> = posed.iter().map(|p| p.frame).collect();
    assert_eq!(order, (0..40).collect::<Vec<_>>());
    assert!(posed.iter().all(|p| p.pose.root.is_finite()));
}

#[test]
fn new_sampling_settings_apply_from_the_next_frame_even_with_other_steps() {
    use ultrapose::poser::drive::online::OnlinePoser;
    let (poser, frames) = demo_frames(60);
    let policy = OnlineSettings::for_model(&poser.model.info.sampling);
    let mut online = OnlinePoser::new(&poser, policy.clone()).unwrap();
    let mut reference = OnlinePoser::new(&poser, policy.clone()).unwrap();
    for (i, f) in frames.iter().enumerate() {
        if i == 30 {
            // other steps need other per-step states: a new window starts here
            online.set_sample_settings(ultrapose::settings::SampleSettings {
                steps: 5,
                lambda: 0.0,
                ..policy.sample.clone()
            });
        }
        let (a, b) = (
            online.push(f).unwrap().unwrap(),
            reference.push(f).unwrap().unwrap(),
        );
        let moved = (a.pose.root - b.pose.root).length()
            + (a.pose.local_rot[18].dot(b.pose.local_rot[18]) - 1.0).abs();
        // (two drivers on the same frames agree to rounding)
        if i < 30 {
            assert!(
                moved < 1e-5,
                "frame {i} changed before the settings did: {moved}"
            );
        } else if i == 30 {
            // (ten times the rounding bound above)
            assert!(
                moved > 1e-4,
                "the new settings did not reach frame 30: {moved}"
            );
        }
    }
}
