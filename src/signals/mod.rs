//! Sensor signals: the [`SensorFrame`] every source of sensor data produces (synthesis from motion,
//! recordings, live streams), the noise models, and the root-relative normalisation.

mod draws;
pub mod estimate;
pub mod frame;
pub mod noise;
pub mod normalize;
pub mod orientation_filter;
pub mod real_noise;
pub mod synth;

pub use frame::{SampleOrigin, SampleOrigins, SensorFrame};
pub use noise::{NoiseModel, REAL};
pub use synth::synthesize;

/// Standard gravity; accelerations enter the model divided by it (units of g).
pub const GRAVITY: f32 = 9.81;

/// The largest acceleration a sample may have, m/s²: 200 g, beyond the range of any IMU a person
/// wears. A larger (or non-finite) one is a broken sample, taken as missing wherever sensor data
/// enters (live streams, sensor files).
pub const MAX_ACCELERATION: f32 = 200.0 * GRAVITY;

/// Whether `q` is a rotation: finite and of unit length (a zero or subnormal quaternion
/// normalises to NaN).
pub fn is_rotation(q: glam::Quat) -> bool {
    q.is_finite() && (q.length_squared() - 1.0).abs() < 1e-3
}

/// Whether `a` is an acceleration a worn IMU can measure: finite and at most
/// [`MAX_ACCELERATION`].
pub fn is_acceleration(a: glam::Vec3) -> bool {
    a.is_finite() && a.length() <= MAX_ACCELERATION
}
