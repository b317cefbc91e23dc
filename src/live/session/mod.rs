//! The live session: a UDP receiver thread feeding a bounded queue, the fuser, optional
//! calibration, the online poser, and a recording written frame by frame and flushed every
//! second (a killed process loses at most that second). Status (rates, loss, latency) is printed
//! and kept in the report.

use super::admission::{Admission, AllowedSource};
use super::calibration::{Calibration, CalibrationPose, CalibrationProgress, Calibrator};
use super::clock::{cpu_seconds, unix_ns};
use super::fuser::{FusedFrame, Fuser, FuserConfig};
use super::receiver::{Received, Wire, spawn_receiver};
use super::recorder::Recorder;
use super::slimevr::server::{SlimeServer, TrackerAssignment};
use crate::poser::drive::offline::{PosedFrame, Poser};
use crate::poser::drive::online::{OnlinePoser, OnlineSettings};
use crate::record::pose_settings::{pose_settings, with_settings};
use crate::record::recording::Metadata;
use crate::settings::{DriverKind, SampleSettings};
use crossbeam_channel::{Receiver, RecvTimeoutError};
use std::collections::VecDeque;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

pub use super::receiver::QUEUE_CAPACITY;
pub use error::LiveError;

mod error;
pub mod estimates;
mod recording;
mod status;
mod trackers;
pub mod without_uwb;
use status::{count_into, status_line};

/// Frames that may wait unshown while the poser is behind: half a second at 60 Hz.
const MAX_WAITING: usize = 30;

pub struct LiveOptions {
    pub listen: SocketAddr,
    pub record: Option<PathBuf>,
    pub duration_s: Option<f64>,
    /// Stop after this long without packets (once some arrived).
    pub idle_timeout_s: f64,
    pub online: OnlineSettings,
    pub calibrate: Option<CalibrationPose>,
    pub fuser: FuserConfig,
    pub status_every_s: f64,
    /// Who may feed the session: the session key and the allowed sources.
    pub admission: AdmissionSettings,
    /// Listen as the SlimeVR trackers' server instead, the trackers assigned to sites by these
    /// entries (and by the body positions they announce).
    pub slimevr: Option<Vec<TrackerAssignment>>,
    /// The model to go on with where the stream carries no UWB (the IMU-only model;
    /// [`without_uwb`]); `None`: the session's model poses whatever comes.
    pub without_uwb: Option<PathBuf>,
}

/// The session key (only datagrams signed with it are taken) and the allowed sources (none
/// given: each device is bound to the address of its first datagram).
#[derive(Clone, Default)]
pub struct AdmissionSettings {
    pub key: Option<super::protocol::SessionKey>,
    pub allow: Vec<AllowedSource>,
}

#[derive(Clone, Debug, Default)]
pub struct LiveReport {
    pub frames: u64,
    pub gaps: u64,
    pub posed: u64,
    /// Frames that waited while the poser was behind real time: each is posed as it is taken,
    /// but of the frames waiting only the newest is shown.
    pub behind: u64,
    /// Of those, the frames whose poses were recorded with the next shown frame.
    pub posed_late: u64,
    pub malformed: u64,
    pub queue_dropped: u64,
    /// Datagrams the session took (every one the recording's raw channel holds).
    pub taken: u64,
    /// Of those, packets off the session's clock (refused by the fuser) and IMU samples that
    /// were no rotation or acceleration (taken as missing).
    pub off_clock: u64,
    pub invalid_samples: u64,
    /// Datagrams from sources the session does not take, in all and per source.
    pub refused: u64,
    pub refused_by_source: Vec<String>,
    /// The sources taken, `device@address`.
    pub sources: Vec<String>,
    /// Capture time → pose ready, per posed frame, ms.
    pub latency_ms: Vec<f64>,
    pub inference_ms: Vec<f64>,
    pub cpu_seconds: f64,
    pub wall_seconds: f64,
    pub calibration: Option<Calibration>,
    pub lost_packets: u64,
    /// Why the recording stopped early, if it did.
    pub record_error: Option<String>,
    /// The files the recording went to: the one asked for, then the parts it resumed in.
    pub record_parts: Vec<PathBuf>,
    /// Each sensor's heading drift taken off by the end, degrees ([`estimates`]).
    pub heading_drift_deg: Option<[f32; crate::body::sensors::NUM_SENSORS]>,
    /// Where the stream carried no UWB: from which frame, and by which model, it was posed.
    pub without_uwb: Option<String>,
}

impl LiveReport {
    pub fn percentile(v: &[f64], p: f64) -> f64 {
        if v.is_empty() {
            return 0.0;
        }
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        s[((s.len() - 1) as f64 * p).round() as usize]
    }
}

/// What a caller tells a running session (the app's live panel).
#[derive(Clone, Debug)]
pub enum LiveControl {
    /// Sampling settings for the online poser, from the next frame on.
    Settings(SampleSettings),
    /// Calibrate: a countdown, one still second in `pose`, then applied to every later frame.
    Calibrate(CalibrationPose),
    /// Turn the body to face +z as it stands at the next frame; the sensor alignment stays.
    ResetHeading,
    /// Try now to resume a recording stopped by a write error, in a new file.
    ResumeRecording,
    /// Put a SlimeVR tracker on a site, from its next rotation on.
    AssignTracker(TrackerAssignment),
}

/// What the session reports about each finished frame (for the app's live view and status).
#[derive(Clone, Debug)]
pub struct LiveFrame {
    pub index: u64,
    pub frame: crate::signals::SensorFrame,
    pub pose: Option<PosedFrame>,
    pub gap: Option<String>,
    /// Capture → pose ready, ms (posed frames).
    pub latency_ms: Option<f64>,
    /// When the pose was ready (Unix ns), for the viewer's pose-ready → drawn latency.
    pub ready_ns: Option<u64>,
    pub devices: Vec<(u16, super::fuser::StreamStats)>,
    /// New sampling settings and the first frame posed with them, on the frame they took effect.
    pub settings: Option<(u64, SampleSettings)>,
    pub calibration: Option<CalibrationProgress>,
    /// The calibration in use from this frame on, where it changed here (a calibration ended,
    /// or the heading was reset).
    pub calibrated: Option<Calibration>,
    /// The SlimeVR trackers, in a SlimeVR session, every half second (empty on the frames
    /// between: trackers are never forgotten, so an empty list is never news).
    pub trackers: Vec<super::slimevr::server::TrackerStatus>,
    /// What the session's estimators have learnt of the sensors, on every
    /// [`estimates::ESTIMATES_EVERY`]th frame.
    pub estimates: Option<crate::record::recording::SensorEstimates>,
}

/// What a running session tells its caller as it goes.
#[derive(Clone, Debug)]
pub enum SessionEvent {
    /// A finished frame.
    Frame(Box<LiveFrame>),
    /// The status every `status_every_s`: frames, gaps, latency, each device, drops.
    Status(String),
    /// The recording stopped on a write error (the path and why); posing goes on.
    RecordingStopped(String),
    /// The recording went on in a new file (its path and the frame it starts at).
    RecordingResumed(String),
    /// The stream carries no UWB: the IMU-only model poses from here on (the line says so).
    WithoutUwb(String),
}

/// The live recording is flushed this often, s: a process killed at any moment loses at most
/// this much of it.
pub const FLUSH_EVERY_S: f64 = 1.0;

/// Runs until the duration is up, the stream goes idle, or `stop` is set.
pub fn run(
    poser: &Poser,
    opts: &LiveOptions,
    metadata: Metadata,
    stop: &AtomicBool,
) -> Result<LiveReport, LiveError> {
    run_with(poser, opts, metadata, stop, None, &mut |_| {})
}

/// As [`run`], taking `control` messages between frames and telling `on_event` of every
/// finished frame and status.
pub fn run_with(
    poser: &Poser,
    opts: &LiveOptions,
    mut metadata: Metadata,
    stop: &AtomicBool,
    control: Option<&Receiver<LiveControl>>,
    on_event: &mut dyn FnMut(SessionEvent),
) -> Result<LiveReport, LiveError> {
    let recv = listen(opts)?;
    let mut trackers = trackers::TrackerWatch::default();
    let mut fuser = Fuser::new(opts.fuser);
    // (loaded only where the stream has no UWB; it outlives the posing that borrows it)
    let imu_only: std::cell::OnceCell<Poser> = std::cell::OnceCell::new();
    let mut uwb = without_uwb::UwbWatch::new(opts.without_uwb.clone());
    let mut posing = Posing::new(poser, opts, &mut metadata)?;
    let mut cal = Calibrator::new(opts.calibrate);
    let start = Instant::now();
    let cpu0 = cpu_seconds();
    let mut last_packet = Instant::now();
    let mut last_status = Instant::now();
    let mut started = false;
    let mut pending: Vec<FusedFrame> = Vec::new();
    let mut batch = 0u64;
    loop {
        if stop.load(Ordering::Relaxed)
            || opts
                .duration_s
                .is_some_and(|d| start.elapsed().as_secs_f64() >= d)
        {
            break;
        }
        match recv.rx.recv_timeout(Duration::from_millis(50)) {
            Ok(r) => {
                started = true;
                last_packet = Instant::now();
                batch += 1;
                posing.take(&r, batch, &mut fuser);
                // and whatever else arrived while the last frame was posed
                while let Ok(r) = recv.rx.try_recv() {
                    posing.take(&r, batch, &mut fuser);
                }
                pending.extend(fuser.ready());
            }
            Err(RecvTimeoutError::Timeout) => {
                if started && last_packet.elapsed().as_secs_f64() > opts.idle_timeout_s {
                    break;
                }
            }
            Err(RecvTimeoutError::Disconnected) => break,
        }
        let recorder = (&mut posing.recording.file, &mut metadata);
        trackers.poll(recv.slimevr.as_deref(), &mut cal, recorder, on_event);
        // when frames wait, the poser is behind real time: pose only the newest
        let newest = pending.iter().rposition(|f| f.gap.is_none());
        for (i, f) in pending.drain(..).enumerate() {
            // what the caller asked applies from the next frame on
            let resume_asked = apply_controls(control, &mut posing, &mut cal, &recv);
            if let Some(msg) = posing.recording.file.resume_if_due(f.index, resume_asked) {
                on_event(SessionEvent::RecordingResumed(msg));
            }
            let (progress, new_calibration) = cal.take(&f);
            if let Some(c) = &new_calibration {
                posing.calibrated(c, f.index, &mut metadata, opts.record.as_deref())?;
            }
            // a frame taken by a calibration (or before the first one asked for) is not posed
            let pose = if progress.is_some() || (opts.calibrate.is_some() && cal.in_use().is_none())
            {
                posing.record(&f, cal.in_use());
                None
            } else {
                // a frame is shown when it is the newest, or when the frames waiting would
                // otherwise hold their poses back for longer than MAX_WAITING frames
                let pose_it = Some(i) == newest || posing.unposed.len() + 1 >= MAX_WAITING;
                if let Some(line) = uwb.go_on(&mut posing, &imu_only, &f, &mut metadata)? {
                    on_event(SessionEvent::WithoutUwb(line));
                }
                posing.process(&f, pose_it, cal.in_use())?
            };
            trackers.frame_done(&f);
            let tracked = trackers::statuses(recv.slimevr.as_deref(), f.index);
            let calibration = (progress, new_calibration);
            let live = posing.live_frame(&f, pose, &fuser, calibration, tracked);
            on_event(SessionEvent::Frame(Box::new(live)));
        }
        flush_and_tell(&mut posing, &fuser, &recv, opts, &mut last_status, on_event);
    }
    recv.stop.store(true, Ordering::Relaxed);
    for f in fuser.finish() {
        if cal.in_use().is_some() || opts.calibrate.is_none() {
            posing.process(&f, true, cal.in_use())?;
        }
    }
    let file = &mut posing.recording.file;
    trackers.finish(file, &mut metadata);
    let heading_drift = estimates::finish(&posing.online, file, &mut metadata);
    let mut report = posing.close()?;
    report.heading_drift_deg = heading_drift;
    count_into(&recv, &fuser, &mut report);
    report.wall_seconds = start.elapsed().as_secs_f64();
    report.cpu_seconds = cpu_seconds() - cpu0;
    report.calibration = cal.in_use().copied();
    Ok(report)
}

/// Flushes the recording as it is due and tells what there is to tell: a recording that stopped,
/// the status line when one is due (after a flush, so what it counts is on disk).
fn flush_and_tell(
    posing: &mut Posing,
    fuser: &Fuser,
    recv: &super::receiver::Receiver_,
    opts: &LiveOptions,
    last_status: &mut Instant,
    on_event: &mut dyn FnMut(SessionEvent),
) {
    let status_due = last_status.elapsed().as_secs_f64() >= opts.status_every_s;
    let file = &mut posing.recording.file;
    file.flush_every(FLUSH_EVERY_S, status_due);
    if let Some(why) = file.take_unreported() {
        on_event(SessionEvent::RecordingStopped(why));
    }
    if status_due {
        *last_status = Instant::now();
        on_event(SessionEvent::Status(status_line(
            fuser,
            &posing.report,
            recv,
        )));
    }
}

/// The session's receiver on its address, speaking its wire, taking whom its admission takes.
fn listen(opts: &LiveOptions) -> Result<super::receiver::Receiver_, LiveError> {
    let admission = Admission::new(opts.admission.key.clone(), opts.admission.allow.clone());
    let wire = match &opts.slimevr {
        Some(map) => Wire::SlimeVr(SlimeServer::new(map.clone())),
        None => Wire::Ultrapose,
    };
    spawn_receiver(opts.listen, admission, wire).map_err(|error| LiveError::Listen {
        addr: opts.listen,
        error,
    })
}

/// Applies what the caller sent; whether it asked to resume a stopped recording.
fn apply_controls(
    control: Option<&Receiver<LiveControl>>,
    posing: &mut Posing,
    cal: &mut Calibrator,
    recv: &super::receiver::Receiver_,
) -> bool {
    let mut resume = false;
    for c in control.into_iter().flat_map(|c| c.try_iter()) {
        match c {
            LiveControl::Settings(s) => posing.change_settings(s),
            LiveControl::Calibrate(pose) => cal.start(pose),
            LiveControl::ResetHeading => cal.reset_heading(),
            LiveControl::ResumeRecording => resume = true,
            LiveControl::AssignTracker(a) => {
                if let Some(server) = &recv.slimevr {
                    server.lock().unwrap_or_else(|e| e.into_inner()).assign(a);
                }
            }
        }
    }
    resume
}

fn capture_meta(m: &mut Metadata, key: &str, value: String) {
    m.entry("capture".into())
        .or_default()
        .insert(key.into(), value);
}

/// The posing half of a session: the online poser, the frames it holds, the counts; and the
/// recording it hands what it takes and poses.
struct Posing<'p> {
    online: OnlinePoser<'p>,
    recording: recording::SessionRecording,
    /// New sampling settings not yet applied to a frame: the next frame carries the change.
    settings_changed: Option<SampleSettings>,
    /// The change applied, with the first frame posed with it, for the next `LiveFrame`.
    settings_applied: Option<(u64, SampleSettings)>,
    report: LiveReport,
    /// Frames taken by the poser whose poses have not come out yet (a lookahead holds them):
    /// (index, sensor time, capture ns).
    taken: VecDeque<(u64, f64, u64)>,
    /// Frames posed but not shown since the last shown one, with their poses.
    unposed: Vec<((u64, f64, u64), PosedFrame)>,
    /// When the newest pose was ready, Unix ns.
    ready_ns: u64,
}

impl<'p> Posing<'p> {
    /// The posing half of a session with `opts`; `metadata` gets the capture's description. With
    /// calibration the metadata is complete only after it: the file is opened then.
    fn new(
        poser: &'p Poser,
        opts: &LiveOptions,
        metadata: &mut Metadata,
    ) -> Result<Self, LiveError> {
        capture_meta(metadata, "source", format!("live, UDP {}", opts.listen));
        capture_meta(metadata, "fuser", format!("{:?}", opts.fuser));
        if opts.calibrate.is_none() {
            capture_meta(metadata, "calibration", "none".into());
        }
        let file = match &opts.record {
            Some(p) if opts.calibrate.is_none() => Recorder::create(p, metadata)?,
            _ => Recorder::default(),
        };
        let name = &poser.model.info.name;
        let settings = pose_settings(name, DriverKind::Online, &opts.online.sample);
        Ok(Posing {
            online: OnlinePoser::new(poser, opts.online.clone())?,
            recording: recording::SessionRecording::new(file, settings),
            settings_changed: None,
            settings_applied: None,
            report: LiveReport::default(),
            taken: VecDeque::new(),
            unposed: Vec::new(),
            ready_ns: 0,
        })
    }

    /// A calibration in use from frame `index` on: into the capture metadata, and into the
    /// recording (opened now if it waited for the calibration).
    fn calibrated(
        &mut self,
        c: &Calibration,
        index: u64,
        metadata: &mut Metadata,
        record: Option<&std::path::Path>,
    ) -> Result<(), LiveError> {
        capture_meta(metadata, "calibration", serde_json::to_string(c)?);
        capture_meta(metadata, "calibration_frame", index.to_string());
        let file = &mut self.recording.file;
        if file.is_asked() {
            file.write(|w| w.write_metadata("capture", &metadata["capture"]));
        } else if let Some(p) = record {
            *file = Recorder::create(p, metadata)?;
        }
        Ok(())
    }

    /// New sampling settings, for the next frame on.
    fn change_settings(&mut self, s: SampleSettings) {
        let changed = with_settings(self.recording.pose_settings(), &s);
        self.recording.set_pose_settings(changed);
        self.online.set_sample_settings(s.clone());
        self.settings_changed = Some(s);
    }

    /// The settings change (if one waits) as an event at `f`, the first frame posed with it.
    fn write_change(&mut self, f: &FusedFrame) {
        if let Some(s) = self.settings_changed.take() {
            self.recording.change_at(f);
            self.settings_applied = Some((f.index, s));
        }
    }

    /// A datagram of the session's `batch` into the fuser, and as it was received into the
    /// recording's raw channel.
    fn take(&mut self, r: &Received, batch: u64, fuser: &mut Fuser) {
        self.recording.raw(r, batch);
        fuser.push(&r.packet, r.at);
    }

    /// Records a frame that is not posed (a calibration is under way).
    fn record(&mut self, f: &FusedFrame, cal: Option<&Calibration>) {
        self.write_change(f);
        self.report.frames += 1;
        let frame = cal.map_or(f.frame, |c| c.apply(&f.frame));
        self.recording.frame(f, &frame);
    }

    /// What the caller is told of frame `f`, posed as `pose`: the frame, the pose and its
    /// latency, the devices, a settings change that took effect, the estimates when due (into
    /// the recording too), with the calibration's progress (and a calibration that came into
    /// use) and the trackers the session gives.
    fn live_frame(
        &mut self,
        f: &FusedFrame,
        pose: Option<PosedFrame>,
        fuser: &Fuser,
        (calibration, calibrated): (Option<CalibrationProgress>, Option<Calibration>),
        trackers: Vec<super::slimevr::server::TrackerStatus>,
    ) -> LiveFrame {
        let time = (f.index, f.frame.time);
        LiveFrame {
            index: f.index,
            frame: f.frame,
            pose,
            gap: f.gap.clone(),
            latency_ms: pose.map(|_| *self.report.latency_ms.last().unwrap_or(&0.0)),
            ready_ns: pose.map(|_| self.ready_ns),
            devices: fuser.devices.iter().map(|(k, v)| (*k, v.clone())).collect(),
            settings: self.settings_applied.take(),
            calibration,
            calibrated,
            trackers,
            estimates: estimates::on_frame(
                &self.online,
                time,
                &mut self.recording.file,
                f.receive_ns,
            ),
        }
    }

    /// Records the poses still held, finishes the recording and gives the counts: the stream
    /// has ended.
    fn close(mut self) -> Result<LiveReport, LiveError> {
        let done = unix_ns();
        let late = std::mem::take(&mut self.unposed);
        let held: Vec<_> = self.taken.drain(..).zip(self.online.finish()).collect();
        self.report.posed_late += late.len() as u64;
        self.report.posed += held.len() as u64;
        for ((index, time, _), p) in late.into_iter().chain(held) {
            self.recording.pose((index, time), done, &p);
        }
        let file = &mut self.recording.file;
        file.finish();
        self.report.record_error = file.failed().map(str::to_owned);
        self.report.record_parts = file.parts.clone();
        Ok(self.report)
    }

    /// Poses (or marks as a gap) and records one frame; returns the pose to show, if any.
    fn process(
        &mut self,
        f: &FusedFrame,
        pose_it: bool,
        cal: Option<&Calibration>,
    ) -> Result<Option<PosedFrame>, LiveError> {
        self.write_change(f);
        let Posing {
            online,
            recording,
            report,
            taken,
            unposed,
            ready_ns,
            ..
        } = self;
        report.frames += 1;
        let frame = cal.map_or(f.frame, |c| c.apply(&f.frame));
        if let Some(reason) = &f.gap {
            report.gaps += 1;
            recording.gap(f, &frame, reason);
            return Ok(None);
        }
        // with a lookahead k the pose that comes out is that of the frame taken k frames ago
        taken.push_back((f.index, frame.time, f.capture_ns));
        let posed = online.push(&frame)?;
        recording.frame(f, &frame);
        let Some(pose) = posed else {
            return Ok(None);
        };
        let Some(of) = taken.pop_front() else {
            return Err(LiveError::PoseForNoFrame);
        };
        if !pose_it {
            report.behind += 1;
            unposed.push((of, pose));
            return Ok(None);
        }
        let done = unix_ns();
        *ready_ns = done;
        // the frames posed while behind, just before this one, are recorded with it
        report.posed_late += unposed.len() as u64;
        report.posed += 1;
        report.inference_ms.push(pose.pose.inference_ms as f64);
        for ((index, time, capture_ns), p) in unposed.drain(..).chain([(of, pose)]) {
            report
                .latency_ms
                .push(done.saturating_sub(capture_ns) as f64 / 1e6);
            recording.pose((index, time), done, &p);
        }
        Ok(Some(pose))
    }
}
