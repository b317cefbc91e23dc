//! What the session's estimators have learned of the sensors while posing: each limb sensor's
//! heading drift, read off its hinge and taken off its orientation (`poser::drive::heading_drift`),
//! and each pair's ranging noise, read off the shortfalls of its fresh ranges
//! (`poser::sampling::range_trust`). Every [`ESTIMATES_EVERY`]th frame they go into the recording
//! as an event and out with the live frame (the app's live panel shows them); the report ends
//! with the heading drift, and the recording keeps the session's last estimate of it in its
//! capture metadata (`heading_drift_deg`: degrees per sensor, by site).

use crate::body::sensors::{NUM_PAIRS, NUM_SENSORS, PAIRS, SENSOR_NAMES};
use crate::live::recorder::Recorder;
use crate::poser::drive::online::OnlinePoser;
use crate::record::recording::{Metadata, SensorEstimates};
use std::collections::BTreeMap;

/// Corrections smaller than this (degrees) are not news.
const SHOWN_FROM_DEG: f32 = 0.05;

/// Each sensor's heading correction so far, degrees (`None` with the correction off).
pub fn heading_drift_deg(online: &OnlinePoser) -> Option<[f32; NUM_SENSORS]> {
    online.heading_corrections().map(|c| c.map(f32::to_degrees))
}

/// Frames between two estimates in the recording and the live frames (half a second).
pub const ESTIMATES_EVERY: u64 = 30;

/// The estimates of frame `index` (at `sensor_time`), on every [`ESTIMATES_EVERY`]th frame;
/// into the recording, for the live frame.
pub fn on_frame(
    online: &OnlinePoser,
    (index, sensor_time): (u64, f64),
    recorder: &mut Recorder,
    receive_ns: u64,
) -> Option<SensorEstimates> {
    if index % ESTIMATES_EVERY != 0 {
        return None;
    }
    let e = SensorEstimates {
        frame: index,
        sensor_time,
        heading_drift_deg: heading_drift_deg(online),
        pair_noise_cm: online.pair_noise().map(|m| 100.0 * m),
    };
    recorder.write(|w| w.write_estimates(&e, receive_ns));
    Some(e)
}

/// One line for the live panel: the pairs whose ranges are noisiest, cm, the worst first.
pub fn pair_noise_line(noise_cm: &[f32; NUM_PAIRS]) -> String {
    let mut pairs: Vec<(usize, f32)> = noise_cm.iter().copied().enumerate().collect();
    pairs.sort_by(|a, b| b.1.total_cmp(&a.1));
    let shown: Vec<String> = pairs
        .iter()
        .take(4)
        .filter(|(_, cm)| *cm >= NOISE_SHOWN_FROM_CM)
        .map(|&(k, cm)| {
            let (i, j) = PAIRS[k];
            format!("{}–{} {cm:.1}", SENSOR_NAMES[i], SENSOR_NAMES[j])
        })
        .collect();
    match shown.is_empty() {
        true => "ranging noise: under a centimetre on every pair".into(),
        false => format!("ranging noise σ, cm: {}", shown.join(", ")),
    }
}

/// Ranging noise under this (cm) is the pose's own roughness, not the radios'.
const NOISE_SHOWN_FROM_CM: f32 = 1.0;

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

    #[test]
    fn the_noise_line_names_the_noisiest_pairs_first() {
        let mut cm = [0.3; NUM_PAIRS];
        assert!(pair_noise_line(&cm).contains("under a centimetre"));
        cm[0] = 2.5;
        cm[14] = 7.04;
        assert_eq!(
            pair_noise_line(&cm),
            format!(
                "ranging noise σ, cm: {}–{} 7.0, {}–{} 2.5",
                SENSOR_NAMES[PAIRS[14].0],
                SENSOR_NAMES[PAIRS[14].1],
                SENSOR_NAMES[PAIRS[0].0],
                SENSOR_NAMES[PAIRS[0].1]
            )
        );
    }
}
