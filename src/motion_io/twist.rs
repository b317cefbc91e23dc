//! The twist of retargeted limbs, which positions cannot tell: the constant alignment of a source
//! joint's rotation, each thigh's and upper arm's turn about its bone that makes its knee or
//! elbow bend about SMPL's hinge axis, and each shank's and forearm's turn about its own bone that
//! takes the knee's or elbow's twist to zero on average.

use crate::body::rotation::{mean_rotation, weighted_mean_rotation};
use crate::body::skeleton::{HINGES, HingeAxes, NUM_JOINTS};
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
/// child bends about SMPL's hinge axis on average; then turns the child (shank, forearm) about its
/// own bone, again by one angle, so that the joint does not twist on average. Positions cannot
/// tell a limb's twist; the twist alignment makes it zero on average, which puts an elbow's hinge
/// anywhere around the upper arm (12-23° from clip to clip of one HDM05 actor, whose elbows are
/// exact hinges, and over 100° in some) and leaves the forearm turned against it by a constant
/// of the clip (28-35° sd from clip to clip, 1-5° within one): the same forearm orientation came
/// with upper arms 30° apart. The hands' and feet's rotations are kept.
pub(super) fn hinge_twists(global: &mut [[Quat; NUM_JOINTS]], rest: &[Vec3; NUM_JOINTS]) {
    for limb @ (j, c, _, _) in HINGES {
        let hinge = HingeAxes::new(rest, limb);
        let (bone, child_bone) = (hinge.bone, hinge.child_bone);
        // the bend plane's normal in the limb's frame, as long as the sine of the bend
        let normal: Vec3 = global
            .iter()
            .map(|g| bone.cross(g[j].inverse() * g[c] * child_bone))
            .sum();
        let normal = normal - bone * bone.dot(normal);
        if normal.length() >= MIN_HINGE_BEND * global.len() as f32 {
            let angle = hinge
                .axis
                .cross(normal)
                .dot(bone)
                .atan2(hinge.axis.dot(normal));
            let twist = Quat::from_axis_angle(bone, angle);
            for g in global.iter_mut() {
                g[j] = (g[j] * twist).normalize();
            }
        }
        // a joint that only bends keeps the hinge axis at one place in the child's frame: the
        // circular mean of the angle about the child's bone from there (that place is normal
        // to the bone, so the axis's part along the bone counts in neither sum)
        let at = hinge.axis_in_child;
        let (sin, cos) = global
            .iter()
            .map(|g| g[c].inverse() * g[j] * hinge.axis)
            .fold((0.0, 0.0), |(s, c), v| {
                (s + child_bone.dot(at.cross(v)), c + at.dot(v))
            });
        let untwist = Quat::from_axis_angle(child_bone, sin.atan2(cos));
        for g in global.iter_mut() {
            g[c] = (g[c] * untwist).normalize();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::skeleton::Skeleton;

    #[test]
    fn a_forearm_turned_against_its_elbow_hinge_is_turned_back() {
        let rest = *Skeleton::smpl_male().rest_joints();
        let elbow @ (shoulder, forearm, _, _) = HINGES[2];
        let hinge = HingeAxes::new(&rest, elbow);
        // an elbow that only bends, its forearm turned 40° about itself all clip long
        let turn = Quat::from_axis_angle(hinge.child_bone, 0.7);
        let mut global: Vec<[Quat; NUM_JOINTS]> = (0..60)
            .map(|i| {
                let mut g = [Quat::IDENTITY; NUM_JOINTS];
                g[forearm] = hinge.bent(0.025 * i as f32) * turn;
                g
            })
            .collect();
        // where the hinge axis lies in the forearm's frame
        let axis_in_forearm =
            |g: &[Quat; NUM_JOINTS]| g[forearm].inverse() * g[shoulder] * hinge.axis;
        let before = axis_in_forearm(&global[0]);
        assert!((before.angle_between(hinge.axis_in_child).to_degrees() - 40.0).abs() < 0.5);
        hinge_twists(&mut global, &rest);
        for g in &global {
            let off = axis_in_forearm(g).angle_between(hinge.axis_in_child);
            assert!(off.to_degrees() < 0.1, "{:.2}°", off.to_degrees());
        }
    }
}
