//! Real motion in: BVH and ASF/AMC readers, retargeting onto SMPL, resampling to 60 Hz, the AMASS
//! importer and the training-corpus builder.

pub mod amass;
pub mod asf_amc;
pub mod bvh;
pub mod corpus;
pub mod pickle;
pub mod resample;
pub mod retarget;
pub mod source;
pub mod torch_pt;
mod twist;

use crate::body::motion::{MODEL_FPS, Motion};
use crate::body::npz::NpzError;
use crate::body::skeleton::Skeleton;
use retarget::RetargetQuality;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    #[error("{file}: cannot read: {source}")]
    Io {
        file: PathBuf,
        source: std::io::Error,
    },
    #[error("{file}:{line}: {msg}")]
    Parse {
        file: PathBuf,
        line: usize,
        msg: String,
    },
    #[error("{file}: {msg}")]
    Invalid { file: PathBuf, msg: String },
    #[error(
        "{file}: no skeleton for this AMC: no <subject>.asf in its folder or the one above (pass --asf FILE)"
    )]
    MissingAsf { file: PathBuf },
    #[error(transparent)]
    Npz(#[from] NpzError),
}

/// What in a file's content breaks its format, said for whoever made the file; the caller adds
/// which file ([`ImportError::Invalid`]).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct Malformed(pub String);

impl From<String> for Malformed {
    fn from(s: String) -> Self {
        Malformed(s)
    }
}

impl From<&str> for Malformed {
    fn from(s: &str) -> Self {
        Malformed(s.to_owned())
    }
}

/// What one motion file may ask of memory, so that a small hostile file cannot make a reader
/// allocate gigabytes: more joints (or bones) than any capture rig has, and more joint-frames
/// (joints × frames) than an hour-long take at 120 Hz with a full-body rig holds.
pub const MAX_JOINTS: usize = 1024;
pub const MAX_JOINT_FRAMES: usize = 25_000_000;
/// Reads a file, gunzipping `*.gz` (to at most [`crate::bounded::MAX_INFLATED_BYTES`]).
pub fn read_bytes(path: &Path) -> Result<Vec<u8>, ImportError> {
    let io = |source| ImportError::Io {
        file: path.to_owned(),
        source,
    };
    let raw = std::fs::read(path).map_err(io)?;
    if path.extension().is_some_and(|e| e == "gz") {
        let mut out = Vec::new();
        crate::bounded::read_capped(
            flate2::read::GzDecoder::new(&raw[..]),
            crate::bounded::gzip_declared_size(&raw),
            &mut out,
        )
        .map_err(io)?;
        Ok(out)
    } else {
        Ok(raw)
    }
}

/// File kind from the name, ignoring a trailing `.gz`.
pub fn kind_of(path: &Path) -> Option<&'static str> {
    let name = path.file_name()?.to_string_lossy().to_ascii_lowercase();
    let name = name.strip_suffix(".gz").unwrap_or(&name);
    if name.ends_with(".bvh") {
        Some("bvh")
    } else if name.ends_with(".amc") {
        Some("amc")
    } else if name.ends_with(".npz") {
        Some("npz")
    } else {
        None
    }
}

#[derive(Clone, Debug, Default)]
pub struct ImportOptions {
    /// Frame rate to use instead of the one the file declares (e.g. from the manifest).
    pub fps: Option<f32>,
    /// Skeleton for an AMC file, instead of searching for `<subject>.asf`.
    pub asf: Option<PathBuf>,
}

/// One imported clip, retargeted onto SMPL and resampled to the model rate.
#[derive(Clone, Debug)]
pub struct ImportedClip {
    pub motion: Motion,
    pub format: &'static str,
    pub rig: String,
    pub source_joints: usize,
    pub source_frames: usize,
    pub source_fps: f32,
    /// `None` when the file is already SMPL (AMASS).
    pub quality: Option<RetargetQuality>,
}

pub fn import(path: &Path, opts: &ImportOptions) -> Result<ImportedClip, ImportError> {
    let skel = Skeleton::smpl_male();
    let invalid = |msg: Malformed| ImportError::Invalid {
        file: path.to_owned(),
        msg: msg.0,
    };
    let clip = match kind_of(path) {
        Some("bvh") => {
            let text = asf_amc::latin1(&read_bytes(path)?);
            bvh::Bvh::parse(path, &text)?.evaluate()
        }
        Some("amc") => {
            let asf_path = match &opts.asf {
                Some(p) => p.clone(),
                None => asf_amc::find_asf(path).ok_or_else(|| ImportError::MissingAsf {
                    file: path.to_owned(),
                })?,
            };
            let asf = asf_amc::Asf::parse(&asf_path, &asf_amc::latin1(&read_bytes(&asf_path)?))?;
            // Acclaim files do not store their rate; CMU and HDM05 capture at 120 fps
            asf.read_amc(path, &asf_amc::latin1(&read_bytes(path)?), 120.0)?
        }
        Some("npz") => return amass::import(path, opts.fps),
        _ => {
            return Err(invalid(
                "unsupported file type (expected .bvh, .amc or .npz, optionally .gz)".into(),
            ));
        }
    };
    let mut clip = clip;
    if let Some(fps) = opts.fps {
        if !(fps.is_finite() && (1.0..=1000.0).contains(&fps)) {
            return Err(invalid(
                format!("frame rate {fps} is outside 1–1000 fps").into(),
            ));
        }
        clip.fps = fps;
    }
    let rig = retarget::detect_rig(&clip.skeleton.names).map_err(invalid)?;
    let r = retarget::retarget(&clip, rig, skel).map_err(invalid)?;
    Ok(ImportedClip {
        motion: resample::resample(&r.motion, MODEL_FPS),
        format: clip.format,
        rig: rig.name.to_owned(),
        source_joints: clip.skeleton.len(),
        source_frames: clip.num_frames(),
        source_fps: clip.fps,
        quality: Some(r.quality),
    })
}
