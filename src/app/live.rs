//! The app's live source: a live session (receiver, fuser, online poser, optional recording) on
//! its own thread, reporting every finished frame and taking the model panel's settings and the
//! calibration buttons through a channel; the view keeps the newest pose and the status.

use crate::body::fk::Pose;
use crate::live::calibration::{Calibration, CalibrationPose, CalibrationProgress};
use crate::live::fuser::StreamStats;
use crate::live::session::{LiveControl, LiveFrame, LiveOptions, LiveReport, SessionEvent};
use crate::poser::drive::offline::Poser;
use crate::poser::drive::online::OnlineSettings;
use crate::poser::model::LoadedModel;
use crate::settings::SampleSettings;
use crate::signals::SensorFrame;
use crossbeam_channel::{Receiver, Sender, bounded, unbounded};
use std::collections::VecDeque;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

pub enum LiveEvent {
    Frame(Box<LiveFrame>),
    /// The recording stopped on a write error; the session goes on.
    RecordingStopped(String),
    /// It went on in a new file.
    RecordingResumed(String),
    /// The stream has no UWB: the IMU-only model poses it.
    WithoutUwb(String),
    Ended(Result<String, super::AppError>),
}

/// A running live session.
pub struct LiveClient {
    pub rx: Receiver<LiveEvent>,
    control: Sender<LiveControl>,
    stop: Arc<AtomicBool>,
    pub listen: SocketAddr,
    pub record: Option<PathBuf>,
}

/// Where a live session listens, what it speaks, and where it records and streams.
#[derive(Clone, Debug)]
pub struct LiveSetup {
    pub listen: SocketAddr,
    pub record: Option<PathBuf>,
    /// Be the SlimeVR trackers' server (the IMU-only model poses unless one was chosen).
    pub slimevr: bool,
    /// Send each pose to a VMC receiver there.
    pub vmc: Option<SocketAddr>,
    /// Log each posed frame to a new Rerun viewer.
    pub rerun: bool,
}

impl LiveClient {
    /// Starts a session posing with `online`'s window and sampling settings. The model loads on
    /// the session's thread; a model that does not load ends the session with why.
    pub fn start(
        model_dir: PathBuf,
        setup: LiveSetup,
        online: OnlineSettings,
        notify: impl Fn() + Send + 'static,
    ) -> Result<Self, super::AppError> {
        let LiveSetup {
            listen,
            record,
            slimevr,
            vmc,
            rerun,
        } = setup;
        // SlimeVR trackers have no UWB; our own protocol's stream may lack it, and says so
        let imu_only = crate::poser::model::model_without_uwb(&model_dir);
        let (model_dir, without_uwb) = match slimevr {
            true => (imu_only, None),
            false => {
                let other = (imu_only != model_dir).then_some(imu_only);
                (model_dir, other)
            }
        };
        let mut vmc = vmc
            .map(|to| crate::live::vmc::VmcSender::new(to, crate::body::Skeleton::smpl_male()))
            .transpose()
            .map_err(super::AppError::Vmc)?;
        let mut rerun = rerun
            .then(|| {
                crate::live::rerun_out::LiveRerun::new(crate::record::rerun_log::Target::Spawn)
            })
            .transpose()?;
        // frames the UI has not taken yet are dropped rather than piling up
        let (tx, rx) = bounded(256);
        let (control, control_rx) = unbounded();
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let rec = record.clone();
        std::thread::Builder::new()
            .name("live".into())
            .spawn(move || {
                let poser = match LoadedModel::load(&model_dir) {
                    Ok(model) => Poser::new(model),
                    Err(e) => {
                        let _ = tx.send(LiveEvent::Ended(Err(e.into())));
                        notify();
                        return;
                    }
                };
                let opts = LiveOptions {
                    listen,
                    record: rec,
                    duration_s: None,
                    idle_timeout_s: f64::INFINITY,
                    online,
                    calibrate: None,
                    fuser: Default::default(),
                    status_every_s: f64::INFINITY,
                    slimevr: slimevr.then(Vec::new),
                    admission: Default::default(),
                    without_uwb,
                };
                let result = crate::live::session::run_with(
                    &poser,
                    &opts,
                    Default::default(),
                    &s,
                    Some(&control_rx),
                    &mut |event| {
                        if let SessionEvent::Frame(f) = &event {
                            // a receiver not there loses the frame, nothing else
                            if let Some(v) = &mut vmc {
                                let _ = v.send_frame(f);
                            }
                            if let Some(r) = &mut rerun {
                                r.frame(f);
                            }
                        }
                        // the status line is the CLI's; the panel shows the frames' own figures
                        let event = match event {
                            SessionEvent::Frame(f) => LiveEvent::Frame(f),
                            SessionEvent::RecordingStopped(why) => LiveEvent::RecordingStopped(why),
                            SessionEvent::RecordingResumed(msg) => LiveEvent::RecordingResumed(msg),
                            SessionEvent::WithoutUwb(line) => LiveEvent::WithoutUwb(line),
                            SessionEvent::Status(_) => return,
                        };
                        let _ = tx.try_send(event);
                        notify();
                    },
                );
                let logged = rerun.map(|r| r.finish());
                let summary = result
                    .map(|r: LiveReport| {
                        format!(
                            "live session ended: {} frames, {} posed ({} more posed late while behind), {} gaps, {} packets lost",
                            r.frames, r.posed, r.posed_late, r.gaps, r.lost_packets
                        )
                    })
                    .map(|line| match logged {
                        Some(Ok(n)) => format!("{line}; {n} frames logged to Rerun"),
                        Some(Err(e)) => format!("{line}; logging to Rerun failed: {e:#}"),
                        None => line,
                    })
                    .map_err(Into::into);
                let _ = tx.send(LiveEvent::Ended(summary));
            })
            .map_err(super::AppError::Thread)?;
        Ok(LiveClient {
            rx,
            control,
            stop,
            listen,
            record,
        })
    }

    pub fn stop(&self) {
        self.stop.store(true, Ordering::Relaxed);
    }

    /// Tells the session; it takes the message before its next frame.
    pub fn send(&self, c: LiveControl) {
        // a session that ended has nothing to change; its end arrives as an event
        let _ = self.control.send(c);
    }
}

/// The "Live capture" dialog's fields, as typed.
pub struct LiveDialog {
    pub listen: String,
    pub record: String,
    pub slimevr: bool,
    pub vmc: String,
    pub rerun: bool,
}

impl Default for LiveDialog {
    fn default() -> Self {
        LiveDialog {
            listen: "127.0.0.1:9870".into(),
            record: String::new(),
            slimevr: false,
            vmc: String::new(),
            rerun: false,
        }
    }
}

impl LiveDialog {
    /// The session the fields ask for, or which field is wrong.
    pub fn setup(&self) -> Result<LiveSetup, super::AppError> {
        let addr = |what: &'static str, s: &str| {
            s.trim()
                .parse::<SocketAddr>()
                .map_err(|error| super::AppError::Address {
                    what,
                    text: s.to_owned(),
                    error,
                })
        };
        let vmc = self.vmc.trim();
        Ok(LiveSetup {
            listen: addr("listen address", &self.listen)?,
            record: (!self.record.trim().is_empty()).then(|| PathBuf::from(self.record.trim())),
            slimevr: self.slimevr,
            rerun: self.rerun,
            vmc: (!vmc.is_empty())
                .then(|| addr("VMC address", vmc))
                .transpose()?,
        })
    }
}

/// What the view shows of a live session.
#[derive(Default)]
pub struct LiveView {
    pub frame: Option<SensorFrame>,
    pub pose: Option<Pose>,
    pub frames: u64,
    pub gaps: u64,
    /// Capture → pose ready, ms.
    pub latency_ms: VecDeque<f64>,
    pub inference_ms: VecDeque<f64>,
    /// Pose ready → drawn, ms.
    pub drawn_ms: VecDeque<f64>,
    /// When the newest pose was ready (Unix ns), until it is drawn.
    undrawn: Option<u64>,
    pub devices: Vec<(u16, StreamStats)>,
    /// Frames per second of incoming frames, over the last second.
    pub arrivals: VecDeque<std::time::Instant>,
    /// The newest frame's index.
    pub index: u64,
    /// The settings the live poses use and the frame they took effect on (`None` until changed).
    pub settings: Option<(u64, SampleSettings)>,
    /// The calibration under way, or how the last one ended.
    pub calibration: Option<CalibrationProgress>,
    /// The calibration in use.
    pub calibrated: Option<Calibration>,
    /// The recording stopped on a write error and has not resumed yet.
    pub recording_stopped: bool,
    /// Per device, its packet count a second or more ago, for the packet rate.
    rate_base: std::collections::BTreeMap<u16, (std::time::Instant, u64)>,
    /// Per device, packets per second over the last second or so.
    pub rates: std::collections::BTreeMap<u16, f64>,
    /// The SlimeVR trackers, in a SlimeVR session.
    pub trackers: Vec<crate::live::slimevr::server::TrackerStatus>,
    /// Each sensor's heading drift taken off so far, degrees.
    /// The session's newest estimates of its sensors.
    pub estimates: Option<crate::record::recording::SensorEstimates>,
}

/// A device that sent nothing for this long is shown as stopped.
const STOPPED_AFTER_MS: f64 = 500.0;

impl LiveView {
    pub fn take(&mut self, f: LiveFrame) {
        let skel = crate::body::Skeleton::smpl_male();
        self.frames += 1;
        self.arrivals.push_back(std::time::Instant::now());
        while self
            .arrivals
            .front()
            .is_some_and(|t| t.elapsed().as_secs_f32() > 1.0)
        {
            self.arrivals.pop_front();
        }
        if f.gap.is_some() {
            self.gaps += 1;
        }
        if let Some(p) = &f.pose {
            self.pose = Some(crate::body::forward_kinematics(
                skel,
                &p.pose.local_rot,
                p.pose.root,
            ));
            self.inference_ms.push_back(p.pose.inference_ms as f64);
            self.undrawn = f.ready_ns;
        }
        if let Some(l) = f.latency_ms {
            self.latency_ms.push_back(l);
        }
        for q in [
            &mut self.latency_ms,
            &mut self.inference_ms,
            &mut self.drawn_ms,
        ] {
            while q.len() > 600 {
                q.pop_front();
            }
        }
        let now = std::time::Instant::now();
        for (id, s) in &f.devices {
            let (t, n) = *self.rate_base.entry(*id).or_insert((now, s.packets));
            let dt = now.duration_since(t).as_secs_f64();
            if dt >= 1.0 {
                self.rates.insert(*id, (s.packets - n) as f64 / dt);
                self.rate_base.insert(*id, (now, s.packets));
            }
        }
        self.frame = Some(f.frame);
        self.devices = f.devices;
        if !f.trackers.is_empty() {
            self.trackers = f.trackers;
        }
        if f.estimates.is_some() {
            self.estimates = f.estimates;
        }
        self.index = f.index;
        if let Some(s) = f.settings {
            self.settings = Some(s);
        }
        if let Some(c) = f.calibration {
            self.calibration = Some(c);
        }
        if let Some(c) = f.calibrated {
            self.calibrated = Some(c);
        }
    }

    /// The viewport is drawing the newest pose: how long it waited since it was ready.
    pub fn drawing(&mut self) {
        if let Some(ready) = self.undrawn.take() {
            let now = crate::live::clock::unix_ns();
            self.drawn_ms
                .push_back(now.saturating_sub(ready) as f64 / 1e6);
        }
    }

    /// The calibration's state in words.
    fn calibration_text(&self) -> String {
        let names = crate::body::SENSOR_NAMES;
        match &self.calibration {
            None => "not calibrated".into(),
            Some(CalibrationProgress::Countdown { pose, seconds_left }) => {
                format!("{pose:?}: get into the pose, hold still in {seconds_left:.0} s")
            }
            Some(CalibrationProgress::Holding { pose, frames }) => format!(
                "{pose:?}: hold still… {frames} of {}",
                crate::live::calibration::CALIBRATION_FRAMES
            ),
            Some(CalibrationProgress::Failed(e)) => format!("calibration failed: {e}"),
            Some(CalibrationProgress::Done(c)) => format!(
                "calibrated ({:?}); acceleration spread while still: {}",
                c.pose,
                names
                    .iter()
                    .zip(c.spread)
                    .map(|(n, s)| format!("{n} {s:.2}"))
                    .collect::<Vec<_>>()
                    .join(", ")
                    + " m/s²"
            ),
        }
    }

    /// The live panel; returns what the user asked the session to do.
    pub fn ui(&self, ui: &mut egui::Ui, client: &LiveClient) -> Option<LiveControl> {
        let mut asked = None;
        ui.heading("Live");
        ui.label(format!(
            "listening on {}{}",
            client.listen,
            client
                .record
                .as_ref()
                .map_or(String::new(), |p| format!(", recording to {}", p.display()))
        ));
        let p = |v: &VecDeque<f64>, q: f64| {
            LiveReport::percentile(&v.iter().copied().collect::<Vec<f64>>(), q)
        };
        if self.recording_stopped
            && ui
                .button("resume recording")
                .on_hover_text(
                    "go on in a new file beside the stopped one (tried every 2 s anyway)",
                )
                .clicked()
        {
            asked = Some(LiveControl::ResumeRecording);
        }
        ui.label(format!(
            "{} frames ({:.0}/s), {} gaps",
            self.frames,
            self.arrivals.len(),
            self.gaps
        ));
        ui.label(format!(
            "latency capture to pose ready: median {:.1} ms, p99 {:.1} ms; pose ready to drawn: median {:.1} ms, p99 {:.1} ms",
            p(&self.latency_ms, 0.5),
            p(&self.latency_ms, 0.99),
            p(&self.drawn_ms, 0.5),
            p(&self.drawn_ms, 0.99)
        ));
        ui.label(format!(
            "inference per frame: median {:.1} ms",
            p(&self.inference_ms, 0.5)
        ));
        if let Some((frame, s)) = &self.settings {
            ui.label(format!("posing since frame {frame} with {}", s.summary()));
        }
        ui.horizontal(|ui| {
            for (pose, label) in [
                (CalibrationPose::TPose, "calibrate T-pose"),
                (CalibrationPose::NPose, "calibrate N-pose"),
            ] {
                if ui.button(label).clicked() {
                    asked = Some(LiveControl::Calibrate(pose));
                }
            }
            if ui
                .button("reset heading")
                .on_hover_text("face forward and click: the body turns to face +z")
                .clicked()
            {
                asked = Some(LiveControl::ResetHeading);
            }
        });
        ui.label(self.calibration_text());
        egui::Grid::new("devices").striped(true).show(ui, |ui| {
            for h in [
                "device",
                "packets",
                "rate",
                "lost",
                "clock offset",
                "age",
                "battery",
            ] {
                ui.label(h);
            }
            ui.end_row();
            let now = crate::live::clock::unix_ns();
            for (id, s) in &self.devices {
                ui.label(id.to_string());
                ui.label(s.packets.to_string());
                ui.label(
                    self.rates
                        .get(id)
                        .map_or("–".into(), |r| format!("{r:.0}/s")),
                );
                ui.label(s.lost.to_string());
                ui.label(format!("{:+.1} ms", s.clock_offset_ns as f64 / 1e6));
                let age = now.saturating_sub(s.last_receive_ns) as f64 / 1e6;
                if age > STOPPED_AFTER_MS {
                    ui.colored_label(
                        egui::Color32::from_rgb(255, 110, 100),
                        format!("stopped {:.1} s ago", age / 1e3),
                    );
                } else {
                    ui.label(format!("{age:.0} ms"));
                }
                ui.label(s.battery_percent.map_or("–".into(), |b| format!("{b} %")));
                ui.end_row();
            }
        });
        if let Some(a) = self.trackers_ui(ui) {
            asked = Some(a);
        }
        self.sensors_ui(ui);
        asked
    }

    /// The newest frame's sensors and pairs, and the heading drift taken off so far.
    fn sensors_ui(&self, ui: &mut egui::Ui) {
        use crate::live::session::estimates::{heading_drift_line, pair_noise_line};
        if let Some(e) = &self.estimates {
            if let Some(deg) = &e.heading_drift_deg {
                ui.label(heading_drift_line(deg))
                    .on_hover_text("each knee and wrist sensor's heading drift, read off its hinge against the posed limb and taken off its orientation");
            }
            ui.label(pair_noise_line(&e.pair_noise_cm))
                .on_hover_text("each pair's ranging noise, read off how far its fresh ranges fall short of the pose and of their neighbours: the guidance trusts a noisy pair less");
        }
        if let Some(f) = &self.frame {
            ui.label(format!(
                "sensors: {}; UWB pairs valid: {} of {}",
                crate::body::SENSOR_NAMES
                    .iter()
                    .zip(f.imu_valid)
                    .map(|(n, v)| if v {
                        n.to_string()
                    } else {
                        format!("{n} (missing)")
                    })
                    .collect::<Vec<_>>()
                    .join(", "),
                f.valid_pairs(),
                crate::body::sensors::NUM_PAIRS
            ));
        }
    }

    /// The SlimeVR trackers, each with a site to choose: the assignment asked for, if any.
    fn trackers_ui(&self, ui: &mut egui::Ui) -> Option<LiveControl> {
        use crate::live::slimevr::server::TrackerAssignment;
        let names = crate::body::SENSOR_NAMES;
        let mut asked = None;
        if self.trackers.is_empty() {
            return None;
        }
        egui::Grid::new("trackers").striped(true).show(ui, |ui| {
            for h in ["tracker", "site", "battery", "signal", ""] {
                ui.label(h);
            }
            ui.end_row();
            for t in &self.trackers {
                ui.label(format!("{}/{}", t.id, t.sensor));
                let shown = t.site.map_or("none", |s| names[s]);
                egui::ComboBox::from_id_salt(("site", &t.id, t.sensor))
                    .selected_text(shown)
                    .show_ui(ui, |ui| {
                        for (site, name) in names.iter().enumerate() {
                            if ui.selectable_label(t.site == Some(site), *name).clicked() {
                                asked = Some(LiveControl::AssignTracker(TrackerAssignment {
                                    key: t.key,
                                    sensor: t.sensor,
                                    site,
                                }));
                            }
                        }
                    });
                ui.label(t.battery_percent.map_or("–".into(), |b| format!("{b} %")));
                ui.label(t.rssi_dbm.map_or("–".into(), |r| format!("{r} dBm")));
                if t.connected {
                    ui.label(format!("{} rotations", t.rotations));
                } else {
                    ui.colored_label(egui::Color32::from_rgb(255, 110, 100), "lost");
                }
                ui.end_row();
            }
        });
        asked
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_dialog_asks_for_a_slimevr_session_streaming_to_vmc_or_names_the_bad_field() {
        let d = LiveDialog {
            listen: "0.0.0.0:6969".into(),
            record: " s.mcap ".into(),
            slimevr: true,
            vmc: "127.0.0.1:39539".into(),
            rerun: false,
        };
        let s = d.setup().unwrap();
        assert!(s.slimevr);
        assert_eq!(s.record, Some(PathBuf::from("s.mcap")));
        assert_eq!(s.vmc, Some("127.0.0.1:39539".parse().unwrap()));
        assert_eq!(LiveDialog::default().setup().unwrap().vmc, None);
        let bad = LiveDialog {
            vmc: "vseeface".into(),
            ..LiveDialog::default()
        };
        assert!(
            bad.setup()
                .unwrap_err()
                .to_string()
                .starts_with("VMC address 'vseeface'")
        );
    }
}
