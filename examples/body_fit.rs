//! How well `layout::body_fit` turns the canonical MDS layouts into the root's frame, on the
//! validation corpus (every fourth clip): the fitted layout's mean distance from the sensors'
//! true root-frame positions, and how often the reflection tracker's resolved candidate is the
//! wrong reflection and the fit's cost picks the right one, and how far the thighs' and upper
//! arms' rotations it implies (`BodyFit::limbs`, what a model with `limb_fit_skip` starts from)
//! are from the true ones.
//!
//! `cargo run --release --example body_fit -- [CORPUS] [--uip]`
//! (default corpus: data/validation.corpus.safetensors)

use glam::{Quat, Vec3};
use std::path::PathBuf;
use ultrapose::body::sensors::{ROOT_SENSOR, SENSOR_OFFSETS, SensorSites};
use ultrapose::body::skeleton::{HINGES, Skeleton};
use ultrapose::layout::{Layout, LayoutTracker, body_fit::BodyFit, mirror_z};
use ultrapose::motion_io::corpus::Corpus;
use ultrapose::signals::noise::{NoiseKind, NoiseModel};
use ultrapose::signals::{normalize::root_relative, synthesize};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let uip = args.iter().any(|a| a == "--uip");
    let path = args
        .iter()
        .find(|a| !a.starts_with("--"))
        .map(PathBuf::from)
        .unwrap_or_else(|| "data/validation.corpus.safetensors".into());
    let corpus = Corpus::load(&path)?;
    let skel = Skeleton::smpl_male();
    let sites = SensorSites::from_offsets(skel);
    let mean_error = |l: &Layout, truth: &Layout| {
        l.iter()
            .zip(truth)
            .map(|(a, b)| a.distance(*b))
            .sum::<f32>()
            / l.len() as f32
    };
    let (mut tracked, mut fitted, mut costs) = (Vec::new(), Vec::new(), Vec::new());
    let (mut mirror_right, mut cost_right) = (0usize, 0usize);
    // what the fitted layout says of the unmeasured bones: the thighs (knee joint from the knee
    // sensor, hip fixed in the root's frame) and the upper arms (elbow from the wrist sensor,
    // here from the true shoulder)
    let (mut thigh_deg, mut upper_arm_deg) = (0.0f32, 0.0f32);
    // the whole rotations of the four limbs (`BodyFit::limbs`), in HINGES' order, where it has them
    let (mut limb_deg, mut limb_count) = ([0.0f32; 4], [0usize; 4]);
    for m in corpus.motions.iter().step_by(4) {
        let poses = m.poses(skel);
        let mut frames = synthesize(m, skel, &sites);
        if uip {
            let at: Vec<_> = poses.iter().map(|p| sites.positions(p)).collect();
            NoiseModel {
                kinds: vec![NoiseKind::Uip],
            }
            .apply(&mut frames, &poses, &at, 7);
        }
        let mut tracker = LayoutTracker::default();
        for (f, pose) in frames.iter().zip(&poses) {
            let Some(pair) = tracker.push(&f.dist, &f.uwb_valid, None).layouts else {
                continue;
            };
            let at = sites.positions(pose);
            // the frame the network's inputs are in: the pelvis sensor's measured orientation
            let to_root = f.ori[ROOT_SENSOR].inverse();
            let truth = at.map(|p| to_root * (p - at[ROOT_SENSOR]));
            let ori = root_relative(f).ori;
            // the two reflections: the tracker's resolved one and its mirror
            let fit = BodyFit::new(&ori, &f.imu_valid);
            let (a, cost_a) = fit.turn(&pair.resolved);
            let (b, cost_b) = fit.turn(&mirror_z(&pair.resolved));
            let (ea, eb) = (mean_error(&a, &truth), mean_error(&b, &truth));
            mirror_right += (eb < ea) as usize;
            cost_right += ((cost_a <= cost_b) == (ea <= eb)) as usize;
            tracked.push(ea);
            let best = if cost_a <= cost_b { (a, ea) } else { (b, eb) };
            costs.push(cost_a.min(cost_b));
            fitted.push(best.1);
            let joints = pose.joints.map(|j| to_root * (j - at[ROOT_SENSOR]));
            let joint_of = |s: usize| best.0[s] - ori[s] * SENSOR_OFFSETS[s];
            let angle = |u: Vec3, v: Vec3| u.angle_between(v).to_degrees();
            for (s, hip, knee) in [(2, 1, 4), (3, 2, 5)] {
                thigh_deg += angle(joint_of(s) - joints[hip], joints[knee] - joints[hip]) / 2.0;
            }
            for (k, limb) in fit.limbs(&best.0).into_iter().enumerate() {
                if let Some(m) = limb {
                    let j = HINGES[k].0;
                    let truth = pose.global_rot[0].inverse() * pose.global_rot[j];
                    limb_deg[k] += Quat::from_mat3(&m).angle_between(truth).to_degrees();
                    limb_count[k] += 1;
                }
            }
            for (s, shoulder, elbow) in [(0, 16, 18), (1, 17, 19)] {
                upper_arm_deg += angle(
                    joint_of(s) - joints[shoulder],
                    joints[elbow] - joints[shoulder],
                ) / 2.0;
            }
        }
    }
    let n = fitted.len().max(1) as f32;
    costs.sort_by(f32::total_cmp);
    let qc = |p: f32| costs[((costs.len() - 1) as f32 * p) as usize];
    println!(
        "fit cost m²: p10 {:.5} median {:.5} p90 {:.5}",
        qc(0.1),
        qc(0.5),
        qc(0.9)
    );
    let mean = |v: &[f32]| v.iter().sum::<f32>() / n;
    fitted.sort_by(f32::total_cmp);
    let q = |p: f32| fitted[((fitted.len() - 1) as f32 * p) as usize];
    println!(
        "{} frames{}: the lower-cost candidate fitted {:.3} m from the truth (median {:.3}, p90 {:.3}); the tracked one {:.3}",
        fitted.len(),
        if uip { " (uip)" } else { "" },
        mean(&fitted),
        q(0.5),
        q(0.9),
        mean(&tracked)
    );
    println!(
        "the tracked candidate is the wrong reflection in {:.1} % of frames; the fit's cost picks the right one in {:.1} %",
        100.0 * mirror_right as f32 / n,
        100.0 * cost_right as f32 / n
    );
    println!(
        "the bones it places: thighs {:.1}° off, upper arms {:.1}° (from the true shoulders)",
        thigh_deg / n,
        upper_arm_deg / n
    );
    let limb = |k: usize| limb_deg[k] / limb_count[k].max(1) as f32;
    println!(
        "the limbs' rotations it implies (knees and elbows hinged): thighs {:.1}° / {:.1}°, upper arms {:.1}° / {:.1}° from the truth (left / right; {:.1} % of frames have all four)",
        limb(0),
        limb(1),
        limb(2),
        limb(3),
        100.0 * limb_count.iter().min().copied().unwrap_or(0) as f32 / n
    );
    Ok(())
}
