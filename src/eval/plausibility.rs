//! What physics says of a posed motion, for recordings without ground truth (real sensor
//! files): the feet on one floor when in contact, no floating, no sinking, no sliding. The same
//! figures of a ground truth say what a real motion scores (a jump floats, a pivot slides a
//! little).
//!
//! A foot's sole height is `skeleton::sole_height`. The floor is not known: it is estimated as the median sole height of the
//! feet in contact (the lower sole where nothing is in contact at all).

use crate::body::skeleton::{CONTACT_JOINTS, Skeleton, sole_height};
use crate::body::{Motion, forward_kinematics};
use serde::{Deserialize, Serialize};

/// How far (m) from the floor a foot still stands on it.
pub const ON_FLOOR_M: f32 = 0.03;
/// A contact value above this is a foot in contact.
pub const IN_CONTACT: f32 = 0.5;

/// One motion's plausibility.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Plausibility {
    pub frames: usize,
    /// The estimated floor height, m.
    pub floor_m: f32,
    /// Of the frames with a foot in contact, the share whose contact foot is within 3 cm of the
    /// floor.
    pub contact_on_floor: f32,
    /// The share of frames whose lower sole is more than 3 cm above the floor.
    pub floating: f32,
    /// The lower sole's mean height above the floor, cm.
    pub lowest_sole_cm: f32,
    /// How deep the soles go below the floor, cm: the mean over frames and feet.
    pub penetration_cm: f32,
    /// How fast a foot in contact slides, cm/s: its mean horizontal speed.
    pub skate_cm_s: f32,
}

/// One recording's plausibility: its prediction's, and its ground truth's where it has one.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlausibilityRow {
    pub name: String,
    pub prediction: Plausibility,
    pub ground_truth: Option<Plausibility>,
}

/// The rows as a table, a line for each motion.
pub fn table(rows: &[PlausibilityRow]) -> String {
    use std::fmt::Write;
    let mut s = format!(
        "{:<44} {:>6} {:>8} {:>9} {:>9} {:>8} {:>11} {:>9}\n",
        "plausibility",
        "frames",
        "floor m",
        "on floor",
        "floating",
        "sole cm",
        "sinking cm",
        "skate cm/s"
    );
    let line = |s: &mut String, name: &str, p: &Plausibility| {
        let name: String = name.chars().take(44).collect();
        writeln!(
            s,
            "{:<44} {:>6} {:>8.3} {:>8.0}% {:>8.0}% {:>8.2} {:>11.2} {:>9.1}",
            name,
            p.frames,
            p.floor_m,
            100.0 * p.contact_on_floor,
            100.0 * p.floating,
            p.lowest_sole_cm,
            p.penetration_cm,
            p.skate_cm_s
        )
        .ok();
    };
    for r in rows {
        line(&mut s, &r.name, &r.prediction);
        if let Some(g) = &r.ground_truth {
            line(&mut s, "  its ground truth", g);
        }
    }
    writeln!(
        s,
        "(on floor: frames in contact with the contact foot within {:.0} cm of the floor; floating: the lower sole above that)",
        100.0 * ON_FLOOR_M
    )
    .ok();
    s
}

/// Each frame's sole heights (left, right) and horizontal foot positions.
fn feet(motion: &Motion, skel: &Skeleton) -> Vec<([f32; 2], [glam::Vec2; 2])> {
    (0..motion.len())
        .map(|f| {
            let j = forward_kinematics(skel, &motion.local_rot[f], motion.root[f]).joints;
            let side = |k: usize| {
                let (ankle, toe) = (j[CONTACT_JOINTS[2 * k]], j[CONTACT_JOINTS[2 * k + 1]]);
                let mid = 0.5 * (ankle + toe);
                (sole_height(ankle, toe), glam::Vec2::new(mid.x, mid.z))
            };
            let (l, r) = (side(0), side(1));
            ([l.0, r.0], [l.1, r.1])
        })
        .collect()
}

fn median(mut v: Vec<f32>) -> Option<f32> {
    v.sort_by(f32::total_cmp);
    (!v.is_empty()).then(|| v[v.len() / 2])
}

/// `motion`'s plausibility with per-frame contact values (ankle, toe of each foot, as the poser
/// predicts them and `poser::features::contact_labels` makes them).
pub fn plausibility(motion: &Motion, contacts: &[[f32; 4]], skel: &Skeleton) -> Plausibility {
    let feet = feet(motion, skel);
    let n = feet.len().min(contacts.len());
    let touching = |f: usize, k: usize| contacts[f][2 * k].max(contacts[f][2 * k + 1]) > IN_CONTACT;
    let contact_soles: Vec<f32> = (0..n)
        .flat_map(|f| (0..2).filter(move |&k| touching(f, k)).map(move |k| (f, k)))
        .map(|(f, k)| feet[f].0[k])
        .collect();
    let lowest: Vec<f32> = feet.iter().map(|(s, _)| s[0].min(s[1])).collect();
    let Some(floor) = median(contact_soles).or_else(|| median(lowest.clone())) else {
        return Plausibility::default();
    };
    let (mut with_contact, mut on_floor, mut slide, mut slides) = (0usize, 0usize, 0.0f32, 0usize);
    for f in 0..n {
        let down: Vec<usize> = (0..2).filter(|&k| touching(f, k)).collect();
        if !down.is_empty() {
            with_contact += 1;
            on_floor +=
                down.iter()
                    .any(|&k| (feet[f].0[k] - floor).abs() <= ON_FLOOR_M) as usize;
        }
        if f > 0 {
            for &k in down.iter().filter(|&&k| touching(f - 1, k)) {
                slide += (feet[f].1[k] - feet[f - 1].1[k]).length() * motion.fps;
                slides += 1;
            }
        }
    }
    let frames = feet.len();
    let share = |a: usize, b: usize| if b > 0 { a as f32 / b as f32 } else { 0.0 };
    Plausibility {
        frames,
        floor_m: floor,
        contact_on_floor: share(on_floor, with_contact),
        floating: share(
            lowest.iter().filter(|&&s| s - floor > ON_FLOOR_M).count(),
            frames,
        ),
        lowest_sole_cm: 100.0 * lowest.iter().map(|s| s - floor).sum::<f32>() / frames as f32,
        penetration_cm: 100.0
            * feet
                .iter()
                .flat_map(|(s, _)| s.iter().map(|h| (floor - h).max(0.0)))
                .sum::<f32>()
            / (2 * frames) as f32,
        skate_cm_s: if slides > 0 {
            100.0 * slide / slides as f32
        } else {
            0.0
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::poser::model::features::contact_labels;

    fn clip() -> Motion {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/recordings/demo.mcap");
        let (rec, _) = crate::record::read_recording(std::path::Path::new(path)).unwrap();
        rec.ground_truth.unwrap()
    }

    fn of(m: &Motion) -> Plausibility {
        let skel = Skeleton::smpl_male();
        let poses: Vec<_> = (0..m.len()).map(|f| m.pose(skel, f)).collect();
        plausibility(m, &contact_labels(&poses), skel)
    }

    #[test]
    fn real_motion_stands_on_its_floor_and_a_rising_one_floats() {
        let gt = clip();
        let p = of(&gt);
        assert!(p.contact_on_floor > 0.9, "{p:?}");
        assert!(
            p.floating < 0.1 && p.penetration_cm < 1.0 && p.skate_cm_s < 25.0,
            "{p:?}"
        );
        // the whole body rising 30 cm over the clip: the contacts stay (the feet do not move
        // relative to each other), but a third of it floats over the floor of the median contact
        // and another third sinks below it
        let mut risen = gt.clone();
        let n = risen.len() as f32;
        for (f, r) in risen.root.iter_mut().enumerate() {
            r.y += 0.3 * f as f32 / n;
        }
        let q = of(&risen);
        assert!(q.floating > 0.3 && q.penetration_cm > 2.0, "{q:?}");
        assert!(q.contact_on_floor < 0.6, "{q:?}");
    }
}
