//! A stream without UWB posed by the IMU-only model. The model a session starts with leans on
//! the ranges; without any it poses worse than one trained without them (`docs/imu-only.md`).
//! A session given an IMU-only model watches its first frames: if a second of them holds no
//! valid pair, it goes on with that model, says so, and marks the change in its recording.

use crate::signals::SensorFrame;

/// Frames without one valid pair after which a session takes the IMU-only model: a second at
/// 60 Hz, where UWB radios range at 10–20 Hz, so a stream with UWB shows a pair well within it.
pub const NO_UWB_FRAMES: u32 = 60;

/// Whether the stream carries UWB, decided once.
#[derive(Default)]
pub(super) struct UwbWatch {
    without: u32,
    decided: bool,
}

impl UwbWatch {
    /// Takes a frame (not a gap); true once, at the frame that decides the stream has no UWB.
    pub(super) fn decides_none(&mut self, f: &SensorFrame) -> bool {
        if self.decided {
            return false;
        }
        if f.valid_pairs() > 0 {
            self.decided = true;
            return false;
        }
        self.without += 1;
        self.decided = self.without >= NO_UWB_FRAMES;
        self.decided
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::sensors::NUM_PAIRS;

    #[test]
    fn a_second_without_a_pair_decides_once_and_one_pair_keeps_the_model() {
        let none = SensorFrame::empty(0.0);
        let mut watch = UwbWatch::default();
        let decided: Vec<bool> = (0..2 * NO_UWB_FRAMES)
            .map(|_| watch.decides_none(&none))
            .collect();
        assert_eq!(decided.iter().filter(|d| **d).count(), 1);
        assert!(decided[NO_UWB_FRAMES as usize - 1]);
        let mut ranged = SensorFrame::empty(0.0);
        ranged.uwb_valid = [true; NUM_PAIRS];
        let mut watch = UwbWatch::default();
        assert!(!watch.decides_none(&none));
        assert!(!watch.decides_none(&ranged));
        assert!((0..2 * NO_UWB_FRAMES).all(|_| !watch.decides_none(&none)));
    }
}
