//! Attacks on a live session over loopback UDP, each from the bytes the red-team report gives:
//! datagrams with made-up capture times, a captured signed stream sent again (into the running
//! session and into a new one), and a flood from many addresses with the wrong key.

use std::net::{SocketAddr, UdpSocket};
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};
use ultrapose::live::protocol::{Packet, Payload, SessionKey, decode, encode};
use ultrapose::live::replay::{Impairments, Replayer};
use ultrapose::live::session::{
    AdmissionSettings, LiveOptions, LiveReport, SessionEvent, run_with,
};
use ultrapose::poser::drive::offline::Poser;
use ultrapose::poser::drive::online::OnlineSettings;
use ultrapose::poser::model::{DEFAULT_MODEL, LoadedModel};
use ultrapose::record::{Recording, read_recording};

fn clip(frames: usize) -> Recording {
    let (mut demo, _) = read_recording(Path::new("recordings/demo.mcap")).unwrap();
    demo.frames.truncate(frames);
    demo
}

fn poser() -> Poser {
    Poser::new(LoadedModel::load(Path::new(DEFAULT_MODEL)).unwrap())
}

fn session(listen: SocketAddr, record: Option<&Path>, key: Option<SessionKey>) -> LiveOptions {
    LiveOptions {
        listen,
        record: record.map(Path::to_owned),
        duration_s: Some(60.0),
        idle_timeout_s: 1.0,
        online: OnlineSettings::default(),
        calibrate: None,
        fuser: Default::default(),
        status_every_s: 0.25,
        slimevr: None,
        admission: AdmissionSettings {
            key,
            allow: Vec::new(),
        },
        without_uwb: None,
    }
}

fn free_loopback_addr() -> SocketAddr {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
}

/// Runs a session on `opts` while `feed` sends to it; the report and every status line.
fn run_session(
    poser: &Poser,
    opts: &LiveOptions,
    feed: impl FnOnce() + Send,
) -> (LiveReport, Vec<String>) {
    let stop = AtomicBool::new(false);
    std::thread::scope(|s| {
        let session = s.spawn(|| {
            let mut status = Vec::new();
            let report = run_with(poser, opts, Default::default(), &stop, None, &mut |e| {
                if let SessionEvent::Status(line) = e {
                    status.push(line);
                }
            })
            .unwrap();
            (report, status)
        });
        std::thread::sleep(Duration::from_millis(300));
        feed();
        session.join().unwrap()
    })
}

/// Sends `clip` as a sender signs it to a socket of the test's own, handing each datagram to
/// `on` as it arrives there (the way a relay, or an attacker on the path, sees it).
fn intercept(clip: &Recording, key: Option<SessionKey>, mut on: impl FnMut(&[u8])) {
    let tap = UdpSocket::bind("127.0.0.1:0").unwrap();
    tap.set_read_timeout(Some(Duration::from_millis(500)))
        .unwrap();
    let to = tap.local_addr().unwrap();
    std::thread::scope(|s| {
        s.spawn(|| {
            let mut r = Replayer::new(to, 1.0, 3, &Impairments::default())
                .unwrap()
                .signed(key);
            for f in &clip.frames {
                r.push(f).unwrap();
            }
            r.finish().unwrap();
        });
        let mut buf = [0u8; 1024];
        while let Ok(n) = tap.recv(&mut buf) {
            on(&buf[..n]);
        }
    });
}

/// The datagrams a recording's raw channel holds, in order.
fn raw_datagrams(file: &Path) -> Vec<Vec<u8>> {
    use prost::Message;
    let mut out = Vec::new();
    ultrapose::record::mcap_read::for_each_message(
        file,
        |topic, _, _, data| {
            if topic == "/raw/packets" {
                out.push(
                    ultrapose::record::proto::RawPacket::decode(data)
                        .unwrap()
                        .datagram,
                );
            }
            Ok(())
        },
        |_| {},
    )
    .unwrap();
    out
}

/// Item 1: a 24-byte UWB block with no entries captured at `u64::MAX` (it used to re-anchor the
/// clock and make frames towards 2^64 until memory ran out), and then one captured 1.99 s ahead
/// every half second (it used to turn most frames into gaps). The session records the stream as
/// it was sent: every frame, no gap, the hostile datagrams counted as off the clock.
#[test]
fn datagrams_with_made_up_capture_times_neither_end_a_session_nor_make_gaps() {
    let clip = clip(150);
    let poser = poser();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("hostile.mcap");
    let listen = free_loopback_addr();
    let opts = session(listen, Some(&out), None);
    let hostile = |capture_ns: u64, sequence: u32| {
        encode(&Packet {
            device: 9,
            epoch: 0,
            sequence,
            capture_ns,
            payload: Payload::Uwb { samples: vec![] },
        })
    };
    assert_eq!(hostile(u64::MAX, 0).len(), 24);
    let (report, status) = run_session(&poser, &opts, || {
        std::thread::scope(|s| {
            s.spawn(|| {
                let mut r = Replayer::new(listen, 1.0, 3, &Impairments::default()).unwrap();
                for f in &clip.frames {
                    r.push(f).unwrap();
                }
                r.finish().unwrap();
            });
            let attacker = UdpSocket::bind("127.0.0.1:0").unwrap();
            std::thread::sleep(Duration::from_millis(200));
            attacker.send_to(&hostile(u64::MAX, 0), listen).unwrap();
            for k in 1..5 {
                std::thread::sleep(Duration::from_millis(500));
                let ahead = ultrapose::live::clock::unix_ns() + 1_990_000_000;
                attacker.send_to(&hostile(ahead, k), listen).unwrap();
            }
        });
    });
    assert_eq!(report.off_clock, 5, "{status:?}");
    assert_eq!(report.gaps, 0, "{status:?}");
    let (rec, _) = read_recording(&out).unwrap();
    assert!(
        (149..=150).contains(&rec.frames.len()),
        "{} frames",
        rec.frames.len()
    );
    assert!(
        status.iter().any(|l| l.contains("5 off the clock")),
        "{status:?}"
    );
}

/// Item 2: a signed stream captured on its way and sent again. Into the running session: the
/// first datagram raced ahead of the real one from another address, then ten old datagrams after
/// every real one (duplicates and rolled-back sequence numbers), while the real stream loses
/// every seventh datagram. The session takes exactly what the real stream delivered, counts
/// exactly its loss, and refuses every replay. Into a new session two seconds later: nothing.
#[test]
fn a_captured_signed_stream_sent_again_is_refused() {
    let key = SessionKey::new(b"a lab's shared secret, 32 bytes!").unwrap();
    let clip = clip(150);
    let poser = poser();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("signed.mcap");
    let listen = free_loopback_addr();
    let opts = session(listen, Some(&out), Some(key.clone()));
    let mut delivered: Vec<Vec<u8>> = Vec::new();
    let mut replays = 0u64;
    let mut captured: Vec<Vec<u8>> = Vec::new();
    let (report, _) = run_session(&poser, &opts, || {
        let relay = UdpSocket::bind("127.0.0.1:0").unwrap();
        let attacker = UdpSocket::bind("127.0.0.1:0").unwrap();
        intercept(&clip, Some(key.clone()), |d| {
            let i = captured.len();
            captured.push(d.to_vec());
            if i == 0 {
                attacker.send_to(d, listen).unwrap();
                delivered.push(d.to_vec());
                std::thread::sleep(Duration::from_millis(5));
                relay.send_to(d, listen).unwrap();
                replays += 1;
                return;
            }
            if i % 7 == 3 {
                return;
            }
            relay.send_to(d, listen).unwrap();
            delivered.push(d.to_vec());
            for back in [0, 1, 2, 3, 5, 8, 13, 21, 34, 55] {
                let old = &delivered[delivered.len().saturating_sub(1 + back)];
                attacker.send_to(old, listen).unwrap();
                replays += 1;
            }
        });
    });
    let ended = Instant::now();
    assert_eq!(report.taken, delivered.len() as u64);
    assert_eq!(report.refused, replays, "{:?}", report.refused_by_source);
    assert_eq!(
        raw_datagrams(&out),
        delivered,
        "the recording holds the real stream"
    );
    // the loss is the real stream's: the sequence numbers it skipped
    let mut top = std::collections::BTreeMap::<u16, u32>::new();
    let packets: Vec<Packet> = captured.iter().map(|d| decode(d).unwrap()).collect();
    for (i, p) in packets.iter().enumerate() {
        if i % 7 != 3 {
            let t = top.entry(p.device).or_default();
            *t = (*t).max(p.sequence);
        }
    }
    let lost = packets
        .iter()
        .enumerate()
        .filter(|(i, p)| i % 7 == 3 && p.sequence < top[&p.device])
        .count();
    assert_eq!(report.lost_packets, lost as u64);

    // into a new session once the stream is two seconds old
    std::thread::sleep(Duration::from_millis(2_100).saturating_sub(ended.elapsed()));
    let listen = free_loopback_addr();
    // nothing is taken, so the session would wait for a first datagram: it ends by the clock
    let opts = LiveOptions {
        duration_s: Some(2.0),
        ..session(listen, None, Some(key.clone()))
    };
    let (report, _) = run_session(&poser, &opts, || {
        let attacker = UdpSocket::bind("127.0.0.1:0").unwrap();
        for d in &captured {
            attacker.send_to(d, listen).unwrap();
            std::thread::sleep(Duration::from_micros(200));
        }
    });
    assert_eq!(report.taken, 0);
    assert_eq!(report.frames, 0);
    assert_eq!(report.refused, captured.len() as u64);
    assert!(report.refused_by_source[0].contains("from this machine's clock"));
}

/// Item 3: datagrams signed with the wrong key from a thousand addresses while the real stream
/// flows. The real stream is taken whole; what is refused is counted in a bounded table, and no
/// status line grows past 2 KB.
#[test]
fn a_wrong_key_flood_from_many_addresses_keeps_the_state_and_the_status_small() {
    let key = SessionKey::new(b"a lab's shared secret, 32 bytes!").unwrap();
    let wrong = SessionKey::new(b"someone else's secret, 32 bytes!").unwrap();
    let clip = clip(150);
    let poser = poser();
    let listen = free_loopback_addr();
    let opts = session(listen, None, Some(key.clone()));
    let mut flood = 0u64;
    let mut sent = 0u64;
    let (report, status) = run_session(&poser, &opts, || {
        std::thread::scope(|s| {
            let real = s.spawn(|| {
                let mut r = Replayer::new(listen, 1.0, 3, &Impairments::default())
                    .unwrap()
                    .signed(Some(key.clone()));
                for f in &clip.frames {
                    r.push(f).unwrap();
                }
                r.finish().unwrap().sent
            });
            let forged = wrong.encode(&Packet {
                device: 1,
                epoch: 1,
                sequence: 0,
                capture_ns: ultrapose::live::clock::unix_ns(),
                payload: Payload::Uwb { samples: vec![] },
            });
            for i in 0..1000u32 {
                let from = format!("127.0.{}.{}:0", 1 + i / 250, 1 + i % 250);
                let Ok(sock) = UdpSocket::bind(&from) else {
                    continue;
                };
                sock.send_to(&forged, listen).unwrap();
                flood += 1;
                std::thread::sleep(Duration::from_micros(1500));
            }
            sent = real.join().unwrap();
        });
    });
    assert!(flood >= 900, "{flood} sources bound");
    assert_eq!(report.taken, sent);
    assert_eq!(report.refused, flood);
    assert!(
        report.refused_by_source.len() <= 9,
        "{:?}",
        report.refused_by_source
    );
    let longest = status.iter().map(String::len).max().unwrap();
    assert!(longest <= 2048, "a status line of {longest} bytes");
    assert!(
        status.iter().any(|l| l.contains("more sources")),
        "{status:?}"
    );
}
