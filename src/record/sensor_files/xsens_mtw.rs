//! MT Manager's text export of Xsens MTw (and MTi) sensors: `//` header lines (`// Update Rate:
//! 100.0Hz`, filter profile, firmware), then tab-separated columns from `PacketCounter`. Time is
//! `SampleTimeFine` (10 kHz ticks, 32-bit) where the export has it, else the 16-bit
//! `PacketCounter` at the update rate (the Awinda station numbers its sensors' packets alike).
//! Orientation as `Mat[1][1]…Mat[3][3]` (sensor → ENU global, column by column),
//! `Quat_q0..q3` or `Roll, Pitch, Yaw`; acceleration as `FreeAcc_E/N/U` (global, gravity
//! removed) or `Acc_X..Z` (sensor frame, with gravity).

use super::columns::{AccelerationColumns, OrientationColumns, samples};
use super::table::Table;
use super::{Clock, SensorFileError, SensorTrack};
use std::path::Path;

pub fn looks_like(text: &str) -> bool {
    text.lines().any(|l| l.starts_with("// Update Rate"))
        && text.lines().any(|l| l.starts_with("PacketCounter\t"))
}

const MATRIX: [&str; 9] = [
    "Mat[1][1]",
    "Mat[2][1]",
    "Mat[3][1]",
    "Mat[1][2]",
    "Mat[2][2]",
    "Mat[3][2]",
    "Mat[1][3]",
    "Mat[2][3]",
    "Mat[3][3]",
];

pub fn parse(file: &Path, text: &str) -> Result<SensorTrack, SensorFileError> {
    let table = Table::parse(file, text, '\t', "PacketCounter", "//")?;
    let missing = |what: &str| SensorFileError::new(file, format!("no {what} column"));
    let rate_hz = table.rate(file, "Update Rate")?;
    let counter = table
        .column("PacketCounter")
        .ok_or_else(|| missing("PacketCounter"))?;
    let fine = table.column("SampleTimeFine").filter(|&c| {
        table
            .each_row()
            .all(|(_, r)| !r.get(c).is_none_or(|s| s.is_empty()))
    });
    let (clock, time) = match fine {
        Some(c) => (
            Clock {
                name: "SampleTimeFine",
                tick_s: 1e-4,
                wrap: 1 << 32,
            },
            c,
        ),
        None => (
            Clock {
                name: "PacketCounter",
                tick_s: 1.0 / rate_hz,
                wrap: 1 << 16,
            },
            counter,
        ),
    };
    let ori = if let Some(c) = table.columns_of(MATRIX) {
        OrientationColumns::Matrix(c)
    } else if let Some(c) = table.columns_of(["Quat_q0", "Quat_q1", "Quat_q2", "Quat_q3"]) {
        OrientationColumns::Quat(c)
    } else if let Some(c) = table.columns_of(["Roll", "Pitch", "Yaw"]) {
        OrientationColumns::Euler(c)
    } else {
        return Err(missing(
            "orientation (Mat[1][1]…Mat[3][3], Quat_q0…q3 or Roll/Pitch/Yaw)",
        ));
    };
    let acc = if let Some(c) = table.columns_of(["FreeAcc_E", "FreeAcc_N", "FreeAcc_U"]) {
        AccelerationColumns::Free(c)
    } else if let Some(c) = table.columns_of(["Acc_X", "Acc_Y", "Acc_Z"]) {
        AccelerationColumns::Sensor(c)
    } else {
        return Err(missing("acceleration (FreeAcc_E/N/U or Acc_X…Z)"));
    };
    let samples = samples(file, &table, |r| r.u64(time), counter, &ori, &acc)?;
    if samples.is_empty() {
        return Err(SensorFileError::new(
            file,
            "no samples after the column line",
        ));
    }
    Ok(SensorTrack {
        file: file.to_owned(),
        format: "Xsens MTw export",
        rate_hz,
        clock,
        synced: None,
        orientation_source: match ori {
            OrientationColumns::Matrix(_) => "rotation matrix (sensor → ENU global)",
            OrientationColumns::Quat(_) => "quaternion (sensor → ENU global)",
            OrientationColumns::Euler(_) => "Euler angles (sensor → ENU global)",
        },
        acceleration_source: acc.source(),
        samples,
    })
}
