//! Sensor signals: the [`SensorFrame`] every source of sensor data produces (synthesis from motion,
//! recordings, live streams), the noise models, and the root-relative normalisation.

pub mod estimate;
pub mod frame;
pub mod noise;
pub mod normalize;
pub mod synth;

pub use frame::{SampleOrigin, SampleOrigins, SensorFrame};
pub use noise::NoiseModel;
pub use synth::synthesize;

/// Standard gravity; accelerations enter the model divided by it (units of g).
pub const GRAVITY: f32 = 9.81;
