//! The checks of an imported take against its own ground truth: the accelerations' unit and
//! rate, and the sensor order (each sensor's rotation speed against the bones').

use super::{ACC_RATIO_RANGE, AccUnit, ORDER_MARGIN};
use crate::body::rotation::angle_between;
use crate::body::sensors::{NUM_SENSORS, SENSOR_JOINTS, SENSOR_NAMES};
use crate::motion_io::Malformed;
use crate::record::Recording;
use glam::Quat;

pub(super) fn check_acc_ratio(ratio: f32, unit: AccUnit) -> Result<(), Malformed> {
    let (lo, hi) = ACC_RATIO_RANGE;
    if (lo..=hi).contains(&ratio) {
        return Ok(());
    }
    let hint = if unit == AccUnit::MetresPerSecond2 && (lo..=hi).contains(&(ratio * 9.81)) {
        " They look like units of g: pass --acc-unit g."
    } else if unit == AccUnit::G && (lo..=hi).contains(&(ratio / 9.81)) {
        " They look like m/s² already: drop --acc-unit g."
    } else if (lo..=hi).contains(&(ratio / 4.0)) || (lo..=hi).contains(&(ratio * 4.0)) {
        " A factor near 4 means a frame rate other than 60 Hz: resample the file first."
    } else {
        " Gravity left in, or the wrong sensors?"
    };
    Err(format!(
        "accelerations are {ratio:.2}× what the ground-truth motion implies (expected {lo}–{hi}×).{hint}"
    ).into())
}

/// Rotation speed (rad per frame) of a sequence of orientations.
fn rotation_speed(q: impl Iterator<Item = Quat>) -> Vec<f32> {
    let q: Vec<Quat> = q.collect();
    q.windows(2).map(|w| angle_between(w[0], w[1])).collect()
}

fn correlation(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len()) as f32;
    if n < 2.0 {
        return 0.0;
    }
    let (ma, mb) = (a.iter().sum::<f32>() / n, b.iter().sum::<f32>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    sab / (saa * sbb).sqrt().max(1e-12)
}

/// Each sensor's rotation speed must follow its own bone's (constant mounting offsets do not
/// change it) better than any other sensor bone's; otherwise the file's sensor order is not the
/// one assumed, and the message names the order that fits.
pub(super) fn check_order(
    rec: &Recording,
    poses: &[crate::body::fk::Pose],
    order: &[usize; NUM_SENSORS],
    user_order: bool,
) -> Result<[f32; NUM_SENSORS], Malformed> {
    let sensor: Vec<Vec<f32>> = (0..NUM_SENSORS)
        .map(|s| rotation_speed(rec.frames.iter().map(|f| f.ori[s])))
        .collect();
    let bone: Vec<Vec<f32>> = SENSOR_JOINTS
        .iter()
        .map(|&j| rotation_speed(poses.iter().map(|p| p.global_rot[j])))
        .collect();
    let c: Vec<[f32; NUM_SENSORS]> = sensor
        .iter()
        .map(|s| std::array::from_fn(|b| correlation(s, &bone[b])))
        .collect();
    // the assignment of sensors to bones that fits best (6! = 720 to try)
    let mut best = ([0usize, 1, 2, 3, 4, 5], f32::MIN);
    permutations(&mut [0, 1, 2, 3, 4, 5], 0, &mut |p| {
        let score: f32 = (0..NUM_SENSORS).map(|s| c[s][p[s]]).sum();
        if score > best.1 {
            best = (*p, score);
        }
    });
    let own: f32 = (0..NUM_SENSORS).map(|s| c[s][s]).sum();
    let misplaced: Vec<usize> = (0..NUM_SENSORS).filter(|&s| best.0[s] != s).collect();
    if !misplaced.is_empty() && best.1 - own > ORDER_MARGIN {
        let mut fitting = *order;
        for s in 0..NUM_SENSORS {
            fitting[best.0[s]] = order[s];
        }
        let moved: Vec<String> = misplaced
            .iter()
            .map(|&s| {
                format!(
                    "stored sensor {} turns with joint {} (the {} sensor's bone), not joint {} ({})",
                    order[s],
                    SENSOR_JOINTS[best.0[s]],
                    SENSOR_NAMES[best.0[s]],
                    SENSOR_JOINTS[s],
                    SENSOR_NAMES[s]
                )
            })
            .collect();
        let list = |o: &[usize; NUM_SENSORS]| o.map(|v| v.to_string()).join(",");
        return Err(format!(
            "the sensor order {} does not fit the ground truth: {}; --sensor-order {} fits{}",
            list(order),
            moved.join("; "),
            list(&fitting),
            if user_order {
                ""
            } else {
                " (the default order was assumed)"
            }
        )
        .into());
    }
    Ok(std::array::from_fn(|s| c[s][s]))
}

fn permutations(
    p: &mut [usize; NUM_SENSORS],
    k: usize,
    visit: &mut impl FnMut(&[usize; NUM_SENSORS]),
) {
    if k == p.len() {
        visit(p);
        return;
    }
    for i in k..p.len() {
        p.swap(k, i);
        permutations(p, k + 1, visit);
        p.swap(k, i);
    }
}

/// Parses `--sensor-order 7,8,11,12,0,2`.
pub fn parse_order(s: &str) -> Result<[usize; NUM_SENSORS], Malformed> {
    let v: Vec<usize> = s
        .split(',')
        .map(|x| {
            x.trim()
                .parse::<usize>()
                .map_err(|_| format!("{x:?} is not a sensor index"))
        })
        .collect::<Result<_, _>>()?;
    let order: [usize; NUM_SENSORS] = v.try_into().map_err(|v: Vec<usize>| {
        format!(
            "{} indices, expected 6 (lw, rw, lk, rk, head, root)",
            v.len()
        )
    })?;
    if (1..NUM_SENSORS).any(|i| order[..i].contains(&order[i])) {
        return Err(format!("{s}: a stored sensor is named twice").into());
    }
    Ok(order)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn orders_parse_and_repeats_are_refused() {
        assert_eq!(parse_order("7,8,11,12,0,2").unwrap(), [7, 8, 11, 12, 0, 2]);
        assert!(
            parse_order("1,2,3")
                .unwrap_err()
                .to_string()
                .contains("3 indices")
        );
        assert!(
            parse_order("0,0,1,2,3,4")
                .unwrap_err()
                .to_string()
                .contains("twice")
        );
    }
}
