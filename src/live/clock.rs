//! The live path's clocks: the wall clock every capture, receive and pose-ready stamp is taken
//! on (Unix ns, as senders stamp their packets), the session's clock that says which capture
//! times a stream can have, and the process's CPU time for the session's load figure.

use std::time::{SystemTime, UNIX_EPOCH};

/// Now on the wall clock, Unix ns.
pub fn unix_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// CPU seconds this process has used (user + system, from /proc on Linux; 0 elsewhere).
pub fn cpu_seconds() -> f64 {
    std::fs::read_to_string("/proc/self/stat")
        .ok()
        .and_then(|s| {
            let f: Vec<&str> = s.rsplit(')').next()?.split_whitespace().collect();
            let ticks = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
            Some(ticks / 100.0)
        })
        .unwrap_or(0.0)
}

/// A capture time may lie this far ahead of the session's clock (a sender whose clock runs a
/// little fast) and be fused; further ahead it is off the clock.
pub const AHEAD_NS: i128 = 500_000_000;
/// A capture time may lie this far behind the session's clock; later than that no slot could
/// use it, and a capture time further back is a clock that stepped.
pub const BEHIND_NS: i128 = 2_000_000_000;
/// With no IMU packet on the session's clock for this long (receive time) while IMU packets off
/// it arrive, the senders' clock has stepped (a reset, a clock set): the next one re-anchors it.
pub const REANCHOR_AFTER_NS: u64 = 250_000_000;
/// How fast the clock offset may creep upwards, per ns received: two crystals drift apart by tens
/// of ppm.
const DRIFT: f64 = 1e-4;

/// The session's clock: where slot 0 lies on the senders' clock, and what receive time means on
/// it. The offset (receive − capture) is the least one the anchoring device's packets have shown
/// (the packet least delayed on its way), allowed to creep up by [`DRIFT`]: so no packet can move
/// the clock ahead, and a sender's packets are never ahead of it.
#[derive(Clone, Copy, Debug)]
pub(super) struct SessionClock {
    /// Capture time of slot 0 (may lie before the epoch after a re-anchor).
    pub(super) t0: i128,
    offset: i128,
    /// When the offset was last seen (receive ns).
    offset_at: u64,
    anchor: u16,
    /// When the last IMU packet on the clock arrived (receive ns).
    pub(super) last_on_clock: u64,
}

impl SessionClock {
    /// Anchored on an IMU packet of `device` captured at `capture` and received at `receive`,
    /// with slot 0 at `t0` on the senders' clock.
    pub(super) fn anchored(device: u16, capture: u64, receive: u64, t0: i128) -> Self {
        SessionClock {
            t0,
            offset: receive as i128 - capture as i128,
            offset_at: receive,
            anchor: device,
            last_on_clock: receive,
        }
    }

    fn offset(&self, receive: u64) -> i128 {
        self.offset + (receive.saturating_sub(self.offset_at) as f64 * DRIFT) as i128
    }

    /// The capture time the senders' clock shows at `receive`.
    pub(super) fn now(&self, receive: u64) -> i128 {
        receive as i128 - self.offset(receive)
    }

    pub(super) fn on_clock(&self, capture: u64, receive: u64) -> bool {
        let off = capture as i128 - self.now(receive);
        (-BEHIND_NS..=AHEAD_NS).contains(&off)
    }

    pub(super) fn observe(&mut self, device: u16, capture: u64, receive: u64) {
        if device == self.anchor && receive >= self.offset_at {
            self.offset = self.offset(receive).min(receive as i128 - capture as i128);
            self.offset_at = receive;
        }
    }
}
