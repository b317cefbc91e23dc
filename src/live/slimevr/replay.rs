//! A recording played as six SlimeVR trackers send (`replay --as slimevr`): one socket per
//! tracker, each shaking hands as the firmware does and waiting for the server's reply, then
//! announcing its sensor with its body position (so the server assigns it without a map), and
//! sending each frame's rotation and acceleration as one bundle. A tracker can be cut off for a
//! while ([`Outage`]); it comes back with a new handshake, as a tracker that lost its network
//! does. There is no UWB in a SlimeVR set.

use super::packets::{self, Handshake, tracker};
use crate::body::sensors::{NUM_SENSORS, SENSOR_NAMES};
use crate::live::replay::ReplayStats;
use crate::signals::SensorFrame;
use glam::Quat;
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

/// How long a tracker waits for the server's handshake reply before it gives up.
const HANDSHAKE_WAIT: Duration = Duration::from_secs(5);
/// The SlimeVR body position each site announces (lower arms, lower legs, head, hip).
const SITE_POSITIONS: [u8; NUM_SENSORS] = [13, 14, 9, 10, 1, 6];
/// ICM-45686, the IMU of current SlimeVR boards.
const IMU_TYPE: u8 = 16;

/// One tracker silent from `from_s` to `to_s` seconds into the recording.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Outage {
    pub site: usize,
    pub from_s: f64,
    pub to_s: f64,
}

impl std::str::FromStr for Outage {
    type Err = crate::settings::BadValue;

    /// `SITE@FROM-TO` in seconds, e.g. `lk@2-3.5`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || crate::settings::BadValue::new(s, "SITE@FROM-TO in seconds (e.g. lk@2-3.5)");
        let (site, span) = s.split_once('@').ok_or_else(bad)?;
        let site = SENSOR_NAMES
            .iter()
            .position(|n| *n == site)
            .ok_or_else(bad)?;
        let (a, b) = span.split_once('-').ok_or_else(bad)?;
        let (from_s, to_s): (f64, f64) =
            (a.parse().map_err(|_| bad())?, b.parse().map_err(|_| bad())?);
        if !(from_s.is_finite() && to_s > from_s) {
            return Err(bad());
        }
        Ok(Outage { site, from_s, to_s })
    }
}

struct Tracker {
    sock: UdpSocket,
    handshake: Handshake,
    number: i64,
    connected: bool,
}

impl Tracker {
    fn send(&mut self, datagram: &[u8], to: SocketAddr) -> std::io::Result<()> {
        self.sock.send_to(datagram, to)?;
        Ok(())
    }

    fn next(&mut self) -> i64 {
        self.number += 1;
        self.number
    }

    /// Shakes hands, waiting for the reply when `wait`, then announces the sensor.
    fn connect(&mut self, site: usize, to: SocketAddr, wait: bool) -> std::io::Result<()> {
        self.number = 0;
        let hello = tracker::handshake(&self.handshake);
        self.send(&hello, to)?;
        if wait {
            let start = Instant::now();
            let mut buf = [0u8; 128];
            loop {
                match self.sock.recv_from(&mut buf) {
                    Ok((n, _)) if buf[..n].starts_with(packets::HANDSHAKE_REPLY) => break,
                    Ok(_) => {}
                    Err(e) if start.elapsed() >= HANDSHAKE_WAIT => {
                        return Err(std::io::Error::new(
                            e.kind(),
                            format!("no SlimeVR server answered at {to} ({e})"),
                        ));
                    }
                    // the firmware says hello again every second until it is answered
                    Err(_) => self.send(&hello, to)?,
                }
            }
        }
        let n = self.next();
        self.send(
            &tracker::sensor_info(n, 0, IMU_TYPE, SITE_POSITIONS[site]),
            to,
        )?;
        let n = self.next();
        self.send(&tracker::feature_flags(n), to)?;
        let n = self.next();
        self.send(&tracker::battery(n, 3.9, 0.8), to)?;
        self.connected = true;
        Ok(())
    }
}

/// Sends frames as they are handed over, at `rate` × real time.
pub struct SlimeReplayer {
    trackers: Vec<Tracker>,
    to: SocketAddr,
    rate: f64,
    outage: Option<Outage>,
    t0: Option<f64>,
    start: Instant,
    stats: ReplayStats,
}

/// The firmware's z-up world from ultrapose's y-up one (the inverse of the server's turn).
fn y_up_to_z_up() -> Quat {
    Quat::from_rotation_x(std::f32::consts::FRAC_PI_2)
}

impl SlimeReplayer {
    /// Six trackers connected to the server at `to`.
    pub fn connect(to: SocketAddr, rate: f64, outage: Option<Outage>) -> std::io::Result<Self> {
        let mut trackers = Vec::new();
        for site in 0..NUM_SENSORS {
            let sock = UdpSocket::bind(if to.is_ipv4() { "0.0.0.0:0" } else { "[::]:0" })?;
            sock.set_read_timeout(Some(Duration::from_millis(250)))?;
            let mut t = Tracker {
                sock,
                handshake: Handshake {
                    board: 9,
                    imu: IMU_TYPE as i32,
                    mcu: 2,
                    protocol: 22,
                    firmware: "0.6.0".into(),
                    // locally administered MACs, one per site
                    mac: [0x02, 0x55, 0x50, 0x00, 0x00, site as u8],
                },
                number: 0,
                connected: false,
            };
            t.connect(site, to, true)?;
            trackers.push(t);
        }
        Ok(SlimeReplayer {
            trackers,
            to,
            rate,
            outage,
            t0: None,
            start: Instant::now(),
            stats: ReplayStats::default(),
        })
    }

    /// Sends frame `f` at its time: each worn sensor's rotation and acceleration as a bundle.
    pub fn push(&mut self, f: &SensorFrame) -> std::io::Result<()> {
        let t0 = *self.t0.get_or_insert(f.time);
        let t = f.time - t0;
        let due = Duration::from_secs_f64((t / self.rate).max(0.0));
        if let Some(wait) = due.checked_sub(self.start.elapsed()) {
            std::thread::sleep(wait);
        }
        let to = self.to;
        for (site, tr) in self.trackers.iter_mut().enumerate() {
            let out = self
                .outage
                .is_some_and(|o| o.site == site && (o.from_s..o.to_s).contains(&t));
            if out {
                tr.connected = false;
                self.stats.dropped += 1;
                continue;
            }
            if !tr.connected {
                // back on the network: it shakes hands again, the server still listening
                tr.connect(site, to, false)?;
            }
            // drain the server's heartbeats
            tr.sock.set_nonblocking(true)?;
            let mut buf = [0u8; 128];
            while tr.sock.recv_from(&mut buf).is_ok() {}
            tr.sock.set_nonblocking(false)?;
            if !f.imu_valid[site] {
                continue;
            }
            let q = f.ori[site];
            let inner = [
                tracker::rotation(0, 0, y_up_to_z_up() * q),
                tracker::acceleration(0, 0, q.inverse() * f.acc[site]),
            ];
            let n = tr.next();
            tr.send(&tracker::bundle(n, &inner), to)?;
            self.stats.sent += 1;
        }
        Ok(())
    }

    pub fn finish(self) -> ReplayStats {
        self.stats
    }
}
