//! The poser: the paper's Rotation Estimator and LSTM diffusion denoiser in candle, the noise
//! schedule and samplers, UWB-diffusion guidance, the offline and online drivers, training and
//! model files.

pub mod config;
pub mod contact_root;
pub mod kernels;
pub mod lstm;
pub mod networks;
pub mod rotations;
pub mod schedule;

pub use config::{Ablation, JointRotations, Objective, PoserConfig};
pub mod driver;
pub mod features;
pub mod frame_driver;
pub mod guidance;
pub mod heading_drift;
pub mod model;
pub mod online;
pub mod range_trust;
pub mod sampler;
pub mod smoothing;
pub mod stream;
pub mod train;
