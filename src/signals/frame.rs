//! One 60 Hz frame of the six sensors.

use crate::body::sensors::{NUM_PAIRS, NUM_SENSORS, PAIRS};
use glam::{Quat, Vec3};

/// How one sample of a frame came to be: measured for it, or made up by the receiver from the
/// samples around it (right for the poser's input, but not a measurement).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum SampleOrigin {
    /// Not recorded (files from before, synthesized data).
    #[default]
    Unknown = 0,
    /// A sample taken at the frame's time (IMU: within a millisecond; UWB: within the frame).
    Measured = 1,
    /// Between the samples before and after it (IMU).
    Interpolated = 2,
    /// The nearest or latest sample repeated.
    Held = 3,
    /// None: the frame has no value there.
    Missing = 4,
}

impl SampleOrigin {
    pub const ALL: [SampleOrigin; 5] = [
        SampleOrigin::Unknown,
        SampleOrigin::Measured,
        SampleOrigin::Interpolated,
        SampleOrigin::Held,
        SampleOrigin::Missing,
    ];

    /// The origin a stored byte names (an unknown value reads as unknown).
    pub fn from_byte(b: u8) -> Self {
        Self::ALL.get(b as usize).copied().unwrap_or_default()
    }

    pub fn name(self) -> &'static str {
        match self {
            SampleOrigin::Unknown => "unknown",
            SampleOrigin::Measured => "measured",
            SampleOrigin::Interpolated => "interpolated",
            SampleOrigin::Held => "held",
            SampleOrigin::Missing => "missing",
        }
    }
}

/// The origin of every sample of one frame: each sensor's IMU sample, each pair's distance.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SampleOrigins {
    pub imu: [SampleOrigin; NUM_SENSORS],
    pub uwb: [SampleOrigin; NUM_PAIRS],
}

/// How many of a recording's samples were measured, interpolated, held or missing.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct OriginCounts {
    /// By [`SampleOrigin`] (its byte), IMU samples and UWB distances.
    pub imu: [u64; 5],
    pub uwb: [u64; 5],
}

impl OriginCounts {
    pub fn add(&mut self, o: Option<&SampleOrigins>) {
        if let Some(o) = o {
            o.imu.iter().for_each(|&x| self.imu[x as usize] += 1);
            o.uwb.iter().for_each(|&x| self.uwb[x as usize] += 1);
        }
    }

    /// `"1200 measured, 30 interpolated, 2 held, 0 missing"` for the IMU and the UWB, where the
    /// file said any.
    pub fn lines(&self) -> Option<(String, String)> {
        let line = |c: &[u64; 5]| {
            SampleOrigin::ALL[1..]
                .iter()
                .map(|o| format!("{} {}", c[*o as usize], o.name()))
                .collect::<Vec<_>>()
                .join(", ")
        };
        (self.imu.iter().sum::<u64>() > 0).then(|| (line(&self.imu), line(&self.uwb)))
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorFrame {
    /// Capture time in seconds.
    pub time: f64,
    /// Global sensor orientations (sensor frame → world, Y up).
    pub ori: [Quat; NUM_SENSORS],
    /// Global accelerations, gravity removed, m/s².
    pub acc: [Vec3; NUM_SENSORS],
    /// Whether each sensor's orientation and acceleration are real (false: missing or rejected).
    pub imu_valid: [bool; NUM_SENSORS],
    /// UWB distances in metres, in [`PAIRS`] order; 0 where invalid.
    pub dist: [f32; NUM_PAIRS],
    pub uwb_valid: [bool; NUM_PAIRS],
}

impl SensorFrame {
    pub fn empty(time: f64) -> Self {
        SensorFrame {
            time,
            ori: [Quat::IDENTITY; NUM_SENSORS],
            acc: [Vec3::ZERO; NUM_SENSORS],
            imu_valid: [false; NUM_SENSORS],
            dist: [0.0; NUM_PAIRS],
            uwb_valid: [false; NUM_PAIRS],
        }
    }

    /// The full symmetric 6×6 distance matrix (zero diagonal, zero where invalid).
    pub fn distance_matrix(&self) -> [[f32; NUM_SENSORS]; NUM_SENSORS] {
        let mut m = [[0.0; NUM_SENSORS]; NUM_SENSORS];
        for (k, &(i, j)) in PAIRS.iter().enumerate() {
            let d = if self.uwb_valid[k] { self.dist[k] } else { 0.0 };
            m[i][j] = d;
            m[j][i] = d;
        }
        m
    }

    /// How far the distances between sensor sites at `sites` are from the measured ones,
    /// |d̂ − d| (m), for each valid pair: what the guidance minimises and the views colour.
    pub fn uwb_violations(&self, sites: &[Vec3; NUM_SENSORS]) -> [Option<f32>; NUM_PAIRS] {
        let d = crate::body::sensors::site_distances(sites);
        std::array::from_fn(|k| self.uwb_valid[k].then(|| (d[k] - self.dist[k]).abs()))
    }

    pub fn valid_pairs(&self) -> usize {
        self.uwb_valid.iter().filter(|v| **v).count()
    }

    /// The valid pairs that hold a new sample, not `before`'s again: sample-and-hold (the 20 Hz
    /// UWB of a 60 Hz stream, the live fuser's hold) repeats a distance bit for bit, where a new
    /// measurement practically never does.
    pub fn fresh_pairs(&self, before: Option<&SensorFrame>) -> [bool; NUM_PAIRS] {
        std::array::from_fn(|k| {
            self.uwb_valid[k]
                && !before.is_some_and(|b| {
                    b.uwb_valid[k] && b.dist[k].to_bits() == self.dist[k].to_bits()
                })
        })
    }

    /// A frame with any non-finite value marked invalid (and zeroed) rather than passed on.
    /// Returns the frame and whether anything was rejected.
    pub fn sanitized(mut self) -> (Self, bool) {
        let mut rejected = false;
        for s in 0..NUM_SENSORS {
            let ok = self.ori[s].is_finite()
                && self.acc[s].is_finite()
                && (self.ori[s].length() - 1.0).abs() < 0.1
                && self.acc[s].length() < 2000.0;
            if !ok && self.imu_valid[s] {
                rejected = true;
            }
            if !ok {
                self.ori[s] = Quat::IDENTITY;
                self.acc[s] = Vec3::ZERO;
                self.imu_valid[s] = false;
            } else {
                self.ori[s] = self.ori[s].normalize();
            }
        }
        for k in 0..NUM_PAIRS {
            // a body is at most a few metres across; anything else is a ranging error
            let ok = self.dist[k].is_finite() && (0.0..=5.0).contains(&self.dist[k]);
            if !ok && self.uwb_valid[k] {
                rejected = true;
            }
            if !ok || !self.uwb_valid[k] {
                self.dist[k] = 0.0;
                self.uwb_valid[k] = false;
            }
        }
        (self, rejected)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sanitizing_marks_bad_values_invalid() {
        let mut f = SensorFrame::empty(0.0);
        f.imu_valid = [true; NUM_SENSORS];
        f.uwb_valid = [true; NUM_PAIRS];
        f.dist = [0.5; NUM_PAIRS];
        f.acc[2] = Vec3::new(f32::NAN, 0.0, 0.0);
        f.dist[7] = f32::INFINITY;
        f.dist[3] = -0.2;
        let (g, rejected) = f.sanitized();
        assert!(rejected);
        assert!(!g.imu_valid[2] && g.acc[2] == Vec3::ZERO);
        assert!(g.imu_valid[1]);
        assert!(!g.uwb_valid[7] && g.dist[7] == 0.0);
        assert!(!g.uwb_valid[3]);
        assert_eq!(g.valid_pairs(), 13);
        let m = g.distance_matrix();
        assert_eq!(m[0][1], 0.5);
        assert_eq!(m[1][0], 0.5);
        assert_eq!(m[0][0], 0.0);
    }
}
