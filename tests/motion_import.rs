//! Real mocap files of each of the five rigs import onto SMPL as plausible motion.

mod common;

use common::{corpus, fixture};
use glam::Vec3;
use std::path::Path;
use ultrapose::body::Skeleton;
use ultrapose::body::rotation::quat_to_axis_angle;
use ultrapose::body::skeleton::{ANKLE_HEIGHT, joint};
use ultrapose::motion_io::{ImportOptions, import};

struct WalkStats {
    advance: f32,
    facing_along_travel: f32,
    left_down: usize,
    right_down: usize,
    alternations: usize,
    knee_flexion_deg: f32,
    quality: f32,
}

fn walk_stats(file: &Path, fps: Option<f32>) -> WalkStats {
    let clip = import(file, &ImportOptions { fps, asf: None }).unwrap();
    let m = &clip.motion;
    let skel = Skeleton::smpl_male();
    let poses = m.poses(skel);
    let travel = (m.root[m.len() - 1] - m.root[0]) * Vec3::new(1.0, 0.0, 1.0);
    let mut facing = 0.0;
    for p in &poses {
        facing += (p.global_rot[0] * Vec3::Z).dot(travel.normalize());
    }
    // a foot is down when its ankle is within 5 cm of its standing height
    let down = |p: &ultrapose::body::Pose, j: usize| p.joints[j].y - ANKLE_HEIGHT < 0.05;
    let (mut l, mut r, mut alt, mut last) = (0, 0, 0, 0i8);
    for p in &poses {
        let (dl, dr) = (down(p, joint::L_ANKLE), down(p, joint::R_ANKLE));
        l += dl as usize;
        r += dr as usize;
        let only = if dl && !dr {
            1
        } else if dr && !dl {
            -1
        } else {
            0
        };
        if only != 0 && only != last {
            alt += 1;
            last = only;
        }
    }
    let flex: f32 = m
        .local_rot
        .iter()
        .map(|r| quat_to_axis_angle(r[joint::L_KNEE]).x.to_degrees())
        .sum::<f32>()
        / m.len() as f32;
    WalkStats {
        advance: travel.length(),
        facing_along_travel: facing / poses.len() as f32,
        left_down: l,
        right_down: r,
        alternations: alt,
        knee_flexion_deg: flex,
        quality: clip.quality.map_or(0.0, |q| q.mean_deg),
    }
}

fn check_walk(file: &Path, fps: Option<f32>, min_advance: f32) {
    let s = walk_stats(file, fps);
    eprintln!(
        "{}: advance {:.2} m, facing·travel {:.2}, feet down L {} R {}, {} alternations, mean knee flexion {:.1}°, retarget {:.1}°",
        file.display(),
        s.advance,
        s.facing_along_travel,
        s.left_down,
        s.right_down,
        s.alternations,
        s.knee_flexion_deg,
        s.quality
    );
    assert!(s.advance > min_advance, "root advances");
    assert!(s.facing_along_travel > 0.7, "body faces where it walks");
    assert!(
        s.left_down > 10 && s.right_down > 10,
        "both feet touch the floor"
    );
    assert!(s.alternations >= 3, "feet alternate");
    assert!(s.knee_flexion_deg > 5.0, "knees bend forward");
    assert!(s.quality < 20.0);
}

#[test]
fn cmu_asf_amc_walk() {
    check_walk(&fixture("cmu/asfamc/02/02_01.amc.gz"), None, 1.5);
}

/// The AMC files of a folder, sorted.
fn amc_files(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.to_string_lossy().ends_with(".amc.gz"))
        .collect();
    files.sort();
    files
}

#[test]
fn hdm05_asf_amc_jog() {
    let Some(dir) = corpus("hdm05/asfamc/jogLeftCircle4StepsRstart") else {
        return;
    };
    check_walk(&amc_files(&dir)[0], None, 1.0);
}

#[test]
fn hdm05_squats_bend_the_knees_about_their_hinge() {
    // a knee bends about its rest x axis (4-6° off it on average in the CMU and Bandai-Namco
    // clips); with the thighs' twist aligned over every frame of a squat (their outward roll
    // counted as zero twist) HDM05's squatting knees bent 10-57° off it, 34° on average; now
    // 4-14°
    let Some(dir) = corpus("hdm05/asfamc/squat1Reps") else {
        return;
    };
    let mut worst = 0.0f32;
    for file in &amc_files(&dir) {
        let m = import(file, &ImportOptions::default()).unwrap().motion;
        let off_axis: f32 = m
            .local_rot
            .iter()
            .flat_map(|r| [r[joint::L_KNEE], r[joint::R_KNEE]])
            .map(|q| (q * Vec3::X).angle_between(Vec3::X).to_degrees())
            .sum::<f32>()
            / (2 * m.len()) as f32;
        eprintln!(
            "{}: knees {off_axis:.1}° off their hinge axis",
            file.display()
        );
        worst = worst.max(off_axis);
    }
    assert!(worst < 15.0, "worst clip {worst:.1}°");
}

#[test]
fn hdm05_elbows_bend_about_the_smpl_elbow_axis() {
    // HDM05's elbows are exact hinges; positions leave the upper arm's twist open, and aligned to
    // zero twist on average it put each clip's elbow hinge elsewhere around the arm (0-103° off
    // SMPL's, 21° on average, in these clips); turned so the elbow bends about SMPL's axis, every
    // bent frame does
    let Some(root) = corpus("hdm05/asfamc") else {
        return;
    };
    let skel = Skeleton::smpl_male();
    let rest = skel.rest_joints();
    let mut axis_in_forearm = [Vec::new(), Vec::new()];
    for class in [
        "throwBasketball",
        "grabHighR",
        "rotateArmsBothBackward1Reps",
    ] {
        for file in amc_files(&root.join(class)).iter().step_by(4) {
            let m = import(file, &ImportOptions::default()).unwrap().motion;
            for (shoulder, elbow, wrist) in [
                (joint::L_SHOULDER, joint::L_ELBOW, joint::L_WRIST),
                (joint::R_SHOULDER, joint::R_ELBOW, joint::R_WRIST),
            ] {
                let bone = (rest[elbow] - rest[shoulder]).normalize();
                let forearm = (rest[wrist] - rest[elbow]).normalize();
                let hinge = bone.cross(Vec3::Z).normalize();
                let off: Vec<f32> = m
                    .local_rot
                    .iter()
                    .map(|r| bone.cross(r[elbow] * forearm))
                    .filter(|n| n.length() > 0.5)
                    .map(|n| n.angle_between(hinge).to_degrees())
                    .collect();
                if off.len() < 20 {
                    continue;
                }
                let mean = off.iter().sum::<f32>() / off.len() as f32;
                eprintln!(
                    "{}: elbow {elbow} bends {mean:.1}° off SMPL's axis",
                    file.display()
                );
                assert!(mean < 10.0, "{}: elbow {elbow} {mean:.1}°", file.display());
                // nor does the forearm turn against the upper arm: the hinge axis sits at one
                // place in the forearm's frame (aligned on its own, each clip's forearm sat
                // turned about itself by a constant of the clip: up to 84° from the mean here)
                let in_forearm: Vec3 = m.local_rot.iter().map(|r| r[elbow].inverse() * hinge).sum();
                axis_in_forearm[elbow - joint::L_ELBOW].push(in_forearm.normalize());
            }
        }
    }
    for (arm, axes) in axis_in_forearm.iter().enumerate() {
        let mean = axes.iter().sum::<Vec3>().normalize();
        let spread = axes
            .iter()
            .map(|a| a.angle_between(mean).to_degrees())
            .fold(0.0, f32::max);
        eprintln!("arm {arm}: the hinge axis in the forearm, {spread:.1}° from clip to clip");
        assert!(spread < 3.0, "arm {arm}: {spread:.1}°");
    }
}

#[test]
fn iclone_bvh_walk() {
    check_walk(&fixture("cmu/bvh_iclone/06/06_01.bvh.gz"), None, 1.0);
}

#[test]
fn bandai_bvh_walk() {
    if let Some(file) = corpus("bandai/dataset-1/dataset-1_walk_normal_001.bvh.gz") {
        check_walk(&file, None, 2.0);
    }
}

#[test]
fn salsa_bvh_dances_on_the_floor() {
    // a dance, not a walk: both feet on the floor often, the body upright
    let s = walk_stats(&fixture("cmu/bvh_salsa/60/60_01_scaled.bvh.gz"), Some(60.0));
    eprintln!(
        "salsa: feet down L {} R {}, retarget {:.1}°",
        s.left_down, s.right_down, s.quality
    );
    assert!(s.left_down > 100 && s.right_down > 100);
    assert!(s.quality < 20.0);
}

#[test]
fn every_clip_of_both_splits_imports_and_nearly_all_pass_the_retarget_threshold() {
    use ultrapose::motion_io::corpus::{MAX_RETARGET_ERROR_DEG, build};
    let Some(manifest) = corpus("manifest.csv") else {
        return;
    };
    for split in ["train", "validation"] {
        let bar = indicatif::ProgressBar::hidden();
        let corpus = build(&manifest, split, &bar).unwrap();
        let total = corpus.info.clips.len() + corpus.info.rejects.len();
        let worst = corpus
            .info
            .clips
            .iter()
            .map(|c| c.retarget_error_deg)
            .fold(0.0f32, f32::max);
        eprintln!(
            "{split}: {} of {total} clips accepted ({:.1} min), worst retarget error {worst:.1}° (threshold {MAX_RETARGET_ERROR_DEG}°)",
            corpus.info.clips.len(),
            corpus.minutes()
        );
        for r in &corpus.info.rejects {
            eprintln!("  rejected {}: {}", r.file, r.reason);
        }
        assert!(corpus.info.clips.len() as f32 >= 0.95 * total as f32);
        assert!(corpus.info.clips.iter().all(|c| c.frames >= 2));
    }
}
