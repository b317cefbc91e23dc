//! The server side of the SlimeVR tracker protocol: one device per source address, made by its
//! handshake and answered as the SlimeVR server answers (handshake reply, sensor-info ack,
//! feature flags, a heartbeat every 500 ms, without which a tracker drops back to discovery after
//! 3 s). Each tracker (a device's sensor) is assigned a site: the user's `--map`, else the body
//! position the tracker was given in the SlimeVR server, else none (counted, not posed). Its
//! rotations become the session's IMU packets, device `1 + site`, captured when they arrive (the
//! protocol carries no time).
//!
//! Frames: the firmware's world is right-handed with z up; the server turns it into y up by
//! A = −90° about x, which is ultrapose's world up to a heading, which calibration sets. The
//! acceleration (gravity removed, m/s²) is in the sensor's own frame; firmware before protocol
//! 22 sent it turned by +90° about z, which the server undoes and so does this.

use super::packets::{self, Handshake, TrackerPacket, action, server as reply};
use crate::body::sensors::{NUM_SENSORS, SENSOR_NAMES};
use crate::live::protocol::{ImuSample, Packet, Payload, acc_flags};
use glam::{Quat, Vec3};
use std::collections::{BTreeMap, HashMap};
use std::net::{IpAddr, SocketAddr};

/// A device without a datagram for this long is lost (the SlimeVR server's timeout).
pub const DEVICE_TIMEOUT_NS: u64 = 1_000_000_000;
/// The server's heartbeat to each device, which keeps the tracker connected.
pub const KEEPALIVE_NS: u64 = 500_000_000;
/// Devices (source addresses) the server keeps; datagrams from further ones are refused.
pub const MAX_DEVICES: usize = 16;
/// Sensors per device kept (a tracker has one or two).
pub const MAX_SENSORS: usize = 4;
/// Packet types counted one by one; further unknown types are counted together.
const MAX_UNKNOWN_KINDS: usize = 8;
/// Firmware before this protocol version sent its acceleration turned by +90° about z.
const ACCELERATION_FIXED_FROM: i32 = 22;

/// The SlimeVR body positions (sensor info, the SlimeVR server's `TrackerPosition`) that are
/// one of ultrapose's sites: lower arms and hands, lower legs, head, hip and waist.
const POSITION_SITES: [(u8, usize); 10] = [
    (13, 0),
    (17, 0),
    (14, 1),
    (18, 1),
    (9, 2),
    (10, 3),
    (1, 4),
    (6, 5),
    (5, 5),
    (2, 4),
];

/// Who a tracker is: its device's MAC, or its address where the MAC is not given.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrackerKey {
    Mac([u8; 6]),
    Ip(IpAddr),
}

/// One `--map` entry: the tracker `key` (sensor `sensor` of it) goes to `site`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TrackerAssignment {
    pub key: TrackerKey,
    pub sensor: u8,
    pub site: usize,
}

impl std::str::FromStr for TrackerAssignment {
    type Err = crate::settings::BadValue;

    /// `MAC=SITE`, `IP=SITE`, either with `/SENSOR` (e.g. `24:6F:28:01:02:03=lk`,
    /// `192.168.1.31/1=rk`).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || {
            crate::settings::BadValue::new(
                s,
                "TRACKER=SITE, TRACKER a MAC (24:6F:28:01:02:03) or an IP, optionally /SENSOR, \
                 SITE one of lw, rw, lk, rk, head, root",
            )
        };
        let (tracker, site) = s.split_once('=').ok_or_else(bad)?;
        let site = SENSOR_NAMES
            .iter()
            .position(|n| *n == site.trim())
            .ok_or_else(bad)?;
        let (id, sensor) = match tracker.trim().split_once('/') {
            Some((id, k)) => (id, k.parse().map_err(|_| bad())?),
            None => (tracker.trim(), 0),
        };
        let key = match (parse_mac(id), id.parse::<IpAddr>()) {
            (Some(mac), _) => TrackerKey::Mac(mac),
            (None, Ok(ip)) => TrackerKey::Ip(ip),
            _ => return Err(bad()),
        };
        Ok(TrackerAssignment { key, sensor, site })
    }
}

fn parse_mac(s: &str) -> Option<[u8; 6]> {
    let parts: Vec<u8> = s
        .split([':', '-'])
        .map(|p| {
            (p.len() == 2)
                .then(|| u8::from_str_radix(p, 16).ok())
                .flatten()
        })
        .collect::<Option<_>>()?;
    parts.try_into().ok()
}

pub fn format_mac(mac: &[u8; 6]) -> String {
    mac.map(|b| format!("{b:02X}")).join(":")
}

/// A tracker as the session shows it.
#[derive(Clone, Debug, PartialEq)]
pub struct TrackerStatus {
    /// Who it is, as a map entry takes it.
    pub key: TrackerKey,
    /// The device's MAC, or its address where it sent none.
    pub id: String,
    pub address: SocketAddr,
    pub sensor: u8,
    pub site: Option<usize>,
    pub battery_percent: Option<u8>,
    pub rssi_dbm: Option<i8>,
    pub connected: bool,
    pub rotations: u64,
}

/// What happened to a tracker or what its user asked.
#[derive(Clone, Debug, PartialEq)]
pub enum TrackerEvent {
    Connected {
        id: String,
    },
    /// No datagram for [`DEVICE_TIMEOUT_NS`] since `since_ns` (Unix ns).
    Lost {
        id: String,
        since_ns: u64,
    },
    /// Back after being lost since `since_ns`.
    Reconnected {
        id: String,
        since_ns: u64,
    },
    /// The tracker's reset action (full or yaw reset): the body's heading is to be reset.
    ResetHeading {
        id: String,
    },
}

/// Datagrams that were not data, counted.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SlimeCounts {
    pub malformed: u64,
    /// Packet numbers at or below the device's last (a late or repeated datagram), dropped as
    /// the SlimeVR server drops them.
    pub stale: u64,
    /// Data from an address that has not shaken hands.
    pub before_handshake: u64,
    /// Rotations of trackers with no site.
    pub unassigned: u64,
    /// From devices beyond [`MAX_DEVICES`].
    pub too_many_devices: u64,
    /// Packet types ultrapose does not know, by type (the first few; the rest under -1).
    pub unknown: BTreeMap<i32, u64>,
}

/// What a datagram made: replies to send back to its tracker, and the session's packets.
#[derive(Debug, Default)]
pub struct Taken {
    pub replies: Vec<Vec<u8>>,
    pub packets: Vec<Packet>,
}

struct Sensor {
    site: Option<usize>,
    /// The newest acceleration, sent with the next rotation.
    acc: Vec3,
    sequence: u32,
    rotations: u64,
}

struct Device {
    handshake: Handshake,
    last_number: i64,
    last_ns: u64,
    last_keepalive_ns: u64,
    lost_since: Option<u64>,
    battery: Option<u8>,
    rssi: Option<i8>,
    sensors: BTreeMap<u8, Sensor>,
}

impl Device {
    fn id(&self, address: SocketAddr) -> String {
        match self.handshake.mac {
            [0, 0, 0, 0, 0, 0] => address.to_string(),
            mac => format_mac(&mac),
        }
    }

    /// The id after the sites of its sensors, as events name the tracker (`lk 24:6F:…`).
    fn label(&self, address: SocketAddr) -> String {
        let sites: Vec<&str> = self
            .sensors
            .values()
            .filter_map(|s| s.site.map(|k| SENSOR_NAMES[k]))
            .collect();
        match sites.is_empty() {
            true => self.id(address),
            false => format!("{} {}", sites.join("+"), self.id(address)),
        }
    }
}

/// The trackers' server: their connections, sites and counts.
pub struct SlimeServer {
    map: Vec<TrackerAssignment>,
    devices: HashMap<SocketAddr, Device>,
    pub counts: SlimeCounts,
    events: Vec<TrackerEvent>,
}

/// The firmware's z-up world into the server's (and ultrapose's) y-up one: −90° about x.
fn z_up_to_y_up() -> Quat {
    Quat::from_rotation_x(-std::f32::consts::FRAC_PI_2)
}

impl SlimeServer {
    pub fn new(map: Vec<TrackerAssignment>) -> Self {
        SlimeServer {
            map,
            devices: HashMap::new(),
            counts: SlimeCounts::default(),
            events: Vec::new(),
        }
    }

    /// Takes one datagram from `from`, received at `now_ns` (Unix ns).
    pub fn take(&mut self, b: &[u8], from: SocketAddr, now_ns: u64) -> Taken {
        let mut out = Taken::default();
        let d = match packets::parse(b) {
            Ok(d) => d,
            Err(_) => {
                self.counts.malformed += 1;
                return out;
            }
        };
        if let [TrackerPacket::Handshake(h)] = &d.packets[..] {
            self.handshake(h, from, now_ns, &mut out);
            return out;
        }
        let Some(mut dev) = self.devices.remove(&from) else {
            self.counts.before_handshake += 1;
            return out;
        };
        // the server takes a datagram numbered 0 or past the last one, and no other
        if d.number != 0 && d.number <= dev.last_number {
            self.counts.stale += 1;
            self.devices.insert(from, dev);
            return out;
        }
        dev.last_number = d.number;
        dev.last_ns = now_ns;
        if let Some(since_ns) = dev.lost_since.take() {
            let id = dev.label(from);
            self.events.push(TrackerEvent::Reconnected { id, since_ns });
        }
        let mut rotations: BTreeMap<u8, Quat> = BTreeMap::new();
        for p in d.packets {
            self.packet(&mut dev, p, from, &mut rotations, &mut out);
        }
        self.rotations(&mut dev, from, rotations, now_ns, &mut out);
        self.devices.insert(from, dev);
        out
    }

    fn handshake(&mut self, h: &Handshake, from: SocketAddr, now_ns: u64, out: &mut Taken) {
        if !self.devices.contains_key(&from) && self.devices.len() >= MAX_DEVICES {
            self.counts.too_many_devices += 1;
            return;
        }
        let known = self.devices.remove(&from);
        let mut dev = Device {
            handshake: h.clone(),
            last_number: 0,
            last_ns: now_ns,
            last_keepalive_ns: now_ns,
            lost_since: None,
            battery: None,
            rssi: None,
            sensors: BTreeMap::new(),
        };
        let id = dev.id(from);
        match known {
            // a tracker that restarted keeps its sensors (it sends their info again)
            Some(k) => {
                dev.sensors = k.sensors;
                let id = dev.label(from);
                if let Some(since_ns) = k.lost_since {
                    self.events.push(TrackerEvent::Reconnected { id, since_ns });
                }
            }
            None => self.events.push(TrackerEvent::Connected { id }),
        }
        // old firmware and owoTrack announce no sensors: their sensor 0 is there
        if h.protocol < 9 || h.firmware.is_empty() {
            self.sensor(&mut dev, from, 0, None);
        }
        self.devices.insert(from, dev);
        out.replies.push(reply::handshake_reply());
    }

    /// The sensor `k` of `dev`, made (and assigned its site) if it is new.
    fn sensor<'d>(
        &self,
        dev: &'d mut Device,
        from: SocketAddr,
        k: u8,
        position: Option<u8>,
    ) -> Option<&'d mut Sensor> {
        if !dev.sensors.contains_key(&k) && dev.sensors.len() >= MAX_SENSORS {
            return None;
        }
        let mac = dev.handshake.mac;
        let mapped = self.map.iter().find(|m| {
            m.sensor == k
                && match m.key {
                    TrackerKey::Mac(x) => x == mac,
                    TrackerKey::Ip(ip) => ip == from.ip(),
                }
        });
        let from_position = position
            .and_then(|p| POSITION_SITES.iter().find(|(q, _)| *q == p))
            .map(|&(_, s)| s);
        let site = mapped.map(|m| m.site).or(from_position);
        let s = dev.sensors.entry(k).or_insert(Sensor {
            site,
            acc: Vec3::ZERO,
            sequence: 0,
            rotations: 0,
        });
        if s.site.is_none() {
            s.site = site;
        }
        Some(s)
    }

    /// One packet of a datagram from `from` (which has shaken hands); rotations are collected
    /// so a bundle's acceleration goes with its sensor's rotation.
    fn packet(
        &mut self,
        dev: &mut Device,
        p: TrackerPacket,
        from: SocketAddr,
        rotations: &mut BTreeMap<u8, Quat>,
        out: &mut Taken,
    ) {
        match p {
            TrackerPacket::Rotation { sensor, q } => {
                rotations.insert(sensor, q);
            }
            TrackerPacket::Acceleration { sensor, a } => {
                let fix = dev.handshake.protocol < ACCELERATION_FIXED_FROM
                    && !dev.handshake.firmware.is_empty();
                if let Some(s) = self.sensor(dev, from, sensor, None) {
                    s.acc = if fix {
                        Quat::from_rotation_z(-std::f32::consts::FRAC_PI_2) * a
                    } else {
                        a
                    };
                }
            }
            TrackerPacket::RotationAcceleration { sensor, q, a } => {
                if let Some(s) = self.sensor(dev, from, sensor, None) {
                    s.acc = a;
                }
                rotations.insert(sensor, q.normalize());
            }
            TrackerPacket::SensorInfo {
                sensor,
                status,
                position,
                ..
            } => {
                self.sensor(dev, from, sensor, position);
                out.replies.push(reply::sensor_info_ack(sensor, status));
            }
            TrackerPacket::Battery { level, voltage } => {
                // the server's rule: a level only with a plausible voltage, where one is sent
                let plausible = voltage.is_none_or(|v| v > 2.0 && v < 6.0);
                dev.battery = (plausible && level.is_finite())
                    .then(|| (level.clamp(0.0, 1.0) * 100.0).round() as u8);
            }
            TrackerPacket::SignalStrength(rssi) => dev.rssi = Some(rssi),
            TrackerPacket::FeatureFlags => out.replies.push(reply::feature_flags()),
            TrackerPacket::UserAction(action::RESET_FULL | action::RESET_YAW) => {
                self.events.push(TrackerEvent::ResetHeading {
                    id: dev.label(from),
                })
            }
            TrackerPacket::Unknown(kind) => {
                let n = self.counts.unknown.len();
                let key = if self.counts.unknown.contains_key(&kind) || n < MAX_UNKNOWN_KINDS {
                    kind
                } else {
                    -1
                };
                *self.counts.unknown.entry(key).or_default() += 1;
            }
            TrackerPacket::Heartbeat
            | TrackerPacket::Handshake(_)
            | TrackerPacket::Pong(_)
            | TrackerPacket::UserAction(_)
            | TrackerPacket::Ignored(_) => {}
        }
    }

    /// The session's IMU packets of a datagram's rotations, one per assigned tracker.
    fn rotations(
        &mut self,
        dev: &mut Device,
        from: SocketAddr,
        rotations: BTreeMap<u8, Quat>,
        now_ns: u64,
        out: &mut Taken,
    ) {
        let battery = dev.battery;
        for (k, q) in rotations {
            let Some(s) = self.sensor(dev, from, k, None) else {
                continue;
            };
            let Some(site) = s.site else {
                self.counts.unassigned += 1;
                continue;
            };
            s.rotations += 1;
            s.sequence = s.sequence.wrapping_add(1);
            let flags = acc_flags::SENSOR_FRAME | battery.map_or(0, |_| acc_flags::HAS_BATTERY);
            out.packets.push(Packet {
                device: 1 + site as u16,
                epoch: 0,
                sequence: s.sequence,
                capture_ns: now_ns,
                payload: Payload::Imu {
                    flags,
                    samples: vec![ImuSample {
                        sensor: site as u8,
                        status: 0,
                        orientation: z_up_to_y_up() * q,
                        acceleration: s.acc,
                        gyro: None,
                        battery_percent: battery,
                    }],
                },
            });
        }
    }

    /// The heartbeats due at `now_ns`, and the devices lost by then.
    pub fn keepalive(&mut self, now_ns: u64) -> Vec<(SocketAddr, Vec<u8>)> {
        let mut out = Vec::new();
        for (addr, dev) in &mut self.devices {
            if now_ns.saturating_sub(dev.last_keepalive_ns) >= KEEPALIVE_NS {
                dev.last_keepalive_ns = now_ns;
                out.push((*addr, reply::heartbeat()));
            }
            if dev.lost_since.is_none() && now_ns.saturating_sub(dev.last_ns) > DEVICE_TIMEOUT_NS {
                dev.lost_since = Some(dev.last_ns);
                self.events.push(TrackerEvent::Lost {
                    id: dev.label(*addr),
                    since_ns: dev.last_ns,
                });
            }
        }
        out
    }

    /// Puts a tracker on a site from its next rotation on (and keeps it there if it reconnects),
    /// in place of what the map or its body position said.
    pub fn assign(&mut self, a: TrackerAssignment) {
        self.map.retain(|m| (m.key, m.sensor) != (a.key, a.sensor));
        self.map.insert(0, a);
        for (addr, dev) in &mut self.devices {
            let key_matches = match a.key {
                TrackerKey::Mac(mac) => mac == dev.handshake.mac,
                TrackerKey::Ip(ip) => ip == addr.ip(),
            };
            if let Some(s) = dev.sensors.get_mut(&a.sensor).filter(|_| key_matches) {
                s.site = Some(a.site);
            }
        }
    }

    /// What happened since the last call.
    pub fn take_events(&mut self) -> Vec<TrackerEvent> {
        std::mem::take(&mut self.events)
    }

    /// Every tracker, by site (unassigned last), then by id.
    pub fn trackers(&self) -> Vec<TrackerStatus> {
        let mut out: Vec<TrackerStatus> = self
            .devices
            .iter()
            .flat_map(|(addr, dev)| {
                dev.sensors.iter().map(move |(k, s)| TrackerStatus {
                    key: match dev.handshake.mac {
                        [0, 0, 0, 0, 0, 0] => TrackerKey::Ip(addr.ip()),
                        mac => TrackerKey::Mac(mac),
                    },
                    id: dev.id(*addr),
                    address: *addr,
                    sensor: *k,
                    site: s.site,
                    battery_percent: dev.battery,
                    rssi_dbm: dev.rssi,
                    connected: dev.lost_since.is_none(),
                    rotations: s.rotations,
                })
            })
            .collect();
        out.sort_by_key(|t| (t.site.unwrap_or(NUM_SENSORS), t.id.clone(), t.sensor));
        out
    }
}

#[cfg(test)]
mod tests;
