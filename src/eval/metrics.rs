//! Metric definitions (reference notes §8).
//!
//! Both motions get identity local rotations on the ignored joints (root included, so every
//! "global" quantity is relative to the root) and their translations shifted to start at 0.
//! * JPE: joint position error after aligning the root positions, cm, all 24 joints.
//! * GAE ("angle error"): angle of `G_pᵀ G_t` of the global joint rotations, degrees, 24 joints.
//! * SIP: GAE over the hips and shoulders (1, 2, 16, 17).
//! * Jitter: mean third difference of the predicted global joint positions × fps³, in km/s³
//!   (the unit of the paper's tables).
//! * TE@w: cumulative translation error over pairs of frames `w` metres of travel apart, scaled
//!   to w (metres).
//! * UWB violation (ours): |d̂ − d| between the predicted sensor sites' distances and the
//!   measured ones, over valid pairs, cm.

use crate::body::fk::{Pose, forward_kinematics};
use crate::body::motion::Motion;
use crate::body::rotation::angle_between;
use crate::body::sensors::SensorSites;
use crate::body::skeleton::{NUM_JOINTS, Skeleton};
pub use crate::record::recording::FrameMetrics;
use crate::signals::SensorFrame;
use glam::{Quat, Vec3};
use serde::{Deserialize, Serialize};

pub const IGNORED_JOINTS: [usize; 9] = [0, 7, 8, 10, 11, 20, 21, 22, 23];
pub const SIP_JOINTS: [usize; 4] = [1, 2, 16, 17];

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SequenceMetrics {
    pub name: String,
    pub frames: usize,
    /// degrees
    pub sip_deg: f64,
    /// degrees
    pub angle_deg: f64,
    /// cm
    pub jpe_cm: f64,
    /// km/s³
    pub jitter: f64,
    /// km/s³
    pub jitter_gt: f64,
    /// metres; `None` where the ground truth travels less than 2 m / 5 m
    pub te_2m: Option<f64>,
    pub te_5m: Option<f64>,
    /// cm; `None` without valid UWB pairs
    pub uwb_violation_mean_cm: Option<f64>,
    pub uwb_violation_max_cm: Option<f64>,
    /// Per joint (SMPL order): position error after root alignment, cm, and global angle error,
    /// degrees (the ignored joints follow their parents).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub joint_cm: Vec<f64>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub joint_deg: Vec<f64>,
    /// JPE over each minute of the sequence (the last as far as it goes), cm, for sequences
    /// longer than a minute: how the error grows in a long session (heading drift).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub jpe_by_minute_cm: Vec<f64>,
}

/// A pose as the protocol scores it: the ignored joints set to identity.
fn protocol_pose(local: &[Quat; NUM_JOINTS], root: Vec3, skel: &Skeleton) -> Pose {
    let mut r = *local;
    for j in IGNORED_JOINTS {
        r[j] = Quat::IDENTITY;
    }
    forward_kinematics(skel, &r, root)
}

fn protocol_poses(m: &Motion, skel: &Skeleton) -> Vec<Pose> {
    let t0 = m.root.first().copied().unwrap_or(Vec3::ZERO);
    m.local_rot
        .iter()
        .zip(&m.root)
        .map(|(r, &p)| protocol_pose(r, p - t0, skel))
        .collect()
}

/// Each joint's position error after aligning the roots (m) and global angle error (degrees).
fn joint_errors(p: &Pose, t: &Pose) -> [(f64, f64); NUM_JOINTS] {
    let align = t.joints[0] - p.joints[0];
    std::array::from_fn(|j| {
        (
            (p.joints[j] + align - t.joints[j]).length() as f64,
            angle_between(p.global_rot[j], t.global_rot[j]).to_degrees() as f64,
        )
    })
}

/// Each joint's position error (cm) in one frame, by the protocol (the ignored joints' local
/// rotations set to identity, the roots aligned): what the per-joint table averages.
pub fn frame_joint_errors_cm(
    pred: (&[Quat; NUM_JOINTS], Vec3),
    gt: (&[Quat; NUM_JOINTS], Vec3),
    skel: &Skeleton,
) -> [f32; NUM_JOINTS] {
    let e = joint_errors(
        &protocol_pose(pred.0, pred.1, skel),
        &protocol_pose(gt.0, gt.1, skel),
    );
    e.map(|(m, _)| (m * 100.0) as f32)
}

/// One frame's mean position error (m), mean angle error and SIP (degrees).
fn frame_errors(p: &Pose, t: &Pose) -> (f64, f64, f64) {
    let e = joint_errors(p, t);
    let (je, gae) = e.iter().fold((0.0, 0.0), |(a, b), e| (a + e.0, b + e.1));
    let sip: f64 = SIP_JOINTS.iter().map(|&j| e[j].1).sum();
    (
        je / NUM_JOINTS as f64,
        gae / NUM_JOINTS as f64,
        sip / SIP_JOINTS.len() as f64,
    )
}

/// Mean third-difference magnitude × fps³ over frames and joints (m/s³).
pub fn jerk(poses: &[Pose], fps: f32) -> f64 {
    jerk_over(poses, fps, None)
}

/// As [`jerk`], over the runs of four frames all `scored` (every run where it is `None`).
fn jerk_over(poses: &[Pose], fps: f32, scored: Option<&[bool]>) -> f64 {
    if poses.len() < 4 {
        return 0.0;
    }
    let (mut sum, mut runs) = (0.0f64, 0usize);
    for n in 0..poses.len() - 3 {
        if scored.is_some_and(|s| !s[n..n + 4].iter().all(|k| *k)) {
            continue;
        }
        runs += 1;
        for j in 0..NUM_JOINTS {
            let d = poses[n + 3].joints[j] - 3.0 * poses[n + 2].joints[j]
                + 3.0 * poses[n + 1].joints[j]
                - poses[n].joints[j];
            sum += d.length() as f64;
        }
    }
    if runs == 0 {
        return 0.0;
    }
    sum / (runs * NUM_JOINTS) as f64 * (fps as f64).powi(3)
}

/// Cumulative translation error at travelled distance `w` (metres), on unshifted translations.
pub fn translation_error(gt: &[Vec3], pred: &[Vec3], w: f64) -> Option<f64> {
    let (sum, pairs) = translation_error_sum(gt, pred, w)?;
    Some(sum / pairs as f64)
}

/// As [`translation_error`], within each run of `scored` frames: the pairs never span a frame
/// that is not scored.
fn translation_error_over(gt: &[Vec3], pred: &[Vec3], w: f64, scored: &[bool]) -> Option<f64> {
    let (mut sum, mut pairs, mut start) = (0.0, 0, 0);
    for end in 0..=scored.len() {
        if end < scored.len() && scored[end] {
            continue;
        }
        if let Some((s, p)) = translation_error_sum(&gt[start..end], &pred[start..end], w) {
            (sum, pairs) = (sum + s, pairs + p);
        }
        start = end + 1;
    }
    (pairs > 0).then(|| sum / pairs as f64)
}

/// The sum of the scaled errors over the pairs of frames `w` metres of travel apart, and how
/// many pairs there are.
fn translation_error_sum(gt: &[Vec3], pred: &[Vec3], w: f64) -> Option<(f64, usize)> {
    let n = gt.len().min(pred.len());
    if n < 2 {
        return None;
    }
    let mut dist = vec![0.0f64; n];
    for i in 1..n {
        dist[i] = dist[i - 1] + (gt[i] - gt[i - 1]).length() as f64;
    }
    let mut pairs: Vec<(usize, usize)> = Vec::new();
    let (mut s, mut e) = (0usize, 1usize);
    while e < n {
        if dist[e] - dist[s] < w {
            e += 1;
        } else {
            if pairs.last().is_none_or(|&(_, pe)| pe != e) {
                pairs.push((s, e));
            }
            s += 1;
        }
    }
    if pairs.is_empty() {
        return None;
    }
    let sum: f64 = pairs
        .iter()
        .map(|&(s, e)| {
            let err = ((gt[e] - gt[s]) - (pred[e] - pred[s])).length() as f64;
            err / (dist[e] - dist[s]) * w
        })
        .sum();
    Some((sum, pairs.len()))
}

/// |d̂ − d| (cm) of a pose's sensor distances for each valid pair of a frame.
fn pair_violations(pose: &Pose, sites: &SensorSites, frame: &SensorFrame) -> Vec<f32> {
    let viol = frame.uwb_violations(&sites.positions(pose));
    viol.into_iter().flatten().map(|v| 100.0 * v).collect()
}

fn violations(
    pred: &Motion,
    skel: &Skeleton,
    sites: &SensorSites,
    frames: &[SensorFrame],
) -> Vec<Vec<f32>> {
    (0..pred.len().min(frames.len()))
        .map(|f| pair_violations(&pred.pose(skel, f), sites, &frames[f]))
        .collect()
}

/// A recording's ground truth and stored prediction, or what it lacks to be scored.
pub fn posed(
    rec: &crate::record::Recording,
) -> Result<(&Motion, &crate::record::Prediction), &'static str> {
    let gt = rec
        .ground_truth
        .as_ref()
        .ok_or("no ground truth to score against")?;
    let pred = rec
        .prediction
        .as_ref()
        .ok_or("no prediction (run `ultrapose infer` first)")?;
    Ok((gt, pred))
}

/// A posed recording's stored prediction scored against its ground truth, as `ultrapose
/// metrics` scores it (the app's folder table): over the frames its gap marks leave, since a
/// frame lost or without IMU data holds only the pose before it.
pub fn score_recording(
    rec: &crate::record::Recording,
    name: &str,
) -> Result<SequenceMetrics, &'static str> {
    let (gt, pred) = posed(rec)?;
    let skel = Skeleton::smpl_male();
    let sites = SensorSites::from_offsets(skel);
    let scored = scored_frames(rec.frames.len(), &rec.gaps);
    Ok(evaluate_frames(
        name,
        (&pred.motion, gt),
        Some(&rec.frames),
        scored.as_deref(),
        (skel, &sites),
    ))
}

/// Which of `n` frames are scored: all but those the gap marks cover (`None`: all of them).
pub fn scored_frames(n: usize, gaps: &[crate::record::recording::GapMark]) -> Option<Vec<bool>> {
    if gaps.is_empty() {
        return None;
    }
    let mut scored = vec![true; n];
    for g in gaps {
        let start = (g.frame as usize).min(n);
        let end = start.saturating_add(g.frames as usize).min(n);
        scored[start..end].fill(false);
    }
    Some(scored)
}

/// All metrics of one sequence. `frames` (the measured sensor data) enables the UWB violation.
pub fn evaluate_sequence(
    name: &str,
    pred: &Motion,
    gt: &Motion,
    frames: Option<&[SensorFrame]>,
    skel: &Skeleton,
    sites: &SensorSites,
) -> SequenceMetrics {
    evaluate_frames(name, (pred, gt), frames, None, (skel, sites))
}

/// As [`evaluate_sequence`], over the `scored` frames only (all where it is `None`): a
/// difference or a travelled distance never spans a frame left out.
pub fn evaluate_frames(
    name: &str,
    (pred, gt): (&Motion, &Motion),
    frames: Option<&[SensorFrame]>,
    scored: Option<&[bool]>,
    (skel, sites): (&Skeleton, &SensorSites),
) -> SequenceMetrics {
    let n = pred.len().min(gt.len());
    let (pred, gt) = (pred.slice(0..n), gt.slice(0..n));
    let scored = scored.map(|s| {
        let mut s = s[..n.min(s.len())].to_vec();
        s.resize(n, true);
        s
    });
    let keep = |f: usize| scored.as_ref().is_none_or(|s| s[f]);
    let pp = protocol_poses(&pred, skel);
    let pt = protocol_poses(&gt, skel);
    let mut joint = [(0.0, 0.0); NUM_JOINTS];
    let minute = ((60.0 * pred.fps) as usize).max(1);
    // per minute: the sum of the frames' mean position errors, and how many frames
    let mut minutes = vec![(0.0, 0usize); n.div_ceil(minute)];
    for (f, (p, t)) in pp.iter().zip(&pt).enumerate().filter(|(f, _)| keep(*f)) {
        let errors = joint_errors(p, t);
        for (sum, e) in joint.iter_mut().zip(errors) {
            sum.0 += e.0;
            sum.1 += e.1;
        }
        let m = &mut minutes[f / minute];
        m.0 += errors.iter().map(|e| e.0).sum::<f64>() / NUM_JOINTS as f64;
        m.1 += 1;
    }
    let jpe_by_minute_cm = if n > minute {
        minutes
            .iter()
            .map(|&(sum, k)| 100.0 * sum / k.max(1) as f64)
            .collect()
    } else {
        Vec::new()
    };
    let kept = (0..n).filter(|&f| keep(f)).count();
    let nf = kept.max(1) as f64;
    let joint_cm: Vec<f64> = joint.iter().map(|e| 100.0 * e.0 / nf).collect();
    let joint_deg: Vec<f64> = joint.iter().map(|e| e.1 / nf).collect();
    let mean = |v: &[f64], of: &mut dyn Iterator<Item = usize>| {
        let (sum, k) = of.fold((0.0, 0), |(s, k), j| (s + v[j], k + 1));
        sum / k as f64
    };
    let v = frames.map(|f| violations(&pred, skel, sites, f));
    let all: Vec<f32> = v
        .iter()
        .flat_map(|v| v.iter().enumerate())
        .filter(|(f, _)| keep(*f))
        .flat_map(|(_, d)| d)
        .copied()
        .collect();
    let te = |w| match &scored {
        None => translation_error(&gt.root, &pred.root, w),
        Some(s) => translation_error_over(&gt.root, &pred.root, w, s),
    };
    SequenceMetrics {
        name: name.to_owned(),
        frames: kept,
        sip_deg: mean(&joint_deg, &mut SIP_JOINTS.into_iter()),
        angle_deg: mean(&joint_deg, &mut (0..NUM_JOINTS)),
        jpe_cm: mean(&joint_cm, &mut (0..NUM_JOINTS)),
        jitter: jerk_over(&pp, pred.fps, scored.as_deref()) / 1000.0,
        jitter_gt: jerk_over(&pt, gt.fps, scored.as_deref()) / 1000.0,
        te_2m: te(2.0),
        te_5m: te(5.0),
        uwb_violation_mean_cm: (!all.is_empty())
            .then(|| all.iter().map(|&x| x as f64).sum::<f64>() / all.len() as f64),
        uwb_violation_max_cm: all.iter().copied().reduce(f32::max).map(|x| x as f64),
        joint_cm,
        joint_deg,
        jpe_by_minute_cm,
    }
}

/// Per-frame JPE, SIP and violation (for the app's plot strip). Without ground truth the error
/// columns are zero.
pub fn per_frame(
    pred: &Motion,
    gt: Option<&Motion>,
    frames: Option<&[SensorFrame]>,
    skel: &Skeleton,
    sites: &SensorSites,
) -> Vec<FrameMetrics> {
    (0..pred.len())
        .map(|f| {
            frame_score(
                (&pred.local_rot[f], pred.root[f]),
                gt.filter(|g| f < g.len())
                    .map(|g| (&g.local_rot[f], g.root[f])),
                frames.and_then(|fr| fr.get(f)),
                skel,
                sites,
            )
        })
        .collect()
}

/// One frame's JPE, SIP and violation from its predicted pose (local rotations, root), the true
/// pose where known and the measured frame where known.
pub fn frame_score(
    pred: (&[Quat; NUM_JOINTS], Vec3),
    gt: Option<(&[Quat; NUM_JOINTS], Vec3)>,
    frame: Option<&SensorFrame>,
    skel: &Skeleton,
    sites: &SensorSites,
) -> FrameMetrics {
    // JPE is root-aligned and SIP uses global rotations: the translation origin does not matter
    let (je, _, sip) = gt.map_or((0.0, 0.0, 0.0), |(r, p)| {
        frame_errors(
            &protocol_pose(pred.0, pred.1, skel),
            &protocol_pose(r, p, skel),
        )
    });
    let viol = frame
        .map(|f| pair_violations(&forward_kinematics(skel, pred.0, pred.1), sites, f))
        .filter(|d| !d.is_empty())
        .map_or(0.0, |d| d.iter().sum::<f32>() / d.len() as f32);
    FrameMetrics {
        jpe_cm: (100.0 * je) as f32,
        sip_deg: sip as f32,
        uwb_violation_cm: viol,
    }
}

/// The mean frame scores over the frames whose every IMU sample was measured (none interpolated
/// or held by the receiver), and how many such frames there are; `None` where the recording does
/// not say how its samples were made.
pub fn measured_frames_score(
    pred: &Motion,
    gt: &Motion,
    frames: &[SensorFrame],
    origins: &[crate::signals::SampleOrigins],
    skel: &Skeleton,
    sites: &SensorSites,
) -> Option<(usize, FrameMetrics)> {
    use crate::signals::SampleOrigin::{Held, Interpolated};
    if origins.is_empty() {
        return None;
    }
    let n = pred
        .len()
        .min(gt.len())
        .min(frames.len())
        .min(origins.len());
    let kept: Vec<FrameMetrics> = (0..n)
        .filter(|&f| {
            !origins[f]
                .imu
                .iter()
                .any(|o| matches!(o, Interpolated | Held))
        })
        .map(|f| {
            frame_score(
                (&pred.local_rot[f], pred.root[f]),
                Some((&gt.local_rot[f], gt.root[f])),
                Some(&frames[f]),
                skel,
                sites,
            )
        })
        .collect();
    let k = kept.len().max(1) as f32;
    let mean = |v: fn(&FrameMetrics) -> f32| kept.iter().map(v).sum::<f32>() / k;
    Some((
        kept.len(),
        FrameMetrics {
            jpe_cm: mean(|m| m.jpe_cm),
            sip_deg: mean(|m| m.sip_deg),
            uwb_violation_cm: mean(|m| m.uwb_violation_cm),
        },
    ))
}

#[cfg(test)]
mod tests;
