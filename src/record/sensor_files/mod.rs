//! Sensor files people already have, read: the Xsens DOT app's CSV export and MT Manager's MTw
//! text export (one sensor's track each), and DWM1001 ranging logs. On the way in every IMU
//! sample is converted to ultrapose's frames: orientation sensor → world (Y up, from the vendors'
//! ENU global frame), acceleration in the world frame with gravity removed, m/s². Which site each
//! track is comes from its file name or the user's map. `live::file_import` fuses tracks recorded
//! together into one recording, as a live session fuses streams.

mod columns;
pub mod dwm1001;
mod table;
pub mod xsens_dot;
pub mod xsens_mtw;

use crate::body::sensors::{ROOT_SENSOR, SENSOR_NAMES};
use crate::settings::BadValue;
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
    pub fn unwrapped(&self) -> Result<Vec<u64>, SensorFileError> {
        let mut out = vec![0];
        for (i, w) in self.samples.windows(2).enumerate() {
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
            out.push(out[i] + step);
        }
        Ok(out)
    }

    /// The file's stated rate against its samples' spacing (the median step per packet, so
    /// that lost packets do not count as a lower rate).
    pub fn check_rate(&self, ticks: &[u64]) -> Result<(), SensorFileError> {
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
pub fn parse_site(s: &str) -> Result<Option<usize>, BadValue> {
    if s == "skip" {
        return Ok(None);
    }
    SENSOR_NAMES
        .iter()
        .position(|n| *n == s)
        .map(Some)
        .ok_or_else(|| BadValue::new(s, "a site (lw, rw, lk, rk, head, root or skip)"))
}

/// `KEY=SITE` of `--map`: the files whose name holds KEY (a serial, a segment) go to SITE.
pub fn parse_map_entry(s: &str) -> Result<(String, Option<usize>), BadValue> {
    let (k, v) = s
        .split_once('=')
        .ok_or_else(|| BadValue::new(s, "KEY=SITE (e.g. 00B42279=root)"))?;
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
