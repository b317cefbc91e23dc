//! The twist of retargeted limbs, which positions cannot tell: the constant alignment of a source
//! joint's rotation, and each thigh's and upper arm's turn about its bone that makes its knee or
//! elbow bend about SMPL's hinge axis.

use crate::body::rotation::{mean_rotation, weighted_mean_rotation};
use crate::body::skeleton::{HINGES, NUM_JOINTS, hinge_axes};
use glam::{Quat, Vec3};

/// Frames whose bone is swung this far (rad) from its parent's rest direction count e⁻¹ as much
/// in the twist alignment as an unswung one: the swing-only frame is a bone's zero twist near its
/// rest direction and drifts from it far away (a squatting thigh's outward roll would otherwise
/// count as zero twist, and its knee then bends 34° off its hinge axis).
const ALIGNMENT_SWING: f32 = 0.7;

/// The constant alignment of a source joint from (source-to-swing-only rotation, swing angle)
/// per frame: their mean, weighed toward the frames near the rest direction; the plain mean
/// where fewer than one frame's worth of weight is near it (arms that never reach the rest
/// T-pose).
pub(super) fn twist_alignment(frames: impl Iterator<Item = (Quat, f32)>) -> Quat {
    let frames: Vec<(Quat, f32)> = frames
        .map(|(q, swing)| (q, (-(swing / ALIGNMENT_SWING).powi(2)).exp()))
        .collect();
    if frames.iter().map(|f| f.1).sum::<f32>() >= 1.0 {
        weighted_mean_rotation(frames)
    } else {
        mean_rotation(frames.into_iter().map(|f| f.0))
    }
}

/// The mean bend (sin of the angle) under which a clip's knee or elbow does not say where its
/// hinge is.
const MIN_HINGE_BEND: f32 = 0.1;

/// Turns each thigh and upper arm about its bone, by one angle for the whole clip, so that its
/// child bends about SMPL's hinge axis on average. Positions cannot tell a limb's twist; the
/// twist alignment makes it zero on average, which puts an elbow's hinge anywhere around the
/// upper arm (12-23° from clip to clip of one HDM05 actor, whose elbows are exact hinges, and
/// over 100° in some). The child's own rotation is kept, so the sensors measure the same.
pub(super) fn hinge_twists(global: &mut [[Quat; NUM_JOINTS]], rest: &[Vec3; NUM_JOINTS]) {
    for limb @ (j, c, _, _) in HINGES {
        let [bone, hinge, child_bone] = hinge_axes(rest, limb);
        // the bend plane's normal in the limb's frame, as long as the sine of the bend
        let normal: Vec3 = global
            .iter()
            .map(|g| bone.cross(g[j].inverse() * g[c] * child_bone))
            .sum();
        let normal = normal - bone * bone.dot(normal);
        if normal.length() < MIN_HINGE_BEND * global.len() as f32 {
            continue;
        }
        let angle = hinge.cross(normal).dot(bone).atan2(hinge.dot(normal));
        let twist = Quat::from_axis_angle(bone, angle);
        for g in global.iter_mut() {
            g[j] = (g[j] * twist).normalize();
        }
    }
}
