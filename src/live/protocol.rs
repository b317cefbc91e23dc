//! The ultrapose wire format, documented in `docs/live-protocol.md`: one datagram per IMU block or
//! UWB block, little-endian, every length bounded. Version 1 is unsigned (or signed without replay
//! protection, still read); version 2 is always signed and carries the sender session's epoch, so
//! a receiver can refuse a datagram it has taken before ([`super::sequence`]). The same frames
//! travel over TCP, a serial port or stdin with a `u16` length prefix ([`read_framed`]).

use glam::{Quat, Vec3};

pub const MAGIC: [u8; 4] = *b"UPOS";
/// Unsigned datagrams (and the older, replayable signature).
pub const VERSION_1: u8 = 1;
/// Signed datagrams with the sender session's epoch (offset 24, `u64`).
pub const VERSION_2: u8 = 2;
pub const KIND_IMU: u8 = 1;
pub const KIND_UWB: u8 = 2;
/// Version 1's header; version 2 adds the epoch.
pub const HEADER_LEN: usize = 24;
pub const HEADER_LEN_V2: usize = 32;
pub const MAX_DATAGRAM: usize = 512;
/// Header flags (offset 22): the datagram ends in an HMAC-SHA256 tag ([`SessionKey`]).
pub const SIGNED: u16 = 1;
pub const TAG_LEN: usize = 32;

/// How a device states its accelerations (converted to m/s², world frame, gravity removed here).
pub mod acc_flags {
    pub const HAS_GYRO: u8 = 1 << 0;
    pub const HAS_BATTERY: u8 = 1 << 1;
    /// Units: 0 = m/s², 1 = g, 2 = milli-g (bits 2–3).
    pub const UNIT_SHIFT: u8 = 2;
    pub const UNIT_MASK: u8 = 0b11 << UNIT_SHIFT;
    /// The acceleration includes gravity (the receiver removes it).
    pub const WITH_GRAVITY: u8 = 1 << 4;
    /// The acceleration is in the sensor's own frame (the receiver rotates it to the world).
    pub const SENSOR_FRAME: u8 = 1 << 5;
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImuSample {
    pub sensor: u8,
    pub status: u8,
    /// Sensor → world, Y up.
    pub orientation: Quat,
    /// As sent; see the block's flags.
    pub acceleration: Vec3,
    pub gyro: Option<Vec3>,
    pub battery_percent: Option<u8>,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UwbSample {
    pub a: u8,
    pub b: u8,
    pub quality: u8,
    pub valid: bool,
    pub distance_m: f32,
}

#[derive(Clone, Debug, PartialEq)]
pub enum Payload {
    Imu { flags: u8, samples: Vec<ImuSample> },
    Uwb { samples: Vec<UwbSample> },
}

#[derive(Clone, Debug, PartialEq)]
pub struct Packet {
    pub device: u16,
    /// The sender session this packet belongs to (version 2; 0 in version 1, which has none):
    /// it grows each time a sender starts, so its sequence numbers may start again.
    pub epoch: u64,
    pub sequence: u32,
    pub capture_ns: u64,
    pub payload: Payload,
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    #[error("{0} bytes: shorter than the {HEADER_LEN}-byte header")]
    Short(usize),
    #[error("bad magic")]
    Magic,
    #[error("version {0} (this build reads {VERSION_1} and {VERSION_2})")]
    Version(u8),
    #[error("a version 2 datagram without a signature (version 2 is always signed)")]
    Unsigned2,
    #[error("unknown block kind {0}")]
    Kind(u8),
    #[error("{kind} block with {count} entries (at most {max})")]
    Count {
        kind: &'static str,
        count: usize,
        max: usize,
    },
    #[error("length {got} does not match the {want} bytes the header announces")]
    Length { got: usize, want: usize },
    #[error("entry {0}: sensor or pair index out of range")]
    Index(usize),
    #[error("entry {0}: value is not finite")]
    NotFinite(usize),
}

fn imu_entry_len(flags: u8) -> usize {
    2 + 16
        + 12
        + if flags & acc_flags::HAS_GYRO != 0 {
            12
        } else {
            0
        }
        + if flags & acc_flags::HAS_BATTERY != 0 {
            1
        } else {
            0
        }
}

const UWB_ENTRY_LEN: usize = 8;

/// The unsigned (version 1) datagram of `p`; its epoch is not sent.
pub fn encode(p: &Packet) -> Vec<u8> {
    encode_version(p, VERSION_1)
}

fn encode_version(p: &Packet, version: u8) -> Vec<u8> {
    let mut out = Vec::with_capacity(128);
    out.extend_from_slice(&MAGIC);
    out.push(version);
    let (kind, count, flags) = match &p.payload {
        Payload::Imu { flags, samples } => (KIND_IMU, samples.len(), *flags),
        Payload::Uwb { samples } => (KIND_UWB, samples.len(), 0),
    };
    out.push(kind);
    out.extend_from_slice(&p.device.to_le_bytes());
    out.extend_from_slice(&p.sequence.to_le_bytes());
    out.extend_from_slice(&p.capture_ns.to_le_bytes());
    out.push(count as u8);
    out.push(flags);
    out.extend_from_slice(&0u16.to_le_bytes());
    if version == VERSION_2 {
        out.extend_from_slice(&p.epoch.to_le_bytes());
    }
    let f = |out: &mut Vec<u8>, v: f32| out.extend_from_slice(&v.to_le_bytes());
    match &p.payload {
        Payload::Imu { flags, samples } => {
            for s in samples {
                out.push(s.sensor);
                out.push(s.status);
                for v in [
                    s.orientation.w,
                    s.orientation.x,
                    s.orientation.y,
                    s.orientation.z,
                ] {
                    f(&mut out, v);
                }
                for v in s.acceleration.to_array() {
                    f(&mut out, v);
                }
                if flags & acc_flags::HAS_GYRO != 0 {
                    for v in s.gyro.unwrap_or(Vec3::ZERO).to_array() {
                        f(&mut out, v);
                    }
                }
                if flags & acc_flags::HAS_BATTERY != 0 {
                    out.push(s.battery_percent.unwrap_or(0));
                }
            }
        }
        Payload::Uwb { samples } => {
            for s in samples {
                out.extend_from_slice(&[s.a, s.b, s.quality, s.valid as u8]);
                f(&mut out, s.distance_m);
            }
        }
    }
    out
}

/// A session's shared secret: senders sign each datagram with it ([`SessionKey::encode`]) and a
/// session given it takes only datagrams whose tag it verifies. The tag is HMAC-SHA256 over the
/// header (with [`SIGNED`] set, the epoch, sequence number and capture time in it) and the
/// entries, appended after them.
#[derive(Clone)]
pub struct SessionKey(Vec<u8>);

/// Why a session key was refused.
#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    #[error("the key is {0} bytes; at least {MIN_KEY_LEN} are needed")]
    TooShort(usize),
    #[error("cannot read: {0}")]
    Read(std::io::Error),
    #[error("{}: {error}", file.display())]
    File {
        file: std::path::PathBuf,
        error: Box<KeyError>,
    },
}

/// Keys shorter than this are refused: a short secret is guessed.
pub const MIN_KEY_LEN: usize = 16;

impl SessionKey {
    pub fn new(secret: &[u8]) -> Result<Self, KeyError> {
        if secret.len() < MIN_KEY_LEN {
            return Err(KeyError::TooShort(secret.len()));
        }
        Ok(SessionKey(secret.to_vec()))
    }

    /// The key in a file (its bytes, a trailing newline dropped).
    pub fn from_file(path: &std::path::Path) -> Result<Self, KeyError> {
        let in_file = |error| KeyError::File {
            file: path.to_owned(),
            error: Box::new(error),
        };
        let bytes = std::fs::read(path).map_err(|e| in_file(KeyError::Read(e)))?;
        let secret = bytes.strip_suffix(b"\n").unwrap_or(&bytes);
        let secret = secret.strip_suffix(b"\r").unwrap_or(secret);
        SessionKey::new(secret).map_err(in_file)
    }

    fn mac(&self) -> hmac::Hmac<sha2::Sha256> {
        use hmac::Mac;
        hmac::Hmac::new_from_slice(&self.0).expect("HMAC takes keys of any length")
    }

    /// The datagram of `p`, signed (version 2, with `p.epoch`).
    pub fn encode(&self, p: &Packet) -> Vec<u8> {
        self.sign(encode_version(p, VERSION_2))
    }

    /// `datagram` with its signature flag set and its tag appended.
    pub(super) fn sign(&self, mut out: Vec<u8>) -> Vec<u8> {
        use hmac::Mac;
        out[22..24].copy_from_slice(&SIGNED.to_le_bytes());
        let mut mac = self.mac();
        mac.update(&out);
        out.extend_from_slice(&mac.finalize().into_bytes());
        out
    }

    /// Whether `datagram` is signed with this key (the tag compared in constant time).
    pub fn verify(&self, datagram: &[u8]) -> bool {
        use hmac::Mac;
        if !is_signed(datagram) || datagram.len() < header_len(datagram) + TAG_LEN {
            return false;
        }
        let (body, tag) = datagram.split_at(datagram.len() - TAG_LEN);
        let mut mac = self.mac();
        mac.update(body);
        mac.verify_slice(tag).is_ok()
    }
}

/// Whether the header says a tag follows (it is checked only by [`SessionKey::verify`]).
pub fn is_signed(datagram: &[u8]) -> bool {
    datagram.len() >= HEADER_LEN && u16::from_le_bytes([datagram[22], datagram[23]]) & SIGNED != 0
}

/// The datagram's version byte (0 when it is too short to have one).
pub fn version(datagram: &[u8]) -> u8 {
    datagram.get(4).copied().unwrap_or(0)
}

fn header_len(datagram: &[u8]) -> usize {
    if version(datagram) == VERSION_2 {
        HEADER_LEN_V2
    } else {
        HEADER_LEN
    }
}

fn f32_at(b: &[u8], at: usize) -> f32 {
    f32::from_le_bytes(b[at..at + 4].try_into().expect("4 bytes"))
}

/// Decodes one datagram. Nothing in it is trusted: counts, lengths and indices are checked
/// before use, and non-finite numbers are refused.
pub fn decode(b: &[u8]) -> Result<Packet, DecodeError> {
    if b.len() < HEADER_LEN {
        return Err(DecodeError::Short(b.len()));
    }
    if b[0..4] != MAGIC {
        return Err(DecodeError::Magic);
    }
    if b[4] != VERSION_1 && b[4] != VERSION_2 {
        return Err(DecodeError::Version(b[4]));
    }
    if b[4] == VERSION_2 && !is_signed(b) {
        return Err(DecodeError::Unsigned2);
    }
    let header = header_len(b);
    // a signed datagram's tag follows its entries
    let b = if is_signed(b) {
        if b.len() < header + TAG_LEN {
            return Err(DecodeError::Short(b.len()));
        }
        &b[..b.len() - TAG_LEN]
    } else {
        b
    };
    let kind = b[5];
    let device = u16::from_le_bytes([b[6], b[7]]);
    let sequence = u32::from_le_bytes(b[8..12].try_into().unwrap());
    let capture_ns = u64::from_le_bytes(b[12..20].try_into().unwrap());
    let count = b[20] as usize;
    let flags = b[21];
    let epoch = if header == HEADER_LEN_V2 {
        u64::from_le_bytes(b[24..32].try_into().unwrap())
    } else {
        0
    };
    let body = &b[header..];
    let payload = match kind {
        KIND_IMU => {
            if count > 6 {
                return Err(DecodeError::Count {
                    kind: "IMU",
                    count,
                    max: 6,
                });
            }
            let len = imu_entry_len(flags);
            if body.len() != count * len {
                return Err(DecodeError::Length {
                    got: b.len(),
                    want: header + count * len,
                });
            }
            let mut samples = Vec::with_capacity(count);
            for k in 0..count {
                let e = &body[k * len..(k + 1) * len];
                if e[0] >= 6 {
                    return Err(DecodeError::Index(k));
                }
                let q = Quat::from_xyzw(f32_at(e, 6), f32_at(e, 10), f32_at(e, 14), f32_at(e, 2));
                let a = Vec3::new(f32_at(e, 18), f32_at(e, 22), f32_at(e, 26));
                let mut at = 30;
                let gyro = (flags & acc_flags::HAS_GYRO != 0).then(|| {
                    let g = Vec3::new(f32_at(e, at), f32_at(e, at + 4), f32_at(e, at + 8));
                    at += 12;
                    g
                });
                let battery_percent = (flags & acc_flags::HAS_BATTERY != 0).then(|| e[at]);
                if !q.is_finite() || !a.is_finite() || gyro.is_some_and(|g| !g.is_finite()) {
                    return Err(DecodeError::NotFinite(k));
                }
                samples.push(ImuSample {
                    sensor: e[0],
                    status: e[1],
                    orientation: q,
                    acceleration: a,
                    gyro,
                    battery_percent,
                });
            }
            Payload::Imu { flags, samples }
        }
        KIND_UWB => Payload::Uwb {
            samples: uwb_entries(body, count, header + count * UWB_ENTRY_LEN, b.len())?,
        },
        other => return Err(DecodeError::Kind(other)),
    };
    Ok(Packet {
        device,
        epoch,
        sequence,
        capture_ns,
        payload,
    })
}

/// A UWB block's `count` entries in `body` (the datagram, `got` bytes, should be `want`).
fn uwb_entries(
    body: &[u8],
    count: usize,
    want: usize,
    got: usize,
) -> Result<Vec<UwbSample>, DecodeError> {
    if count > 15 {
        return Err(DecodeError::Count {
            kind: "UWB",
            count,
            max: 15,
        });
    }
    if body.len() != count * UWB_ENTRY_LEN {
        return Err(DecodeError::Length { got, want });
    }
    let mut samples = Vec::with_capacity(count);
    for k in 0..count {
        let e = &body[k * UWB_ENTRY_LEN..(k + 1) * UWB_ENTRY_LEN];
        if e[0] >= 6 || e[1] >= 6 || e[0] == e[1] {
            return Err(DecodeError::Index(k));
        }
        let d = f32_at(e, 4);
        if !d.is_finite() {
            return Err(DecodeError::NotFinite(k));
        }
        samples.push(UwbSample {
            a: e[0],
            b: e[1],
            quality: e[2],
            valid: e[3] & 1 != 0,
            distance_m: d,
        });
    }
    Ok(samples)
}

/// Reads one length-prefixed frame from a byte stream (TCP, serial, stdin). `Ok(None)` at a clean
/// end of stream.
pub fn read_framed(
    r: &mut impl std::io::Read,
    buf: &mut Vec<u8>,
) -> std::io::Result<Option<usize>> {
    let mut len = [0u8; 2];
    match r.read_exact(&mut len) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => return Ok(None),
        Err(e) => return Err(e),
    }
    let n = u16::from_le_bytes(len) as usize;
    if n > MAX_DATAGRAM {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("frame of {n} bytes (at most {MAX_DATAGRAM})"),
        ));
    }
    buf.resize(n, 0);
    r.read_exact(buf)?;
    Ok(Some(n))
}

pub fn write_framed(w: &mut impl std::io::Write, datagram: &[u8]) -> std::io::Result<()> {
    w.write_all(&(datagram.len() as u16).to_le_bytes())?;
    w.write_all(datagram)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn imu_packet() -> Packet {
        Packet {
            device: 7,
            epoch: 0,
            sequence: 42,
            capture_ns: 1_234_567_890,
            payload: Payload::Imu {
                flags: acc_flags::HAS_GYRO | acc_flags::HAS_BATTERY | (1 << acc_flags::UNIT_SHIFT),
                samples: (0..crate::body::sensors::NUM_SENSORS as u8)
                    .map(|s| ImuSample {
                        sensor: s,
                        status: 0,
                        orientation: Quat::from_rotation_y(0.1 * s as f32),
                        acceleration: Vec3::new(0.1, -0.2, s as f32),
                        gyro: Some(Vec3::splat(0.5)),
                        battery_percent: Some(80 + s),
                    })
                    .collect(),
            },
        }
    }

    #[test]
    fn packets_round_trip() {
        let p = imu_packet();
        assert_eq!(decode(&encode(&p)).unwrap(), p);
        let u = Packet {
            device: 2,
            epoch: 0,
            sequence: 9,
            capture_ns: 5,
            payload: Payload::Uwb {
                samples: vec![
                    UwbSample {
                        a: 0,
                        b: 5,
                        quality: 200,
                        valid: true,
                        distance_m: 0.61,
                    },
                    UwbSample {
                        a: 3,
                        b: 4,
                        quality: 0,
                        valid: false,
                        distance_m: 0.0,
                    },
                ],
            },
        };
        assert_eq!(decode(&encode(&u)).unwrap(), u);
        let mut framed = Vec::new();
        write_framed(&mut framed, &encode(&u)).unwrap();
        let mut buf = Vec::new();
        let mut r = &framed[..];
        assert!(read_framed(&mut r, &mut buf).unwrap().is_some());
        assert_eq!(decode(&buf).unwrap(), u);
        assert!(read_framed(&mut r, &mut buf).unwrap().is_none());
    }

    #[test]
    fn version_2_carries_the_epoch_under_the_signature() {
        let key = SessionKey::new(b"sixteen byte key").unwrap();
        let p = Packet {
            epoch: 1_766_620_000_000_000_000,
            ..imu_packet()
        };
        let signed = key.encode(&p);
        assert_eq!(version(&signed), VERSION_2);
        assert_eq!(signed.len(), HEADER_LEN_V2 + 6 * 43 + TAG_LEN);
        assert!(key.verify(&signed));
        assert_eq!(decode(&signed).unwrap(), p);
        // the epoch, like the sequence number and the capture time, is under the tag
        for at in [8, 12, 24] {
            let mut b = signed.clone();
            b[at] ^= 1;
            assert!(!key.verify(&b), "byte {at} changed");
        }
        // version 2 is never unsigned
        let mut unsigned = signed[..signed.len() - TAG_LEN].to_vec();
        unsigned[22] = 0;
        assert_eq!(decode(&unsigned), Err(DecodeError::Unsigned2));
        // version 1 has no epoch
        assert_eq!(decode(&encode(&p)).unwrap().epoch, 0);
    }

    #[test]
    fn bad_datagrams_are_refused_with_the_reason() {
        let good = encode(&imu_packet());
        assert_eq!(decode(&good[..10]), Err(DecodeError::Short(10)));
        let mut b = good.clone();
        b[0] = b'X';
        assert_eq!(decode(&b), Err(DecodeError::Magic));
        let mut b = good.clone();
        b[20] = 200;
        assert!(matches!(decode(&b), Err(DecodeError::Count { .. })));
        assert!(matches!(
            decode(&good[..good.len() - 1]),
            Err(DecodeError::Length { .. })
        ));
        let mut b = good.clone();
        b[HEADER_LEN] = 9;
        assert_eq!(decode(&b), Err(DecodeError::Index(0)));
        let mut b = good.clone();
        b[HEADER_LEN + 2..HEADER_LEN + 6].copy_from_slice(&f32::NAN.to_le_bytes());
        assert_eq!(decode(&b), Err(DecodeError::NotFinite(0)));
    }

    #[test]
    fn random_and_truncated_bytes_never_panic() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(1);
        let good = encode(&imu_packet());
        for i in 0..200_000 {
            let mut b = if i % 2 == 0 {
                good.clone()
            } else {
                (0..rng.random_range(0..600))
                    .map(|_| rng.random())
                    .collect()
            };
            if i % 2 == 0 {
                for _ in 0..rng.random_range(1..8) {
                    let k = rng.random_range(0..b.len());
                    b[k] = rng.random();
                }
                b.truncate(rng.random_range(0..=b.len()));
            }
            let _ = decode(&b);
        }
    }
}
