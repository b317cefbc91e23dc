//! A SlimeVR session's trackers as the session sees them: their connections said in the status,
//! a tracker's reset action turned into a heading reset, and each time a tracker was lost marked
//! in the recording (capture metadata `tracker_losses`: the tracker, the first frame it was gone
//! and for how many frames, whether it came back). Its samples over those frames are recorded as
//! missing, as any missing sample is; the frames are posed from the other sensors.

use super::SessionEvent;
use crate::live::calibration::Calibrator;
use crate::live::clock::unix_ns;
use crate::live::fuser::{FusedFrame, SLOT_NS};
use crate::live::recorder::Recorder;
use crate::live::slimevr::server::{SlimeServer, TrackerEvent, TrackerStatus};
use crate::record::recording::Metadata;
use serde::Serialize;
use std::collections::HashMap;
use std::sync::Mutex;

/// Frames between two lists of the trackers: their state changes slowly, and a list per frame
/// would lock the receiver's server and copy every tracker 60 times a second.
pub const TRACKERS_EVERY: u64 = 30;

/// The trackers of the session's server, where it has one, on every [`TRACKERS_EVERY`]th frame
/// (`index`); none on the others.
pub(super) fn statuses(server: Option<&Mutex<SlimeServer>>, index: u64) -> Vec<TrackerStatus> {
    match server {
        Some(s) if index % TRACKERS_EVERY == 0 => {
            s.lock().unwrap_or_else(|e| e.into_inner()).trackers()
        }
        _ => Vec::new(),
    }
}

#[derive(Default)]
pub(super) struct TrackerWatch {
    /// The newest finished frame: its index, sensor time and capture time (Unix ns).
    last: Option<(u64, f64, u64)>,
    /// The trackers lost and not back: when their last datagram came (Unix ns).
    lost: HashMap<String, u64>,
    losses: Vec<TrackerLoss>,
}

/// One time a tracker was lost, as the recording keeps it.
#[derive(Serialize)]
struct TrackerLoss {
    tracker: String,
    frame: u64,
    frames: u64,
    back: bool,
}

impl TrackerWatch {
    /// What the trackers' server (where the session has one) saw since the last call.
    pub(super) fn poll(
        &mut self,
        server: Option<&Mutex<SlimeServer>>,
        cal: &mut Calibrator,
        (recorder, metadata): (&mut Recorder, &mut Metadata),
        on_event: &mut dyn FnMut(SessionEvent),
    ) {
        let Some(server) = server else { return };
        let events = server
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .take_events();
        for e in events {
            let line = match e {
                TrackerEvent::Connected { id } => format!("tracker {id} connected"),
                TrackerEvent::Lost { id, since_ns } => {
                    self.lost.insert(id.clone(), since_ns);
                    format!("tracker {id} lost: no datagram for a second")
                }
                TrackerEvent::Reconnected { id, since_ns } => {
                    self.lost.remove(&id);
                    self.mark((recorder, metadata), &id, since_ns, unix_ns(), true);
                    format!(
                        "tracker {id} back after {:.1} s",
                        unix_ns().saturating_sub(since_ns) as f64 / 1e9
                    )
                }
                TrackerEvent::ResetHeading { id } => {
                    cal.reset_heading();
                    format!("tracker {id}: reset, the heading is reset at the next frame")
                }
            };
            on_event(SessionEvent::Status(line));
        }
    }

    pub(super) fn frame_done(&mut self, f: &FusedFrame) {
        self.last = Some((f.index, f.frame.time, f.capture_ns));
    }

    /// The trackers still lost, marked up to the end of the session.
    pub(super) fn finish(&mut self, recorder: &mut Recorder, metadata: &mut Metadata) {
        let end = self.last.map_or(0, |(_, _, c)| c);
        for (id, since_ns) in std::mem::take(&mut self.lost) {
            self.mark((recorder, metadata), &id, since_ns, end, false);
        }
    }

    /// The loss of tracker `id` from `since_ns` to `until_ns` (Unix ns, capture times) into
    /// the recording's capture metadata.
    fn mark(
        &mut self,
        (recorder, metadata): (&mut Recorder, &mut Metadata),
        id: &str,
        since_ns: u64,
        until_ns: u64,
        back: bool,
    ) {
        let Some((index, _, capture_ns)) = self.last else {
            return;
        };
        // frames are a slot apart in capture time: count back from the newest
        let behind = capture_ns.saturating_sub(since_ns) / SLOT_NS;
        self.losses.push(TrackerLoss {
            tracker: id.to_owned(),
            frame: index.saturating_sub(behind),
            frames: (until_ns.saturating_sub(since_ns) / SLOT_NS).max(1),
            back,
        });
        let capture = metadata.entry("capture".into()).or_default();
        let losses = serde_json::to_string(&self.losses).expect("plain values");
        capture.insert("tracker_losses".into(), losses);
        let capture = capture.clone();
        recorder.write(|w| w.write_metadata("capture", &capture));
    }
}
