//! The model: the paper's networks in candle (`networks`: the Rotation Estimator and the LSTM
//! denoiser; `lstm`, and the batch-1 `kernels` they run on), the same networks one frame at a time
//! (`stream`), the motion and condition vectors they read and write (`features`, `rotations`),
//! their sizes (`config`), and model directories: `assets/models/<name>/model.safetensors`
//! (weights by name) and `config.json` (sizes, sampling defaults, and how the model was trained).

pub mod config;
pub mod features;
pub mod kernels;
pub mod lstm;
pub mod networks;
pub mod rotations;
pub mod stream;

use self::config::{COND_DIM, COND_DIM_BEFORE_LIMBS, PoserConfig};
use self::features::LIMB_OFFSET;
use self::networks::PoserNet;
use crate::settings::SampleSettings;
use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Where the README's main command finds its model.
pub const DEFAULT_MODEL: &str = "assets/models/udp-compact";
/// The shipped model for sensor sets without UWB (SlimeVR and most hobby sets): the default
/// one's denoiser trained on without the ranges.
pub const IMU_ONLY_MODEL: &str = "assets/models/udp-compact-imu";

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainingRecord {
    pub corpus: String,
    pub corpus_sha256: String,
    pub corpus_minutes: f32,
    /// Licences of the training data, with minutes each.
    pub licences: Vec<(String, f32)>,
    pub weights_licence: String,
    pub noise: String,
    #[serde(default)]
    pub sampling: String,
    pub epochs: usize,
    pub steps: usize,
    pub batch: usize,
    pub seconds: f64,
    pub tokens_per_second: f64,
    pub git_commit: String,
    /// The last validation report, as the eval command writes it.
    pub validation: Option<serde_json::Value>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelInfo {
    pub name: String,
    pub config: PoserConfig,
    /// Sampling settings the model was validated with; the commands' defaults.
    pub sampling: SampleSettings,
    pub training: TrainingRecord,
}

/// The model that poses a session or recording without UWB: the shipped IMU-only model where
/// `model` is the default one (and the IMU-only one is there), else `model`.
pub fn model_without_uwb(model: &Path) -> PathBuf {
    let shipped = crate::assets::resolve(Path::new(IMU_ONLY_MODEL));
    if model == Path::new(DEFAULT_MODEL) && shipped.join("config.json").exists() {
        PathBuf::from(IMU_ONLY_MODEL)
    } else {
        model.to_owned()
    }
}

pub struct LoadedModel {
    pub dir: PathBuf,
    pub info: ModelInfo,
    pub varmap: VarMap,
    pub net: PoserNet,
}

/// A model directory that cannot be read or written, naming the file and what was wrong.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("{}: {msg}", file.display())]
    File { file: PathBuf, msg: String },
    /// The networks could not be built for the configuration.
    #[error("model network: {0}")]
    Network(#[from] candle_core::Error),
}

fn err(file: &Path, msg: impl std::fmt::Display) -> ModelError {
    ModelError::File {
        file: file.to_owned(),
        msg: msg.to_string(),
    }
}

impl LoadedModel {
    /// A freshly initialised model.
    pub fn init(
        name: &str,
        config: PoserConfig,
        sampling: SampleSettings,
    ) -> Result<Self, ModelError> {
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        let net = PoserNet::new(vb, &config)?;
        Ok(LoadedModel {
            dir: PathBuf::new(),
            info: ModelInfo {
                name: name.to_owned(),
                config,
                sampling,
                training: TrainingRecord::default(),
            },
            varmap,
            net,
        })
    }

    /// Loads a model directory (a shipped one such as [`DEFAULT_MODEL`] from wherever the binary
    /// runs, see `assets`).
    pub fn load(dir: &Path) -> Result<Self, ModelError> {
        Self::load_with(dir, |_| {})
    }

    /// Loads the model in `dir` as the ablation `ablation` of its configuration: the weights
    /// the ablation has (the denoiser's) from the file, the rest dropped. The start of an
    /// ablation trained on from a full model.
    pub fn load_as(dir: &Path, ablation: config::Ablation) -> Result<Self, ModelError> {
        Self::load_with(dir, |c| *c = c.clone().with_ablation(ablation))
    }

    fn load_with(dir: &Path, edit: impl FnOnce(&mut PoserConfig)) -> Result<Self, ModelError> {
        let dir = &crate::assets::resolve(dir);
        let cfg_path = dir.join("config.json");
        let text = std::fs::read_to_string(&cfg_path)
            .map_err(|e| err(&cfg_path, format!("cannot read model config: {e}")))?;
        let mut info: ModelInfo = serde_json::from_str(&text)
            .map_err(|e| err(&cfg_path, format!("not a model config: {e}")))?;
        info.sampling.validate().map_err(|e| err(&cfg_path, e))?;
        info.config.validate().map_err(|e| err(&cfg_path, e))?;
        edit(&mut info.config);
        let mut model = Self::init(&info.name, info.config.clone(), info.sampling.clone())?;
        model.info = info;
        let weights = dir.join("model.safetensors");
        load_weights(&model.varmap, &weights)
            .map_err(|e| err(&weights, format!("cannot load weights: {e}")))?;
        model
            .flush_subnormal_weights()
            .map_err(|e| err(&weights, format!("cannot read weights: {e}")))?;
        model.dir = dir.to_owned();
        Ok(model)
    }

    /// Sets weights below the normal f32 range to zero. Weight decay drives the weights of inputs
    /// that training always shows as zero (the β channels) into the subnormal range, where each
    /// multiply takes a microcode assist: the condition embedding ran 20× slower than its
    /// neighbours. What is dropped is below 1.2e-38 per weight.
    fn flush_subnormal_weights(&self) -> candle_core::Result<()> {
        for var in self.varmap.all_vars() {
            let v = var.as_tensor().flatten_all()?.to_vec1::<f32>()?;
            if v.iter().any(|x| x.is_subnormal()) {
                let flushed: Vec<f32> = v
                    .iter()
                    .map(|&x| if x.is_subnormal() { 0.0 } else { x })
                    .collect();
                var.set(&Tensor::from_vec(flushed, var.shape(), var.device())?)?;
            }
        }
        Ok(())
    }

    pub fn save(&self, dir: &Path) -> Result<(), ModelError> {
        std::fs::create_dir_all(dir).map_err(|e| err(dir, e))?;
        let weights = dir.join("model.safetensors");
        replace_file(&weights, |tmp| {
            self.varmap
                .save(tmp)
                .map_err(|e| std::io::Error::other(e.to_string()))
        })?;
        self.save_config(dir)
    }

    /// Rewrites only `config.json` (the weights stay as they are).
    pub fn save_config(&self, dir: &Path) -> Result<(), ModelError> {
        let cfg = serde_json::to_string_pretty(&self.info).map_err(|e| err(dir, e))? + "\n";
        replace_file(&dir.join("config.json"), |tmp| std::fs::write(tmp, &cfg))
    }
}

/// Sets every variable of `varmap` from the tensor of its name in the safetensors file `path`
/// (older models' condition inputs widened: [`widened`]).
fn load_weights(varmap: &VarMap, path: &Path) -> candle_core::Result<()> {
    let mut saved = candle_core::safetensors::load(path, &Device::Cpu)?;
    for (name, var) in varmap.data().lock().expect("not poisoned").iter() {
        let t = saved
            .remove(name)
            .ok_or_else(|| candle_core::Error::Msg(format!("no tensor {name}")))?;
        var.set(&widened(t, var.dims())?)
            .map_err(|e| candle_core::Error::Msg(format!("{name}: {e}")))?;
    }
    Ok(())
}

/// A saved tensor `t` for a variable of shape `dims`: itself, or, for the condition's input
/// layers of a model saved before x_imu gained the fitted limb rows ([`COND_DIM_BEFORE_LIMBS`]
/// wide), with zero columns for those rows, so the model poses as it did (and its optimizer's
/// moments resume).
pub(crate) fn widened(t: Tensor, dims: &[usize]) -> candle_core::Result<Tensor> {
    match (t.dims(), dims) {
        (&[rows, COND_DIM_BEFORE_LIMBS], &[_, COND_DIM]) => Tensor::cat(
            &[
                &t.narrow(1, 0, LIMB_OFFSET)?,
                &Tensor::zeros(
                    (rows, COND_DIM - COND_DIM_BEFORE_LIMBS),
                    t.dtype(),
                    t.device(),
                )?,
                &t.narrow(1, LIMB_OFFSET, COND_DIM_BEFORE_LIMBS - LIMB_OFFSET)?,
            ],
            1,
        ),
        _ => Ok(t),
    }
}

/// Writes `path` through its temporary ([`crate::staged`]), errors naming the file: a run killed
/// mid-write leaves the previous file intact.
pub fn replace_file<E: std::fmt::Display + From<std::io::Error>>(
    path: &Path,
    write: impl FnOnce(&Path) -> Result<(), E>,
) -> Result<(), ModelError> {
    crate::staged::replace_file(path, write).map_err(|e| err(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_model_saved_before_the_fitted_limb_rows_loads_with_zero_columns_for_them() {
        let dir = tempfile::tempdir().unwrap();
        let model =
            LoadedModel::init("old", PoserConfig::tiny(), SampleSettings::default()).unwrap();
        model.save(dir.path()).unwrap();
        // the weights as an older model has them: the condition's input layers without the
        // limb columns
        let limbs = COND_DIM - COND_DIM_BEFORE_LIMBS;
        let after = LIMB_OFFSET + limbs;
        let conditioned = |t: &Tensor| t.dims().len() == 2 && t.dims()[1] == COND_DIM;
        let path = dir.path().join("model.safetensors");
        let mut old = candle_core::safetensors::load(&path, &Device::Cpu).unwrap();
        let mut narrowed = 0;
        for t in old.values_mut().filter(|t| conditioned(t)) {
            let keep = [
                t.narrow(1, 0, LIMB_OFFSET),
                t.narrow(1, after, COND_DIM - after),
            ];
            *t = Tensor::cat(&keep.map(Result::unwrap), 1).unwrap();
            narrowed += 1;
        }
        assert_eq!(
            narrowed, 2,
            "the condition embedding and the estimator's first layer"
        );
        candle_core::safetensors::save(&old, &path).unwrap();
        let loaded = LoadedModel::load(dir.path()).unwrap();
        let max = |t: Tensor| {
            t.abs()
                .unwrap()
                .max_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap()
        };
        let before = model.varmap.data().lock().unwrap();
        for (name, var) in loaded.varmap.data().lock().unwrap().iter() {
            let (got, want) = (var.as_tensor(), before[name].as_tensor());
            if conditioned(got) {
                assert_eq!(
                    max(got.narrow(1, LIMB_OFFSET, limbs).unwrap()),
                    0.0,
                    "{name}"
                );
                for (at, len) in [(0, LIMB_OFFSET), (after, COND_DIM - after)] {
                    let d = got.narrow(1, at, len).unwrap() - want.narrow(1, at, len).unwrap();
                    assert_eq!(max(d.unwrap()), 0.0, "{name}");
                }
            }
        }
    }
}
