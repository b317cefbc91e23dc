//! The MCAP recording format: bit-exact round trips, damaged files, and a writer killed mid-stream.

mod common;

use glam::{Quat, Vec3};
use std::collections::BTreeMap;
use std::path::Path;
use ultrapose::body::Motion;
use ultrapose::eval::FrameMetrics;
use ultrapose::record::mcap_io::RecordingWriter;
use ultrapose::record::recording::{GapMark, SensorEstimates, SettingsChange};
use ultrapose::record::write_recording;
use ultrapose::record::{Prediction, Recording, read_recording};
use ultrapose::settings::{SampleSettings, Sampler};
use ultrapose::signals::SampleOrigin;
use ultrapose::signals::SensorFrame;

fn value(i: usize, k: usize) -> f32 {
    ((i * 31 + k * 17) % 97) as f32 / 97.0 - 0.4
}

fn frame(i: usize) -> SensorFrame {
    let mut f = SensorFrame::empty(12.5 + i as f64 / 60.0);
    for s in 0..6 {
        f.ori[s] = Quat::from_scaled_axis(Vec3::new(value(i, s), value(i, s + 7), value(i, s + 3)))
            .normalize();
        f.acc[s] = Vec3::new(value(i, s) * 9.0, value(i, s + 1), -value(i, s + 2));
        f.imu_valid[s] = (i + s) % 11 != 0;
    }
    for k in 0..15 {
        f.uwb_valid[k] = (i + k) % 7 != 0;
        f.dist[k] = if f.uwb_valid[k] {
            0.3 + value(i, k).abs()
        } else {
            0.0
        };
    }
    f
}

fn motion(n: usize, shift: f32) -> Motion {
    Motion::new(
        60.0,
        (0..n)
            .map(|i| {
                std::array::from_fn(|j| {
                    Quat::from_scaled_axis(Vec3::new(value(i, j), shift, value(i, j + 5)))
                })
            })
            .collect(),
        (0..n)
            .map(|i| Vec3::new(value(i, 1), 0.9 + shift, value(i, 2)))
            .collect(),
    )
}

fn sample_recording(n: usize) -> Recording {
    let mut metadata = BTreeMap::new();
    metadata.insert(
        "capture".to_string(),
        BTreeMap::from([
            ("noise_model".to_string(), "uip".to_string()),
            ("seed".to_string(), "7".to_string()),
        ]),
    );
    metadata.insert(
        "provenance".to_string(),
        BTreeMap::from([("source_file".to_string(), "walk.bvh".to_string())]),
    );
    Recording {
        metadata,
        frames: (0..n).map(frame).collect(),
        ground_truth: Some(motion(n, 0.0)),
        prediction: Some(Prediction {
            motion: motion(n, 0.05),
            contacts: (0..n)
                .map(|i| [value(i, 0), value(i, 1), value(i, 2), value(i, 3)])
                .collect(),
            model: "udp-compact".into(),
            settings: SampleSettings {
                sampler: Sampler::Ddpm,
                steps: 50,
                lambda: 123.5,
                guided_max_step: 20,
                seed: 9,
                guidance_sigma: 4.5,
                refine_steps: 3,
                orientation_weight: 7.5,
                noise_aware: true,
                hinge_weight: 2.5,
                // derived from the signals, not recorded
                ..SampleSettings::default()
            },
            driver: ultrapose::settings::DriverKind::Offline,
            inference_ms: (0..n).map(|i| i as f32 * 0.25).collect(),
        }),
        scores: (0..n)
            .map(|i| FrameMetrics {
                jpe_cm: value(i, 4),
                sip_deg: value(i, 5),
                uwb_violation_cm: value(i, 6),
            })
            .collect(),
        gaps: vec![GapMark {
            frame: 3,
            sensor_time: 12.55,
            frames: 2,
            what: "imu packets lost".into(),
        }],
        settings_changes: vec![SettingsChange {
            frame: 20,
            sensor_time: 12.9,
            model: "udp-compact-imu".into(),
            settings: SampleSettings {
                sampler: Sampler::Ddim,
                steps: 5,
                lambda: 0.5,
                guided_max_step: 20,
                seed: 9,
                guidance_sigma: 4.5,
                refine_steps: 10,
                orientation_weight: 7.5,
                noise_aware: false,
                hinge_weight: 0.0,
                ..SampleSettings::default()
            },
        }],
        // a live session's estimates, one with the heading correction off
        estimates: [(0, true), (30, false)]
            .into_iter()
            .map(|(frame, drift)| SensorEstimates {
                frame,
                sensor_time: 12.5 + frame as f64 / 60.0,
                heading_drift_deg: drift.then_some([0.0, -1.25, 3.5, 0.0, 0.125, 0.0]),
                pair_noise_cm: std::array::from_fn(|k| 0.5 * k as f32),
            })
            .collect(),
        receive_ns: (0..n)
            .map(|i| 1_000_000_000 + i as u64 * 16_666_667 + 1_234)
            .collect(),
        // every origin at some sample of some frame
        origins: (0..n)
            .map(|i| ultrapose::signals::SampleOrigins {
                imu: std::array::from_fn(|s| SampleOrigin::from_byte(((i + s) % 4 + 1) as u8)),
                uwb: std::array::from_fn(|k| SampleOrigin::from_byte(((i + k) % 3 + 1) as u8)),
            })
            .collect(),
    }
}

#[test]
fn every_message_type_round_trips_bit_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rec.mcap");
    let rec = sample_recording(50);
    write_recording(&path, &rec).unwrap();
    let (back, report) = read_recording(&path).unwrap();
    assert!(!report.truncated);
    assert_eq!(back.frames, rec.frames);
    assert_eq!(back.ground_truth, rec.ground_truth);
    assert_eq!(back.prediction, rec.prediction);
    assert_eq!(back.scores, rec.scores);
    assert_eq!(back.gaps, rec.gaps);
    assert_eq!(back.settings_changes, rec.settings_changes);
    assert_eq!(back.estimates, rec.estimates);
    assert_eq!(back.receive_ns, rec.receive_ns);
    assert_eq!(back.origins, rec.origins);
    assert_eq!(back.metadata, rec.metadata);
    let topics: Vec<&str> = report.channels.iter().map(|c| c.topic.as_str()).collect();
    for t in [
        "/imu",
        "/uwb",
        "/gt/pose",
        "/pred/pose",
        "/tf",
        "/world/gt/skeleton",
        "/world/sensors",
        "/events/settings",
        "/events/estimates",
    ] {
        assert!(topics.contains(&t), "{t} in {topics:?}");
    }
}

#[test]
fn damaged_files_give_clear_errors_or_what_they_hold() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rec.mcap");
    write_recording(&path, &sample_recording(400)).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.path().join("cut.mcap");
    // cut anywhere: either a partial recording flagged as truncated, or one clear error line
    for len in [
        0,
        5,
        8,
        100,
        bytes.len() / 3,
        bytes.len() / 2,
        bytes.len() - 30,
    ] {
        std::fs::write(&cut, &bytes[..len]).unwrap();
        match read_recording(&cut) {
            Ok((rec, report)) => {
                assert!(report.truncated, "a cut file is flagged (len {len})");
                assert!(!rec.frames.is_empty() && rec.frames.len() <= 400);
            }
            Err(e) => {
                let msg = e.to_string();
                assert!(msg.starts_with(&cut.display().to_string()), "{msg}");
                assert!(!msg.contains('\n'), "one line: {msg}");
            }
        }
    }
    std::fs::write(&cut, b"this is not an mcap file at all").unwrap();
    let e = read_recording(&cut).unwrap_err().to_string();
    assert!(e.contains("not a readable recording"), "{e}");
    // flipped bits inside the compressed data are caught by the chunk CRC, never a panic
    let mut flipped = bytes.clone();
    for k in (200..flipped.len() - 200).step_by(4099) {
        flipped[k] ^= 0x5a;
    }
    std::fs::write(&cut, &flipped).unwrap();
    if let Err(e) = read_recording(&cut) {
        assert!(e.to_string().starts_with(&cut.display().to_string()));
    }
}

const CHILD_ENV: &str = "ULTRAPOSE_TEST_WRITER_PATH";

/// Not a test of its own: the child process of `a_killed_writer_leaves_a_readable_file`.
#[test]
fn writer_child_process() {
    let Ok(path) = std::env::var(CHILD_ENV) else {
        return;
    };
    let mut w = RecordingWriter::create(Path::new(&path), &BTreeMap::new()).unwrap();
    for i in 0.. {
        w.write_frame(i, &frame(i as usize), None, i * 16_666_667)
            .unwrap();
        if i % 60 == 59 {
            // once a second of data, as live capture does
            w.flush().unwrap();
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
    }
}

#[test]
fn a_killed_writer_leaves_a_readable_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("live.mcap");
    let mut child = std::process::Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "writer_child_process",
            "--nocapture",
            "--test-threads",
            "1",
        ])
        .env(CHILD_ENV, &path)
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // wait until a few seconds of data are on disk, then kill without warning
    let start = std::time::Instant::now();
    while std::fs::metadata(&path).map_or(0, |m| m.len()) < 60_000 && start.elapsed().as_secs() < 30
    {
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    child.kill().unwrap(); // SIGKILL on Unix
    child.wait().unwrap();
    let (rec, report) = read_recording(&path).unwrap();
    assert!(report.truncated);
    assert!(
        rec.frames.len() >= 60,
        "{} frames recovered",
        rec.frames.len()
    );
    assert_eq!(rec.frames.len() % 60, 0, "whole flushed seconds survive");
    for (i, f) in rec.frames.iter().enumerate() {
        assert_eq!(*f, frame(i));
    }
}

/// Every message of a file in order: (topic, log time, data).
fn messages(path: &Path) -> (Vec<(String, u64, Vec<u8>)>, ultrapose::record::ReadReport) {
    let mut all = Vec::new();
    let report = ultrapose::record::mcap_read::for_each_message(
        path,
        |topic, _, t, data| {
            all.push((topic.to_owned(), t, data.to_vec()));
            Ok(())
        },
        |_| {},
    )
    .unwrap();
    (all, report)
}

#[test]
fn a_damaged_chunk_loses_only_its_own_messages_and_says_which() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rec.mcap");
    write_recording(&path, &sample_recording(3000)).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let (original, _) = messages(&path);
    let all = common::mcap_chunks(&bytes);
    let n = all.len();
    assert!(n >= 10, "{n} chunks");
    // the first chunk holds the channels' definitions: damage it apart (below)
    for k in [1, 3, n.div_ceil(10)] {
        let hit: Vec<usize> = (0..k).map(|i| 1 + i * (n - 2) / k).collect();
        let mut damaged = bytes.clone();
        for &c in &hit {
            common::damage_chunk(&mut damaged, all[c]);
        }
        let bad = dir.path().join(format!("damaged-{k}.mcap"));
        std::fs::write(&bad, &damaged).unwrap();
        let (read, report) = messages(&bad);
        // the lost ranges are exactly the damaged chunks'
        let lost: Vec<(u64, u64)> = report.lost.iter().map(|l| (l.start_ns, l.end_ns)).collect();
        let want: Vec<(u64, u64)> = hit.iter().map(|&c| (all[c].2, all[c].3)).collect();
        assert_eq!(lost, want, "{k} damaged chunks");
        assert_eq!(report.orphaned_messages, 0);
        // what was read is the original, bit-exact, less one run of messages per damaged chunk,
        // each inside its chunk's time range
        let mut runs = Vec::new();
        let mut i = 0;
        for m in &read {
            let start = i;
            while original[i] != *m {
                i += 1;
            }
            if i > start {
                runs.push(&original[start..i]);
            }
            i += 1;
        }
        if i < original.len() {
            runs.push(&original[i..]);
        }
        assert_eq!(runs.len(), k, "one run lost per damaged chunk");
        for (run, (s, e)) in runs.iter().zip(&want) {
            assert!(run.iter().all(|m| (*s..=*e).contains(&m.1)));
        }
        // and the recording reads, with the lost frames as gaps
        let (rec, report) = read_recording(&bad).unwrap();
        assert_eq!(rec.frames.len(), 3000);
        assert!(
            report
                .damage()
                .unwrap()
                .contains(&format!("{k} damaged chunk"))
        );
    }
    // a damaged first chunk takes the channel definitions with it: the summary section's
    // copies read what follows
    let mut damaged = bytes.clone();
    common::damage_chunk(&mut damaged, all[0]);
    let bad = dir.path().join("first.mcap");
    std::fs::write(&bad, &damaged).unwrap();
    let (read, report) = messages(&bad);
    assert_eq!((report.orphaned_messages, report.lost.len()), (0, 1));
    let first_chunk = original
        .iter()
        .filter(|m| (all[0].2..=all[0].3).contains(&m.1))
        .count();
    assert!(
        read.len() >= original.len() - first_chunk,
        "{} of {}",
        read.len(),
        original.len()
    );
}

/// A file that holds at most `limit` bytes, as a full disk or a process's file size limit does:
/// a write past it fails with EFBIG (after writing what fits, as the OS does).
struct Limited {
    file: std::io::Cursor<Vec<u8>>,
    limit: u64,
}

impl std::io::Write for Limited {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let room = self.limit.saturating_sub(self.file.position()) as usize;
        if room == 0 {
            return Err(std::io::Error::from_raw_os_error(27));
        }
        self.file.write(&buf[..buf.len().min(room)])
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl std::io::Seek for Limited {
    fn seek(&mut self, to: std::io::SeekFrom) -> std::io::Result<u64> {
        self.file.seek(to)
    }
}

#[test]
fn a_recording_whose_file_fills_up_at_any_byte_fails_with_an_error_and_never_panics() {
    // flushed twice a second, as live capture does: the file fills while a chunk is written,
    // finished, or (the write mcap 0.25 lost its writer in) started
    let mut stopped = 0;
    for limit in (1_500..120_000).step_by(613) {
        let out = std::io::BufWriter::new(Limited {
            file: Default::default(),
            limit,
        });
        let written = (|| {
            let mut w = RecordingWriter::new(out, &BTreeMap::new())?;
            for i in 0..600u64 {
                w.write_frame(i, &frame(i as usize), None, i * 16_666_667)?;
                if i % 30 == 29 {
                    w.flush()?;
                }
            }
            w.finish().map(|_| ())
        })();
        // the error says what failed; the writer was dropped on the way out without a panic
        if let Err(e) = written {
            assert!(e.to_string().contains("File too large"), "{e}");
            stopped += 1;
        }
    }
    assert!(stopped > 150, "{stopped} of 193 limits were hit");
}
