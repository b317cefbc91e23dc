//! The replay sender: streams a recording's sensor data over UDP in our wire format (or as Xsens
//! relay datagrams), at any rate, with optional loss, jitter and reordering, so the whole live
//! path can be exercised without hardware. Capture times are the sender's wall clock (Unix ns).
//! The first frame is always delivered, so the receiver's clock starts on frame 0.

use super::clock::unix_ns;
use super::protocol::{ImuSample, Packet, Payload, SessionKey, UwbSample, encode};
use crate::body::sensors::{NUM_PAIRS, NUM_SENSORS, PAIRS};
use crate::record::Recording;
use crate::signals::SensorFrame;
use rand::{Rng, SeedableRng, rngs::StdRng};
use rand_distr::{Distribution, Normal};
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

pub const IMU_DEVICE: u16 = 1;
pub const UWB_DEVICE: u16 = 2;

#[derive(Clone, Copy, Debug, Default)]
pub struct Impairments {
    pub loss: f64,
    pub jitter_ms: f64,
    pub reorder: f64,
    pub seed: u64,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ReplayStats {
    pub sent: u64,
    pub dropped: u64,
    pub reordered: u64,
}

/// The datagrams of frame `k`, stamped with its capture time offset from the first frame (ns).
fn frame_packets(k: usize, f: &SensorFrame, t0: f64, uwb_every: usize) -> Vec<Packet> {
    let t = ((f.time - t0) * 1e9).round() as u64;
    let mut out = Vec::new();
    let samples: Vec<ImuSample> = (0..NUM_SENSORS)
        .filter(|&s| f.imu_valid[s])
        .map(|s| ImuSample {
            sensor: s as u8,
            status: 0,
            orientation: f.ori[s],
            acceleration: f.acc[s],
            gyro: None,
            battery_percent: None,
        })
        .collect();
    if !samples.is_empty() {
        out.push(Packet {
            device: IMU_DEVICE,
            epoch: 0,
            sequence: k as u32,
            capture_ns: t,
            payload: Payload::Imu { flags: 0, samples },
        });
    }
    if k % uwb_every.max(1) == 0 {
        let samples: Vec<UwbSample> = (0..NUM_PAIRS)
            .filter(|&p| f.uwb_valid[p])
            .map(|p| UwbSample {
                a: PAIRS[p].0 as u8,
                b: PAIRS[p].1 as u8,
                quality: 255,
                valid: true,
                distance_m: f.dist[p],
            })
            .collect();
        out.push(Packet {
            device: UWB_DEVICE,
            epoch: 0,
            sequence: (k / uwb_every.max(1)) as u32,
            capture_ns: t,
            payload: Payload::Uwb { samples },
        });
    }
    out
}

/// A datagram waiting for its send time (ms after the start); ordered by that time, then by when
/// it was scheduled.
struct Due(f64, u64, Packet);

impl PartialEq for Due {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o).is_eq()
    }
}
impl Eq for Due {}
impl PartialOrd for Due {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Due {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&o.0).then(self.1.cmp(&o.1))
    }
}

/// Sends frames as they are handed over, so a recording of any length replays in bounded memory.
/// `rate` 2.0 plays twice as fast.
pub struct Replayer {
    sock: UdpSocket,
    to: SocketAddr,
    rate: f64,
    uwb_every: usize,
    imp: Impairments,
    rng: StdRng,
    jitter: Normal<f64>,
    stats: ReplayStats,
    /// Datagrams scheduled but not yet sent (a frame and a half at most, plus jitter).
    queue: std::collections::BinaryHeap<std::cmp::Reverse<Due>>,
    scheduled: u64,
    frames: usize,
    t0: Option<f64>,
    start: Instant,
    base: u64,
    key: Option<SessionKey>,
}

impl Replayer {
    pub fn new(
        to: SocketAddr,
        rate: f64,
        uwb_every: usize,
        imp: &Impairments,
    ) -> std::io::Result<Self> {
        Ok(Replayer {
            sock: UdpSocket::bind(if to.is_ipv4() { "0.0.0.0:0" } else { "[::]:0" })?,
            to,
            rate,
            uwb_every,
            imp: *imp,
            rng: StdRng::seed_from_u64(imp.seed),
            jitter: Normal::new(0.0, imp.jitter_ms.max(0.0)).expect("non-negative jitter"),
            stats: ReplayStats::default(),
            queue: Default::default(),
            scheduled: 0,
            frames: 0,
            t0: None,
            start: Instant::now(),
            base: unix_ns(),
            key: None,
        })
    }

    /// Signs every datagram with `key` (none: unsigned), as version 2 with the sender's start
    /// time as its epoch.
    pub fn signed(mut self, key: Option<SessionKey>) -> Self {
        self.key = key;
        self
    }

    /// Schedules the next frame's datagrams and sends every datagram due before it.
    pub fn push(&mut self, f: &SensorFrame) -> std::io::Result<()> {
        let t0 = *self.t0.get_or_insert(f.time);
        let k = self.frames;
        self.frames += 1;
        let nominal_ms = (f.time - t0) * 1e3 / self.rate;
        for p in frame_packets(k, f, t0, self.uwb_every) {
            let i = self.scheduled;
            self.scheduled += 1;
            // schedule: nominal time (scaled by rate) plus |jitter|, reordered ones a frame and a
            // half later; the first datagrams always arrive
            if i > 1 && self.rng.random_bool(self.imp.loss.clamp(0.0, 1.0)) {
                self.stats.dropped += 1;
                continue;
            }
            let mut at = nominal_ms + self.jitter.sample(&mut self.rng).abs();
            if i > 1 && self.rng.random_bool(self.imp.reorder.clamp(0.0, 1.0)) {
                at += 1000.0 / 60.0 / self.rate * 1.5;
                self.stats.reordered += 1;
            }
            self.queue.push(std::cmp::Reverse(Due(at, i, p)));
        }
        // later frames are scheduled no earlier than their nominal time, so whatever is due
        // before this frame's can go now, in order
        self.send_due(nominal_ms)
    }

    fn send_due(&mut self, until_ms: f64) -> std::io::Result<()> {
        while let Some(std::cmp::Reverse(Due(at, _, _))) = self.queue.peek() {
            if *at > until_ms {
                break;
            }
            let std::cmp::Reverse(Due(at_ms, _, mut p)) = self.queue.pop().expect("peeked");
            let due = Duration::from_secs_f64(at_ms / 1000.0);
            if let Some(wait) = due.checked_sub(self.start.elapsed()) {
                std::thread::sleep(wait);
            }
            // capture time on the sender's clock: when the sample was taken, i.e. its nominal time
            p.capture_ns = self.base + (p.capture_ns as f64 / self.rate) as u64;
            // this sender's session: its start, later than any earlier session's
            p.epoch = self.base;
            let datagram = match &self.key {
                Some(k) => k.encode(&p),
                None => encode(&p),
            };
            self.sock.send_to(&datagram, self.to)?;
            self.stats.sent += 1;
        }
        Ok(())
    }

    /// Sends what is still scheduled.
    pub fn finish(mut self) -> std::io::Result<ReplayStats> {
        self.send_due(f64::INFINITY)?;
        Ok(self.stats)
    }
}

/// Sends a recording's frames to `to`. `rate` 2.0 plays twice as fast.
pub fn replay(
    rec: &Recording,
    to: SocketAddr,
    rate: f64,
    uwb_every: usize,
    imp: &Impairments,
) -> std::io::Result<ReplayStats> {
    let mut r = Replayer::new(to, rate, uwb_every, imp)?;
    for f in &rec.frames {
        r.push(f)?;
    }
    r.finish()
}
