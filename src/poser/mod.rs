//! The poser, in the rooms of the method: the model (`model`: the Rotation Estimator and the LSTM
//! diffusion denoiser, model files), sampling (`sampling`: schedule, samplers, UWB-diffusion
//! guidance), the drivers that turn sensor frames into poses (`drive`: offline and online), and
//! training (`train`).

pub mod drive;
pub mod model;
pub mod sampling;
pub mod train;
