//! `recover` on the demo recording with one byte flipped at every 1009th offset (item 6 of the
//! hostile-input report): the frames the damage did not take are recovered, in at least 99 % of
//! the cases at least 95 % of them; the lost ones are gaps, with no pose of their own, and
//! `metrics` does not score copies in their place.

mod common;

use std::io::Cursor;
use std::path::Path;
use ultrapose::record::collector::read_recording_from;
use ultrapose::record::frame_stream::stream_frames_from;

/// Frames with sensor data in `bytes`, read as a recording; `None` where it does not read.
fn frames_held(bytes: &[u8]) -> Option<usize> {
    let mut held = 0;
    stream_frames_from(Cursor::new(bytes), Path::new("damaged.mcap"), |f| {
        held += f.sensor.imu_valid.iter().any(|v| *v) as usize;
        Ok(())
    })
    .ok()?;
    Some(held)
}

#[test]
fn one_flipped_byte_anywhere_loses_at_most_a_chunk() {
    let demo = std::fs::read("recordings/demo.mcap").unwrap();
    let all = frames_held(&demo).unwrap();
    let offsets: Vec<usize> = (0..demo.len()).step_by(1009).collect();
    let recovered: Vec<(usize, Option<usize>)> = std::thread::scope(|s| {
        let halves: Vec<_> = offsets
            .chunks(offsets.len().div_ceil(2))
            .map(|part| {
                let demo = &demo;
                s.spawn(move || {
                    part.iter()
                        .map(|&at| {
                            let mut bad = demo.clone();
                            bad[at] = !bad[at];
                            (at, frames_held(&bad))
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        halves.into_iter().flat_map(|h| h.join().unwrap()).collect()
    });
    let short: Vec<_> = recovered
        .iter()
        .filter(|(_, n)| n.is_none_or(|n| n * 100 < all * 95))
        .collect();
    assert!(
        short.len() * 100 <= offsets.len(),
        "{} of {} flips lost more than 5 % of {all} frames: {short:?}",
        short.len(),
        offsets.len()
    );
}

#[test]
fn recovered_frames_lost_with_a_chunk_are_gaps_that_metrics_leaves_out() {
    let dir = tempfile::tempdir().unwrap();
    let demo = std::fs::read("recordings/demo.mcap").unwrap();
    // a flip inside the fifth chunk's data, and one inside the first (the channels' definitions)
    let chunks = common::mcap_chunks(&demo);
    for k in [4, 0] {
        let mut bad = demo.clone();
        common::damage_chunk(&mut bad, chunks[k]);
        let input = dir.path().join(format!("damaged-{k}.mcap"));
        let out = dir.path().join(format!("recovered-{k}.mcap"));
        std::fs::write(&input, &bad).unwrap();
        let run = std::process::Command::new(env!("CARGO_BIN_EXE_ultrapose"))
            .args([
                "recover",
                input.to_str().unwrap(),
                "-o",
                out.to_str().unwrap(),
            ])
            .output()
            .unwrap();
        assert!(
            run.status.success(),
            "{}",
            String::from_utf8_lossy(&run.stderr)
        );
        let said = String::from_utf8_lossy(&run.stdout);
        assert!(said.contains("1 damaged chunk"), "{said}");
        let (rec, _) =
            read_recording_from(Cursor::new(std::fs::read(&out).unwrap()), &out).unwrap();
        let lost: Vec<usize> = (0..rec.frames.len())
            .filter(|&i| !rec.frames[i].imu_valid.iter().any(|v| *v))
            .collect();
        // the first chunk holds the channels' definitions and little else: the summary's copies
        // read the rest
        assert!(
            (k == 0 || !lost.is_empty()) && lost.len() < 60,
            "chunk {k}: {} lost",
            lost.len()
        );
        assert_eq!(rec.frames.len(), 611);
        let scored = ultrapose::eval::metrics::scored_frames(rec.frames.len(), &rec.gaps)
            .unwrap_or_else(|| vec![true; rec.frames.len()]);
        assert!(
            lost.iter().all(|&i| !scored[i]),
            "chunk {k}: the lost frames are gaps"
        );
        // a pose written for one of them is the file's own (its message sat in an intact
        // chunk), never a copy of the frame before
        let poses = |file: &Path| {
            let mut all = std::collections::BTreeMap::new();
            ultrapose::record::stream_frames(file, |f| {
                if let Some(p) = f.prediction {
                    all.insert(f.index as usize, p.local_rot);
                }
                Ok::<_, ultrapose::record::mcap_io::RecordError>(())
            })
            .unwrap();
            all
        };
        let (own, intact) = (poses(&out), poses(Path::new("recordings/demo.mcap")));
        for i in &lost {
            if let Some(p) = own.get(i) {
                assert_eq!(
                    Some(p),
                    intact.get(i),
                    "chunk {k}: frame {i}'s pose is its own"
                );
            }
        }
        assert!(
            k == 0 || lost.iter().any(|i| !own.contains_key(i)),
            "chunk {k}: the lost frames' poses are lost too"
        );
        // scored without the lost frames, the recording scores as the intact one does
        let (intact, _) =
            ultrapose::record::read_recording(Path::new("recordings/demo.mcap")).unwrap();
        let a = ultrapose::eval::score_recording(&intact, "intact").unwrap();
        let b = ultrapose::eval::score_recording(&rec, "recovered").unwrap();
        assert!(
            (b.jitter - a.jitter).abs() < 0.1 * a.jitter,
            "chunk {k}: jitter {} against {}",
            b.jitter,
            a.jitter
        );
        assert!((b.jpe_cm - a.jpe_cm).abs() < 0.1 * a.jpe_cm);
    }
}

/// A chunk whose length field is damaged (the reader cannot step over it by its length): read
/// on at the next chunk, only that chunk's frames lost; it used to refuse the whole file.
#[test]
fn a_damaged_length_field_costs_one_chunk() {
    let demo = std::fs::read("recordings/demo.mcap").unwrap();
    let all = frames_held(&demo).unwrap();
    let chunks = common::mcap_chunks(&demo);
    for (k, value) in [(3, u64::MAX - 1), (7, 17), (12, demo.len() as u64)] {
        let mut bad = demo.clone();
        let at = chunks[k].0 + 1;
        bad[at..at + 8].copy_from_slice(&value.to_le_bytes());
        let held = frames_held(&bad).unwrap_or(0);
        assert!(
            held * 100 >= all * 95 && held < all,
            "chunk {k}, length {value}: {held} of {all} frames"
        );
    }
}
