//! The root's step from the foot on the ground. The network predicts the root's translation and,
//! beside it, which feet are in contact; a translation predicted frame by frame drifts, while a
//! foot in contact does not move and stands on the floor. So each emitted frame takes the
//! network's root step, and where a foot is surely in contact, the step that keeps that foot
//! where it was (x and z) with its sole on the floor (y): one floor, the height of the sole of
//! the first foot surely in contact. The offset this adds to the network's path passes a causal
//! smoother, so a contact that starts or ends does not show as a jerk. Both drivers run it on
//! the poses they emit, in order.

use crate::body::forward_kinematics;
use crate::body::skeleton::{CONTACT_JOINTS, NUM_JOINTS, Skeleton, sole_height};
use glam::{Quat, Vec3};

/// A foot's contact value (of the network's x̂₀, ground truth 0 or 1) above which it holds the
/// foot: a foot held only where the network is sure leaves the root least drift; a lower
/// threshold, or the value as a weight, holds feet that slide (docs/experiments.md, "The root from
/// the feet").
pub const CONTACT_THRESHOLD: f32 = 0.95;

/// Weight of each stage of the two-stage exponential smoother of the offset (lag 18 frames).
pub const OFFSET_SMOOTHING: f32 = 0.1;

/// The (ankle, toe) joints of the left and right foot: a pose's contact values 0–1 and 2–3.
const FEET: [(usize, usize); 2] = [
    (CONTACT_JOINTS[0], CONTACT_JOINTS[1]),
    (CONTACT_JOINTS[2], CONTACT_JOINTS[3]),
];

/// The frame before, as the stage left it.
#[derive(Clone, Copy, Debug)]
struct Before {
    /// The network's root.
    network: Vec3,
    /// The root with the foot's steps, before the offset's smoothing.
    held: Vec3,
    /// Each foot (mean of ankle and toe) of the held pose.
    feet: [Vec3; 2],
}

#[derive(Clone, Debug, Default)]
pub struct ContactRoot {
    before: Option<Before>,
    /// The smoother's two stages of the offset from the network's root.
    stages: [Vec3; 2],
    /// The floor's height: the sole of the first foot surely in contact.
    floor: Option<f32>,
}

impl ContactRoot {
    /// The root for the pose of the frame after the last one (`local_rot`, its contact values,
    /// the network's `root`) on the path the feet in contact make.
    pub fn apply(
        &mut self,
        skel: &Skeleton,
        local_rot: &[Quat; NUM_JOINTS],
        contacts: [f32; 4],
        root: Vec3,
    ) -> Vec3 {
        let network = root;
        let guess = match self.before {
            Some(b) => b.held + (network - b.network),
            None => network,
        };
        let fk = forward_kinematics(skel, local_rot, guess);
        let feet = FEET.map(|(ankle, toe)| 0.5 * (fk.joints[ankle] + fk.joints[toe]));
        let soles = FEET.map(|(ankle, toe)| sole_height(fk.joints[ankle], fk.joints[toe]));
        let mut held = guess;
        let sure = |k: usize| contacts[2 * k].max(contacts[2 * k + 1]);
        let foot = (0..2)
            .filter(|&k| sure(k) > CONTACT_THRESHOLD)
            .max_by(|&i, &j| sure(i).total_cmp(&sure(j)));
        if let Some(k) = foot {
            if let Some(b) = self.before {
                let slip = feet[k] - b.feet[k];
                held -= Vec3::new(slip.x, 0.0, slip.z);
            }
            held.y += *self.floor.get_or_insert(soles[k]) - soles[k];
        }
        let shift = held - guess;
        self.before = Some(Before {
            network,
            held,
            feet: feet.map(|f| f + shift),
        });
        let w = OFFSET_SMOOTHING;
        let [a, b] = &mut self.stages;
        *a = w * (held - network) + (1.0 - w) * *a;
        *b = w * *a + (1.0 - w) * *b;
        network + *b
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const STANDING: [Quat; NUM_JOINTS] = [Quat::IDENTITY; NUM_JOINTS];

    /// The network's roots of a standing pose it moves by `step` a frame.
    fn sliding(step: Vec3, frames: usize) -> impl Iterator<Item = Vec3> {
        (0..frames).map(move |t| Vec3::new(0.0, 0.9, 0.0) + step * t as f32)
    }

    #[test]
    fn a_foot_in_contact_holds_the_root_and_an_uncertain_one_leaves_it() {
        let skel = Skeleton::smpl_male();
        // the network slides a standing pose 1 cm a frame: the foot in contact holds it
        let mut stage = ContactRoot::default();
        let mut last = Vec3::ZERO;
        for root in sliding(Vec3::new(0.01, 0.0, 0.0), 300) {
            last = stage.apply(skel, &STANDING, [1.0, 1.0, 0.0, 0.0], root);
        }
        // 2.99 m of the network's slide; what remains is the smoother's lag, 18 frames of 1 cm
        let lag = 2.0 * (1.0 - OFFSET_SMOOTHING) / OFFSET_SMOOTHING;
        assert!(
            (last.x - 0.01 * lag).abs() < 1e-3,
            "held root moved {} m",
            last.x
        );
        assert!((last.y - 0.9).abs() < 1e-6, "the foot stays on its floor");
        // the network's root sinks 1 cm a frame: the foot in contact keeps it on the floor
        let mut stage = ContactRoot::default();
        for root in sliding(Vec3::new(0.0, -0.01, 0.0), 300) {
            last = stage.apply(skel, &STANDING, [1.0, 1.0, 0.0, 0.0], root);
        }
        assert!((last.y - (0.9 - 0.01 * lag)).abs() < 1e-3, "{}", last.y);
        // without a sure contact the network's path stands
        let mut stage = ContactRoot::default();
        for root in sliding(Vec3::new(0.01, 0.0, 0.0), 50) {
            let held = stage.apply(skel, &STANDING, [CONTACT_THRESHOLD, 0.5, 0.0, 0.0], root);
            assert!((held - root).length() < 1e-6);
        }
    }
}
