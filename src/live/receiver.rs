//! The session's receiver: a thread that takes datagrams off the UDP socket, decodes them, lets
//! through only what the session's admission takes, and queues them for the session (bounded:
//! beyond the queue's capacity it drops and counts).

use super::admission::Admission;
use super::clock::unix_ns;
use super::protocol::{Packet, decode};
use crossbeam_channel::{Receiver, bounded};
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Packets waiting for the poser; beyond this the receiver drops (and counts) them.
pub const QUEUE_CAPACITY: usize = 2048;

/// One admitted datagram: decoded, when it arrived (Unix ns), from whom, and its bytes.
pub(super) struct Received {
    pub(super) packet: Packet,
    pub(super) at: u64,
    pub(super) from: SocketAddr,
    pub(super) datagram: Vec<u8>,
}

pub(super) struct Receiver_ {
    pub(super) rx: Receiver<Received>,
    pub(super) malformed: Arc<AtomicU64>,
    pub(super) admission: Arc<Mutex<Admission>>,
    pub(super) dropped: Arc<AtomicU64>,
    pub(super) stop: Arc<AtomicBool>,
}

pub(super) fn spawn_receiver(
    listen: SocketAddr,
    admission: Admission,
) -> std::io::Result<Receiver_> {
    let sock = UdpSocket::bind(listen)?;
    let admission = Arc::new(Mutex::new(admission));
    let adm = admission.clone();
    sock.set_read_timeout(Some(Duration::from_millis(100)))?;
    let (tx, rx) = bounded(QUEUE_CAPACITY);
    let malformed = Arc::new(AtomicU64::new(0));
    let dropped = Arc::new(AtomicU64::new(0));
    let stop = Arc::new(AtomicBool::new(false));
    let (m, d, s) = (malformed.clone(), dropped.clone(), stop.clone());
    std::thread::Builder::new()
        .name("udp-receiver".into())
        .spawn(move || {
            let mut buf = [0u8; super::protocol::MAX_DATAGRAM + 1];
            while !s.load(Ordering::Relaxed) {
                let Ok((n, from)) = sock.recv_from(&mut buf) else {
                    continue;
                };
                let now = unix_ns();
                match decode(&buf[..n]) {
                    Ok(p) => {
                        let admitted = adm.lock().unwrap_or_else(|e| e.into_inner()).admit(
                            &buf[..n],
                            &p,
                            from,
                            now,
                        );
                        if !admitted {
                            continue;
                        }
                        let received = Received {
                            packet: p,
                            at: now,
                            from,
                            datagram: buf[..n].to_vec(),
                        };
                        if tx.try_send(received).is_err() {
                            d.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                    Err(_) => {
                        m.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
        })?;
    Ok(Receiver_ {
        rx,
        malformed,
        admission,
        dropped,
        stop,
    })
}
