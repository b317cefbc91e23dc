//! What a running session says of itself: the status line and the report's counts.

use super::LiveReport;
use crate::live::fuser::Fuser;
use crate::live::receiver::Receiver_;
use crate::live::slimevr::server::SlimeServer;
use std::sync::atomic::Ordering;

/// What the receiver and the fuser dropped, and whom they took, into `report`.
pub(super) fn count_into(recv: &Receiver_, fuser: &Fuser, report: &mut LiveReport) {
    report.lost_packets = fuser.devices.values().map(|d| d.lost).sum();
    report.off_clock = fuser.devices.values().map(|d| d.off_clock).sum();
    report.invalid_samples = fuser.devices.values().map(|d| d.invalid_samples).sum();
    report.malformed = recv.malformed.load(Ordering::Relaxed);
    if let Some(server) = &recv.slimevr {
        report.malformed += server
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .counts
            .malformed;
    }
    report.queue_dropped = recv.dropped.load(Ordering::Relaxed);
    let adm = recv.admission.lock().unwrap_or_else(|e| e.into_inner());
    report.taken = adm.taken;
    report.refused = adm.refused_total();
    report.refused_by_source = adm.refused_summary();
    report.sources = adm.sources();
}

/// Sources and devices a status line names one by one; the rest are counted, so the line stays
/// short whatever arrives.
const STATUS_NAMED: usize = 4;

/// The one-line status of a running session.
pub(super) fn status_line(fuser: &Fuser, report: &LiveReport, recv: &Receiver_) -> String {
    let named = |mut items: Vec<String>, what: &str| {
        if items.len() > STATUS_NAMED {
            let more = items.len() - STATUS_NAMED;
            items.truncate(STATUS_NAMED);
            items.push(format!("{more} more {what}"));
        }
        items
    };
    let refused = {
        let adm = recv.admission.lock().unwrap_or_else(|e| e.into_inner());
        match adm.refused_summary() {
            r if r.is_empty() => String::new(),
            r => format!("; refused {}", named(r, "sources").join(", ")),
        }
    };
    let devices: Vec<String> = fuser
        .devices
        .iter()
        .map(|(id, s)| {
            format!(
                "device {id}: {} packets, {} lost{}{}{}",
                s.packets,
                s.lost,
                match s.off_clock {
                    0 => String::new(),
                    n => format!(", {n} off the clock"),
                },
                match s.invalid_samples {
                    0 => String::new(),
                    n => format!(", {n} invalid samples"),
                },
                s.battery_percent
                    .map_or(String::new(), |b| format!(", battery {b} %"))
            )
        })
        .collect();
    format!(
        "live: {} frames ({} gaps, {} posed, {} behind of which {} posed late), latency p50 {:.1} ms p99 {:.1} ms, inference {:.1} ms; {}; {} malformed, {} dropped from the queue{}",
        report.frames,
        report.gaps,
        report.posed,
        report.behind,
        report.posed_late,
        LiveReport::percentile(&report.latency_ms, 0.5),
        LiveReport::percentile(&report.latency_ms, 0.99),
        LiveReport::percentile(&report.inference_ms, 0.5),
        named(devices, "devices").join("; "),
        recv.malformed.load(Ordering::Relaxed),
        recv.dropped.load(Ordering::Relaxed),
        refused
    ) + &recv.slimevr.as_ref().map_or(String::new(), |s| {
        trackers_status(&s.lock().unwrap_or_else(|e| e.into_inner()))
    })
}

/// The SlimeVR trackers: each assigned one (site, id, battery, signal, connected), the
/// unassigned ones by id (what `--map` needs), and what was not data.
fn trackers_status(server: &SlimeServer) -> String {
    use crate::body::sensors::SENSOR_NAMES;
    let (assigned, unassigned): (Vec<_>, Vec<_>) = server
        .trackers()
        .into_iter()
        .partition(|t| t.site.is_some());
    let mut items: Vec<String> = assigned
        .iter()
        .map(|t| {
            format!(
                "{} {}{}{}{}",
                SENSOR_NAMES[t.site.expect("assigned")],
                t.id,
                t.battery_percent
                    .map_or(String::new(), |b| format!(" {b} %")),
                t.rssi_dbm.map_or(String::new(), |r| format!(" {r} dBm")),
                if t.connected { "" } else { " lost" }
            )
        })
        .collect();
    if !unassigned.is_empty() {
        let ids: Vec<String> = unassigned
            .iter()
            .take(STATUS_NAMED)
            .map(|t| format!("{}/{}", t.id, t.sensor))
            .collect();
        items.push(format!(
            "{} without a site (--map TRACKER=SITE): {}",
            unassigned.len(),
            ids.join(", ")
        ));
    }
    let c = &server.counts;
    let mut not_data = Vec::new();
    for (n, what) in [
        (c.stale, "late"),
        (c.before_handshake, "before a handshake"),
        (c.too_many_devices, "from too many devices"),
    ] {
        if n > 0 {
            not_data.push(format!("{n} {what}"));
        }
    }
    if !c.unknown.is_empty() {
        let kinds: Vec<String> = c.unknown.iter().map(|(k, n)| format!("{k}×{n}")).collect();
        not_data.push(format!("unknown packet types {}", kinds.join(" ")));
    }
    let not_data = match not_data.is_empty() {
        true => String::new(),
        false => format!("; SlimeVR datagrams dropped: {}", not_data.join(", ")),
    };
    format!("; trackers: {}{not_data}", items.join(", "))
}
