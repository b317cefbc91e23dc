//! The field's real-IMU datasets in: DIP-IMU and TotalCapture (DIP-style `.pkl`) become
//! recordings with their real IMU signals, their SMPL poses as ground truth and UWB distances
//! synthesized from that body (neither dataset measured any), as the reference code evaluates
//! them. Each file is checked on the way in: shapes, missing values, acceleration units against
//! what the ground-truth motion implies, and the sensor order against the ground-truth bones.

mod checks;
mod take;

use super::Recording;
use crate::motion_io::Malformed;
pub use checks::parse_order;
use take::take_recording;

use crate::body::sensors::NUM_SENSORS;
use crate::motion_io::pickle::{self, NdArray, Py};
use crate::motion_io::{ImportError, read_bytes};
use std::path::Path;

/// Which dataset a file comes from: the keys it holds and the sensors it stores.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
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

impl crate::settings::Named for ResearchFormat {
    const NAMES: &'static [(Self, &'static str, &'static str)] = &[
        (ResearchFormat::DipImu, "dip-imu", "DIP-IMU s_XX/*.pkl"),
        (
            ResearchFormat::TotalCapture,
            "total-capture",
            "TotalCapture in the DIP layout",
        ),
        (
            ResearchFormat::UipDb,
            "uip-db",
            "a UIP-DB take, with its measured UWB",
        ),
        (
            ResearchFormat::ProcessedPt,
            "processed-pt",
            "a processed split saved with torch.save (UIP-DB, GIP-DB, DIP, TotalCapture)",
        ),
    ];
}

impl crate::settings::Named for AccUnit {
    const NAMES: &'static [(Self, &'static str, &'static str)] = &[
        (
            AccUnit::MetresPerSecond2,
            "metres-per-second2",
            "m/s² (the datasets' own unit)",
        ),
        (AccUnit::G, "g", "units of g = 9.81 m/s²"),
    ];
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

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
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
    let bad = |msg: Malformed| ImportError::Invalid {
        file: path.to_owned(),
        msg: msg.0,
    };
    let lay = opts.format.layout();
    let stem = path
        .file_stem()
        .map_or("take".into(), |s| s.to_string_lossy().to_string());
    if opts.format == ResearchFormat::ProcessedPt {
        let root = crate::motion_io::torch_pt::load(bytes).map_err(bad)?;
        let list = |key: &str| -> Result<&[Py], Malformed> {
            match root.get(key) {
                Some(Py::List(l)) => Ok(l),
                Some(_) => Err(format!("key `{key}` is not a list of takes").into()),
                None => Err(format!(
                    "no key `{key}` (a processed split has `acc`, `ori`, `pose`, `tran` and `vuwb`; this one has {:?})",
                    root.keys()
                ).into()),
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
                    .map_err(|e| format!("key `{key}` take {i}: {e}").into())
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
        .map_err(|e| bad(format!("not a readable {} pickle: {e}", lay.name).into()))?;
    let take = |key: &str| -> Result<NdArray, Malformed> {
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
        v.ndarray().map_err(|e| format!("key `{key}`: {e}").into())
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
        mut get: impl FnMut(&str) -> Result<NdArray, Malformed>,
    ) -> Result<Self, Malformed> {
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
#[derive(Clone, Copy)]
enum UwbLayout {
    /// 15 pairs per sample (strict upper triangle of the stored order), held for `hold` frames.
    Pairs { hold: usize },
    /// A 6×6 matrix per frame, in the stored order.
    Matrix,
}
