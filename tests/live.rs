//! The live path end to end over loopback UDP: the demo recording replayed with 10 % loss, jitter
//! and reordering into a live session that poses and records; then the recording is checked.

mod common;

use std::path::Path;
use std::sync::atomic::AtomicBool;
use ultrapose::body::{SensorSites, Skeleton};
use ultrapose::eval::per_frame;
use ultrapose::live::replay::{Impairments, replay};
use ultrapose::live::session::{LiveOptions, run};
use ultrapose::poser::drive::offline::Poser;
use ultrapose::poser::drive::online::{OnlinePoser, OnlineSettings};
use ultrapose::poser::model::{DEFAULT_MODEL, LoadedModel};
use ultrapose::record::read_recording;

#[test]
fn replayed_with_loss_jitter_and_reordering_every_frame_is_posed_or_marked() {
    replay_and_check(0);
}

#[test]
fn with_a_lookahead_every_frame_is_posed_too_and_the_held_poses_are_recorded_at_the_end() {
    replay_and_check(5);
}

/// Replays three seconds of the demo, impaired, into a live session posing with `lookahead`,
/// and checks its recording against the online driver on the clean clip.
fn replay_and_check(lookahead: usize) {
    let (demo, _) = read_recording(Path::new("recordings/demo.mcap")).unwrap();
    // three seconds of the demo
    let mut clip = demo.clone();
    clip.frames.truncate(180);
    let gt = demo.ground_truth.as_ref().unwrap().slice(0..180);
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("live.mcap");
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let listen: std::net::SocketAddr = format!("127.0.0.1:{port}").parse().unwrap();
    let online = OnlineSettings {
        lookahead,
        ..Default::default()
    };
    let opts = LiveOptions {
        listen,
        record: Some(out.clone()),
        duration_s: Some(120.0),
        idle_timeout_s: 1.5,
        online: online.clone(),
        calibrate: None,
        fuser: Default::default(),
        status_every_s: 1.0,
        slimevr: None,
        admission: Default::default(),
        without_uwb: None,
    };
    let poser = Poser::new(LoadedModel::load(Path::new(DEFAULT_MODEL)).unwrap());
    let stop = AtomicBool::new(false);
    let report = std::thread::scope(|s| {
        let session = s.spawn(|| run(&poser, &opts, Default::default(), &stop).unwrap());
        std::thread::sleep(std::time::Duration::from_millis(300));
        let stats = replay(
            &clip,
            listen,
            1.0,
            3,
            &Impairments {
                loss: 0.1,
                jitter_ms: 5.0,
                reorder: 0.05,
                seed: 11,
            },
        )
        .unwrap();
        assert!(stats.dropped > 10 && stats.reordered > 3, "{stats:?}");
        (session.join().unwrap(), stats)
    });
    let (report, sent) = (report.0, report.1.sent);
    let (rec, file) = read_recording(&out).unwrap();
    assert!(!file.truncated, "the session finished its file");
    provenance_and_raw_packets(&out, &rec, sent, dir.path());
    // every frame is there (dense) and is either posed or marked as a gap
    assert!(rec.frames.len() >= 175, "{} frames", rec.frames.len());
    assert_eq!(report.frames as usize, rec.frames.len());
    let gap_frames: std::collections::HashSet<u64> = rec
        .gaps
        .iter()
        .flat_map(|g| g.frame..g.frame + g.frames as u64)
        .collect();
    let pred = rec.prediction.as_ref().expect("predictions");
    let mut unposed = 0;
    for (k, f) in rec.frames.iter().enumerate() {
        let is_gap = gap_frames.contains(&(k as u64));
        assert_eq!(
            is_gap,
            !f.imu_valid.iter().any(|v| *v),
            "frame {k}: gap marks match the data"
        );
        unposed += (!is_gap && pred.inference_ms[k] == 0.0) as u64;
    }
    // frames that waited while the poser was behind got their poses from the next window
    assert_eq!(unposed, 0, "predictions for every non-gap frame");
    assert_eq!(report.behind, report.posed_late);
    assert_eq!(
        (report.posed + report.behind) as usize + gap_frames.len(),
        rec.frames.len()
    );
    // accuracy: within 40 % and half a centimetre of the online driver on the clean clip (about
    // a tenth of the IMU packets are lost and their samples filled in, which the sensor skip
    // passes straight into the measured bones, so the live poses are the worse)
    let skel = Skeleton::smpl_male();
    let sites = SensorSites::from_offsets(skel);
    let n = rec.frames.len().min(gt.len());
    let live = per_frame(
        &pred.motion.slice(0..n),
        Some(&gt.slice(0..n)),
        None,
        skel,
        &sites,
    );
    let mut reference = OnlinePoser::new(&poser, online).unwrap();
    let mut rots = Vec::new();
    let mut roots = Vec::new();
    let mut posed: Vec<_> = clip.frames[..n]
        .iter()
        .flat_map(|f| reference.push(f).unwrap())
        .collect();
    posed.extend(reference.finish());
    for p in posed {
        rots.push(p.pose.local_rot);
        roots.push(p.pose.root);
    }
    let ref_motion = ultrapose::body::Motion::new(60.0, rots, roots);
    let offline = per_frame(&ref_motion, Some(&gt.slice(0..n)), None, skel, &sites);
    let keep: Vec<usize> = (0..n)
        .filter(|k| !gap_frames.contains(&(*k as u64)))
        .collect();
    let mean = |m: &[ultrapose::eval::FrameMetrics]| {
        keep.iter().map(|&k| m[k].jpe_cm as f64).sum::<f64>() / keep.len() as f64
    };
    let (jl, jr) = (mean(&live), mean(&offline));
    eprintln!(
        "live: {} frames, {} gaps, {} behind, {} packets lost; JPE live {jl:.2} cm vs clean online {jr:.2} cm; latency p50 {:.1} ms",
        rec.frames.len(),
        gap_frames.len(),
        report.behind,
        report.lost_packets,
        ultrapose::live::session::LiveReport::percentile(&report.latency_ms, 0.5)
    );
    assert!(
        jl <= 1.4 * jr + 0.5,
        "live JPE {jl:.2} cm is not within 40 % and 0.5 cm of {jr:.2} cm"
    );
}

#[test]
fn sigterm_and_sigint_end_a_live_recording_cleanly() {
    let (demo, _) = read_recording(Path::new("recordings/demo.mcap")).unwrap();
    let mut clip = demo.clone();
    clip.frames.truncate(240);
    let dir = tempfile::tempdir().unwrap();
    for signal in [libc::SIGTERM, libc::SIGINT] {
        let out = dir.path().join(format!("signal-{signal}.mcap"));
        let addr = free_loopback_addr();
        let live = std::process::Command::new(env!("CARGO_BIN_EXE_ultrapose"))
            .args(["live", "--listen", &addr, "--record", out.to_str().unwrap()])
            .args([
                "--steps",
                "1",
                "--refine-steps",
                "0",
                "--idle-timeout",
                "60",
            ])
            .stdout(std::process::Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(std::time::Duration::from_millis(1500));
        replay(
            &clip,
            addr.parse().unwrap(),
            1.0,
            3,
            &Impairments::default(),
        )
        .unwrap();
        // the stream has ended, the session still waits for more: the signal ends it
        std::thread::sleep(std::time::Duration::from_millis(300));
        // SAFETY: signalling the child this test started
        unsafe {
            libc::kill(live.id() as libc::pid_t, signal);
        }
        let status = live.wait_with_output().unwrap().status;
        assert!(status.success(), "signal {signal}: {status}");
        let (rec, report) = read_recording(&out).unwrap();
        assert!(
            !report.truncated,
            "signal {signal}: the file has its footer"
        );
        assert!(
            rec.frames.len() >= 235,
            "signal {signal}: {} frames",
            rec.frames.len()
        );
    }
}

#[test]
fn a_live_process_killed_mid_recording_leaves_a_readable_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("killed.mcap");
    let addr = free_loopback_addr();
    let mut live = std::process::Command::new(env!("CARGO_BIN_EXE_ultrapose"))
        .args([
            "live",
            "--listen",
            &addr,
            "--record",
            out.to_str().unwrap(),
            "--steps",
            "1",
            "--refine-steps",
            "0",
        ])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // the status line it prints every second, right after flushing the file
    let stdout = live.stdout.take().unwrap();
    let last_status = std::sync::Arc::new(std::sync::Mutex::new(0usize));
    let ls = last_status.clone();
    let reader = std::thread::spawn(move || {
        use std::io::BufRead;
        for line in std::io::BufReader::new(stdout)
            .lines()
            .map_while(Result::ok)
        {
            if let Some(n) = line
                .strip_prefix("live: ")
                .and_then(|r| r.split(' ').next())
                .and_then(|n| n.parse().ok())
            {
                *ls.lock().unwrap() = n;
            }
        }
    });
    std::thread::sleep(std::time::Duration::from_millis(1500));
    let (demo, _) = read_recording(Path::new("recordings/demo.mcap")).unwrap();
    let started = std::time::Instant::now();
    std::thread::scope(|s| {
        s.spawn(|| {
            replay(
                &demo,
                addr.parse().unwrap(),
                1.0,
                3,
                &Impairments::default(),
            )
            .unwrap()
        });
        // four seconds into the stream: SIGKILL, no chance to finish the file
        std::thread::sleep(std::time::Duration::from_secs(4));
        live.kill().unwrap();
        live.wait().unwrap();
    });
    reader.join().unwrap();
    let flushed = *last_status.lock().unwrap();
    let sent_s = started.elapsed().as_secs_f64().min(4.0);
    let (rec, report) = read_recording(&out).unwrap();
    assert!(report.truncated, "the footer is missing, the data is not");
    let got_s = rec.frames.len() as f64 / 60.0;
    eprintln!(
        "killed after {sent_s:.1} s of stream: {got_s:.2} s recovered, {flushed} frames had been flushed at the last status"
    );
    assert!(
        rec.frames.len() >= flushed,
        "everything flushed before the kill is there"
    );
    let info = std::process::Command::new(env!("CARGO_BIN_EXE_ultrapose"))
        .args(["info", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(info.status.success(), "`ultrapose info` opens it");
    // at most the last second (plus the posing backlog of a busy machine) is missing
    assert!(got_s >= 1.0, "{got_s:.2} s recovered");
}

#[test]
fn a_live_recording_that_hits_the_file_size_limit_stops_goes_on_posing_and_resumes_in_a_new_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("full.mcap");
    let addr = free_loopback_addr();
    // RLIMIT_FSIZE at 300 KiB stands in for a full disk: the write past it fails with EFBIG
    let live = std::process::Command::new("sh")
        .args(["-c", "ulimit -f 300; exec \"$0\" \"$@\""])
        .arg(env!("CARGO_BIN_EXE_ultrapose"))
        .args(["live", "--listen", &addr, "--record", out.to_str().unwrap()])
        .args([
            "--steps",
            "1",
            "--refine-steps",
            "0",
            "--idle-timeout",
            "1.5",
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(1500));
    let (demo, _) = read_recording(Path::new("recordings/demo.mcap")).unwrap();
    replay(
        &demo,
        addr.parse().unwrap(),
        1.0,
        3,
        &Impairments::default(),
    )
    .unwrap();
    let done = live.wait_with_output().unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&done.stdout),
        String::from_utf8_lossy(&done.stderr),
    );
    assert!(
        !done.status.success(),
        "the command says the recording failed"
    );
    let path = out.display().to_string();
    let said = stderr
        .lines()
        .filter(|l| l.starts_with(&format!("error: {path}: recording stopped")))
        .count();
    assert_eq!(said, 1, "the error, with the path, once:\n{stderr}");
    // every frame of the stream was still taken
    let total = stdout
        .lines()
        .find_map(|l| l.split_once(" frames: ")?.0.parse::<usize>().ok())
        .unwrap_or_else(|| panic!("the session's summary line:\n{stdout}\n{stderr}"));
    assert_eq!(total, demo.frames.len(), "{stdout}");
    // what was written before the limit opens
    let (rec, report) = read_recording(&out).unwrap();
    assert!(report.truncated, "no footer: the writer stopped");
    assert!(
        !rec.frames.is_empty() && rec.frames.len() < demo.frames.len(),
        "{} frames kept",
        rec.frames.len()
    );
    // two seconds later the recording went on in a new file (the size limit is per file), from
    // the session's frame it resumed at, which that file counts as its frame 0
    let part2 = dir.path().join("full.part2.mcap");
    let resumed_at: u64 = stdout
        .lines()
        .find(|l| l.starts_with(&part2.display().to_string()) && l.contains("recording resumed"))
        .and_then(|l| l.rsplit(' ').next()?.parse().ok())
        .unwrap_or_else(|| panic!("the resume, said with its file:\n{stdout}"));
    assert!(
        resumed_at as usize > rec.frames.len(),
        "no frame written twice"
    );
    let (part, _) = read_recording(&part2).unwrap();
    assert!(!part.frames.is_empty());
    assert_eq!(
        part.metadata["capture"]["first_frame"],
        resumed_at.to_string()
    );
    assert_eq!(part.metadata["capture"]["continues"], path);
    // its first frame is the stream's frame it says, as the session numbered it
    let k = resumed_at as usize;
    let d = part.frames[0].ori[5].angle_between(demo.frames[k].ori[5]);
    assert!(d < 0.02, "frame {k}: {d} rad off");
}

/// A loopback address with a port no one listens on now.
fn free_loopback_addr() -> String {
    let socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    format!("127.0.0.1:{}", socket.local_addr().unwrap().port())
}

/// Sends `clip` to `listen` from a socket of its own, signed with `key` where given.
fn send(
    clip: &ultrapose::record::Recording,
    listen: std::net::SocketAddr,
    key: Option<ultrapose::live::protocol::SessionKey>,
) -> ultrapose::live::replay::ReplayStats {
    let mut r = ultrapose::live::replay::Replayer::new(listen, 1.0, 3, &Impairments::default())
        .unwrap()
        .signed(key);
    for f in &clip.frames {
        r.push(f).unwrap();
    }
    r.finish().unwrap()
}

/// A second sensor set on the same port (its own device ids 1 and 2, from another address) is
/// refused: by the session key, or, without one, because each device is bound to the address it
/// was first heard from. The recording holds the first set's frames only; the report counts
/// every datagram of the second.
#[test]
fn a_session_takes_only_its_own_sensors() {
    use ultrapose::live::protocol::SessionKey;
    use ultrapose::live::session::AdmissionSettings;
    let (demo, _) = read_recording(Path::new("recordings/demo.mcap")).unwrap();
    let mut own = demo.clone();
    own.frames.truncate(150);
    let mut other = demo.clone();
    other.frames = demo.frames[300..450].to_vec();
    let dir = tempfile::tempdir().unwrap();
    let key_file = dir.path().join("session.key");
    std::fs::write(&key_file, "a lab's shared secret, 32 bytes!\n").unwrap();
    let key = SessionKey::from_file(&key_file).unwrap();
    let poser = Poser::new(LoadedModel::load(Path::new(DEFAULT_MODEL)).unwrap());
    for signed in [true, false] {
        let listen: std::net::SocketAddr = free_loopback_addr().parse().unwrap();
        let out = dir.path().join(format!("signed-{signed}.mcap"));
        let opts = LiveOptions {
            slimevr: None,
            admission: AdmissionSettings {
                key: signed.then(|| key.clone()),
                allow: Vec::new(),
            },
            ..common::recording_session(listen, &out)
        };
        let stop = AtomicBool::new(false);
        let (report, foreign) = std::thread::scope(|s| {
            let session = s.spawn(|| run(&poser, &opts, Default::default(), &stop).unwrap());
            std::thread::sleep(std::time::Duration::from_millis(300));
            let mine = s.spawn(|| send(&own, listen, signed.then(|| key.clone())));
            // unkeyed, the first address heard binds the devices: the other set starts later
            std::thread::sleep(std::time::Duration::from_millis(200));
            let foreign = send(&other, listen, None);
            mine.join().unwrap();
            (session.join().unwrap(), foreign)
        });
        assert_eq!(
            report.refused, foreign.sent,
            "signed {signed}: every foreign datagram"
        );
        let why = if signed { "not signed" } else { "not allowed" };
        assert!(
            report.refused_by_source.len() == 1 && report.refused_by_source[0].contains(why),
            "{:?}",
            report.refused_by_source
        );
        let (rec, _) = read_recording(&out).unwrap();
        assert!(rec.frames.len() >= 145, "{} frames", rec.frames.len());
        // the slots' resampling moves an orientation by a few mrad; the other set is far off
        let off = |a: &ultrapose::signals::SensorFrame, b: &ultrapose::signals::SensorFrame| {
            (0..6)
                .filter(|&s| a.imu_valid[s])
                .map(|s| a.ori[s].angle_between(b.ori[s]))
                .fold(0.0f32, f32::max)
        };
        for (k, f) in rec.frames.iter().enumerate().take(own.frames.len()) {
            let d = off(f, &own.frames[k]);
            assert!(d < 0.01, "signed {signed}: frame {k} is {d} rad off");
            assert!(
                off(f, &other.frames[k]) > 0.05,
                "frame {k}: the sets differ"
            );
        }
    }
}

/// A live recording's provenance: every sample says how it was made (the lost packets' samples
/// are not passed off as measured, and `info` counts them), the raw channel holds every datagram
/// the sender sent (`sent`; loopback loses none), and fusing them again with the session's
/// settings gives the recorded frames.
fn provenance_and_raw_packets(
    out: &Path,
    rec: &ultrapose::record::Recording,
    sent: u64,
    dir: &Path,
) {
    let mut counts = ultrapose::signals::frame::OriginCounts::default();
    ultrapose::record::stream_frames(out, |f| {
        let o = f.origins.expect("a live frame's origins");
        for s in 0..6 {
            let made_up = o.imu[s] != ultrapose::signals::SampleOrigin::Measured;
            assert!(
                made_up || f.sensor.imu_valid[s],
                "frame {}: measured means valid",
                f.index
            );
        }
        counts.add(Some(&o));
        Ok::<_, ultrapose::record::mcap_io::RecordError>(())
    })
    .unwrap();
    let [_, measured, interpolated, held, missing] = counts.imu;
    assert_eq!(
        measured + interpolated + held + missing,
        6 * rec.frames.len() as u64
    );
    assert!(
        interpolated + held + missing > 6 * rec.frames.len() as u64 / 20,
        "about a tenth of the IMU packets were lost: {:?}",
        counts.imu
    );
    assert!(
        measured > 6 * rec.frames.len() as u64 * 7 / 10,
        "{:?}",
        counts.imu
    );
    let info = std::process::Command::new(env!("CARGO_BIN_EXE_ultrapose"))
        .args(["info", out.to_str().unwrap()])
        .output()
        .unwrap();
    let info = String::from_utf8_lossy(&info.stdout);
    assert!(
        info.contains(&format!(
            "IMU {measured} measured, {interpolated} interpolated, {held} held, {missing} missing"
        )),
        "{info}"
    );
    // and the datagrams as they arrived: every one the sender sent (loopback loses none)
    let mut raw = 0u64;
    ultrapose::record::mcap_read::for_each_message(
        out,
        |topic, _, _, data| {
            if topic == "/raw/packets" {
                use prost::Message;
                let p = ultrapose::record::proto::RawPacket::decode(data).unwrap();
                let packet = ultrapose::live::protocol::decode(&p.datagram).unwrap();
                assert_eq!(
                    (packet.device as u32, packet.sequence),
                    (p.device, p.sequence)
                );
                raw += 1;
            }
            Ok(())
        },
        |_| {},
    )
    .unwrap();
    assert_eq!(raw, sent, "the raw channel holds every datagram received");
    // fused again from them with the session's settings: the frames the session recorded
    let refused = dir.join("refused.mcap");
    let again = ultrapose::live::refuse::refuse(out, &refused, Default::default()).unwrap();
    assert_eq!(again.packets, sent);
    let (back, _) = read_recording(&refused).unwrap();
    assert_eq!(back.frames, rec.frames, "re-fused frames");
    assert_eq!(back.origins, rec.origins, "re-fused origins");
    assert_eq!(back.gaps.len(), rec.gaps.len());
}

#[test]
fn with_a_fifth_of_the_datagrams_lost_the_recording_says_what_was_filled_in() {
    let (demo, _) = read_recording(Path::new("recordings/demo.mcap")).unwrap();
    let mut clip = demo.clone();
    clip.frames.truncate(150);
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("lossy.mcap");
    let listen: std::net::SocketAddr = free_loopback_addr().parse().unwrap();
    let opts = common::recording_session(listen, &out);
    let poser = Poser::new(LoadedModel::load(Path::new(DEFAULT_MODEL)).unwrap());
    let stop = AtomicBool::new(false);
    let loss = Impairments {
        loss: 0.2,
        seed: 5,
        ..Default::default()
    };
    let sent = std::thread::scope(|s| {
        let session = s.spawn(|| run(&poser, &opts, Default::default(), &stop).unwrap());
        std::thread::sleep(std::time::Duration::from_millis(300));
        let stats = replay(&clip, listen, 1.0, 3, &loss).unwrap();
        session.join().unwrap();
        stats.sent
    });
    let (rec, _) = read_recording(&out).unwrap();
    provenance_and_raw_packets(&out, &rec, sent, dir.path());
}
