//! One take's arrays become a recording: the shapes checked, our six sensors picked out of the
//! stored ones and repaired, the ground-truth motion, the measured signals over the body's own,
//! and what was done said in the recording's metadata.

use super::checks::{check_acc_ratio, check_order};
use super::{AccUnit, Layout, NAN_FILL_PASSES, ResearchImport, ResearchOptions, ResearchReport};
use super::{TakeArrays, UwbLayout};
use crate::body::motion::{MODEL_FPS, Motion};
use crate::body::rotation::axis_angle_to_quat;
use crate::body::sensors::{NUM_PAIRS, NUM_SENSORS, PAIRS};
use crate::body::skeleton::Skeleton;
use crate::motion_io::ImportError;
use crate::motion_io::Malformed;
use crate::motion_io::pickle::NdArray;
use crate::record::Recording;
use crate::signals::NoiseModel;
use glam::{Mat3, Quat, Vec3};
use std::path::Path;

/// Our six sensors' stored signals, frame by frame (NaN where the file has no value).
struct StoredSensors {
    acc: Vec<[[f32; 3]; NUM_SENSORS]>,
    ori: Vec<[[f32; 9]; NUM_SENSORS]>,
    /// Values filled from neighbouring frames.
    filled: usize,
}

/// What laying the measured signals over the synthesized ones found.
struct Measured {
    /// Sensor frames left invalid (a value the repair could not fill).
    invalid: usize,
    /// RMS of the measured accelerations over that of the ones the ground truth implies.
    acc_ratio: f32,
    /// Per sensor: sums of the measured and the implied accelerations, and their count.
    bias: [(Vec3, Vec3, usize); NUM_SENSORS],
}

pub(super) fn take_recording(
    path: &Path,
    lay: &Layout,
    opts: &ResearchOptions,
    arrays: TakeArrays,
) -> Result<ResearchImport, ImportError> {
    let bad = |msg: Malformed| ImportError::Invalid {
        file: path.to_owned(),
        msg: msg.0,
    };
    let uwb = check_shapes(lay, &arrays).map_err(bad)?;
    let order = opts.sensor_order.unwrap_or(lay.order);
    if let Some(&s) = order.iter().find(|&&s| s >= lay.stored) {
        return Err(bad(format!(
            "sensor order names stored sensor {s}, but the file stores {}",
            lay.stored
        )
        .into()));
    }
    // the arrays can differ in length (TotalCapture): the shortest wins
    let a = &arrays;
    let mut frames = a.acc.shape[0].min(a.ori.shape[0]).min(a.pose.shape[0]);
    if let Some(t) = &a.trans {
        frames = frames.min(t.shape[0]);
    }
    let sensors = stored_sensors(a, lay.stored, &order, frames, opts.acc_unit);
    let motion = ground_truth(a, lay, frames).map_err(bad)?;
    let n = motion.len();

    // the body's own signals: the UWB distances (where the dataset measured none), the
    // accelerations and bone orientations the measured ones are checked against
    let clean: NoiseModel = "clean".parse().expect("the clean model");
    let provenance = [
        ("dataset", lay.name.to_string()),
        ("file", path.display().to_string()),
    ];
    let mut rec = Recording::synthesized(&motion, &clean, 0, &provenance);
    let uwb = a.uwb.as_ref().zip(uwb);
    let measured = lay_measured(&mut rec, &sensors, uwb, &order, lay.trim);
    check_acc_ratio(measured.acc_ratio, opts.acc_unit).map_err(bad)?;
    if lay.acc_bias {
        for f in rec.frames.iter_mut() {
            for (s, &(real, synth, count)) in measured.bias.iter().enumerate() {
                if count > 0 && f.imu_valid[s] {
                    f.acc[s] += (synth - real) / count as f32;
                }
            }
        }
    }
    let poses = motion.poses(Skeleton::smpl_male());
    let order_correlation =
        check_order(&rec, &poses, &order, opts.sensor_order.is_some()).map_err(bad)?;
    let report = ResearchReport {
        frames: n,
        sensor_order: order,
        filled_values: sensors.filled,
        invalid_sensor_frames: measured.invalid,
        trimmed_frames: 2 * lay.trim,
        acc_ratio: measured.acc_ratio,
        order_correlation,
    };
    describe(&mut rec, lay, opts, &report, uwb.is_some());
    Ok(ResearchImport {
        name: String::new(),
        recording: rec,
        report,
    })
}

/// The arrays' shapes against the layout; the measured UWB's layout where the take has UWB.
fn check_shapes(lay: &Layout, a: &TakeArrays) -> Result<Option<UwbLayout>, Malformed> {
    expect_shape(&a.acc, &[lay.stored, 3], lay.acc)?;
    expect_shape(&a.ori, &[lay.stored, 3, 3], lay.ori)?;
    // axis-angle per joint, flat (F, 72) or (F, 24, 3)
    let gt = &a.pose;
    if gt.shape.len() < 2 || gt.shape[1..].iter().product::<usize>() != 72 {
        return Err(format!(
            "key `{}` has shape {:?}, expected (F, 72) or (F, 24, 3)",
            lay.pose, gt.shape
        )
        .into());
    }
    if let (Some(t), Some(k)) = (&a.trans, lay.trans) {
        expect_shape(t, &[3], k)?;
    }
    let (Some(u), Some((k, hold))) = (&a.uwb, lay.uwb) else {
        return Ok(None);
    };
    let pairs =
        u.shape.len() >= 2 && u.shape[1] == NUM_PAIRS && u.shape[2..].iter().all(|&d| d == 1);
    let matrix = u.shape.len() == 3 && u.shape[1..] == [NUM_SENSORS, NUM_SENSORS];
    match (pairs, matrix) {
        (true, _) => Ok(Some(UwbLayout::Pairs { hold })),
        (_, true) => Ok(Some(UwbLayout::Matrix)),
        _ => Err(format!(
            "key `{k}` has shape {:?}, expected (M, 15), (M, 15, 1) or (F, 6, 6)",
            u.shape
        )
        .into()),
    }
}

/// Our six sensors out of the stored ones, in m/s², with the reference's gap repair.
fn stored_sensors(
    a: &TakeArrays,
    n_stored: usize,
    order: &[usize; NUM_SENSORS],
    frames: usize,
    acc_unit: AccUnit,
) -> StoredSensors {
    let mut acc = vec![[[f32::NAN; 3]; NUM_SENSORS]; frames];
    let mut ori = vec![[[f32::NAN; 9]; NUM_SENSORS]; frames];
    let unit = match acc_unit {
        AccUnit::MetresPerSecond2 => 1.0,
        AccUnit::G => 9.81,
    };
    for f in 0..frames {
        for (s, &k) in order.iter().enumerate() {
            for c in 0..3 {
                acc[f][s][c] = (a.acc.data[(f * n_stored + k) * 3 + c] * unit) as f32;
            }
            for c in 0..9 {
                ori[f][s][c] = a.ori.data[(f * n_stored + k) * 9 + c] as f32;
            }
        }
    }
    let filled = fill_gaps(&mut acc) + fill_gaps(&mut ori);
    StoredSensors { acc, ori, filled }
}

/// The ground-truth motion, `lay.trim` frames dropped at each end, translation relative to the
/// first kept frame (as the reference prepares it).
fn ground_truth(a: &TakeArrays, lay: &Layout, frames: usize) -> Result<Motion, Malformed> {
    let gt_rows: Vec<[f32; 72]> = (0..frames)
        .map(|f| std::array::from_fn(|k| a.pose.data[f * 72 + k] as f32))
        .collect();
    if let Some(f) = gt_rows
        .iter()
        .position(|r| r.iter().any(|v| !v.is_finite()))
    {
        return Err(format!(
            "`{}` has a missing or infinite value at frame {f}",
            lay.pose
        )
        .into());
    }
    let trim = lay.trim;
    if frames <= 2 * trim + 2 {
        return Err(
            format!("{frames} frames: too short (the protocol drops {trim} at each end)").into(),
        );
    }
    let keep = trim..frames - trim;
    let roots: Vec<Vec3> = match &a.trans {
        Some(t) => {
            let at = |f: usize| {
                Vec3::new(
                    t.data[f * 3] as f32,
                    t.data[f * 3 + 1] as f32,
                    t.data[f * 3 + 2] as f32,
                )
            };
            let t0 = at(keep.start);
            keep.clone().map(|f| at(f) - t0).collect()
        }
        None => vec![Vec3::ZERO; keep.len()],
    };
    if roots.iter().any(|r| !r.is_finite()) {
        return Err("`trans` has a missing or infinite value".into());
    }
    Ok(Motion::new(
        MODEL_FPS,
        gt_rows[keep]
            .iter()
            .map(|r| {
                std::array::from_fn(|j| axis_angle_to_quat(Vec3::from_slice(&r[3 * j..3 * j + 3])))
            })
            .collect(),
        roots,
    ))
}

/// Lays the measured IMU signals (and the measured UWB, where there is one) over the frames
/// synthesized from the ground truth, whose first frame is stored frame `trim`; a sensor frame
/// with a value the repair could not fill stays invalid.
fn lay_measured(
    rec: &mut Recording,
    sensors: &StoredSensors,
    uwb: Option<(&NdArray, UwbLayout)>,
    order: &[usize; NUM_SENSORS],
    trim: usize,
) -> Measured {
    let n = rec.frames.len();
    let mut m = Measured {
        invalid: 0,
        acc_ratio: 0.0,
        bias: [(Vec3::ZERO, Vec3::ZERO, 0usize); NUM_SENSORS],
    };
    let (mut real_sq, mut synth_sq) = (0.0f64, 0.0f64);
    for (i, f) in rec.frames.iter_mut().enumerate() {
        let src = trim + i;
        for s in 0..NUM_SENSORS {
            let a = Vec3::from_array(sensors.acc[src][s]);
            let q = Quat::from_mat3(&Mat3::from_cols_array(&sensors.ori[src][s]).transpose())
                .normalize();
            // missing, non-finite or beyond any worn IMU (an overflow on the way): not a sample
            if !crate::signals::is_acceleration(a) || !crate::signals::is_rotation(q) {
                f.imu_valid[s] = false;
                m.invalid += 1;
                continue;
            }
            // skip the synthesized acceleration's end frames (set to zero by the stencil)
            if i >= 4 && i + 4 < n {
                real_sq += a.length_squared() as f64;
                synth_sq += f.acc[s].length_squared() as f64;
                m.bias[s].0 += a;
                m.bias[s].1 += f.acc[s];
                m.bias[s].2 += 1;
            }
            f.acc[s] = a;
            f.ori[s] = q;
        }
        if let Some((u, layout)) = uwb {
            for (k, &(i, j)) in PAIRS.iter().enumerate() {
                let (a, b) = (order[i], order[j]);
                let at = match layout {
                    UwbLayout::Pairs { hold } => {
                        let sample = src / hold;
                        (sample < u.shape[0]).then(|| sample * NUM_PAIRS + stored_pair(a, b))
                    }
                    UwbLayout::Matrix => {
                        (src < u.shape[0]).then(|| (src * NUM_SENSORS + a) * NUM_SENSORS + b)
                    }
                };
                let d = at.map(|at| u.data[at] as f32);
                f.uwb_valid[k] = d.is_some_and(|d| d.is_finite() && d > 0.0);
                f.dist[k] = if f.uwb_valid[k] {
                    d.unwrap_or(0.0)
                } else {
                    0.0
                };
            }
        }
    }
    m.acc_ratio = (real_sq / synth_sq.max(1e-12)).sqrt() as f32;
    m
}

/// What the recording's metadata says of the import: the source, the signals, the calibration,
/// the sensor order, the unit and the repairs.
fn describe(
    rec: &mut Recording,
    lay: &Layout,
    opts: &ResearchOptions,
    r: &ResearchReport,
    measured_uwb: bool,
) {
    rec.set_meta("capture", "source", format!("{} (real IMU)", lay.name));
    rec.set_meta(
        "capture",
        "noise_model",
        if measured_uwb {
            "real IMU signals and real UWB distances (20 Hz, each sample held for three frames)"
        } else {
            "real IMU signals; UWB distances synthesized from the ground-truth body (the dataset has no UWB)"
        },
    );
    rec.set_meta(
        "capture",
        "calibration",
        "as the dataset stores it (orientations already aligned with their bones)",
    );
    rec.set_meta(
        "provenance",
        "sensor_order",
        format!("{:?}", r.sensor_order),
    );
    rec.set_meta("provenance", "acc_unit", format!("{:?}", opts.acc_unit));
    rec.set_meta(
        "provenance",
        "repairs",
        format!(
            "{} missing IMU values filled from neighbouring frames, {} sensor frames left invalid, {} frames dropped at each end{}",
            r.filled_values,
            r.invalid_sensor_frames,
            lay.trim,
            if lay.acc_bias { ", accelerations shifted to the ground truth's mean per sensor" } else { "" }
        ),
    );
}

/// Index of the pair (a, b) of stored sensors in the strict upper triangle of the stored order.
fn stored_pair(a: usize, b: usize) -> usize {
    let (a, b) = (a.min(b), a.max(b));
    // pairs before row a, then the offset within it
    a * (2 * NUM_SENSORS - a - 1) / 2 + (b - a - 1)
}

fn expect_shape(a: &NdArray, tail: &[usize], key: &str) -> Result<(), Malformed> {
    if a.shape.len() != tail.len() + 1 || a.shape[1..] != *tail {
        let want: Vec<String> = std::iter::once("F".to_string())
            .chain(tail.iter().map(|d| d.to_string()))
            .collect();
        return Err(format!(
            "key `{key}` has shape {:?}, expected ({})",
            a.shape,
            want.join(", ")
        )
        .into());
    }
    Ok(())
}

/// The reference's repair, value by value: a few passes, each copying every missing value from
/// the frame before and then from the frame after (so each pass closes a gap by one frame at
/// each end). Returns how many values were filled.
fn fill_gaps<const K: usize>(x: &mut [[[f32; K]; NUM_SENSORS]]) -> usize {
    let missing =
        |x: &[[[f32; K]; NUM_SENSORS]]| x.iter().flatten().flatten().filter(|v| v.is_nan()).count();
    let before = missing(x);
    let n = x.len();
    for _ in 0..NAN_FILL_PASSES {
        for from in [-1isize, 1] {
            let prev = x.to_vec();
            for f in 0..n {
                let Some(src) = f.checked_add_signed(from).filter(|&g| g < n) else {
                    continue;
                };
                for s in 0..NUM_SENSORS {
                    for c in 0..K {
                        if x[f][s][c].is_nan() {
                            x[f][s][c] = prev[src][s][c];
                        }
                    }
                }
            }
        }
    }
    before - missing(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stored_pairs_follow_the_upper_triangle() {
        for (k, &(i, j)) in PAIRS.iter().enumerate() {
            assert_eq!(stored_pair(i, j), k);
            assert_eq!(stored_pair(j, i), k);
        }
    }

    #[test]
    fn gaps_fill_from_neighbours_up_to_four_passes() {
        let v = |x: f32| [[x; 3]; NUM_SENSORS];
        let mut x = vec![v(1.0), v(f32::NAN), v(f32::NAN), v(4.0)];
        assert_eq!(fill_gaps(&mut x), 2 * 3 * NUM_SENSORS);
        assert_eq!(x[1][0][0], 1.0);
        assert_eq!(x[2][0][0], 4.0);
        // each pass reaches one frame further: four passes fill four frames of a long gap
        let mut y = vec![v(f32::NAN); 20];
        y[0] = v(0.0);
        assert_eq!(fill_gaps(&mut y), 4 * 3 * NUM_SENSORS);
        assert!(y[5][0][0].is_nan());
    }
}
