//! IMU files recorded together, fused into one recording (`ultrapose import-sensors`): the
//! tracks `record::sensor_files` read are aligned on their shared clock and pushed through the
//! live path's own [`Fuser`] (interpolated, held or missing, as a live stream would be), so a
//! file import and a live session make the same recording. The sites without a file are missing
//! (the poser poses from what is there) and the recording has no UWB.

use super::calibration::{Calibration, CalibrationPose};
use super::fuser::{FusedFrame, Fuser, FuserConfig, MEASURED_WITHIN_NS, SLOT_NS};
use super::protocol::{ImuSample, Packet, Payload};
use crate::body::sensors::{NUM_SENSORS, SENSOR_NAMES};
use crate::record::Recording;
use crate::record::recording::GapMark;
use crate::record::sensor_files::{SensorFileError, SensorTrack};
use crate::signals::{SampleOrigin, SensorFrame};
use std::path::Path;

/// A calibration to run on the imported frames: the pose held still over `still` seconds.
#[derive(Clone, Copy, Debug)]
pub struct CalibrateOn {
    pub pose: CalibrationPose,
    pub still: (f64, f64),
}

/// What an import made, beside the recording.
pub struct Imported {
    pub recording: Recording,
    pub calibration: Option<Calibration>,
    /// Per track (as given): samples that were no rotation or acceleration (a non-finite or
    /// overflowing value), taken as missing.
    pub invalid_samples: Vec<u64>,
}

/// Aligns the tracks that have a site on their clock, fuses them at 60 Hz over the span all of
/// them cover, and calibrates if asked.
pub fn assemble(
    tracks: &[SensorTrack],
    sites: &[Option<usize>],
    calibrate: Option<CalibrateOn>,
) -> Result<Imported, SensorFileError> {
    let used: Vec<(usize, &SensorTrack)> = tracks
        .iter()
        .enumerate()
        .filter(|(j, _)| sites[*j].is_some())
        .collect();
    let times = aligned_times(&used)?;
    let (start, end) = common_span(&used, &times)?;
    let mut rec = Recording::default();
    let present: Vec<usize> = used.iter().filter_map(|(j, _)| sites[*j]).collect();
    // the slot grid starts at the earliest sample: a slot within a measurement's tolerance of
    // the span's ends is in it
    let tol = MEASURED_WITHIN_NS;
    let (start, end) = (start - tol, end + tol);
    let invalid = fuse(&used, sites, &times, |f| {
        if (start..=end).contains(&f.capture_ns) {
            let mut frame = f.frame;
            frame.time = rec.frames.len() as f64 / crate::body::motion::MODEL_FPS as f64;
            rec.frames.push(frame);
            rec.origins.push(f.origins);
        }
    });
    let mut invalid_samples = vec![0; tracks.len()];
    for ((j, _), n) in used.iter().zip(invalid) {
        invalid_samples[*j] = n;
    }
    if rec.frames.is_empty() {
        return Err(SensorFileError::new(
            &used[0].1.file,
            "the files share less than one frame of time",
        ));
    }
    rec.gaps = missing_runs(&rec, &present, tracks, sites);
    describe(&mut rec, tracks, sites);
    let calibration = match calibrate {
        Some(c) => Some(calibrate_recording(&mut rec, c, &used[0].1.file)?),
        None => None,
    };
    Ok(Imported {
        recording: rec,
        calibration,
        invalid_samples,
    })
}

/// Each used track's sample times in ns on one clock: the first track's first sample is 1 s,
/// the others placed by the shortest way round the wrapping clock from it.
fn aligned_times(used: &[(usize, &SensorTrack)]) -> Result<Vec<Vec<u64>>, SensorFileError> {
    let (_, first) = used[0];
    let mut out = Vec::new();
    for (_, t) in used {
        if t.samples.is_empty() {
            return Err(SensorFileError::new(&t.file, "no samples"));
        }
        if t.clock != first.clock {
            return Err(SensorFileError::new(
                &t.file,
                format!(
                    "keeps another clock ({} at {} Hz) than {} ({} at {} Hz): import them separately",
                    t.clock.name,
                    1.0 / t.clock.tick_s,
                    first.name(),
                    first.clock.name,
                    1.0 / first.clock.tick_s
                ),
            ));
        }
        if used.len() > 1 && t.synced == Some(false) {
            return Err(SensorFileError::new(
                &t.file,
                "the file says its sensor was not synchronised (SyncStatus), so its clock \
                 cannot be aligned with the others': sync the sensors before recording, or \
                 import this file alone",
            ));
        }
        let ticks = t.unwrapped()?;
        t.check_rate(&ticks)?;
        let w = t.clock.wrap;
        let d = t.samples[0].tick.wrapping_sub(first.samples[0].tick) % w;
        let offset = if d > w / 2 {
            d as i64 - w as i64
        } else {
            d as i64
        };
        let ns = |k: u64| 1e9 + (offset + k as i64) as f64 * t.clock.tick_s * 1e9;
        if ns(0) < 0.0 {
            return Err(SensorFileError::new(
                &t.file,
                "starts more than a second before the first file",
            ));
        }
        out.push(ticks.iter().map(|&k| ns(k).round() as u64).collect());
    }
    Ok(out)
}

/// The span every used track covers, ns; an error names two tracks that do not overlap.
fn common_span(
    used: &[(usize, &SensorTrack)],
    times: &[Vec<u64>],
) -> Result<(u64, u64), SensorFileError> {
    let (mut start, mut end) = (0u64, u64::MAX);
    let (mut late, mut early) = (0, 0);
    for (i, t) in times.iter().enumerate() {
        let (a, b) = (t[0], *t.last().expect("not empty"));
        if a > start {
            (start, late) = (a, i);
        }
        if b < end {
            (end, early) = (b, i);
        }
    }
    if end < start + SLOT_NS {
        let why = if late == early {
            // one file both starts last and ends first: it spans less than a frame of its own
            let n = times[late].len();
            format!(
                "{n} sample{} spanning less than one 60 Hz frame: a recording needs at least two \
                 samples a frame apart",
                if n == 1 { "" } else { "s" }
            )
        } else {
            format!(
                "starts {:.2} s after {} ends: the files were not recorded together (or their \
                 clocks were not synchronised)",
                (start as f64 - end as f64) * 1e-9,
                used[early].1.name()
            )
        };
        return Err(SensorFileError::new(&used[late].1.file, why));
    }
    Ok((start, end))
}

/// The tracks' samples as IMU packets in capture order, through the live fuser, each finished
/// frame handed to `on_frame` as it comes (a long file is never held twice over); per used
/// track, the samples it took as missing (no rotation or acceleration).
fn fuse(
    used: &[(usize, &SensorTrack)],
    sites: &[Option<usize>],
    times: &[Vec<u64>],
    mut on_frame: impl FnMut(FusedFrame),
) -> Vec<u64> {
    // (capture time, track, sample): the order the packets go in
    let mut order: Vec<(u64, u16, u32)> = times
        .iter()
        .enumerate()
        .flat_map(|(u, t)| {
            t.iter()
                .enumerate()
                .map(move |(i, &ns)| (ns, u as u16, i as u32))
        })
        .collect();
    order.sort_unstable();
    let mut fuser = Fuser::new(FuserConfig::default());
    for (ns, u, i) in order {
        let (j, t) = used[u as usize];
        let s = &t.samples[i as usize];
        let p = Packet {
            device: u,
            epoch: 0,
            sequence: i,
            capture_ns: ns,
            payload: Payload::Imu {
                flags: 0,
                samples: vec![ImuSample {
                    sensor: sites[j].expect("used tracks have a site") as u8,
                    status: 0,
                    orientation: s.ori,
                    acceleration: s.acc,
                    gyro: None,
                    battery_percent: None,
                }],
            },
        };
        fuser.push(&p, ns);
        fuser.ready().into_iter().for_each(&mut on_frame);
    }
    fuser.finish().into_iter().for_each(&mut on_frame);
    (0..used.len())
        .map(|u| {
            fuser
                .devices
                .get(&(u as u16))
                .map_or(0, |d| d.invalid_samples)
        })
        .collect()
}

/// A gap mark for every run of frames in which a site that has a file has no sample.
fn missing_runs(
    rec: &Recording,
    present: &[usize],
    tracks: &[SensorTrack],
    sites: &[Option<usize>],
) -> Vec<GapMark> {
    let mut gaps = Vec::new();
    for &s in present {
        let file = sites
            .iter()
            .position(|x| *x == Some(s))
            .map_or_else(String::new, |j| tracks[j].name());
        let mut since: Option<usize> = None;
        for k in 0..=rec.frames.len() {
            let missing = rec
                .origins
                .get(k)
                .is_some_and(|o| o.imu[s] == SampleOrigin::Missing);
            match (missing, since) {
                (true, None) => since = Some(k),
                (false, Some(a)) => {
                    gaps.push(GapMark {
                        frame: a as u64,
                        sensor_time: rec.frames[a].time,
                        frames: (k - a) as u32,
                        what: format!("{} missing: no sample in {file}", SENSOR_NAMES[s]),
                    });
                    since = None;
                }
                _ => {}
            }
        }
    }
    gaps.sort_by_key(|g| g.frame);
    gaps
}

/// The capture metadata: formats, files and their sites, frames and units, what is missing.
fn describe(rec: &mut Recording, tracks: &[SensorTrack], sites: &[Option<usize>]) {
    let used: Vec<_> = tracks
        .iter()
        .zip(sites)
        .filter(|(_, s)| s.is_some())
        .collect();
    let map: Vec<String> = used
        .iter()
        .map(|(t, s)| {
            serde_json::json!({
                "sensor": SENSOR_NAMES[s.expect("used")],
                "file": t.name(),
                "rate_hz": t.rate_hz,
                "orientation": t.orientation_source,
                "acceleration": t.acceleration_source,
            })
            .to_string()
        })
        .collect();
    let missing: Vec<&str> = (0..NUM_SENSORS)
        .filter(|s| !sites.contains(&Some(*s)))
        .map(|s| SENSOR_NAMES[s])
        .collect();
    let formats: std::collections::BTreeSet<_> = used.iter().map(|(t, _)| t.format).collect();
    let source = formats.into_iter().collect::<Vec<_>>().join(", ");
    rec.set_meta("capture", "source", source);
    rec.set_meta("capture", "sensor_map", format!("[{}]", map.join(",")));
    rec.set_meta("capture", "missing_sites", missing.join(","));
    rec.set_meta("capture", "uwb", "none (the files hold no ranging)");
    rec.set_meta(
        "capture",
        "frames",
        "orientation sensor → world, Y up (from the files' ENU global frame, z up); \
         acceleration in the world frame, gravity removed, m/s²",
    );
    rec.set_meta("capture", "fps", "60");
    rec.set_meta(
        "capture",
        "calibration",
        "none (orientations as the sensors reported them)",
    );
    let skipped: Vec<String> = tracks
        .iter()
        .zip(sites)
        .filter(|(_, s)| s.is_none())
        .map(|(t, _)| t.name())
        .collect();
    if !skipped.is_empty() {
        rec.set_meta("capture", "skipped_files", skipped.join(","));
    }
}

/// Calibrates on the still span and applies the result to every frame.
fn calibrate_recording(
    rec: &mut Recording,
    c: CalibrateOn,
    file: &Path,
) -> Result<Calibration, SensorFileError> {
    let still: Vec<SensorFrame> = rec
        .frames
        .iter()
        .filter(|f| (c.still.0..c.still.1).contains(&f.time))
        .copied()
        .collect();
    let cal = Calibration::from_still(&still, c.pose).map_err(|e| {
        SensorFileError::new(
            file,
            format!("calibration on {:.1}–{:.1} s: {e}", c.still.0, c.still.1),
        )
    })?;
    for f in &mut rec.frames {
        *f = cal.apply(f);
    }
    rec.set_meta(
        "capture",
        "calibration",
        format!(
            "{:?} held still {:.1}–{:.1} s; heading reset to face +z; {}",
            c.pose,
            c.still.0,
            c.still.1,
            cal.residual_line()
        ),
    );
    Ok(cal)
}

#[cfg(test)]
mod tests;
