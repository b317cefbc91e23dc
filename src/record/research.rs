//! The field's real-IMU datasets in: DIP-IMU and TotalCapture (DIP-style `.pkl`) become
//! recordings with their real IMU signals, their SMPL poses as ground truth and UWB distances
//! synthesized from that body (neither dataset measured any), as the reference code evaluates
//! them. Each file is checked on the way in: shapes, missing values, acceleration units against
//! what the ground-truth motion implies, and the sensor order against the ground-truth bones.

use super::Recording;
use crate::body::motion::{MODEL_FPS, Motion};
use crate::body::rotation::{angle_between, axis_angle_to_quat};
use crate::body::sensors::{NUM_PAIRS, NUM_SENSORS, PAIRS, SENSOR_JOINTS, SENSOR_NAMES};
use crate::body::skeleton::Skeleton;
use crate::motion_io::pickle::{self, NdArray, Py};
use crate::motion_io::{ImportError, read_bytes};
use crate::signals::NoiseModel;
use glam::{Mat3, Quat, Vec3};
use std::path::Path;

/// Which dataset a file comes from: the keys it holds and the sensors it stores.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ResearchFormat {
    /// DIP-IMU `s_XX/*.pkl`: `imu_acc` (F,17,3), `imu_ori` (F,17,3,3), `gt` (F,72).
    DipImu,
    /// TotalCapture in the DIP layout: `acc` (F,6,3), `ori` (F,6,3,3), `gt` (F,72).
    TotalCapture,
    /// A UIP-DB take, `<subject>/<motion>/processed_*.pkl`: `imu_acc` (F,6,3), `imu_ori`
    /// (F,6,3,3), `pose` (F,72), `trans` (F,3) and the measured `uwb` (M,15) at 20 Hz.
    UipDb,
    /// A processed split saved with `torch.save` (UIP-DB `train.pt`/`test.pt`, GIP-DB
    /// `person{1,2}/<split>.pt`, DIP and TotalCapture `test.pt`): a dict of per-take lists `acc`
    /// (F,6,3), `ori` (F,6,3,3), `pose` (F,24,3), `tran` (F,3), `vuwb` (F,6,6), in our order.
    ProcessedPt,
}

/// Where a format keeps what we read.
struct Layout {
    name: &'static str,
    acc: &'static str,
    ori: &'static str,
    pose: &'static str,
    trans: Option<&'static str>,
    /// Measured UWB: 15 pairs per sample (strict upper triangle of the stored sensor order),
    /// each sample held for this many frames.
    uwb: Option<(&'static str, usize)>,
    stored: usize,
    /// Stored index of each of our sensors (lw, rw, lk, rk, head, root).
    order: [usize; NUM_SENSORS],
    /// Frames dropped at each end after filling gaps.
    trim: usize,
    /// Shift each sensor's mean acceleration to the one the ground truth implies (the
    /// reference's bias correction for these datasets).
    acc_bias: bool,
}

impl ResearchFormat {
    fn layout(self) -> Layout {
        match self {
            ResearchFormat::DipImu => Layout {
                name: "DIP-IMU",
                acc: "imu_acc",
                ori: "imu_ori",
                pose: "gt",
                trans: None,
                uwb: None,
                stored: 17,
                order: [7, 8, 11, 12, 0, 2],
                trim: 6,
                acc_bias: false,
            },
            // taken as stored, as the reference does; the order check says when that is wrong
            ResearchFormat::TotalCapture => Layout {
                name: "TotalCapture",
                acc: "acc",
                ori: "ori",
                pose: "gt",
                trans: None,
                uwb: None,
                stored: 6,
                order: [0, 1, 2, 3, 4, 5],
                trim: 0,
                acc_bias: true,
            },
            // stored as root, lw, rw, head, lk, rk
            ResearchFormat::UipDb => Layout {
                name: "UIP-DB",
                acc: "imu_acc",
                ori: "imu_ori",
                pose: "pose",
                trans: Some("trans"),
                uwb: Some(("uwb", 3)),
                stored: 6,
                order: [1, 2, 4, 5, 3, 0],
                trim: 0,
                acc_bias: true,
            },
            ResearchFormat::ProcessedPt => Layout {
                name: "processed split (.pt)",
                acc: "acc",
                ori: "ori",
                pose: "pose",
                trans: Some("tran"),
                uwb: Some(("vuwb", 1)),
                stored: 6,
                order: [0, 1, 2, 3, 4, 5],
                trim: 0,
                acc_bias: false,
            },
        }
    }

    pub fn default_order(self) -> [usize; NUM_SENSORS] {
        self.layout().order
    }
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum AccUnit {
    /// m/s² (the datasets' own unit)
    #[default]
    MetresPerSecond2,
    /// units of g = 9.81 m/s²
    G,
}

#[derive(Clone, Debug)]
pub struct ResearchOptions {
    pub format: ResearchFormat,
    /// Stored index of each of our sensors; the format's default when `None`.
    pub sensor_order: Option<[usize; NUM_SENSORS]>,
    pub acc_unit: AccUnit,
}

/// What an import found and did.
#[derive(Clone, Debug, PartialEq)]
pub struct ResearchReport {
    pub frames: usize,
    pub sensor_order: [usize; NUM_SENSORS],
    /// Missing (NaN) IMU values filled from neighbouring frames.
    pub filled_values: usize,
    /// Sensor frames still missing after filling; they are marked invalid.
    pub invalid_sensor_frames: usize,
    pub trimmed_frames: usize,
    /// RMS of the measured accelerations over that of the ones the ground truth implies.
    pub acc_ratio: f32,
    /// Per sensor: correlation of its rotation speed with its bone's.
    pub order_correlation: [f32; NUM_SENSORS],
}

pub struct ResearchImport {
    /// The take's name: the file's stem, or for a split the name it stores (else its index).
    pub name: String,
    pub recording: Recording,
    pub report: ResearchReport,
}

const NAN_FILL_PASSES: usize = 4;
/// The measured and the implied accelerations may differ by this factor either way (sensor
/// placement, filtering, noise); a wrong unit is a factor of 9.81, a wrong rate one of 4.
const ACC_RATIO_RANGE: (f32, f32) = (0.3, 3.0);
/// A sensor whose rotation speed follows another bone's better than this margin is misplaced.
const ORDER_MARGIN: f32 = 0.15;

/// Every take of a file: one for a `.pkl`, one per entry of a processed split.
pub fn import_research(
    path: &Path,
    opts: &ResearchOptions,
) -> Result<Vec<ResearchImport>, ImportError> {
    import_research_bytes(path, &read_bytes(path)?, opts)
}

/// As [`import_research`], from the file's bytes; `path` names it in errors and provenance.
pub fn import_research_bytes(
    path: &Path,
    bytes: &[u8],
    opts: &ResearchOptions,
) -> Result<Vec<ResearchImport>, ImportError> {
    let bad = |msg: String| ImportError::Invalid {
        file: path.to_owned(),
        msg,
    };
    let lay = opts.format.layout();
    let stem = path
        .file_stem()
        .map_or("take".into(), |s| s.to_string_lossy().to_string());
    if opts.format == ResearchFormat::ProcessedPt {
        let root = crate::motion_io::torch_pt::load(bytes).map_err(bad)?;
        let list = |key: &str| -> Result<&[Py], String> {
            match root.get(key) {
                Some(Py::List(l)) => Ok(l),
                Some(_) => Err(format!("key `{key}` is not a list of takes")),
                None => Err(format!(
                    "no key `{key}` (a processed split has `acc`, `ori`, `pose`, `tran` and `vuwb`; this one has {:?})",
                    root.keys()
                )),
            }
        };
        let takes = list(lay.acc).map_err(bad)?.len();
        let names = root.get("fnames");
        let mut out = Vec::with_capacity(takes);
        for i in 0..takes {
            let arrays = TakeArrays::gather(&lay, |key| {
                let l = list(key)?;
                let v = l
                    .get(i)
                    .ok_or_else(|| format!("key `{key}` holds {} takes, `acc` {takes}", l.len()))?;
                v.ndarray()
                    .map_err(|e| format!("key `{key}` take {i}: {e}"))
            })
            .map_err(bad)?;
            let name = match names {
                Some(Py::List(n)) => n.get(i).and_then(Py::text),
                _ => None,
            }
            .map_or(format!("{stem}_{i:03}"), |n| {
                n.replace(['/', '\\', ' '], "_")
            });
            let mut take = take_recording(path, &lay, opts, arrays).map_err(|e| match e {
                ImportError::Invalid { file, msg } => ImportError::Invalid {
                    file,
                    msg: format!("take {i}: {msg}"),
                },
                other => other,
            })?;
            take.name = name;
            take.recording.set_meta("provenance", "take", i.to_string());
            out.push(take);
        }
        return Ok(out);
    }
    let root = pickle::parse(bytes)
        .map_err(|e| bad(format!("not a readable {} pickle: {e}", lay.name)))?;
    let take = |key: &str| -> Result<NdArray, String> {
        let v = root.get(key).ok_or_else(|| {
            format!(
                "no key `{key}` (a {} file has `{}`, `{}` and `{}`; this one has {:?})",
                lay.name,
                lay.acc,
                lay.ori,
                lay.pose,
                root.keys()
            )
        })?;
        v.ndarray().map_err(|e| format!("key `{key}`: {e}"))
    };
    let arrays = TakeArrays::gather(&lay, take).map_err(bad)?;
    let mut one = take_recording(path, &lay, opts, arrays)?;
    one.name = stem;
    Ok(vec![one])
}

/// One take's arrays, as the file stores them.
struct TakeArrays {
    acc: NdArray,
    ori: NdArray,
    pose: NdArray,
    trans: Option<NdArray>,
    uwb: Option<NdArray>,
}

impl TakeArrays {
    /// The layout's arrays, fetched by key.
    fn gather(
        lay: &Layout,
        mut get: impl FnMut(&str) -> Result<NdArray, String>,
    ) -> Result<Self, String> {
        Ok(TakeArrays {
            acc: get(lay.acc)?,
            ori: get(lay.ori)?,
            pose: get(lay.pose)?,
            trans: lay.trans.map(&mut get).transpose()?,
            uwb: lay.uwb.map(|(k, _)| get(k)).transpose()?,
        })
    }
}

/// How a take's measured UWB is laid out.
enum UwbLayout {
    /// 15 pairs per sample (strict upper triangle of the stored order), held for `hold` frames.
    Pairs { hold: usize },
    /// A 6×6 matrix per frame, in the stored order.
    Matrix,
}

fn take_recording(
    path: &Path,
    lay: &Layout,
    opts: &ResearchOptions,
    arrays: TakeArrays,
) -> Result<ResearchImport, ImportError> {
    let bad = |msg: String| ImportError::Invalid {
        file: path.to_owned(),
        msg,
    };
    let TakeArrays {
        acc,
        ori,
        pose: gt,
        trans,
        uwb,
    } = arrays;
    let n_stored = lay.stored;
    expect_shape(&acc, &[n_stored, 3], lay.acc).map_err(bad)?;
    expect_shape(&ori, &[n_stored, 3, 3], lay.ori).map_err(bad)?;
    // axis-angle per joint, flat (F, 72) or (F, 24, 3)
    if gt.shape.len() < 2 || gt.shape[1..].iter().product::<usize>() != 72 {
        return Err(bad(format!(
            "key `{}` has shape {:?}, expected (F, 72) or (F, 24, 3)",
            lay.pose, gt.shape
        )));
    }
    if let (Some(t), Some(k)) = (&trans, lay.trans) {
        expect_shape(t, &[3], k).map_err(bad)?;
    }
    let uwb = match (uwb, lay.uwb) {
        (Some(u), Some((k, hold))) => {
            let pairs = u.shape.len() >= 2
                && u.shape[1] == NUM_PAIRS
                && u.shape[2..].iter().all(|&d| d == 1);
            let matrix = u.shape.len() == 3 && u.shape[1..] == [NUM_SENSORS, NUM_SENSORS];
            let layout = match (pairs, matrix) {
                (true, _) => UwbLayout::Pairs { hold },
                (_, true) => UwbLayout::Matrix,
                _ => {
                    return Err(bad(format!(
                        "key `{k}` has shape {:?}, expected (M, 15), (M, 15, 1) or (F, 6, 6)",
                        u.shape
                    )));
                }
            };
            Some((u, layout))
        }
        _ => None,
    };
    let order = opts.sensor_order.unwrap_or(lay.order);
    if let Some(&s) = order.iter().find(|&&s| s >= n_stored) {
        return Err(bad(format!(
            "sensor order names stored sensor {s}, but the file stores {n_stored}"
        )));
    }
    // the arrays can differ in length (TotalCapture): the shortest wins
    let mut frames = acc.shape[0].min(ori.shape[0]).min(gt.shape[0]);
    if let Some(t) = &trans {
        frames = frames.min(t.shape[0]);
    }

    // our six sensors, NaN where the file has no value
    let mut sensor_acc = vec![[[f32::NAN; 3]; NUM_SENSORS]; frames];
    let mut sensor_ori = vec![[[f32::NAN; 9]; NUM_SENSORS]; frames];
    let unit = match opts.acc_unit {
        AccUnit::MetresPerSecond2 => 1.0,
        AccUnit::G => 9.81,
    };
    for f in 0..frames {
        for (s, &k) in order.iter().enumerate() {
            for c in 0..3 {
                sensor_acc[f][s][c] = (acc.data[(f * n_stored + k) * 3 + c] * unit) as f32;
            }
            for c in 0..9 {
                sensor_ori[f][s][c] = ori.data[(f * n_stored + k) * 9 + c] as f32;
            }
        }
    }
    let filled = fill_gaps(&mut sensor_acc) + fill_gaps(&mut sensor_ori);
    let gt_rows: Vec<[f32; 72]> = (0..frames)
        .map(|f| std::array::from_fn(|k| gt.data[f * 72 + k] as f32))
        .collect();
    if let Some(f) = gt_rows
        .iter()
        .position(|r| r.iter().any(|v| !v.is_finite()))
    {
        return Err(bad(format!(
            "`{}` has a missing or infinite value at frame {f}",
            lay.pose
        )));
    }

    let trim = lay.trim;
    if frames <= 2 * trim + 2 {
        return Err(bad(format!(
            "{frames} frames: too short (the protocol drops {trim} at each end)"
        )));
    }
    let keep = trim..frames - trim;
    let n = keep.len();
    // translation relative to the first frame, as the reference prepares it
    let roots: Vec<Vec3> = match &trans {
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
        None => vec![Vec3::ZERO; n],
    };
    if roots.iter().any(|r| !r.is_finite()) {
        return Err(bad("`trans` has a missing or infinite value".into()));
    }
    let motion = Motion::new(
        MODEL_FPS,
        gt_rows[keep.clone()]
            .iter()
            .map(|r| {
                std::array::from_fn(|j| axis_angle_to_quat(Vec3::from_slice(&r[3 * j..3 * j + 3])))
            })
            .collect(),
        roots,
    );

    // the body's own signals: the UWB distances (where the dataset measured none), the
    // accelerations and bone orientations the measured ones are checked against
    let clean: NoiseModel = "clean".parse().expect("the clean model");
    let provenance = [
        ("dataset", lay.name.to_string()),
        ("file", path.display().to_string()),
    ];
    let mut rec = Recording::synthesized(&motion, &clean, 0, &provenance);
    let skel = Skeleton::smpl_male();
    let poses = motion.poses(skel);
    let mut invalid = 0;
    let mut real_sq = 0.0f64;
    let mut synth_sq = 0.0f64;
    let mut bias = [(Vec3::ZERO, Vec3::ZERO, 0usize); NUM_SENSORS];
    for (i, f) in rec.frames.iter_mut().enumerate() {
        let src = trim + i;
        for s in 0..NUM_SENSORS {
            let a = sensor_acc[src][s];
            let o = sensor_ori[src][s];
            if a.iter().chain(&o).any(|v| !v.is_finite()) {
                f.imu_valid[s] = false;
                invalid += 1;
                continue;
            }
            let a = Vec3::from_array(a);
            // skip the synthesized acceleration's end frames (set to zero by the stencil)
            if i >= 4 && i + 4 < n {
                real_sq += a.length_squared() as f64;
                synth_sq += f.acc[s].length_squared() as f64;
                bias[s].0 += a;
                bias[s].1 += f.acc[s];
                bias[s].2 += 1;
            }
            f.acc[s] = a;
            f.ori[s] = Quat::from_mat3(&Mat3::from_cols_array(&o).transpose()).normalize();
        }
        if let Some((u, layout)) = &uwb {
            for (k, &(i, j)) in PAIRS.iter().enumerate() {
                let (a, b) = (order[i], order[j]);
                let at = match *layout {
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
    let acc_ratio = (real_sq / synth_sq.max(1e-12)).sqrt() as f32;
    check_acc_ratio(acc_ratio, opts.acc_unit).map_err(bad)?;
    if lay.acc_bias {
        for f in rec.frames.iter_mut() {
            for (s, &(real, synth, count)) in bias.iter().enumerate() {
                if count > 0 && f.imu_valid[s] {
                    f.acc[s] += (synth - real) / count as f32;
                }
            }
        }
    }
    let order_correlation =
        check_order(&rec, &poses, &order, opts.sensor_order.is_some()).map_err(bad)?;

    rec.set_meta("capture", "source", format!("{} (real IMU)", lay.name));
    rec.set_meta(
        "capture",
        "noise_model",
        if uwb.is_some() {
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
    rec.set_meta("provenance", "sensor_order", format!("{order:?}"));
    rec.set_meta("provenance", "acc_unit", format!("{:?}", opts.acc_unit));
    rec.set_meta(
        "provenance",
        "repairs",
        format!(
            "{filled} missing IMU values filled from neighbouring frames, {invalid} sensor frames left invalid, {trim} frames dropped at each end{}",
            if lay.acc_bias { ", accelerations shifted to the ground truth's mean per sensor" } else { "" }
        ),
    );
    Ok(ResearchImport {
        name: String::new(),
        recording: rec,
        report: ResearchReport {
            frames: n,
            sensor_order: order,
            filled_values: filled,
            invalid_sensor_frames: invalid,
            trimmed_frames: 2 * trim,
            acc_ratio,
            order_correlation,
        },
    })
}

/// Index of the pair (a, b) of stored sensors in the strict upper triangle of the stored order.
fn stored_pair(a: usize, b: usize) -> usize {
    let (a, b) = (a.min(b), a.max(b));
    // pairs before row a, then the offset within it
    a * (2 * NUM_SENSORS - a - 1) / 2 + (b - a - 1)
}

fn expect_shape(a: &NdArray, tail: &[usize], key: &str) -> Result<(), String> {
    if a.shape.len() != tail.len() + 1 || a.shape[1..] != *tail {
        let want: Vec<String> = std::iter::once("F".to_string())
            .chain(tail.iter().map(|d| d.to_string()))
            .collect();
        return Err(format!(
            "key `{key}` has shape {:?}, expected ({})",
            a.shape,
            want.join(", ")
        ));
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

fn check_acc_ratio(ratio: f32, unit: AccUnit) -> Result<(), String> {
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
    ))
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
fn check_order(
    rec: &Recording,
    poses: &[crate::body::fk::Pose],
    order: &[usize; NUM_SENSORS],
    user_order: bool,
) -> Result<[f32; NUM_SENSORS], String> {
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
        ));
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
pub fn parse_order(s: &str) -> Result<[usize; NUM_SENSORS], String> {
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
        return Err(format!("{s}: a stored sensor is named twice"));
    }
    Ok(order)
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
    fn orders_parse_and_repeats_are_refused() {
        assert_eq!(parse_order("7,8,11,12,0,2").unwrap(), [7, 8, 11, 12, 0, 2]);
        assert!(parse_order("1,2,3").unwrap_err().contains("3 indices"));
        assert!(parse_order("0,0,1,2,3,4").unwrap_err().contains("twice"));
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
