//! The SlimeVR tracker protocol's datagrams, both ways, as the SlimeVR server (SlimeVR-Server
//! `tracking/trackers/udp/UDPPacket.kt` and `UDPProtocolParser.kt` at 554976390) and the tracker
//! firmware (SlimeVR-Tracker-ESP `src/network/connection.cpp` and `packets.h` at 12f4b22) lay
//! them out: big-endian throughout; a tracker's datagram is `i32 type`, `i64 packet number` and
//! a body; a bundle (100) holds `u16 length` + inner packets (`i32 type` + body, no number), a
//! compact bundle (101) `u8 length` + inner packets with a `u8 type`. Fields a newer firmware
//! appends are read only when the bytes are there, as the server does, so older trackers parse.

use glam::{Quat, Vec3};

/// The port trackers send to (the SlimeVR server's `trackerPort`).
pub const PORT: u16 = 6969;
/// The largest datagram the server reads (1500-byte MTU less IP and UDP headers).
pub const MAX_DATAGRAM: usize = 1472;

/// Packet type numbers, tracker to server (T) and server to tracker (S).
pub mod kind {
    pub const HEARTBEAT: i32 = 0;
    /// T: rotation of sensor 0 (deprecated); S: heartbeat.
    pub const ROTATION: i32 = 1;
    pub const HANDSHAKE: i32 = 3;
    pub const ACCELERATION: i32 = 4;
    pub const PING_PONG: i32 = 10;
    pub const SERIAL: i32 = 11;
    pub const BATTERY: i32 = 12;
    pub const TAP: i32 = 13;
    pub const ERROR: i32 = 14;
    pub const SENSOR_INFO: i32 = 15;
    /// Rotation of sensor 1 (deprecated).
    pub const ROTATION_2: i32 = 16;
    pub const ROTATION_DATA: i32 = 17;
    pub const MAGNETOMETER_ACCURACY: i32 = 18;
    pub const SIGNAL_STRENGTH: i32 = 19;
    pub const TEMPERATURE: i32 = 20;
    pub const USER_ACTION: i32 = 21;
    pub const FEATURE_FLAGS: i32 = 22;
    pub const ROTATION_ACCELERATION: i32 = 23;
    pub const ACK_CONFIG: i32 = 24;
    pub const FLEX_DATA: i32 = 26;
    pub const POSITION: i32 = 27;
    pub const BUNDLE: i32 = 100;
    pub const COMPACT_BUNDLE: i32 = 101;
    pub const PROTOCOL_CHANGE: i32 = 200;
}

/// A tracker's user actions (packet 21).
pub mod action {
    pub const RESET_FULL: u8 = 2;
    pub const RESET_YAW: u8 = 3;
    pub const RESET_MOUNTING: u8 = 4;
    pub const PAUSE_TRACKING: u8 = 5;
}

/// Rotation data (17) of this kind is the sensor's orientation; the other kind (2, a
/// correction) is not used by the server either.
pub const ROTATION_NORMAL: u8 = 1;
/// The sensor id that stands for the whole device (signal strength).
pub const WHOLE_DEVICE: u8 = 255;
/// The first byte of the server's handshake reply and what follows it.
pub const HANDSHAKE_REPLY: &[u8; 13] = b"\x03Hey OVR =D 5";
/// The flags the server answers packet 22 with: bundles and compact bundles understood.
pub const SERVER_FEATURES: u8 = 0b11;

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SlimeError {
    #[error("{0} bytes: shorter than the 12-byte header")]
    Short(usize),
    #[error("packet {kind}: its body of {len} bytes ends before its fields do")]
    Truncated { kind: i32, len: usize },
    #[error("a bundle nests another bundle")]
    NestedBundle,
}

/// A tracker's handshake (packet 3): who it is.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Handshake {
    pub board: i32,
    pub imu: i32,
    pub mcu: i32,
    pub protocol: i32,
    /// Empty: a legacy owoTrack device.
    pub firmware: String,
    /// All zero: none.
    pub mac: [u8; 6],
}

/// One tracker packet, the fields ultrapose uses parsed; the others are known and skipped.
#[derive(Clone, Debug, PartialEq)]
pub enum TrackerPacket {
    Heartbeat,
    Handshake(Handshake),
    /// Sensor → firmware world (right-handed, z up), as sent.
    Rotation {
        sensor: u8,
        q: Quat,
    },
    /// Linear acceleration (gravity removed, m/s²) in the sensor's frame.
    Acceleration {
        sensor: u8,
        a: Vec3,
    },
    /// Packet 23: both, the quaternion in Q15 and the acceleration in 1/128 m/s².
    RotationAcceleration {
        sensor: u8,
        q: Quat,
        a: Vec3,
    },
    Pong(i32),
    /// Level 0–1 and, from firmware that sends it, the voltage.
    Battery {
        level: f32,
        voltage: Option<f32>,
    },
    SensorInfo {
        sensor: u8,
        /// 0 offline, 1 ok, 2 error.
        status: u8,
        imu: Option<u8>,
        /// The body position the tracker was assigned in the SlimeVR server, 0 none.
        position: Option<u8>,
    },
    SignalStrength(i8),
    UserAction(u8),
    FeatureFlags,
    /// A packet the protocol defines that ultrapose does not use (serial log, tap, error,
    /// magnetometer accuracy, temperature, config ack, flex, position, protocol change, a
    /// correction rotation).
    Ignored(i32),
    /// A type the protocol does not define (or one of its undocumented ones).
    Unknown(i32),
}

/// One datagram: its packet number (0 for a handshake) and its packets (several in a bundle).
#[derive(Clone, Debug, PartialEq)]
pub struct Datagram {
    pub number: i64,
    pub packets: Vec<TrackerPacket>,
}

/// Big-endian reads that fail with the packet's kind when the body ends.
struct Fields<'a> {
    b: &'a [u8],
    kind: i32,
    len: usize,
}

impl<'a> Fields<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], SlimeError> {
        if self.b.len() < n {
            return Err(SlimeError::Truncated {
                kind: self.kind,
                len: self.len,
            });
        }
        let (head, rest) = self.b.split_at(n);
        self.b = rest;
        Ok(head)
    }
    fn u8(&mut self) -> Result<u8, SlimeError> {
        Ok(self.take(1)?[0])
    }
    fn i32(&mut self) -> Result<i32, SlimeError> {
        Ok(i32::from_be_bytes(self.take(4)?.try_into().unwrap()))
    }
    fn i16(&mut self) -> Result<i16, SlimeError> {
        Ok(i16::from_be_bytes(self.take(2)?.try_into().unwrap()))
    }
    /// An f32; NaN reads as 0, as the server reads it.
    fn f32(&mut self) -> Result<f32, SlimeError> {
        let v = f32::from_be_bytes(self.take(4)?.try_into().unwrap());
        Ok(if v.is_nan() { 0.0 } else { v })
    }
    fn opt_u8(&mut self) -> Option<u8> {
        self.u8().ok()
    }
    /// A quaternion sent as x, y, z, w.
    fn quat(&mut self) -> Result<Quat, SlimeError> {
        let (x, y, z, w) = (self.f32()?, self.f32()?, self.f32()?, self.f32()?);
        Ok(Quat::from_xyzw(x, y, z, w))
    }
    fn vec3(&mut self) -> Result<Vec3, SlimeError> {
        Ok(Vec3::new(self.f32()?, self.f32()?, self.f32()?))
    }
    fn short_string(&mut self) -> Result<String, SlimeError> {
        let n = self.u8()? as usize;
        Ok(String::from_utf8_lossy(self.take(n)?).into_owned())
    }
}

/// Parses one datagram a tracker sent.
pub fn parse(b: &[u8]) -> Result<Datagram, SlimeError> {
    if b.len() < 12 {
        return Err(SlimeError::Short(b.len()));
    }
    let kind = i32::from_be_bytes(b[0..4].try_into().unwrap());
    let number = i64::from_be_bytes(b[4..12].try_into().unwrap());
    let body = &b[12..];
    let packets = match kind {
        kind::BUNDLE => bundle(body, 2)?,
        kind::COMPACT_BUNDLE => bundle(body, 1)?,
        _ => vec![packet(kind, body)?],
    };
    Ok(Datagram { number, packets })
}

/// A bundle's inner packets, each behind a length of `width` bytes (a compact bundle's types are
/// one byte, a bundle's four). An entry longer than what is left is cut to it, an empty one is
/// skipped, as the server reads them.
fn bundle(mut b: &[u8], width: usize) -> Result<Vec<TrackerPacket>, SlimeError> {
    let mut out = Vec::new();
    while b.len() >= width {
        let len = match width {
            1 => b[0] as usize,
            _ => u16::from_be_bytes([b[0], b[1]]) as usize,
        };
        let rest = &b[width..];
        let (inner, after) = rest.split_at(len.min(rest.len()));
        b = after;
        let type_len = if width == 1 { 1 } else { 4 };
        if inner.len() < type_len {
            continue;
        }
        let kind = match width {
            1 => inner[0] as i32,
            _ => i32::from_be_bytes(inner[0..4].try_into().unwrap()),
        };
        if kind == kind::BUNDLE || kind == kind::COMPACT_BUNDLE {
            return Err(SlimeError::NestedBundle);
        }
        out.push(packet(kind, &inner[type_len..])?);
    }
    Ok(out)
}

/// One packet's body.
fn packet(kind: i32, body: &[u8]) -> Result<TrackerPacket, SlimeError> {
    use TrackerPacket as P;
    let mut f = Fields {
        b: body,
        kind,
        len: body.len(),
    };
    Ok(match kind {
        kind::HEARTBEAT => P::Heartbeat,
        kind::ROTATION | kind::ROTATION_2 => P::Rotation {
            sensor: (kind == kind::ROTATION_2) as u8,
            q: f.quat()?,
        },
        kind::HANDSHAKE => P::Handshake(handshake(&mut f)?),
        kind::ACCELERATION => {
            let a = f.vec3()?;
            // owoTrack sends no sensor id: its one sensor
            let sensor = f.opt_u8().unwrap_or(0);
            P::Acceleration { sensor, a }
        }
        kind::PING_PONG => P::Pong(f.i32()?),
        // the voltage comes first where both are sent
        kind::BATTERY => match body.len() {
            ..8 => P::Battery {
                level: f.f32()?,
                voltage: None,
            },
            _ => {
                let voltage = f.f32()?;
                P::Battery {
                    level: f.f32()?,
                    voltage: Some(voltage),
                }
            }
        },
        kind::SENSOR_INFO => {
            let (sensor, status) = (f.u8()?, f.u8()?);
            let imu = f.opt_u8();
            // sensor config (u16), then whether rest calibration is done, then the position
            let _config = f.take(2).ok();
            let _rest_calibrated = f.opt_u8();
            let position = f.opt_u8();
            P::SensorInfo {
                sensor,
                status,
                imu,
                position,
            }
        }
        kind::ROTATION_DATA => {
            let (sensor, data_kind) = (f.u8()?, f.u8()?);
            let q = f.quat()?;
            match data_kind {
                ROTATION_NORMAL => P::Rotation { sensor, q },
                _ => P::Ignored(kind),
            }
        }
        kind::SIGNAL_STRENGTH => {
            let _sensor = f.u8()?;
            P::SignalStrength(f.u8()? as i8)
        }
        kind::USER_ACTION => P::UserAction(f.u8()?),
        kind::FEATURE_FLAGS => P::FeatureFlags,
        kind::ROTATION_ACCELERATION => {
            let sensor = f.u8()?;
            let q: [i16; 4] = [f.i16()?, f.i16()?, f.i16()?, f.i16()?];
            let a: [i16; 3] = [f.i16()?, f.i16()?, f.i16()?];
            let [x, y, z, w] = q.map(|v| v as f32 / 32768.0);
            P::RotationAcceleration {
                sensor,
                q: Quat::from_xyzw(x, y, z, w),
                a: Vec3::from_array(a.map(|v| v as f32 / 128.0)),
            }
        }
        kind::SERIAL
        | kind::TAP
        | kind::ERROR
        | kind::MAGNETOMETER_ACCURACY
        | kind::TEMPERATURE
        | kind::ACK_CONFIG
        | kind::FLEX_DATA
        | kind::POSITION
        | kind::PROTOCOL_CHANGE => P::Ignored(kind),
        _ => P::Unknown(kind),
    })
}

fn handshake(f: &mut Fields) -> Result<Handshake, SlimeError> {
    // every field after the board is read only when it is there, as the server reads them
    let mut h = Handshake {
        board: f.i32()?,
        ..Default::default()
    };
    let Ok(imu) = f.i32() else { return Ok(h) };
    h.imu = imu;
    let Ok(mcu) = f.i32() else { return Ok(h) };
    h.mcu = mcu;
    // three IMU-info words, always zero
    if f.take(12).is_err() {
        return Ok(h);
    }
    let Ok(protocol) = f.i32() else { return Ok(h) };
    h.protocol = protocol;
    let Ok(firmware) = f.short_string() else {
        return Ok(h);
    };
    h.firmware = firmware;
    if let Ok(mac) = f.take(6) {
        h.mac.copy_from_slice(mac);
    }
    Ok(h)
}

/// A datagram being written: the header, then big-endian fields.
pub struct Builder(Vec<u8>);

impl Builder {
    /// A datagram of `kind` numbered `number` (server to tracker: always 0).
    pub fn new(kind: i32, number: i64) -> Self {
        let mut b = Vec::with_capacity(64);
        b.extend_from_slice(&kind.to_be_bytes());
        b.extend_from_slice(&number.to_be_bytes());
        Builder(b)
    }
    pub fn u8(mut self, v: u8) -> Self {
        self.0.push(v);
        self
    }
    pub fn i32(mut self, v: i32) -> Self {
        self.0.extend_from_slice(&v.to_be_bytes());
        self
    }
    pub fn f32(mut self, v: f32) -> Self {
        self.0.extend_from_slice(&v.to_be_bytes());
        self
    }
    pub fn quat(self, q: Quat) -> Self {
        self.f32(q.x).f32(q.y).f32(q.z).f32(q.w)
    }
    pub fn vec3(self, v: Vec3) -> Self {
        self.f32(v.x).f32(v.y).f32(v.z)
    }
    pub fn bytes(mut self, b: &[u8]) -> Self {
        self.0.extend_from_slice(b);
        self
    }
    pub fn short_string(self, s: &str) -> Self {
        let b = &s.as_bytes()[..s.len().min(255)];
        self.u8(b.len() as u8).bytes(b)
    }
    pub fn done(self) -> Vec<u8> {
        self.0
    }
}

/// What the server sends.
pub mod server {
    use super::*;

    /// The handshake reply: `0x03` and "Hey OVR =D 5", in a 64-byte datagram as the SlimeVR
    /// server sends it (the firmware checks those 13 bytes and takes the sender as its server).
    pub fn handshake_reply() -> Vec<u8> {
        let mut b = HANDSHAKE_REPLY.to_vec();
        b.resize(64, 0);
        b
    }
    pub fn heartbeat() -> Vec<u8> {
        Builder::new(kind::ROTATION, 0).done()
    }
    pub fn ping(id: i32) -> Vec<u8> {
        Builder::new(kind::PING_PONG, 0).i32(id).done()
    }
    /// The acknowledgement of a sensor-info packet: type 15 without a packet number.
    pub fn sensor_info_ack(sensor: u8, status: u8) -> Vec<u8> {
        let mut b = kind::SENSOR_INFO.to_be_bytes().to_vec();
        b.extend_from_slice(&[sensor, status]);
        b
    }
    pub fn feature_flags() -> Vec<u8> {
        Builder::new(kind::FEATURE_FLAGS, 0)
            .u8(SERVER_FEATURES)
            .done()
    }
}

/// What a tracker sends, laid out as its firmware writes it (the replay sender's trackers).
pub mod tracker {
    use super::*;

    /// A handshake of `h` with the firmware's default vendor strings.
    pub fn handshake(h: &Handshake) -> Vec<u8> {
        Builder::new(kind::HANDSHAKE, 0)
            .i32(h.board)
            .i32(h.imu)
            .i32(h.mcu)
            .bytes(&[0; 12])
            .i32(h.protocol)
            .short_string(&h.firmware)
            .bytes(&h.mac)
            // tracker type 0 (rotation), then vendor, URL, product, update address and name
            .u8(0)
            .short_string("Unknown")
            .short_string("")
            .short_string("DIY SlimeVR Tracker")
            .short_string("")
            .short_string("")
            .done()
    }

    /// Sensor info: status 1 (ok), the IMU type, sensor config 0, rest calibration done, the
    /// body position (0 none) and data type 0 (rotation).
    pub fn sensor_info(number: i64, sensor: u8, imu: u8, position: u8) -> Vec<u8> {
        Builder::new(kind::SENSOR_INFO, number)
            .u8(sensor)
            .u8(1)
            .u8(imu)
            .bytes(&[0, 0])
            .u8(1)
            .u8(position)
            .u8(0)
            .done()
    }

    pub fn feature_flags(number: i64) -> Vec<u8> {
        Builder::new(kind::FEATURE_FLAGS, number).u8(0x06).done()
    }

    /// Rotation data (17) of `sensor`, `q` from the sensor to the firmware's world (z up).
    pub fn rotation(number: i64, sensor: u8, q: Quat) -> Vec<u8> {
        Builder::new(kind::ROTATION_DATA, number)
            .u8(sensor)
            .u8(ROTATION_NORMAL)
            .quat(q)
            .u8(0)
            .done()
    }

    /// Linear acceleration (4) of `sensor` in its own frame, m/s².
    pub fn acceleration(number: i64, sensor: u8, a: Vec3) -> Vec<u8> {
        Builder::new(kind::ACCELERATION, number)
            .vec3(a)
            .u8(sensor)
            .done()
    }

    pub fn battery(number: i64, voltage: f32, level: f32) -> Vec<u8> {
        Builder::new(kind::BATTERY, number)
            .f32(voltage)
            .f32(level)
            .done()
    }

    pub fn signal_strength(number: i64, rssi: i8) -> Vec<u8> {
        Builder::new(kind::SIGNAL_STRENGTH, number)
            .u8(WHOLE_DEVICE)
            .u8(rssi as u8)
            .done()
    }

    pub fn user_action(number: i64, action: u8) -> Vec<u8> {
        Builder::new(kind::USER_ACTION, number).u8(action).done()
    }

    /// A bundle (100) of single datagrams: each one's type and body behind a u16 length, their
    /// packet numbers dropped.
    pub fn bundle(number: i64, inner: &[Vec<u8>]) -> Vec<u8> {
        let mut b = Builder::new(kind::BUNDLE, number);
        for d in inner {
            let body = [&d[0..4], &d[12..]].concat();
            b = b.bytes(&(body.len() as u16).to_be_bytes()).bytes(&body);
        }
        b.done()
    }
}

#[cfg(test)]
mod tests;
