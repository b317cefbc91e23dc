//! Who may feed a session. A session takes datagrams only from the devices it was told about:
//! an allow-list of device id and source address, given (`--allow 1@192.168.1.20`) or learned,
//! each device bound to the address its first datagram came from. With a session key it takes
//! only datagrams signed with that key (version 2), captured within [`FRESH_NS`] of now, whose
//! sequence number the device's window has not taken ([`SeqWindow`]): a datagram sent again is
//! refused, in a running session and in a new one. Everything else is dropped and counted per
//! source, so a second sensor set on the same network and port cannot mix into the recording
//! unseen; the state kept is bounded whatever arrives.

use super::protocol::{Packet, SessionKey, VERSION_2, version};
use super::sequence::{SeqCheck, SeqWindow};
use std::collections::{BTreeMap, HashMap};
use std::net::{IpAddr, SocketAddr};

/// One allowed source: a device id from an address (any port where none is given).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AllowedSource {
    pub device: u16,
    pub ip: IpAddr,
    pub port: Option<u16>,
}

impl std::str::FromStr for AllowedSource {
    type Err = crate::settings::BadValue;

    /// `DEVICE@IP` or `DEVICE@IP:PORT`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || {
            crate::settings::BadValue::new(s, "DEVICE@IP or DEVICE@IP:PORT (e.g. 1@192.168.1.20)")
        };
        let (device, addr) = s.split_once('@').ok_or_else(bad)?;
        let device = device.trim().parse().map_err(|_| bad())?;
        let addr = addr.trim();
        let (ip, port) = match addr.parse::<SocketAddr>() {
            Ok(a) => (a.ip(), Some(a.port())),
            Err(_) => (addr.parse().map_err(|_| bad())?, None),
        };
        Ok(AllowedSource { device, ip, port })
    }
}

impl std::fmt::Display for AllowedSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.port {
            Some(p) => write!(f, "{}@{}", self.device, SocketAddr::new(self.ip, p)),
            None => write!(f, "{}@{}", self.device, self.ip),
        }
    }
}

impl AllowedSource {
    fn admits(&self, device: u16, from: SocketAddr) -> bool {
        self.device == device && self.ip == from.ip() && self.port.is_none_or(|p| p == from.port())
    }
}

/// Why a datagram was dropped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Refusal {
    /// Not signed with the session's key (unsigned, or another key).
    Unsigned,
    /// Signed as version 1, whose datagrams carry no epoch: a replay cannot be told from it.
    Replayable,
    /// Signed, but captured further than [`FRESH_NS`] from the session's wall clock: an old
    /// datagram sent again (or a sender whose clock is off).
    Stale,
    /// A sequence number the device's window has taken before or left behind, or of an earlier
    /// sender session: a replay or a duplicate.
    Replayed,
    /// A device, or a device from an address, the session was not told about.
    NotAllowed,
    /// A device beyond the [`MAX_DEVICES`] the session keeps.
    TooManyDevices,
}

impl Refusal {
    fn why(self) -> String {
        match self {
            Refusal::Unsigned => "not signed with the session key".into(),
            Refusal::Replayable => "signed as version 1, which a replay cannot be told from".into(),
            Refusal::Stale => format!(
                "captured more than {} s from this machine's clock",
                FRESH_NS / 1_000_000_000
            ),
            Refusal::Replayed => "sequence number taken before or too old (a replay)".into(),
            Refusal::NotAllowed => "device or address not allowed".into(),
            Refusal::TooManyDevices => format!("more than {MAX_DEVICES} devices"),
        }
    }
}

/// Devices a session keeps state for: six IMUs and the UWB radios with room to spare. Any
/// further device is refused, so made-up device ids cannot grow the session's state.
pub const MAX_DEVICES: usize = 16;
/// (source, reason) pairs counted one by one; refusals beyond them are summed per reason, so a
/// flood from spoofed addresses cannot grow the counts or the status line.
pub const MAX_COUNTED_SOURCES: usize = 8;
/// A signed datagram's capture time (Unix ns) must lie this close to the receiving machine's
/// clock: what bounds a replay into a session that has not seen the original.
pub const FRESH_NS: u64 = 2_000_000_000;

/// Who may feed the session, and what it dropped.
pub struct Admission {
    key: Option<SessionKey>,
    /// Given sources; when empty and unsigned, each device is bound to its first datagram's
    /// address (with a key the signature is what identifies a device).
    allowed: Vec<AllowedSource>,
    bound: HashMap<u16, SocketAddr>,
    /// Per device taken: its sequence window.
    windows: HashMap<u16, SeqWindow>,
    /// Datagrams taken.
    pub taken: u64,
    /// Datagrams dropped, by source address and why (at most [`MAX_COUNTED_SOURCES`] pairs).
    pub refused: BTreeMap<(SocketAddr, Refusal), u64>,
    /// Datagrams dropped from the sources beyond those, by why.
    pub refused_elsewhere: BTreeMap<Refusal, u64>,
}

impl Admission {
    pub fn new(key: Option<SessionKey>, allowed: Vec<AllowedSource>) -> Self {
        Admission {
            key,
            allowed,
            bound: HashMap::new(),
            windows: HashMap::new(),
            taken: 0,
            refused: BTreeMap::new(),
            refused_elsewhere: BTreeMap::new(),
        }
    }

    /// Whether the session takes `datagram` (decoded as `p`), received from `from` at `now_ns`
    /// (Unix ns); a refusal is counted. Nothing of a refused datagram is kept: it binds no
    /// device and moves no window.
    pub fn admit(&mut self, datagram: &[u8], p: &Packet, from: SocketAddr, now_ns: u64) -> bool {
        match self.refusal(datagram, p, from, now_ns) {
            Some(r) => {
                let at = (from, r);
                if self.refused.contains_key(&at) || self.refused.len() < MAX_COUNTED_SOURCES {
                    *self.refused.entry(at).or_default() += 1;
                } else {
                    *self.refused_elsewhere.entry(r).or_default() += 1;
                }
                false
            }
            None => {
                if self.key.is_none() && self.allowed.is_empty() {
                    self.bound.entry(p.device).or_insert(from);
                }
                self.windows
                    .entry(p.device)
                    .and_modify(|w| {
                        w.take(p.epoch, p.sequence);
                    })
                    .or_insert_with(|| SeqWindow::new(p.epoch, p.sequence));
                self.taken += 1;
                true
            }
        }
    }

    fn refusal(
        &self,
        datagram: &[u8],
        p: &Packet,
        from: SocketAddr,
        now_ns: u64,
    ) -> Option<Refusal> {
        if let Some(key) = &self.key {
            if !key.verify(datagram) {
                return Some(Refusal::Unsigned);
            }
            if version(datagram) != VERSION_2 {
                return Some(Refusal::Replayable);
            }
            if p.capture_ns.abs_diff(now_ns) > FRESH_NS {
                return Some(Refusal::Stale);
            }
        }
        if !self.allowed.is_empty() {
            if !self.allowed.iter().any(|a| a.admits(p.device, from)) {
                return Some(Refusal::NotAllowed);
            }
        } else if self.key.is_none()
            && let Some(bound) = self.bound.get(&p.device)
            && *bound != from
        {
            return Some(Refusal::NotAllowed);
        }
        match self.windows.get(&p.device) {
            None if self.windows.len() >= MAX_DEVICES => Some(Refusal::TooManyDevices),
            None => None,
            Some(w) => match w.check(p.epoch, p.sequence) {
                SeqCheck::Ahead | SeqCheck::Fills => None,
                SeqCheck::Duplicate => Some(Refusal::Replayed),
                // unsigned senders have no epoch: far behind is a sender started again
                SeqCheck::Stale => self.key.is_some().then_some(Refusal::Replayed),
            },
        }
    }

    /// The sources each device is taken from (given, or learned).
    pub fn sources(&self) -> Vec<String> {
        if !self.allowed.is_empty() {
            return self.allowed.iter().map(|a| a.to_string()).collect();
        }
        if self.key.is_some() {
            let mut devices: Vec<&u16> = self.windows.keys().collect();
            devices.sort();
            return devices
                .iter()
                .map(|d| format!("{d} (signed, any address)"))
                .collect();
        }
        let mut bound: Vec<(&u16, &SocketAddr)> = self.bound.iter().collect();
        bound.sort();
        bound.iter().map(|(d, a)| format!("{d}@{a}")).collect()
    }

    /// Datagrams refused in all.
    pub fn refused_total(&self) -> u64 {
        self.refused.values().sum::<u64>() + self.refused_elsewhere.values().sum::<u64>()
    }

    /// What was refused, per source and reason: `10.0.0.7:5000: 412 (not signed with the session
    /// key)`, then what came from other sources, per reason.
    pub fn refused_summary(&self) -> Vec<String> {
        let from_sources = self
            .refused
            .iter()
            .map(|((from, why), n)| format!("{from}: {n} ({})", why.why()));
        let elsewhere = self
            .refused_elsewhere
            .iter()
            .map(|(why, n)| format!("other sources: {n} ({})", why.why()));
        from_sources.chain(elsewhere).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::live::protocol::{Payload, encode};

    fn packet(device: u16, sequence: u32, capture_ns: u64) -> Packet {
        Packet {
            device,
            epoch: 7,
            sequence,
            capture_ns,
            payload: Payload::Uwb { samples: vec![] },
        }
    }

    /// Admits `p` unsigned (or as `key` signs it) from `from` at time `now`.
    fn admit(adm: &mut Admission, p: &Packet, key: Option<&SessionKey>, from: &str) -> bool {
        let datagram = key.map_or_else(|| encode(p), |k| k.encode(p));
        adm.admit(&datagram, p, from.parse().unwrap(), p.capture_ns)
    }

    #[test]
    fn the_first_address_of_a_device_binds_it() {
        let (a, b) = ("10.0.0.1:5000", "10.0.0.2:5000");
        let mut adm = Admission::new(None, vec![]);
        assert!(admit(&mut adm, &packet(1, 0, 0), None, a));
        assert!(admit(&mut adm, &packet(2, 0, 0), None, a));
        assert!(
            !admit(&mut adm, &packet(1, 1, 0), None, b),
            "device 1 is a's"
        );
        assert!(
            admit(&mut adm, &packet(3, 0, 0), None, b),
            "a device of b's own"
        );
        assert_eq!(adm.refused[&(b.parse().unwrap(), Refusal::NotAllowed)], 1);
        assert_eq!(
            adm.sources(),
            vec!["1@10.0.0.1:5000", "2@10.0.0.1:5000", "3@10.0.0.2:5000"]
        );
        // unsigned duplicates are refused; a sender started again is taken
        assert!(!admit(&mut adm, &packet(1, 0, 0), None, a));
        assert!(admit(&mut adm, &packet(1, 500, 0), None, a));
        assert!(
            admit(&mut adm, &packet(1, 0, 0), None, a),
            "numbers from 0 again"
        );
        assert_eq!(adm.taken, 5);
    }

    #[test]
    fn given_sources_and_the_key_decide() {
        let allowed: AllowedSource = "1@10.0.0.1".parse().unwrap();
        assert_eq!(
            "1@10.0.0.1:7".parse::<AllowedSource>().unwrap().port,
            Some(7)
        );
        assert!("x@10.0.0.1".parse::<AllowedSource>().is_err());
        let key = SessionKey::new(b"sixteen byte key").unwrap();
        assert!(SessionKey::new(b"short").is_err());
        let mut adm = Admission::new(Some(key.clone()), vec![allowed]);
        let from: SocketAddr = "10.0.0.1:6000".parse().unwrap();
        let p = packet(1, 0, 1_000);
        assert!(adm.admit(&key.encode(&p), &p, from, 1_000));
        let p = packet(1, 1, 1_000);
        assert!(!adm.admit(&encode(&p), &p, from, 1_000), "unsigned");
        let other = SessionKey::new(b"another 16B key!").unwrap();
        assert!(
            !adm.admit(&other.encode(&p), &p, from, 1_000),
            "another key"
        );
        let mut tampered = key.encode(&p);
        tampered[8] ^= 1;
        assert!(
            !adm.admit(&tampered, &p, from, 1_000),
            "a changed sequence number"
        );
        let elsewhere = "10.0.0.9:6000".parse().unwrap();
        assert!(!adm.admit(&key.encode(&p), &p, elsewhere, 1_000));
        assert_eq!(adm.refused_total(), 4);
        // a signed datagram decodes as the same packet
        assert_eq!(crate::live::protocol::decode(&key.encode(&p)).unwrap(), p);
    }

    #[test]
    fn a_signed_datagram_is_taken_once_fresh_and_only_as_version_2() {
        let key = SessionKey::new(b"sixteen byte key").unwrap();
        let mut adm = Admission::new(Some(key.clone()), vec![]);
        let now = 1_766_620_000_000_000_000u64;
        let (a, b) = ("10.0.0.1:5000", "10.0.0.2:5000");
        let p = |seq| packet(1, seq, now);
        assert!(admit(&mut adm, &p(100), Some(&key), a));
        assert!(!admit(&mut adm, &p(100), Some(&key), a), "the same again");
        assert!(!admit(&mut adm, &p(100), Some(&key), b), "from elsewhere");
        assert!(
            admit(&mut adm, &p(102), Some(&key), b),
            "signed: any address"
        );
        assert!(admit(&mut adm, &p(101), Some(&key), a), "late, once");
        assert!(!admit(&mut adm, &p(101), Some(&key), a));
        assert!(
            !admit(&mut adm, &p(102 - 64), Some(&key), a),
            "behind the window"
        );
        // an earlier sender session's datagrams, and a newer one's
        let old = Packet { epoch: 6, ..p(200) };
        assert!(!admit(&mut adm, &old, Some(&key), a));
        let new = Packet { epoch: 8, ..p(0) };
        assert!(admit(&mut adm, &new, Some(&key), a));
        assert!(
            !admit(&mut adm, &p(103), Some(&key), a),
            "the old epoch is over"
        );
        // too far from this machine's clock, either way
        for t in [now - FRESH_NS - 1, now + FRESH_NS + 1] {
            let q = Packet {
                epoch: 8,
                ..packet(1, 1, t)
            };
            assert!(!adm.admit(&key.encode(&q), &q, a.parse().unwrap(), now));
        }
        // version 1's signature cannot tell a replay
        let v1 = key.sign(encode(&p(50)));
        assert!(!adm.admit(&v1, &p(50), a.parse().unwrap(), now));
        let counts: BTreeMap<Refusal, u64> =
            adm.refused
                .iter()
                .fold(BTreeMap::new(), |mut m, ((_, r), n)| {
                    *m.entry(*r).or_default() += n;
                    m
                });
        use Refusal::*;
        assert_eq!(
            counts,
            BTreeMap::from([(Replayable, 1), (Stale, 2), (Replayed, 6)])
        );
        assert_eq!(adm.taken, 4);
    }

    #[test]
    fn a_flood_from_many_sources_and_devices_keeps_the_state_bounded() {
        let key = SessionKey::new(b"sixteen byte key").unwrap();
        let wrong = SessionKey::new(b"another 16B key!").unwrap();
        let mut adm = Admission::new(Some(key.clone()), vec![]);
        for i in 0..65_536u32 {
            let from = format!(
                "10.{}.{}.{}:{}",
                i >> 16,
                (i >> 8) & 255,
                i & 255,
                1000 + i % 60_000
            );
            assert!(!admit(&mut adm, &packet(1, i, 0), Some(&wrong), &from));
        }
        let mut unsigned = Admission::new(None, vec![]);
        for d in 0..=u16::MAX {
            admit(&mut unsigned, &packet(d, 0, 0), None, "10.0.0.1:5000");
        }
        assert_eq!(unsigned.taken, MAX_DEVICES as u64);
        assert_eq!(unsigned.sources().len(), MAX_DEVICES);
        for adm in [&adm, &unsigned] {
            let summary = adm.refused_summary().join(", ");
            assert!(summary.len() < 1024, "{} bytes", summary.len());
            assert!(adm.refused.len() <= MAX_COUNTED_SOURCES);
        }
        assert_eq!(adm.refused_total(), 65_536);
        assert!(
            adm.refused_summary()
                .last()
                .unwrap()
                .starts_with("other sources: 65528")
        );
        assert_eq!(unsigned.refused_total(), 65_536 - MAX_DEVICES as u64);
    }
}
