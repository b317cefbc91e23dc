//! The Movella/Xsens DOT app's CSV export: a metadata block (`sep=,`, or `sep=;`, `DeviceTag:,…`,
//! `SyncStatus:,Synced`, `OutputRate:,60Hz`, `Measurement Mode:,…`), then
//! `PacketCounter,SampleTimeFine,…`. `SampleTimeFine` counts µs on a 32-bit clock that wraps
//! (the sensors share it once synced). Orientation as `Quat_W..Z` or `Euler_X..Z` (degrees,
//! x-y-z roll-pitch-yaw: R = Rz·Ry·Rx), sensor → the DOT's ENU global frame; acceleration as
//! `FreeAcc_X..Z` (global frame, gravity removed) or `Acc_X..Z` (sensor frame, with gravity).

use super::columns::{AccelerationColumns, OrientationColumns, samples};
use super::table::Table;
use super::{Clock, SensorFileError, SensorTrack};
use std::path::Path;

pub const CLOCK: Clock = Clock {
    name: "SampleTimeFine",
    tick_s: 1e-6,
    wrap: 1 << 32,
};

pub fn looks_like(text: &str) -> bool {
    let sep = separator(text);
    text.lines()
        .any(|l| l.starts_with(&format!("PacketCounter{sep}SampleTimeFine")))
}

/// The field separator the file's first line names (`sep=;` where the locale writes decimal
/// commas), a comma where it names none.
fn separator(text: &str) -> char {
    text.lines()
        .next()
        .map(|l| l.trim_start_matches('\u{feff}').trim())
        .and_then(|l| l.strip_prefix("sep="))
        .and_then(|s| s.chars().next())
        .unwrap_or(',')
}

pub fn parse(file: &Path, text: &str) -> Result<SensorTrack, SensorFileError> {
    let table = Table::parse(file, text, separator(text), "PacketCounter", "")?;
    let missing = |what: &str| SensorFileError::new(file, format!("no {what} column"));
    let rate_hz = table.rate(file, "OutputRate")?;
    let time = table
        .column("SampleTimeFine")
        .ok_or_else(|| missing("SampleTimeFine"))?;
    let ori = if let Some(c) = table.columns_of(["Quat_W", "Quat_X", "Quat_Y", "Quat_Z"]) {
        OrientationColumns::Quat(c)
    } else if let Some(c) = table.columns_of(["Euler_X", "Euler_Y", "Euler_Z"]) {
        OrientationColumns::Euler(c)
    } else {
        return Err(missing("orientation (Quat_W…Quat_Z or Euler_X…Euler_Z)"));
    };
    let acc = if let Some(c) = table.columns_of(["FreeAcc_X", "FreeAcc_Y", "FreeAcc_Z"]) {
        AccelerationColumns::Free(c)
    } else if let Some(c) = table.columns_of(["Acc_X", "Acc_Y", "Acc_Z"]) {
        AccelerationColumns::Sensor(c)
    } else {
        return Err(missing("acceleration (FreeAcc_X…Z or Acc_X…Z)"));
    };
    let packet = table
        .column("PacketCounter")
        .ok_or_else(|| missing("PacketCounter"))?;
    let samples = samples(file, &table, |r| r.u64(time), packet, &ori, &acc)?;
    if samples.is_empty() {
        return Err(SensorFileError::new(
            file,
            "no samples after the column line",
        ));
    }
    let synced = table
        .meta("SyncStatus")
        .map(|s| s.eq_ignore_ascii_case("synced"));
    Ok(SensorTrack {
        file: file.to_owned(),
        format: "Xsens DOT CSV",
        rate_hz,
        clock: CLOCK,
        synced,
        orientation_source: match ori {
            OrientationColumns::Euler(_) => "Euler angles (sensor → ENU global)",
            _ => "quaternion (sensor → ENU global)",
        },
        acceleration_source: acc.source(),
        samples,
    })
}
