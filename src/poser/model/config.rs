//! Sizes and settings of the poser networks, read from and written to a model's `config.json`.

use crate::settings::Named;
use serde::{Deserialize, Serialize};

/// Per-frame widths of the model's vectors (see `features`).
pub const MOTION_DIM: usize = 151;
pub const COND_DIM: usize = 178;
pub const IMU_DIM: usize = 132;
/// What the condition was before x_imu gained the fitted limb rows: older models' input weights
/// are this wide and load with zero columns for them.
pub const COND_DIM_BEFORE_LIMBS: usize = 154;
/// Width of the layout input: 12 points (layout and mirrored candidate) × 3.
pub const LAYOUT_DIM: usize = 36;
pub const BETA_DIM: usize = 10;
pub const ESTIMATOR_OUT: usize = 24;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoserConfig {
    /// "paper" or "compact" (or a custom name).
    pub preset: String,
    /// Width of the denoiser's embeddings and of its LSTM.
    pub latent: usize,
    pub denoiser_layers: usize,
    pub estimator_hidden: usize,
    pub estimator_layers: usize,
    /// Frames the denoiser predicts per window, and frames of history before them.
    pub window: usize,
    pub history: usize,
    /// Diffusion steps T of the training schedule ("sqrt").
    pub diffusion_steps: usize,
    pub denoiser_dropout: f32,
    pub estimator_dropout: f32,
    /// Which of the paper's variants (the file keeps it as its three flags, `use_uwb`,
    /// `use_spl` and `use_rotation_estimator`).
    #[serde(flatten, with = "ablation_flags")]
    pub ablation: Ablation,
    /// What the denoiser learns: the paper's diffusion model, or the deterministic regressor
    /// baseline of the same size.
    #[serde(default)]
    pub objective: Objective,
    /// The frame of x₀'s joint rotations: each joint's own, relative to its parent (SMPL's pose,
    /// the reference's), or relative to the root (TransPose's).
    #[serde(default)]
    pub joint_rotations: JointRotations,
    /// With root-relative rotations: x̂₀'s rows of the sensors' bones and the root are their
    /// measured orientations (from the condition) plus what the denoiser adds, a skip connection
    /// around the network, so it learns corrections to what the sensors say, not to copy them.
    #[serde(default)]
    pub sensor_skip: bool,
    /// The canonical layouts enter the Rotation Estimator already turned into the root's frame
    /// by the body's fit (`layout::body_fit`), so it corrects a rotation instead of finding one.
    #[serde(default)]
    pub body_fit_layout: bool,
    /// With the sensor skip: x̂₀'s rows of the thighs and upper arms are also a skip, the
    /// rotations the body's fit of the layout implies (`layout::body_fit`, knees and elbows as
    /// hinges) plus what the denoiser adds: the geometry the guidance finds by forward
    /// kinematics, handed to the network as the sensors' bones are.
    #[serde(default)]
    pub limb_fit_skip: bool,
}

/// Sizes that make no network, naming the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("model config: {0}")]
pub struct ConfigError(String);

/// The sizes a new model starts from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Preset {
    Paper,
    Compact,
    Tiny,
}

impl Named for Preset {
    const NAMES: &'static [(Self, &'static str, &'static str)] = &[
        (
            Preset::Compact,
            "compact",
            "the shipped size: latent 256, real time on a laptop CPU",
        ),
        (
            Preset::Paper,
            "paper",
            "the paper's: latent 512, LSTMs of 512",
        ),
        (Preset::Tiny, "tiny", "for tests"),
    ];
}

/// The ablation as model files write it: three flags, each implying the ones before.
mod ablation_flags {
    use super::Ablation;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    fn yes() -> bool {
        true
    }

    #[derive(Serialize, Deserialize)]
    struct Flags {
        /// `false`: the IMU-only baseline; UWB distances and layouts never reach the network.
        use_uwb: bool,
        /// `false`: "without SPL"; the distances reach the network, the layouts do not.
        #[serde(default = "yes")]
        use_spl: bool,
        /// `false`: "without Rotation Estimator"; the canonical layouts enter unoriented.
        #[serde(default = "yes")]
        use_rotation_estimator: bool,
    }

    pub fn serialize<S: Serializer>(a: &Ablation, s: S) -> Result<S::Ok, S::Error> {
        Flags {
            use_uwb: a.uses_uwb(),
            use_spl: a.uses_layouts(),
            use_rotation_estimator: *a == Ablation::Full,
        }
        .serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Ablation, D::Error> {
        let f = Flags::deserialize(d)?;
        Ok(match (f.use_uwb, f.use_spl, f.use_rotation_estimator) {
            (false, _, _) => Ablation::ImuOnly,
            (true, false, _) => Ablation::NoSpl,
            (true, true, false) => Ablation::NoRotationEstimator,
            (true, true, true) => Ablation::Full,
        })
    }
}

impl Ablation {
    /// Whether UWB distances reach the network.
    pub fn uses_uwb(self) -> bool {
        self != Ablation::ImuOnly
    }

    /// Whether the spatial layouts reach the network.
    pub fn uses_layouts(self) -> bool {
        self.uses_uwb() && self != Ablation::NoSpl
    }
}

/// The model variants of the paper's ablations.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Ablation {
    #[default]
    Full,
    NoSpl,
    NoRotationEstimator,
    ImuOnly,
}

/// What the denoiser is trained to do.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Objective {
    /// Predict x̂₀ from a noisy x_t at a diffusion step (the paper's model).
    #[default]
    Diffusion,
    /// Predict the motion from the condition and history alone: the network sees x_t = 0 at a
    /// fixed step token, so one pass is the answer (the same-size baseline of docs/method.md, "Ablations").
    Regression,
}

/// What x₀'s rows 1–23 hold (row 0 is the root's global orientation either way).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum JointRotations {
    /// Each joint's rotation relative to its parent.
    #[default]
    Local,
    /// Each joint's rotation in the root's frame, W₀⁻¹W_j. A sensor's bone is then the
    /// measured root-relative orientation itself, not a product with its unmeasured parents'.
    RootRelative,
}

impl Named for Ablation {
    const NAMES: &'static [(Self, &'static str, &'static str)] = &[
        (Ablation::Full, "full", "the whole model"),
        (
            Ablation::NoSpl,
            "no-spl",
            "the distances reach the network, the layouts do not",
        ),
        (
            Ablation::NoRotationEstimator,
            "no-rotation-estimator",
            "the canonical layouts enter unoriented",
        ),
        (Ablation::ImuOnly, "imu-only", "no UWB at all"),
    ];
}

impl Named for Objective {
    const NAMES: &'static [(Self, &'static str, &'static str)] = &[
        (
            Objective::Diffusion,
            "diffusion",
            "the paper's model: x̂₀ from a noisy x_t",
        ),
        (
            Objective::Regression,
            "regression",
            "the same network as a deterministic regressor",
        ),
    ];
}

impl Named for JointRotations {
    const NAMES: &'static [(Self, &'static str, &'static str)] = &[
        (
            JointRotations::Local,
            "local",
            "each joint relative to its parent (SMPL's)",
        ),
        (
            JointRotations::RootRelative,
            "root-relative",
            "each joint in the root's frame (TransPose's)",
        ),
    ];
}

impl PoserConfig {
    /// The paper's sizes: latent 512, denoiser LSTM 2×512, Rotation Estimator LSTM 3×512.
    pub fn paper() -> Self {
        PoserConfig {
            preset: "paper".into(),
            latent: 512,
            denoiser_layers: 2,
            estimator_hidden: 512,
            estimator_layers: 3,
            window: 170,
            history: 30,
            diffusion_steps: 50,
            denoiser_dropout: 0.4,
            estimator_dropout: 0.2,
            ablation: Ablation::Full,
            objective: Objective::Diffusion,
            joint_rotations: JointRotations::Local,
            sensor_skip: false,
            body_fit_layout: false,
            limb_fit_skip: false,
        }
    }

    /// Sized so a model trains on a 2-core laptop CPU in hours: latent 256, denoiser 2×256,
    /// estimator 2×128. Dropout is lower than the paper's because the model is smaller.
    pub fn compact() -> Self {
        PoserConfig {
            preset: "compact".into(),
            latent: 256,
            denoiser_layers: 2,
            estimator_hidden: 128,
            estimator_layers: 2,
            denoiser_dropout: 0.1,
            estimator_dropout: 0.1,
            ..Self::paper()
        }
    }

    /// A tiny configuration for tests.
    pub fn tiny() -> Self {
        PoserConfig {
            preset: "tiny".into(),
            latent: 32,
            denoiser_layers: 1,
            estimator_hidden: 16,
            estimator_layers: 1,
            window: 20,
            history: 6,
            diffusion_steps: 10,
            denoiser_dropout: 0.0,
            estimator_dropout: 0.0,
            ..Self::paper()
        }
    }

    pub fn with_ablation(self, ablation: Ablation) -> Self {
        PoserConfig { ablation, ..self }
    }

    /// For a regressor, the one step token its denoiser ever sees (the chain's noisiest, where
    /// x_t says nothing about x₀); its x_t is then always zero. `None` for a diffusion model.
    pub fn regression_step(&self) -> Option<usize> {
        (self.objective == Objective::Regression).then(|| self.diffusion_steps.max(1) - 1)
    }

    /// Whether the sizes make a network: every width, depth and window positive, the history
    /// shorter than the window, dropout a probability.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let positive = [
            ("latent", self.latent),
            ("denoiser_layers", self.denoiser_layers),
            ("estimator_hidden", self.estimator_hidden),
            ("estimator_layers", self.estimator_layers),
            ("window", self.window),
            ("diffusion_steps", self.diffusion_steps),
        ];
        if let Some((name, _)) = positive.iter().find(|(_, v)| *v == 0) {
            return Err(ConfigError(format!("`{name}` must be at least 1")));
        }
        if self.history >= self.window {
            return Err(ConfigError(format!(
                "`history` ({}) must be shorter than `window` ({})",
                self.history, self.window
            )));
        }
        for (name, p) in [
            ("denoiser_dropout", self.denoiser_dropout),
            ("estimator_dropout", self.estimator_dropout),
        ] {
            if !(0.0..1.0).contains(&p) {
                return Err(ConfigError(format!("`{name}` ({p}) must be in [0, 1)")));
            }
        }
        Ok(())
    }

    pub fn preset(preset: Preset) -> Self {
        match preset {
            Preset::Paper => Self::paper(),
            Preset::Compact => Self::compact(),
            Preset::Tiny => Self::tiny(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ablation_reads_and_writes_as_the_model_files_flags() {
        for dir in ["udp-compact", "udp-compact-imu"] {
            let path = format!(
                "{}/assets/models/{dir}/config.json",
                env!("CARGO_MANIFEST_DIR")
            );
            let file: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
            let cfg: PoserConfig = serde_json::from_value(file["config"].clone()).unwrap();
            let written: serde_json::Value =
                serde_json::from_str(&serde_json::to_string(&cfg).unwrap()).unwrap();
            assert_eq!(written, file["config"], "{dir}");
            let want = if dir.ends_with("imu") {
                Ablation::ImuOnly
            } else {
                Ablation::Full
            };
            assert_eq!(cfg.ablation, want);
        }
        for a in [
            Ablation::Full,
            Ablation::NoSpl,
            Ablation::NoRotationEstimator,
            Ablation::ImuOnly,
        ] {
            let cfg = PoserConfig::tiny().with_ablation(a);
            let back: PoserConfig =
                serde_json::from_value(serde_json::to_value(&cfg).unwrap()).unwrap();
            assert_eq!(back, cfg);
        }
        let bad = PoserConfig {
            history: 20,
            ..PoserConfig::tiny()
        };
        assert!(
            bad.validate()
                .unwrap_err()
                .to_string()
                .contains("`history`")
        );
        assert!(PoserConfig::compact().validate().is_ok());
    }
}
