//! The session's receiver: a thread that takes datagrams off the UDP socket, decodes them (our
//! wire format, or the SlimeVR trackers' protocol, which it answers as their server), lets
//! through only what the session's admission takes, and queues them for the session (bounded:
//! beyond the queue's capacity it drops and counts).

use super::admission::Admission;
use super::clock::unix_ns;
use super::protocol::{Packet, decode, encode};
use super::slimevr::packets::MAX_DATAGRAM as SLIMEVR_MAX_DATAGRAM;
use super::slimevr::server::SlimeServer;
use crossbeam_channel::{Receiver, Sender, bounded};
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Packets waiting for the poser; beyond this the receiver drops (and counts) them.
pub const QUEUE_CAPACITY: usize = 2048;

/// One admitted datagram: decoded, when it arrived (Unix ns), from whom, and its bytes (in our
/// wire format: a SlimeVR tracker's packet as the session took it).
pub(super) struct Received {
    pub(super) packet: Packet,
    pub(super) at: u64,
    pub(super) from: SocketAddr,
    pub(super) datagram: Vec<u8>,
}

/// What the socket speaks.
pub enum Wire {
    Ultrapose,
    /// SlimeVR trackers, this session their server.
    SlimeVr(SlimeServer),
}

pub(super) struct Receiver_ {
    pub(super) rx: Receiver<Received>,
    pub(super) malformed: Arc<AtomicU64>,
    pub(super) admission: Arc<Mutex<Admission>>,
    pub(super) dropped: Arc<AtomicU64>,
    pub(super) stop: Arc<AtomicBool>,
    /// The trackers' server, when the socket speaks SlimeVR.
    pub(super) slimevr: Option<Arc<Mutex<SlimeServer>>>,
}

/// What the receiving thread shares with the session.
struct Intake {
    tx: Sender<Received>,
    admission: Arc<Mutex<Admission>>,
    malformed: Arc<AtomicU64>,
    dropped: Arc<AtomicU64>,
}

impl Intake {
    /// Admits and queues `packet`, whose bytes are `datagram`.
    fn offer(&self, packet: Packet, datagram: &[u8], from: SocketAddr, now: u64) {
        let admitted = self
            .admission
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .admit(datagram, &packet, from, now);
        if !admitted {
            return;
        }
        let received = Received {
            packet,
            at: now,
            from,
            datagram: datagram.to_vec(),
        };
        if self.tx.try_send(received).is_err() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}

pub(super) fn spawn_receiver(
    listen: SocketAddr,
    admission: Admission,
    wire: Wire,
) -> std::io::Result<Receiver_> {
    let sock = UdpSocket::bind(listen)?;
    sock.set_read_timeout(Some(Duration::from_millis(100)))?;
    let (tx, rx) = bounded(QUEUE_CAPACITY);
    let intake = Intake {
        tx,
        admission: Arc::new(Mutex::new(admission)),
        malformed: Arc::new(AtomicU64::new(0)),
        dropped: Arc::new(AtomicU64::new(0)),
    };
    let stop = Arc::new(AtomicBool::new(false));
    let slimevr = match wire {
        Wire::Ultrapose => None,
        Wire::SlimeVr(server) => Some(Arc::new(Mutex::new(server))),
    };
    let out = Receiver_ {
        rx,
        malformed: intake.malformed.clone(),
        admission: intake.admission.clone(),
        dropped: intake.dropped.clone(),
        stop: stop.clone(),
        slimevr: slimevr.clone(),
    };
    std::thread::Builder::new()
        .name("udp-receiver".into())
        .spawn(move || match slimevr {
            None => receive_ours(&sock, &intake, &stop),
            Some(server) => receive_slimevr(&sock, &intake, &stop, &server),
        })?;
    Ok(out)
}

fn receive_ours(sock: &UdpSocket, intake: &Intake, stop: &AtomicBool) {
    let mut buf = [0u8; super::protocol::MAX_DATAGRAM + 1];
    while !stop.load(Ordering::Relaxed) {
        let Ok((n, from)) = sock.recv_from(&mut buf) else {
            continue;
        };
        match decode(&buf[..n]) {
            Ok(p) => intake.offer(p, &buf[..n], from, unix_ns()),
            Err(_) => {
                intake.malformed.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

/// As the SlimeVR server: answers each tracker, sends the heartbeats that keep them connected,
/// and queues their rotations as our packets (recorded in our wire format).
fn receive_slimevr(
    sock: &UdpSocket,
    intake: &Intake,
    stop: &AtomicBool,
    server: &Mutex<SlimeServer>,
) {
    let mut buf = [0u8; SLIMEVR_MAX_DATAGRAM + 1];
    while !stop.load(Ordering::Relaxed) {
        let got = sock.recv_from(&mut buf);
        let now = unix_ns();
        let mut s = server.lock().unwrap_or_else(|e| e.into_inner());
        // a send that fails (a tracker gone from the network) loses only that reply
        for (to, beat) in s.keepalive(now) {
            let _ = sock.send_to(&beat, to);
        }
        let Ok((n, from)) = got else {
            continue;
        };
        let taken = s.take(&buf[..n], from, now);
        drop(s);
        for r in &taken.replies {
            let _ = sock.send_to(r, from);
        }
        for p in taken.packets {
            let datagram = encode(&p);
            intake.offer(p, &datagram, from, now);
        }
    }
}
