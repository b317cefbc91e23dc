//! A device's sequence numbers as a receiver keeps them, the way DTLS and IPsec do (RFC 6347
//! §4.1.2.6): the sender session's epoch, the highest sequence number taken in it and which of
//! the [`WINDOW`] before it were taken. A number taken before, one older than the window, or one
//! from an earlier epoch is a replay (or a duplicate) and is refused; a number inside the window
//! not yet taken is a late packet and is taken once.

/// How many sequence numbers behind the highest a late packet may be (a second of 60 Hz IMU
/// blocks; later than that no slot can use it).
pub const WINDOW: u32 = 64;

/// What a sequence number is against the window.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SeqCheck {
    /// Past the highest (or the first of a newer epoch): new.
    Ahead,
    /// Inside the window and not taken yet: a late packet.
    Fills,
    /// Taken before.
    Duplicate,
    /// Older than the window, or of an older epoch: a replay or a packet too late to tell.
    Stale,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SeqWindow {
    epoch: u64,
    top: u32,
    /// Bit i: sequence number `top - i` was taken.
    taken: u64,
}

impl SeqWindow {
    /// The window after the device's first packet.
    pub fn new(epoch: u64, sequence: u32) -> Self {
        SeqWindow {
            epoch,
            top: sequence,
            taken: 1,
        }
    }

    pub fn check(&self, epoch: u64, sequence: u32) -> SeqCheck {
        if epoch != self.epoch {
            return if epoch > self.epoch {
                SeqCheck::Ahead
            } else {
                SeqCheck::Stale
            };
        }
        if sequence > self.top {
            return SeqCheck::Ahead;
        }
        let behind = self.top - sequence;
        if behind >= WINDOW {
            SeqCheck::Stale
        } else if self.taken & (1 << behind) != 0 {
            SeqCheck::Duplicate
        } else {
            SeqCheck::Fills
        }
    }

    /// Takes `sequence` of `epoch`. Returns how many numbers a step ahead skipped (packets
    /// lost, unless they arrive late). A number the window calls stale starts it again there:
    /// an unsigned sender that restarted its numbers (a signed one's stale numbers are refused
    /// before they get here).
    pub fn take(&mut self, epoch: u64, sequence: u32) -> u32 {
        if epoch != self.epoch || self.check(epoch, sequence) == SeqCheck::Stale {
            *self = SeqWindow::new(epoch, sequence);
            return 0;
        }
        if sequence > self.top {
            let step = sequence - self.top;
            self.taken = if step >= WINDOW {
                0
            } else {
                self.taken << step
            } | 1;
            self.top = sequence;
            step - 1
        } else {
            self.taken |= 1 << (self.top - sequence);
            0
        }
    }

    /// What `sequence` of `epoch` was against the window, and how many numbers it skipped;
    /// taken.
    pub fn record(&mut self, epoch: u64, sequence: u32) -> (SeqCheck, u32) {
        let check = self.check(epoch, sequence);
        (check, self.take(epoch, sequence))
    }

    pub fn epoch(&self) -> u64 {
        self.epoch
    }

    pub fn top(&self) -> u32 {
        self.top
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use SeqCheck::*;

    #[test]
    fn duplicates_old_numbers_and_old_epochs_are_refused_late_ones_taken_once() {
        let mut w = SeqWindow::new(5, 100);
        assert_eq!(w.check(5, 100), Duplicate);
        assert_eq!(w.check(5, 101), Ahead);
        assert_eq!(w.take(5, 103), 2, "101 and 102 skipped");
        assert_eq!(w.check(5, 101), Fills);
        w.take(5, 101);
        assert_eq!(w.check(5, 101), Duplicate);
        assert_eq!(w.check(5, 102), Fills);
        assert_eq!(w.check(5, 103 - WINDOW + 1), Fills);
        assert_eq!(w.check(5, 103 - WINDOW), Stale);
        assert_eq!(w.check(5, 0), Stale);
        // a jump past the window forgets what it held
        w.take(5, 103 + 2 * WINDOW);
        assert_eq!(w.check(5, 103 + 2 * WINDOW - 1), Fills);
        assert_eq!(w.check(5, 103), Stale);
        // a new sender session starts its numbers again; the old one's are replays
        assert_eq!(w.check(4, 10_000), Stale);
        assert_eq!(w.check(6, 0), Ahead);
        w.take(6, 0);
        assert_eq!((w.epoch(), w.top()), (6, 0));
        assert_eq!(w.check(5, 103 + 2 * WINDOW + 1), Stale);
        assert_eq!(w.check(6, 0), Duplicate);
        // the top end of the numbers
        let mut w = SeqWindow::new(0, u32::MAX - 1);
        assert_eq!(w.take(0, u32::MAX), 0);
        assert_eq!(w.check(0, u32::MAX), Duplicate);
        assert_eq!(w.check(0, u32::MAX - 1), Duplicate);
    }
}
