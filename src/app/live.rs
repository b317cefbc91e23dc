//! The app's live source: a live session (receiver, fuser, online poser, optional recording) on
//! its own thread, reporting every finished frame; the view keeps the newest pose and the status.

use crate::body::fk::Pose;
use crate::live::fuser::StreamStats;
use crate::live::session::{LiveFrame, LiveOptions, LiveReport};
use crate::poser::driver::{OnlineSettings, Poser};
use crate::poser::model::LoadedModel;
use crate::signals::SensorFrame;
use crossbeam_channel::{Receiver, bounded};
use std::collections::VecDeque;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

pub enum LiveEvent {
    Frame(Box<LiveFrame>),
    Ended(Result<String, String>),
}

/// A running live session.
pub struct LiveClient {
    pub rx: Receiver<LiveEvent>,
    stop: Arc<AtomicBool>,
    pub listen: SocketAddr,
    pub record: Option<PathBuf>,
}

impl LiveClient {
    pub fn start(
        model_dir: PathBuf,
        listen: SocketAddr,
        record: Option<PathBuf>,
        notify: impl Fn() + Send + 'static,
    ) -> anyhow::Result<Self> {
        let model = LoadedModel::load(&model_dir)?;
        // frames the UI has not taken yet are dropped rather than piling up
        let (tx, rx) = bounded(256);
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let rec = record.clone();
        std::thread::Builder::new()
            .name("live".into())
            .spawn(move || {
                let online = OnlineSettings::for_model(&model.info.sampling);
                let poser = Poser::new(model);
                let opts = LiveOptions {
                    listen,
                    record: rec,
                    duration_s: None,
                    idle_timeout_s: f64::INFINITY,
                    online,
                    calibrate: None,
                    fuser: Default::default(),
                    status_every_s: f64::INFINITY,
                };
                let result = crate::live::session::run_with(
                    &poser,
                    &opts,
                    Default::default(),
                    &s,
                    &mut |f| {
                        let _ = tx.try_send(LiveEvent::Frame(Box::new(f)));
                        notify();
                    },
                );
                let summary = result
                    .map(|r: LiveReport| {
                        format!(
                            "live session ended: {} frames, {} posed ({} more posed late while behind), {} gaps, {} packets lost",
                            r.frames, r.posed, r.posed_late, r.gaps, r.lost_packets
                        )
                    })
                    .map_err(|e| format!("{e:#}"));
                let _ = tx.send(LiveEvent::Ended(summary));
            })?;
        Ok(LiveClient {
            rx,
            stop,
            listen,
            record,
        })
    }

    pub fn stop(&self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// What the view shows of a live session.
#[derive(Default)]
pub struct LiveView {
    pub frame: Option<SensorFrame>,
    pub pose: Option<Pose>,
    pub frames: u64,
    pub gaps: u64,
    pub latency_ms: VecDeque<f64>,
    pub inference_ms: VecDeque<f64>,
    pub devices: Vec<(u16, StreamStats)>,
    /// Frames per second of incoming frames, over the last second.
    pub arrivals: VecDeque<std::time::Instant>,
}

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
            self.pose = Some(crate::body::forward_kinematics(skel, &p.local_rot, p.root));
            self.inference_ms.push_back(p.seconds * 1000.0);
        }
        if let Some(l) = f.latency_ms {
            self.latency_ms.push_back(l);
        }
        for q in [&mut self.latency_ms, &mut self.inference_ms] {
            while q.len() > 600 {
                q.pop_front();
            }
        }
        self.frame = Some(f.frame);
        self.devices = f.devices;
    }

    pub fn ui(&self, ui: &mut egui::Ui, client: &LiveClient) {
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
        ui.label(format!(
            "{} frames ({:.0}/s), {} gaps",
            self.frames,
            self.arrivals.len(),
            self.gaps
        ));
        ui.label(format!(
            "latency capture to pose: median {:.1} ms, p99 {:.1} ms",
            p(&self.latency_ms, 0.5),
            p(&self.latency_ms, 0.99)
        ));
        ui.label(format!(
            "inference per frame: median {:.1} ms",
            p(&self.inference_ms, 0.5)
        ));
        egui::Grid::new("devices").striped(true).show(ui, |ui| {
            ui.label("device");
            ui.label("packets");
            ui.label("lost");
            ui.label("age");
            ui.label("battery");
            ui.end_row();
            let now = crate::live::replay::unix_ns();
            for (id, s) in &self.devices {
                ui.label(id.to_string());
                ui.label(s.packets.to_string());
                ui.label(s.lost.to_string());
                ui.label(format!(
                    "{:.0} ms",
                    now.saturating_sub(s.last_receive_ns) as f64 / 1e6
                ));
                ui.label(s.battery_percent.map_or("–".into(), |b| format!("{b} %")));
                ui.end_row();
            }
        });
        if let Some(f) = &self.frame {
            ui.label(format!(
                "sensors: {}; UWB pairs valid: {} of 15",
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
                f.valid_pairs()
            ));
        }
    }
}
