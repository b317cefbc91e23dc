//! The live path's clocks: the wall clock every capture, receive and pose-ready stamp is taken
//! on (Unix ns, as senders stamp their packets), and the process's CPU time for the session's
//! load figure.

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
