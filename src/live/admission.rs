//! Who may feed a session. A session takes datagrams only from the devices it was told about:
//! an allow-list of device id and source address, given (`--allow 1@192.168.1.20`) or learned,
//! each device bound to the address its first datagram came from. With a session key it takes
//! only datagrams signed with that key. Everything else is dropped and counted per source, so a
//! second sensor set on the same network and port cannot mix into the recording unseen.

use super::protocol::SessionKey;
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
    type Err = String;

    /// `DEVICE@IP` or `DEVICE@IP:PORT`.
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("'{s}': expected DEVICE@IP or DEVICE@IP:PORT (e.g. 1@192.168.1.20)");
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
    /// A device, or a device from an address, the session was not told about.
    NotAllowed,
}

/// Who may feed the session, and what it dropped.
pub struct Admission {
    key: Option<SessionKey>,
    /// Given sources; when empty, each device is bound to its first datagram's address.
    allowed: Vec<AllowedSource>,
    bound: HashMap<u16, SocketAddr>,
    /// Datagrams dropped, by source address and why.
    pub refused: BTreeMap<(SocketAddr, Refusal), u64>,
}

impl Admission {
    pub fn new(key: Option<SessionKey>, allowed: Vec<AllowedSource>) -> Self {
        Admission {
            key,
            allowed,
            bound: HashMap::new(),
            refused: BTreeMap::new(),
        }
    }

    /// Whether the session takes `datagram`, which says it comes from `device`, received from
    /// `from`; a refusal is counted.
    pub fn admit(&mut self, datagram: &[u8], device: u16, from: SocketAddr) -> bool {
        let refusal = if self.key.as_ref().is_some_and(|k| !k.verify(datagram)) {
            Some(Refusal::Unsigned)
        } else if !self.allowed.is_empty() {
            (!self.allowed.iter().any(|a| a.admits(device, from))).then_some(Refusal::NotAllowed)
        } else {
            let bound = *self.bound.entry(device).or_insert(from);
            (bound != from).then_some(Refusal::NotAllowed)
        };
        if let Some(r) = refusal {
            *self.refused.entry((from, r)).or_default() += 1;
        }
        refusal.is_none()
    }

    /// The sources each device is taken from (given, or learned).
    pub fn sources(&self) -> Vec<String> {
        if !self.allowed.is_empty() {
            return self.allowed.iter().map(|a| a.to_string()).collect();
        }
        let mut bound: Vec<(&u16, &SocketAddr)> = self.bound.iter().collect();
        bound.sort();
        bound.iter().map(|(d, a)| format!("{d}@{a}")).collect()
    }

    /// Datagrams refused in all.
    pub fn refused_total(&self) -> u64 {
        self.refused.values().sum()
    }

    /// What was refused, per source and reason: `10.0.0.7:5000: 412 (not signed with the session
    /// key)`.
    pub fn refused_summary(&self) -> Vec<String> {
        self.refused
            .iter()
            .map(|((from, why), n)| {
                let why = match why {
                    Refusal::Unsigned => "not signed with the session key",
                    Refusal::NotAllowed => "device or address not allowed",
                };
                format!("{from}: {n} ({why})")
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::live::protocol::{Packet, Payload, encode};

    fn datagram(device: u16) -> Vec<u8> {
        encode(&Packet {
            device,
            sequence: 0,
            capture_ns: 0,
            payload: Payload::Uwb { samples: vec![] },
        })
    }

    #[test]
    fn the_first_address_of_a_device_binds_it() {
        let (a, b): (SocketAddr, SocketAddr) = (
            "10.0.0.1:5000".parse().unwrap(),
            "10.0.0.2:5000".parse().unwrap(),
        );
        let mut adm = Admission::new(None, vec![]);
        assert!(adm.admit(&datagram(1), 1, a));
        assert!(adm.admit(&datagram(2), 2, a));
        assert!(!adm.admit(&datagram(1), 1, b), "device 1 is a's");
        assert!(adm.admit(&datagram(3), 3, b), "a device of b's own");
        assert_eq!(adm.refused[&(b, Refusal::NotAllowed)], 1);
        assert_eq!(
            adm.sources(),
            vec!["1@10.0.0.1:5000", "2@10.0.0.1:5000", "3@10.0.0.2:5000"]
        );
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
        let p = Packet {
            device: 1,
            sequence: 0,
            capture_ns: 0,
            payload: Payload::Uwb { samples: vec![] },
        };
        assert!(adm.admit(&key.encode(&p), 1, from));
        assert!(!adm.admit(&encode(&p), 1, from), "unsigned");
        let other = SessionKey::new(b"another 16B key!").unwrap();
        assert!(!adm.admit(&other.encode(&p), 1, from), "another key");
        let mut tampered = key.encode(&p);
        tampered[8] ^= 1;
        assert!(!adm.admit(&tampered, 1, from), "a changed sequence number");
        assert!(!adm.admit(&key.encode(&p), 1, "10.0.0.9:6000".parse().unwrap()));
        assert_eq!(adm.refused_total(), 4);
        // a signed datagram decodes as the same packet
        assert_eq!(crate::live::protocol::decode(&key.encode(&p)).unwrap(), p);
    }
}
