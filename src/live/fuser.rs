//! Aligning IMU and UWB packets (different rates, devices, arrival order) onto the 60 Hz model
//! clock. Time is the packets' capture time: slot k sits at `t₀ + k/60`, where t₀ is the first
//! IMU capture time. A slot is finished once a packet captured at least `reorder` later has
//! arrived (or the stream ends), so late and reordered packets still count.
//!
//! The session's clock maps receive time to capture time ([`SessionClock`]). A capture time far
//! from it is refused and counted (`off_clock`), never fused: it cannot re-anchor the clock, nor
//! finish slots the stream has not reached, so a single datagram cannot make frames the session
//! cannot have. Only when no IMU packet on the clock has come for [`REANCHOR_AFTER_NS`] (the
//! senders' clock stepped: a device reset) does the next IMU packet re-anchor it.
//!
//! * IMU: per sensor, interpolated between the samples around the slot (slerp / lerp) when both are
//!   within `imu_gap`, held from the nearest one when only one is within `imu_hold`, otherwise
//!   missing. A slot with no IMU data at all is a gap.
//! * UWB: per pair, sample-and-hold of the latest measurement no older than `uwb_age`; older pairs
//!   are invalid.
//!
//! Every sample says how it was made ([`FusedFrame::origins`]): measured (an IMU sample within
//! [`MEASURED_WITHIN_NS`] of the slot, a UWB sample within its half-frame), interpolated, held
//! or missing. The poser needs the filled-in values; the recording keeps which they are. A sample
//! that is no rotation or acceleration after conversion (a zero quaternion, an overflowing
//! acceleration) is missing and counted (`invalid_samples`), never fused.

use super::adapters::normalize_acceleration;
use super::clock::{REANCHOR_AFTER_NS, SessionClock};
use super::protocol::{Packet, Payload};
use super::sequence::{SeqCheck, SeqWindow};
use crate::body::sensors::{NUM_PAIRS, NUM_SENSORS, pair_index};
use crate::signals::{SampleOrigin, SampleOrigins, SensorFrame};
use glam::{Quat, Vec3};
use std::collections::{BTreeMap, HashMap, VecDeque};

pub const SLOT_NS: u64 = 1_000_000_000 / 60;
/// An IMU sample this close to a slot's time is that slot's measurement (not interpolated).
pub const MEASURED_WITHIN_NS: u64 = 1_000_000;

#[derive(Clone, Copy, Debug)]
pub struct FuserConfig {
    pub reorder_ns: u64,
    pub imu_gap_ns: u64,
    pub imu_hold_ns: u64,
    pub uwb_age_ns: u64,
}

impl Default for FuserConfig {
    fn default() -> Self {
        FuserConfig {
            reorder_ns: 25_000_000,
            imu_gap_ns: 60_000_000,
            imu_hold_ns: 20_000_000,
            uwb_age_ns: 150_000_000,
        }
    }
}

/// A finished 60 Hz slot.
#[derive(Clone, Debug, PartialEq)]
pub struct FusedFrame {
    pub index: u64,
    pub frame: SensorFrame,
    /// Why this slot has no IMU data, if it has none.
    pub gap: Option<String>,
    /// Arrival (receiver clock, ns) of the newest packet that went into it.
    pub receive_ns: u64,
    pub capture_ns: u64,
    /// How each sample was made: measured, interpolated, held or missing.
    pub origins: SampleOrigins,
}

#[derive(Clone, Copy, Debug)]
struct ImuPoint {
    t: u64,
    ori: Quat,
    acc: Vec3,
}

/// Counts per device and sensor, for the status panel.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StreamStats {
    pub packets: u64,
    pub lost: u64,
    pub duplicates: u64,
    pub late: u64,
    pub last_receive_ns: u64,
    /// Receive time minus capture time of the newest packet, ns: the device clock's offset from
    /// ours plus the network's delay.
    pub clock_offset_ns: i64,
    pub battery_percent: Option<u8>,
    pub clock_jumps: u64,
    /// Packets whose capture time lay off the session's clock: refused.
    pub off_clock: u64,
    /// IMU samples that were no rotation or acceleration after conversion: taken as missing.
    pub invalid_samples: u64,
}

/// What has arrived of one IMU device's packets: every packet up to sequence `upto_seq` (the
/// newest of them captured at `upto_ns`), and those received past a hole.
struct Arrivals {
    upto_seq: u32,
    upto_ns: u64,
    ahead: BTreeMap<u32, u64>,
}

impl Arrivals {
    fn new(seq: u32, capture_ns: u64) -> Self {
        Arrivals {
            upto_seq: seq,
            upto_ns: capture_ns,
            ahead: BTreeMap::new(),
        }
    }

    fn take(&mut self, seq: u32, capture_ns: u64) {
        if seq > self.upto_seq {
            self.ahead.insert(seq, capture_ns);
        }
        self.close_holes(0);
    }

    /// Moves past the packets that followed without a hole, and past holes while what has
    /// arrived without one ends before `lost_before` (a slot waited them out: they are lost).
    fn close_holes(&mut self, lost_before: u64) {
        while let Some((&s, &ns)) = self.ahead.first_key_value() {
            if s != self.upto_seq + 1 && self.upto_ns >= lost_before {
                break;
            }
            self.ahead.pop_first();
            self.upto_seq = s;
            self.upto_ns = self.upto_ns.max(ns);
        }
    }
}

#[derive(Default)]
pub struct Fuser {
    pub config: FuserConfig,
    /// `None` until the first IMU packet.
    clock: Option<SessionClock>,
    next_slot: u64,
    /// Newest capture time seen; `None` until the first packet.
    frontier: Option<u64>,
    imu: [VecDeque<ImuPoint>; NUM_SENSORS],
    /// Per pair: capture time → (distance, valid), oldest first.
    uwb: [BTreeMap<u64, (f32, bool)>; NUM_PAIRS],
    last_receive: u64,
    /// Per device: its sequence numbers, for loss, duplicates and late packets.
    sequences: HashMap<u16, SeqWindow>,
    /// Per device that sends IMU data: what of its packets has arrived.
    imu_arrivals: HashMap<u16, Arrivals>,
    pub devices: BTreeMap<u16, StreamStats>,
    pub sensor_packets: [u64; NUM_SENSORS],
    pub pair_packets: [u64; NUM_PAIRS],
}

impl Fuser {
    pub fn new(config: FuserConfig) -> Self {
        Fuser {
            config,
            ..Default::default()
        }
    }

    fn slot_time(&self, k: u64) -> u64 {
        let t0 = self.clock.map_or(0, |c| c.t0);
        (t0 + (k * SLOT_NS) as i128).clamp(0, u64::MAX as i128) as u64
    }

    /// Whether `p` lies on the session's clock (anchoring it on the first IMU packet, and again
    /// once IMU packets on it have stopped for [`REANCHOR_AFTER_NS`]).
    fn clocked(&mut self, p: &Packet, receive_ns: u64) -> bool {
        let imu = matches!(p.payload, Payload::Imu { .. });
        // no sender's clock reads past 2116: such a time is made up
        if p.capture_ns >= 1 << 62 {
            return false;
        }
        let Some(clock) = &mut self.clock else {
            if imu {
                self.clock = Some(self.anchor_on(p, receive_ns));
            }
            return true;
        };
        if clock.on_clock(p.capture_ns, receive_ns) {
            clock.observe(p.device, p.capture_ns, receive_ns);
            if imu {
                clock.last_on_clock = clock.last_on_clock.max(receive_ns);
            }
            return true;
        }
        if !imu || receive_ns.saturating_sub(clock.last_on_clock) <= REANCHOR_AFTER_NS {
            return false;
        }
        // continue the slot count on the new clock; what was buffered belongs to the old one
        self.clock = Some(self.anchor_on(p, receive_ns));
        self.devices.entry(p.device).or_default().clock_jumps += 1;
        self.frontier = None;
        for q in &mut self.imu {
            q.clear();
        }
        for m in &mut self.uwb {
            m.clear();
        }
        self.imu_arrivals.clear();
        true
    }

    /// The session's clock anchored on `p`: the slot count goes on from the next slot.
    fn anchor_on(&self, p: &Packet, receive_ns: u64) -> SessionClock {
        let t0 = p.capture_ns as i128 - (self.next_slot * SLOT_NS) as i128;
        SessionClock::anchored(p.device, p.capture_ns, receive_ns, t0)
    }

    /// The newest capture time taken, but never past the session's clock.
    fn front(&self) -> Option<u64> {
        let now = self.clock?.now(self.last_receive);
        self.frontier
            .map(|f| f.min(now.clamp(0, u64::MAX as i128) as u64))
    }

    pub fn push(&mut self, p: &Packet, receive_ns: u64) {
        let clocked = self.clocked(p, receive_ns);
        let unfinished_from = self.slot_time(self.next_slot);
        let st = self.devices.entry(p.device).or_default();
        st.packets += 1;
        // the same window the admission keeps: what a sequence number says of the stream
        match self.sequences.get_mut(&p.device) {
            Some(w) => match w.record(p.epoch, p.sequence) {
                (SeqCheck::Ahead, skipped) => st.lost += skipped as u64,
                (SeqCheck::Duplicate, _) => st.duplicates += 1,
                // a reordered packet that was counted lost
                (SeqCheck::Fills, _) => {
                    st.lost = st.lost.saturating_sub(1);
                    st.late += 1;
                }
                // a sender that started its numbers again
                (SeqCheck::Stale, _) => {}
            },
            None => {
                self.sequences
                    .insert(p.device, SeqWindow::new(p.epoch, p.sequence));
            }
        }
        // it arrived (so it is not lost), but its time is not the session's: not fused
        if !clocked {
            st.off_clock += 1;
            return;
        }
        st.last_receive_ns = receive_ns;
        st.clock_offset_ns = (receive_ns as i128 - p.capture_ns as i128) as i64;
        self.last_receive = self.last_receive.max(receive_ns);
        if self.clock.is_none() {
            return;
        }
        if p.capture_ns.saturating_add(self.config.imu_gap_ns) < unfinished_from {
            // too late for any unfinished slot
            st.late += 1;
            return;
        }
        self.frontier = Some(self.frontier.map_or(p.capture_ns, |f| f.max(p.capture_ns)));
        match &p.payload {
            Payload::Imu { flags, samples } => {
                self.imu_arrivals
                    .entry(p.device)
                    .or_insert_with(|| Arrivals::new(p.sequence, p.capture_ns))
                    .take(p.sequence, p.capture_ns);
                for s in samples {
                    let k = s.sensor as usize;
                    self.sensor_packets[k] += 1;
                    if let Some(b) = s.battery_percent {
                        st.battery_percent = Some(b);
                    }
                    let pt = ImuPoint {
                        t: p.capture_ns,
                        ori: s.orientation.normalize(),
                        acc: normalize_acceleration(*flags, s.orientation, s.acceleration),
                    };
                    if !crate::signals::is_rotation(pt.ori)
                        || !crate::signals::is_acceleration(pt.acc)
                    {
                        st.invalid_samples += 1;
                        continue;
                    }
                    let q = &mut self.imu[k];
                    let at = q.partition_point(|x| x.t <= pt.t);
                    q.insert(at, pt);
                }
            }
            Payload::Uwb { samples } => {
                for s in samples {
                    let k = pair_index(s.a as usize, s.b as usize);
                    self.pair_packets[k] += 1;
                    self.uwb[k].insert(p.capture_ns, (s.distance_m, s.valid));
                }
            }
        }
    }

    fn build(&mut self, k: u64) -> FusedFrame {
        let t = self.slot_time(k);
        let c = self.config;
        let mut f = SensorFrame::empty(k as f64 * SLOT_NS as f64 * 1e-9);
        let mut origins = SampleOrigins::default();
        for s in 0..NUM_SENSORS {
            let q = &self.imu[s];
            let at = q.partition_point(|x| x.t <= t);
            let before = at.checked_sub(1).map(|i| q[i]);
            let after = q.get(at).copied();
            let at_slot = |p: &ImuPoint| p.t.abs_diff(t) <= MEASURED_WITHIN_NS;
            let pick = match (before, after) {
                (Some(a), _) if at_slot(&a) => Some((a.ori, a.acc, SampleOrigin::Measured)),
                (_, Some(b)) if at_slot(&b) => Some((b.ori, b.acc, SampleOrigin::Measured)),
                (Some(a), Some(b))
                    if t - a.t <= c.imu_gap_ns && b.t - t <= c.imu_gap_ns && b.t > a.t =>
                {
                    let w = (t - a.t) as f32 / (b.t - a.t) as f32;
                    let (o, acc) = (a.ori.slerp(b.ori, w), a.acc.lerp(b.acc, w));
                    Some((o, acc, SampleOrigin::Interpolated))
                }
                (Some(a), _) if t - a.t <= c.imu_hold_ns => {
                    Some((a.ori, a.acc, SampleOrigin::Held))
                }
                (_, Some(b)) if b.t - t <= c.imu_hold_ns => {
                    Some((b.ori, b.acc, SampleOrigin::Held))
                }
                _ => None,
            };
            origins.imu[s] = pick.map_or(SampleOrigin::Missing, |p| p.2);
            if let Some((o, a, _)) = pick {
                f.ori[s] = o;
                f.acc[s] = a;
                f.imu_valid[s] = true;
            }
        }
        for k in 0..NUM_PAIRS {
            origins.uwb[k] = SampleOrigin::Missing;
            if let Some((&tm, &(d, v))) = self.uwb[k].range(..=t + SLOT_NS / 2).next_back()
                && t.saturating_sub(tm) <= c.uwb_age_ns
                && v
            {
                f.dist[k] = d;
                f.uwb_valid[k] = true;
                // measured for this slot: within its half-frame either side
                origins.uwb[k] = if t.saturating_sub(tm) < SLOT_NS / 2 {
                    SampleOrigin::Measured
                } else {
                    SampleOrigin::Held
                };
            }
        }
        // forget what no later slot can use
        let keep_from = t.saturating_sub(c.imu_gap_ns.max(c.uwb_age_ns));
        for q in &mut self.imu {
            while q.len() > 1 && q[1].t < keep_from {
                q.pop_front();
            }
        }
        for m in &mut self.uwb {
            while m.len() > 1 && m.keys().nth(1).is_some_and(|&t2| t2 < keep_from) {
                m.pop_first();
            }
        }
        let gap = (!f.imu_valid.iter().any(|v| *v))
            .then(|| "no IMU data for this frame (packets lost)".to_string());
        FusedFrame {
            index: k,
            frame: f,
            gap,
            receive_ns: self.last_receive,
            capture_ns: t,
            origins,
        }
    }

    /// Slots that no packet still on its way can change: as soon as every IMU has a sample at
    /// or after the slot and every IMU device's packets up to it have arrived (the usual case:
    /// when the slot's own packets are in), else once a packet captured `reorder_ns` later has
    /// arrived (a sensor is late, a packet lost).
    pub fn ready(&mut self) -> Vec<FusedFrame> {
        let mut out = Vec::new();
        let Some(front) = self.front() else {
            return out;
        };
        // a device silent for longer than a clock step holds no slot back
        self.imu_arrivals
            .retain(|_, a| a.upto_ns.saturating_add(REANCHOR_AFTER_NS) >= front);
        loop {
            let t = self.slot_time(self.next_slot);
            let complete = t <= front
                && self.imu.iter().all(|q| q.back().is_some_and(|p| p.t >= t))
                && self.imu_arrivals.values().all(|a| a.upto_ns >= t);
            let timed_out = t.saturating_add(self.config.reorder_ns) <= front;
            if !complete && !timed_out {
                break;
            }
            if timed_out {
                for a in self.imu_arrivals.values_mut() {
                    a.close_holes(t);
                }
            }
            out.push(self.build(self.next_slot));
            self.next_slot += 1;
        }
        out
    }

    /// Every slot up to the newest capture time (end of stream).
    pub fn finish(&mut self) -> Vec<FusedFrame> {
        let mut out = Vec::new();
        let Some(front) = self.front() else {
            return out;
        };
        while self.slot_time(self.next_slot) <= front {
            out.push(self.build(self.next_slot));
            self.next_slot += 1;
        }
        out
    }
}

#[cfg(test)]
mod tests;
