//! The training corpus: every clip of a manifest split, retargeted to SMPL at 60 Hz, in one
//! versioned safetensors file with per-clip provenance.
//!
//! Layout (version 2; version 1 had the old forearm and shank twists, `motion_io::twist`):
//! tensors `rotations` f32 (F, 24, 4) local joint quaternions as (w, x, y, z), `root` f32 (F, 3)
//! root translation (m, Y-up), `clip_start` i64 (C + 1) first frame of each clip; header metadata
//! `ultrapose_corpus` = JSON [`CorpusInfo`].

use super::{ImportError, ImportOptions, import};
use crate::body::motion::{MODEL_FPS, Motion};
use crate::body::skeleton::NUM_JOINTS;
use glam::{Quat, Vec3};
use rayon::prelude::*;
use safetensors::tensor::{Dtype, TensorView};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Raised whenever the retargeting changes what a clip becomes, so a stale corpus is rebuilt.
pub const CORPUS_VERSION: u32 = 2;

/// Clips whose mean bone-direction error exceeds this are reported and left out. Matching
/// directions bone by bone leaves only what proportions cannot express (the hips', collars' and
/// chest's secondary bones): every staged clip lands between 5° and 10°, while a wrong joint mapping or a
/// mirrored file shows up as tens of degrees.
pub const MAX_RETARGET_ERROR_DEG: f32 = 15.0;

/// Why a clip of the manifest stays out of the corpus (its reason in the corpus's rejects).
#[derive(Debug, thiserror::Error)]
enum Rejected {
    #[error(transparent)]
    Import(super::ImportError),
    #[error("retarget error {0:.1}° exceeds {MAX_RETARGET_ERROR_DEG}°")]
    Retarget(f32),
    #[error("shorter than two frames at 60 Hz")]
    TooShort,
}

/// One row of `shared/motion/manifest.csv`.
#[derive(Clone, Debug, Deserialize)]
pub struct ManifestRow {
    pub file: String,
    pub dataset: String,
    pub subject: String,
    pub trial: String,
    pub description: String,
    pub format: String,
    pub fps: Option<f32>,
    pub source_repo: String,
    pub source_path: String,
    pub source_commit: String,
    pub license: String,
    pub suggested_split: String,
}

/// `path`'s problem `msg`, as an import error naming it.
fn invalid(path: &Path, msg: impl std::fmt::Display) -> ImportError {
    ImportError::Invalid {
        file: path.to_owned(),
        msg: msg.to_string(),
    }
}

pub fn read_manifest(path: &Path) -> Result<Vec<ManifestRow>, ImportError> {
    let mut rdr = csv::Reader::from_path(path).map_err(|e| invalid(path, e))?;
    let mut rows = Vec::new();
    for (i, r) in rdr.deserialize().enumerate() {
        let row: ManifestRow = r.map_err(|e| ImportError::Parse {
            file: path.to_owned(),
            line: i + 2,
            msg: e.to_string(),
        })?;
        rows.push(row);
    }
    Ok(rows)
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct ClipInfo {
    pub name: String,
    pub file: String,
    pub dataset: String,
    pub subject: String,
    pub description: String,
    pub license: String,
    pub source: String,
    pub frames: usize,
    pub retarget_error_deg: f32,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Reject {
    pub file: String,
    pub reason: String,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct CorpusInfo {
    pub version: u32,
    pub split: String,
    pub fps: f32,
    pub skeleton: String,
    pub clips: Vec<ClipInfo>,
    pub rejects: Vec<Reject>,
}

/// A loaded corpus: clip motions with their provenance.
#[derive(Clone, Debug)]
pub struct Corpus {
    pub info: CorpusInfo,
    pub motions: Vec<Motion>,
}

impl Corpus {
    pub fn total_frames(&self) -> usize {
        self.motions.iter().map(|m| m.len()).sum()
    }

    pub fn minutes(&self) -> f32 {
        self.total_frames() as f32 / MODEL_FPS / 60.0
    }

    /// Licences of the clips, each with its minutes.
    /// Each clip's dataset family (`cmu`, `bandai`, …: the dataset name up to its first `_`,
    /// without trailing digits), what the training windows are balanced over.
    pub fn dataset_groups(&self) -> Vec<String> {
        self.info
            .clips
            .iter()
            .map(|c| {
                c.dataset
                    .split('_')
                    .next()
                    .unwrap_or("")
                    .trim_end_matches(char::is_numeric)
                    .to_owned()
            })
            .collect()
    }

    pub fn licences(&self) -> Vec<(String, f32)> {
        let mut m: Vec<(String, f32)> = Vec::new();
        for c in &self.info.clips {
            let mins = c.frames as f32 / MODEL_FPS / 60.0;
            match m.iter_mut().find(|(l, _)| *l == c.license) {
                Some(e) => e.1 += mins,
                None => m.push((c.license.clone(), mins)),
            }
        }
        m
    }

    pub fn save(&self, path: &Path) -> Result<(), ImportError> {
        let total = self.total_frames();
        let mut rot = Vec::with_capacity(total * NUM_JOINTS * 4);
        let mut root = Vec::with_capacity(total * 3);
        let mut start = vec![0i64];
        for m in &self.motions {
            for (r, p) in m.local_rot.iter().zip(&m.root) {
                for q in r {
                    rot.extend_from_slice(&[q.w, q.x, q.y, q.z]);
                }
                root.extend_from_slice(&[p.x, p.y, p.z]);
            }
            start.push(start.last().unwrap() + m.len() as i64);
        }
        let bytes = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
        let (rot_b, root_b) = (bytes(&rot), bytes(&root));
        let start_b: Vec<u8> = start.iter().flat_map(|x| x.to_le_bytes()).collect();
        let view =
            |dtype, shape, data| TensorView::new(dtype, shape, data).map_err(|e| invalid(path, e));
        let views = [
            (
                "rotations",
                view(Dtype::F32, vec![total, NUM_JOINTS, 4], &rot_b)?,
            ),
            ("root", view(Dtype::F32, vec![total, 3], &root_b)?),
            ("clip_start", view(Dtype::I64, vec![start.len()], &start_b)?),
        ];
        let meta = HashMap::from([(
            "ultrapose_corpus".to_owned(),
            serde_json::to_string(&self.info).map_err(|e| invalid(path, e))?,
        )]);
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).ok();
        }
        crate::staged::replace_file(path, |tmp| {
            safetensors::serialize_to_file(views, Some(meta), tmp)
                .map_err(|e| std::io::Error::other(e.to_string()))
        })
        .map_err(|e| invalid(path, format!("cannot write corpus: {e}")))
    }

    pub fn load(path: &Path) -> Result<Corpus, ImportError> {
        let ctx = |m: String| invalid(path, m);
        let data = std::fs::read(path).map_err(|e| ctx(format!("cannot read: {e}")))?;
        let (_, meta) = safetensors::SafeTensors::read_metadata(&data)
            .map_err(|e| ctx(format!("not a corpus file: {e}")))?;
        let info: CorpusInfo = meta
            .metadata()
            .as_ref()
            .and_then(|m| m.get("ultrapose_corpus"))
            .ok_or_else(|| ctx("no 'ultrapose_corpus' metadata (not a corpus file)".into()))
            .and_then(|s| {
                serde_json::from_str(s).map_err(|e| ctx(format!("corpus metadata: {e}")))
            })?;
        if info.version != CORPUS_VERSION {
            return Err(ctx(format!(
                "corpus version {} (this build reads {CORPUS_VERSION}); rebuild it",
                info.version
            )));
        }
        let st = safetensors::SafeTensors::deserialize(&data).map_err(|e| ctx(e.to_string()))?;
        let f32s = |name: &str| -> Result<Vec<f32>, ImportError> {
            let t = st
                .tensor(name)
                .map_err(|e| ctx(format!("tensor '{name}': {e}")))?;
            Ok(t.data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
                .collect())
        };
        let rot = f32s("rotations")?;
        let root = f32s("root")?;
        let st_start = st
            .tensor("clip_start")
            .map_err(|e| ctx(format!("tensor 'clip_start': {e}")))?;
        let start: Vec<usize> = st_start
            .data()
            .chunks_exact(8)
            .map(|b| i64::from_le_bytes(b.try_into().unwrap()) as usize)
            .collect();
        let total = root.len() / 3;
        if rot.len() != total * NUM_JOINTS * 4
            || start.len() != info.clips.len() + 1
            || *start.last().unwrap_or(&0) != total
        {
            return Err(ctx(
                "tensor sizes disagree with each other or with the clip list".into(),
            ));
        }
        let motions = start
            .windows(2)
            .map(|w| {
                let local_rot = (w[0]..w[1])
                    .map(|f| {
                        std::array::from_fn(|j| {
                            let q = &rot[(f * NUM_JOINTS + j) * 4..][..4];
                            Quat::from_xyzw(q[1], q[2], q[3], q[0])
                        })
                    })
                    .collect();
                let r = (w[0]..w[1])
                    .map(|f| Vec3::new(root[3 * f], root[3 * f + 1], root[3 * f + 2]))
                    .collect();
                Motion::new(info.fps, local_rot, r)
            })
            .collect();
        Ok(Corpus { info, motions })
    }
}

/// Summary printed after a build.
pub struct BuildSummary {
    pub clips: usize,
    pub minutes: f32,
    pub rejects: Vec<Reject>,
}

/// Imports every motion clip of `split` listed in the manifest (paths relative to its folder).
pub fn build(
    manifest: &Path,
    split: &str,
    progress: &indicatif::ProgressBar,
) -> Result<Corpus, ImportError> {
    let root: PathBuf = manifest.parent().unwrap_or(Path::new(".")).to_owned();
    let rows: Vec<ManifestRow> = read_manifest(manifest)?
        .into_iter()
        .filter(|r| r.suggested_split == split && (r.format == "BVH" || r.format == "AMC"))
        .collect();
    if rows.is_empty() {
        return Err(invalid(
            manifest,
            format!("no BVH/AMC clips in split '{split}'"),
        ));
    }
    progress.set_length(rows.len() as u64);
    let results: Vec<(ManifestRow, Result<(Motion, f32), Rejected>)> = rows
        .into_par_iter()
        .map(|row| {
            let path = root.join(&row.file);
            let opts = ImportOptions {
                fps: row.fps,
                asf: None,
            };
            let r = import(&path, &opts)
                .map_err(Rejected::Import)
                .and_then(|c| {
                    let q = c.quality.map_or(0.0, |q| q.mean_deg);
                    if q > MAX_RETARGET_ERROR_DEG {
                        Err(Rejected::Retarget(q))
                    } else if c.motion.len() < 2 {
                        Err(Rejected::TooShort)
                    } else {
                        Ok((c.motion, q))
                    }
                });
            progress.inc(1);
            (row, r)
        })
        .collect();
    let mut info = CorpusInfo {
        version: CORPUS_VERSION,
        split: split.to_owned(),
        fps: MODEL_FPS,
        skeleton: "SMPL male, mean shape".into(),
        clips: Vec::new(),
        rejects: Vec::new(),
    };
    let mut motions = Vec::new();
    for (row, r) in results {
        match r {
            Ok((m, q)) => {
                info.clips.push(ClipInfo {
                    name: Path::new(&row.file)
                        .file_name()
                        .map(|n| n.to_string_lossy().trim_end_matches(".gz").to_owned())
                        .unwrap_or_default(),
                    file: row.file.clone(),
                    dataset: row.dataset.clone(),
                    subject: row.subject.clone(),
                    description: row.description.clone(),
                    license: row.license.clone(),
                    source: format!(
                        "{} : {} @ {}",
                        row.source_repo, row.source_path, row.source_commit
                    ),
                    frames: m.len(),
                    retarget_error_deg: q,
                });
                motions.push(m);
            }
            Err(why) => info.rejects.push(Reject {
                file: row.file,
                reason: why.to_string(),
            }),
        }
    }
    Ok(Corpus { info, motions })
}
