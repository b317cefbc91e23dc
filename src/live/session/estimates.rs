//! What the session's estimators have learned of the sensors while posing: each limb sensor's
//! heading drift, read off its hinge and taken off its orientation (`poser::drive::heading_drift`).
//! The live frames carry it every [`super::trackers::TRACKERS_EVERY`]th frame (the app's live
//! panel shows it), the report ends with it, and the recording keeps the session's last
//! estimate in its capture metadata (`heading_drift_deg`: degrees per sensor, by site).

use crate::body::sensors::{NUM_SENSORS, SENSOR_NAMES};
use crate::live::recorder::Recorder;
use crate::poser::drive::online::OnlinePoser;
use crate::record::recording::Metadata;
use std::collections::BTreeMap;

/// Corrections smaller than this (degrees) are not news.
const SHOWN_FROM_DEG: f32 = 0.05;

/// Each sensor's heading correction so far, degrees (`None` with the correction off).
pub fn heading_drift_deg(online: &OnlinePoser) -> Option<[f32; NUM_SENSORS]> {
    online.heading_corrections().map(|c| c.map(f32::to_degrees))
}

/// The estimate a live frame carries: on every [`super::trackers::TRACKERS_EVERY`]th.
pub fn on_frame(online: &OnlinePoser, index: u64) -> Option<[f32; NUM_SENSORS]> {
    (index % super::trackers::TRACKERS_EVERY == 0)
        .then(|| heading_drift_deg(online))
        .flatten()
}

/// The session's last estimate, kept in the recording; for the report.
pub fn finish(
    online: &OnlinePoser,
    recorder: &mut Recorder,
    metadata: &mut Metadata,
) -> Option<[f32; NUM_SENSORS]> {
    let deg = heading_drift_deg(online)?;
    record_heading_drift(recorder, metadata, &deg);
    Some(deg)
}

/// One line for the status and the report: the sensors whose heading has been corrected.
pub fn heading_drift_line(deg: &[f32; NUM_SENSORS]) -> String {
    let corrected: Vec<String> = SENSOR_NAMES
        .iter()
        .zip(deg)
        .filter(|(_, d)| d.abs() >= SHOWN_FROM_DEG)
        .map(|(n, d)| format!("{n} {d:+.1}°"))
        .collect();
    match corrected.is_empty() {
        true => "heading drift: none taken off yet (read from the 30th second on)".into(),
        false => format!("heading drift taken off: {}", corrected.join(", ")),
    }
}

/// The session's last estimate into the recording's capture metadata.
fn record_heading_drift(
    recorder: &mut Recorder,
    metadata: &mut Metadata,
    deg: &[f32; NUM_SENSORS],
) {
    let by_site: BTreeMap<&str, f32> = SENSOR_NAMES
        .iter()
        .copied()
        .zip(deg.iter().copied())
        .collect();
    let capture = metadata.entry("capture".into()).or_default();
    let json = serde_json::to_string(&by_site).expect("plain values");
    capture.insert("heading_drift_deg".into(), json);
    let capture = capture.clone();
    recorder.write(|w| w.write_metadata("capture", &capture));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_line_names_the_corrected_sensors() {
        let mut deg = [0.0; NUM_SENSORS];
        assert!(heading_drift_line(&deg).contains("none taken off yet"));
        deg[2] = 3.21;
        deg[1] = -0.5;
        assert_eq!(
            heading_drift_line(&deg),
            "heading drift taken off: rw -0.5°, lk +3.2°"
        );
    }
}
