//! Sampling: the diffusion schedule, the DDPM and DDIM samplers with their guided refinement,
//! UWB-diffusion guidance (the distance, orientation and hinge terms, by forward kinematics in the
//! loop), each pair's trust for the noise-aware term, and the Gaussian smoothing the guidance and
//! the drivers share.

pub mod guidance;
pub mod range_trust;
pub mod sampler;
pub mod schedule;
pub mod smoothing;
