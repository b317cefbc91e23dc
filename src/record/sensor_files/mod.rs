//! IMU files people already have, in: the Xsens DOT app's CSV export and MT Manager's MTw text
//! export. Each file is one sensor's track; several tracks recorded together are aligned on
//! their shared clock and fused onto the 60 Hz model clock by the live path's own [`Fuser`]
//! (interpolated, held or missing, as a live stream would be), so a file import and a live
//! session make the same recording.
//!
//! On the way in every sample is converted to ultrapose's frames: orientation sensor → world
//! (Y up, from the vendors' ENU global frame), acceleration in the world frame with gravity
//! removed, m/s². The sites without a file are missing (the poser poses from what is there) and
//! the recording has no UWB.

mod columns;
pub mod dwm1001;
mod table;
pub mod xsens_dot;
pub mod xsens_mtw;

use super::Recording;
use super::recording::GapMark;
use crate::body::sensors::{NUM_SENSORS, ROOT_SENSOR, SENSOR_NAMES};
use crate::live::calibration::{Calibration, CalibrationPose};
use crate::live::fuser::{FusedFrame, Fuser, FuserConfig};
use crate::live::protocol::{ImuSample, Packet, Payload};
use crate::signals::{SampleOrigin, SensorFrame};
use glam::{Mat3, Quat, Vec3};
use std::path::{Path, PathBuf};

/// What was wrong, with the file it was wrong in: one line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}: {what}", file.display())]
pub struct SensorFileError {
    pub file: PathBuf,
    pub what: String,
}

impl SensorFileError {
    pub fn new(file: &Path, what: impl Into<String>) -> Self {
        SensorFileError {
            file: file.to_owned(),
            what: what.into(),
        }
    }
}

/// The clock a file's sample times count: `tick_s` seconds a tick, wrapping at `wrap` ticks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Clock {
    pub name: &'static str,
    pub tick_s: f64,
    pub wrap: u64,
}

/// One sample, already in ultrapose's frames.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackSample {
    /// The file's clock as written (before unwrapping).
    pub tick: u64,
    /// The sensor's packet counter (16-bit, wraps), which says how many packets were lost.
    pub packet: u64,
    /// Sensor → world, Y up.
    pub ori: Quat,
    /// World frame, gravity removed, m/s².
    pub acc: Vec3,
}

/// One sensor's file.
#[derive(Clone, Debug, PartialEq)]
pub struct SensorTrack {
    pub file: PathBuf,
    /// `"Xsens DOT CSV"`, `"Xsens MTw export"`.
    pub format: &'static str,
    /// The rate the file states.
    pub rate_hz: f64,
    pub clock: Clock,
    /// Whether the file says its sensor was synchronised with the others (`None`: not stated).
    pub synced: Option<bool>,
    /// How the file gave orientation and acceleration, for the recording's metadata.
    pub orientation_source: &'static str,
    pub acceleration_source: &'static str,
    pub samples: Vec<TrackSample>,
}

impl SensorTrack {
    pub fn name(&self) -> String {
        self.file
            .file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned())
    }

    /// Each sample's time on the file's clock, unwrapped, in ticks from its first sample.
    fn unwrapped(&self) -> Result<Vec<u64>, SensorFileError> {
        let mut out = Vec::with_capacity(self.samples.len());
        let mut t = 0u64;
        for (i, w) in self.samples.windows(2).enumerate() {
            if i == 0 {
                out.push(0);
            }
            let step = w[1].tick.wrapping_sub(w[0].tick) % self.clock.wrap;
            if step == 0 || step > self.clock.wrap / 2 {
                return Err(SensorFileError::new(
                    &self.file,
                    format!(
                        "sample {}: {} does not increase ({} after {})",
                        i + 2,
                        self.clock.name,
                        w[1].tick,
                        w[0].tick
                    ),
                ));
            }
            t += step;
            out.push(t);
        }
        if self.samples.len() == 1 {
            out.push(0);
        }
        Ok(out)
    }

    /// The file's stated rate against its samples' spacing (the median step per packet, so
    /// that lost packets do not count as a lower rate).
    fn check_rate(&self, ticks: &[u64]) -> Result<(), SensorFileError> {
        let mut steps: Vec<f64> = ticks
            .windows(2)
            .zip(self.samples.windows(2))
            .map(|(t, s)| {
                let packets = s[1].packet.wrapping_sub(s[0].packet) % (1 << 16);
                (t[1] - t[0]) as f64 / packets.max(1) as f64
            })
            .collect();
        if steps.is_empty() {
            return Ok(());
        }
        steps.sort_unstable_by(f64::total_cmp);
        let step_s = steps[steps.len() / 2] * self.clock.tick_s;
        let measured = 1.0 / step_s;
        if (measured / self.rate_hz - 1.0).abs() > 0.05 {
            return Err(SensorFileError::new(
                &self.file,
                format!(
                    "the file states {} Hz but its samples are {:.1} ms apart ({measured:.1} Hz)",
                    self.rate_hz,
                    step_s * 1000.0
                ),
            ));
        }
        Ok(())
    }
}

/// ENU (x east, y north, z up) → ultrapose's Y-up world: (x, y, z) → (x, z, −y).
pub fn enu_to_y_up() -> Mat3 {
    Mat3::from_cols(Vec3::X, -Vec3::Z, Vec3::Y)
}

/// Reads a file in whichever of the supported formats it is.
pub fn read_track(file: &Path) -> Result<SensorTrack, SensorFileError> {
    let bytes = std::fs::read(file).map_err(|e| SensorFileError::new(file, e.to_string()))?;
    let text = String::from_utf8_lossy(&bytes);
    if xsens_dot::looks_like(&text) {
        xsens_dot::parse(file, &text)
    } else if xsens_mtw::looks_like(&text) {
        xsens_mtw::parse(file, &text)
    } else {
        Err(SensorFileError::new(
            file,
            "neither an Xsens DOT CSV export (a 'PacketCounter,SampleTimeFine,…' column line) \
             nor an MT Manager text export ('// Update Rate' header, tab-separated columns)",
        ))
    }
}

/// Body-segment words in file names and the site they mean (lower case, no separators).
const SEGMENT_SITES: [(&str, usize); 16] = [
    ("pelvis", ROOT_SENSOR),
    ("sacrum", ROOT_SENSOR),
    ("head", 4),
    ("ltibia", 2),
    ("leftshank", 2),
    ("lshank", 2),
    ("leftlowerleg", 2),
    ("rtibia", 3),
    ("rightshank", 3),
    ("rshank", 3),
    ("rightlowerleg", 3),
    ("lwrist", 0),
    ("leftforearm", 0),
    ("lforearm", 0),
    ("rwrist", 1),
    ("rightforearm", 1),
];

/// A site by its ultrapose name (`lw`, …, `root`), or `None` for `skip`.
pub fn parse_site(s: &str) -> Result<Option<usize>, String> {
    if s == "skip" {
        return Ok(None);
    }
    SENSOR_NAMES
        .iter()
        .position(|n| *n == s)
        .map(Some)
        .ok_or_else(|| format!("'{s}' is not a site (lw, rw, lk, rk, head, root or skip)"))
}

/// `KEY=SITE` of `--map`: the files whose name holds KEY (a serial, a segment) go to SITE.
pub fn parse_map_entry(s: &str) -> Result<(String, Option<usize>), String> {
    let (k, v) = s
        .split_once('=')
        .ok_or_else(|| format!("'{s}' is not KEY=SITE (e.g. 00B42279=root)"))?;
    Ok((k.to_owned(), parse_site(v)?))
}

/// Where each track goes: the first `--map` key its file name holds, else the body segment
/// its name starts with; `None`: no site (said in `notes`).
pub fn assign_sites(
    tracks: &[SensorTrack],
    map: &[(String, Option<usize>)],
) -> Result<(Vec<Option<usize>>, Vec<String>), SensorFileError> {
    let mut notes = Vec::new();
    let mut sites = Vec::new();
    for t in tracks {
        let name = t.name();
        let squashed: String = name
            .to_lowercase()
            .chars()
            .filter(|c| c.is_ascii_alphanumeric())
            .collect();
        let mapped = map.iter().find(|(k, _)| name.contains(k.as_str()));
        let site = match mapped {
            Some((_, s)) => *s,
            None => SEGMENT_SITES
                .iter()
                .find(|(w, _)| squashed.starts_with(w))
                .map(|(_, s)| *s),
        };
        if site.is_none() && mapped.is_none() {
            notes.push(format!(
                "{name}: no site of ultrapose's six (lw rw lk rk head root) for it; skipped \
                 (--map KEY=SITE assigns one)"
            ));
        }
        if let Some(s) = site
            && let Some(j) = sites.iter().position(|x| *x == Some(s))
        {
            return Err(SensorFileError::new(
                &t.file,
                format!(
                    "site {} is {}'s already (one file a site; --map …=skip leaves one out)",
                    SENSOR_NAMES[s],
                    tracks[j].name()
                ),
            ));
        }
        sites.push(site);
    }
    if !sites.contains(&Some(ROOT_SENSOR)) {
        let file = tracks.first().map_or(Path::new(""), |t| t.file.as_path());
        return Err(SensorFileError::new(
            file,
            "no file is the pelvis (root) sensor, which the poser needs: name it with \
             --map KEY=root",
        ));
    }
    Ok((sites, notes))
}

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
    let fused = fuse(&used, sites, &times);
    let mut rec = Recording::default();
    let present: Vec<usize> = used.iter().filter_map(|(j, _)| sites[*j]).collect();
    // the slot grid starts at the earliest sample: a slot within a measurement's tolerance of
    // the span's ends is in it
    let tol = crate::live::fuser::MEASURED_WITHIN_NS;
    let (start, end) = (start - tol, end + tol);
    for f in fused
        .iter()
        .filter(|f| (start..=end).contains(&f.capture_ns))
    {
        let mut frame = f.frame;
        frame.time = rec.frames.len() as f64 / crate::body::motion::MODEL_FPS as f64;
        rec.frames.push(frame);
        rec.origins.push(f.origins);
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
    if end < start + crate::live::fuser::SLOT_NS {
        return Err(SensorFileError::new(
            &used[late].1.file,
            format!(
                "starts {:.2} s after {} ends: the files were not recorded together (or their \
                 clocks were not synchronised)",
                (start as f64 - end as f64) * 1e-9,
                used[early].1.name()
            ),
        ));
    }
    Ok((start, end))
}

/// The tracks' samples as IMU packets in capture order, through the live fuser.
fn fuse(
    used: &[(usize, &SensorTrack)],
    sites: &[Option<usize>],
    times: &[Vec<u64>],
) -> Vec<FusedFrame> {
    let mut packets: Vec<Packet> = Vec::new();
    for (u, (j, t)) in used.iter().enumerate() {
        let sensor = sites[*j].expect("used tracks have a site") as u8;
        for (i, (s, &ns)) in t.samples.iter().zip(&times[u]).enumerate() {
            packets.push(Packet {
                device: u as u16,
                sequence: i as u32,
                capture_ns: ns,
                payload: Payload::Imu {
                    flags: 0,
                    samples: vec![ImuSample {
                        sensor,
                        status: 0,
                        orientation: s.ori,
                        acceleration: s.acc,
                        gyro: None,
                        battery_percent: None,
                    }],
                },
            });
        }
    }
    packets.sort_by_key(|p| (p.capture_ns, p.device));
    let mut fuser = Fuser::new(FuserConfig::default());
    let mut out = Vec::new();
    for p in &packets {
        fuser.push(p, p.capture_ns);
        out.extend(fuser.ready());
    }
    out.extend(fuser.finish());
    out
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
        let valid = f.imu_valid;
        *f = cal.apply(f);
        f.imu_valid = valid;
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
