//! The desktop app: play a recording, compare prediction and ground truth, inspect the spatial
//! layout and the UWB violations, change the sampling settings and watch the poser re-run, and
//! save what you see. The poser runs on a worker thread; everything the app computes is also
//! reachable from the CLI (`infer`, `metrics`, `export`).

mod automation;
mod body_mesh;
pub mod camera;
mod error;
mod file_work;
pub mod jobs;
pub mod live;
mod menu;
pub mod panels;
pub mod render;
pub mod scene;
pub mod state;
pub mod video;
mod viewport;
mod vmc_out;
pub mod worker;

use crate::body::sensors::SensorSites;
use crate::body::skeleton::Skeleton;
use crate::poser::model::LoadedModel;
use crate::record::Recording;
use camera::OrbitCamera;
use jobs::FileJobs;
use panels::files::{FileDialog, Purpose};
use render::{BackdropCallback, SceneRenderer};
use state::{AppState, Run};
use std::path::PathBuf;
use worker::{RunRequest, Worker, WorkerEvent};

pub use error::AppError;

/// How the app was started.
#[derive(Clone, Debug, Default)]
pub struct AppOptions {
    pub recording: Option<PathBuf>,
    pub model: PathBuf,
    /// Sampling settings to start with instead of the model's.
    pub settings: Option<crate::settings::SampleSettings>,
    /// Save a PNG of the window after the first full run and quit (documented screenshot command).
    pub screenshot: Option<PathBuf>,
    /// Start on this frame.
    pub frame: Option<usize>,
    /// Show the spatial layout panel expanded.
    pub layout_panel: bool,
    /// Measure the redraw rate for this many seconds while the poser re-runs, print it, quit.
    pub measure_fps: Option<f32>,
    /// Start a live session on this address right away.
    pub live: Option<std::net::SocketAddr>,
    /// Record that session to this file.
    pub live_record: Option<PathBuf>,
    /// That session is the SlimeVR trackers' server.
    pub live_slimevr: bool,
    /// It streams its poses to a VMC receiver there.
    pub live_vmc: Option<std::net::SocketAddr>,
    /// Stream the poses shown to this VMC receiver from the start ("Stream to VMC…").
    pub vmc: Option<std::net::SocketAddr>,
    /// An SMPL model file (`.npz`) for drawing the skinned body.
    pub smpl_model: Option<PathBuf>,
    /// The UWB pair whose distances the timeline plots from the start.
    pub pair: Option<usize>,
    /// Show runs A and B together, and the per-joint heatmap, from the start.
    pub both_runs: bool,
    pub joint_heatmap: bool,
    /// A folder whose recordings the folder table shows from the start.
    pub folder: Option<PathBuf>,
}

pub struct UltraposeApp {
    pub state: AppState,
    pub worker: Option<Worker>,
    /// Opening, saving and exporting files, off the UI thread.
    pub jobs: FileJobs,
    pub camera: OrbitCamera,
    /// Camera views kept with Ctrl+1…4, recalled with 1…4.
    bookmarks: [Option<OrbitCamera>; 4],
    files: FileDialog,
    timeline: panels::timeline::TimelinePanel,
    view: panels::view::ViewPanel,
    model: panels::model::ModelPanel,
    layout: panels::layout::LayoutPanel,
    pub folder: panels::folder::FolderTable,
    show_layout: bool,
    sites: SensorSites,
    options: AppOptions,
    screenshot_pending: Option<(PathBuf, Option<egui::Rect>)>,
    /// Where the viewport was last drawn (screenshots crop to it).
    pub viewport_rect: Option<egui::Rect>,
    frames_after_result: usize,
    /// FPS measurement: (start, frames drawn, runs finished).
    fps: Option<(std::time::Instant, usize, usize)>,
    pending_png: Option<std::sync::mpsc::Receiver<Result<String, AppError>>>,
    live: Option<(live::LiveClient, live::LiveView)>,
    /// The model panel's settings from before the live session, back when it ends (while live,
    /// the panel shows and changes the online poser's).
    settings_before_live: Option<crate::settings::SampleSettings>,
    /// The "start live" dialog: listen address and recording path being edited.
    live_dialog: Option<live::LiveDialog>,
    /// The poses shown, streamed to avatar software.
    pub vmc: vmc_out::VmcOut,
    /// Triangles the viewport drew in the last frame.
    pub drawn_triangles: usize,
    /// Set until the recording given at start has opened; then the start frame is sought and,
    /// with settings of their own, a run started.
    startup_open: bool,
}

impl UltraposeApp {
    pub fn new(cc: &eframe::CreationContext<'_>, options: AppOptions) -> Self {
        if let Some(rs) = cc.wgpu_render_state.as_ref() {
            SceneRenderer::install(rs);
        }
        let ctx = cc.egui_ctx.clone();
        let jobs = FileJobs::new(move || ctx.request_repaint());
        let ctx = cc.egui_ctx.clone();
        let imu_only = crate::poser::model::model_without_uwb(&options.model);
        let without_uwb = (imu_only != options.model).then_some(imu_only);
        let (worker, error) = match LoadedModel::load(&options.model) {
            Ok(m) => (
                Some(Worker::spawn(m, without_uwb, move || ctx.request_repaint())),
                None,
            ),
            Err(e) => (None, Some(format!("{e:#} (playback only)"))),
        };
        let settings = options
            .settings
            .clone()
            .or_else(|| worker.as_ref().map(|w| w.default_settings.clone()))
            .unwrap_or_default();
        let mut app = UltraposeApp {
            state: AppState::new(settings),
            worker,
            jobs,
            camera: OrbitCamera::default(),
            files: FileDialog::default(),
            timeline: Default::default(),
            view: Default::default(),
            model: Default::default(),
            layout: Default::default(),
            folder: Default::default(),
            show_layout: options.layout_panel,
            sites: SensorSites::from_offsets(Skeleton::smpl_male()),
            screenshot_pending: None,
            viewport_rect: None,
            bookmarks: [None; 4],
            frames_after_result: 0,
            fps: None,
            pending_png: None,
            live: None,
            settings_before_live: None,
            live_dialog: None,
            vmc: Default::default(),
            drawn_triangles: 0,
            startup_open: false,
            options,
        };
        app.state.error = error;
        if let Some(to) = app.options.vmc
            && let Err(e) = app.vmc.start(to)
        {
            app.state.error = Some(format!("VMC: {e}"));
        }
        if let Some(p) = app.options.smpl_model.clone() {
            app.open_smpl_model(&p);
        }
        if let Some(p) = app.options.recording.clone() {
            app.startup_open = true;
            app.open(&p);
        }
        if let Some(d) = app.options.folder.clone() {
            app.open_folder(&d);
        }
        if let Some(listen) = app.options.live {
            let setup = live::LiveSetup {
                listen,
                record: app.options.live_record.clone(),
                slimevr: app.options.live_slimevr,
                vmc: app.options.live_vmc,
                rerun: false,
            };
            if let Err(e) = app.start_live(&cc.egui_ctx, setup) {
                app.state.error = Some(format!("{e:#}"));
            }
        }
        app
    }

    /// The live session's view, while one runs.
    pub fn live_view(&self) -> Option<&live::LiveView> {
        self.live.as_ref().map(|(_, v)| v)
    }

    /// Starts a live session posing with the model panel's settings under the online policy;
    /// the panel then shows and changes what the live poser uses.
    fn start_live(&mut self, ctx: &egui::Context, setup: live::LiveSetup) -> Result<(), AppError> {
        let online =
            crate::poser::drive::online::OnlineSettings::for_model(&self.state.model.settings);
        let c = ctx.clone();
        let addr = setup.listen;
        let client = live::LiveClient::start(
            self.options.model.clone(),
            setup,
            online.clone(),
            move || c.request_repaint(),
        )?;
        self.settings_before_live = Some(std::mem::replace(
            &mut self.state.model.settings,
            online.sample,
        ));
        self.live = Some((client, live::LiveView::default()));
        self.state.status = format!("live: listening on {addr}");
        Ok(())
    }

    /// Shows a recording that finished opening (or why it did not open).
    fn opened(
        &mut self,
        result: Result<(Box<state::Opened>, Option<String>), AppError>,
        startup: bool,
    ) {
        match result {
            Ok((opened, damage)) => {
                self.state.open(*opened);
                // a damaged file opens with what was intact, and says what was lost
                self.state.error = damage;
                if startup {
                    let o = &self.options;
                    self.state.pair = o.pair;
                    self.state.joint_heatmap = o.joint_heatmap;
                    if o.both_runs {
                        self.state.view.runs = state::RunsShown::Both;
                    }
                }
                if let Some(f) = self.options.frame.filter(|_| startup) {
                    let n = self.state.frames();
                    self.state.timeline.seek(f, n);
                }
                // settings given on the command line are for a run of their own
                if self.state.current.is_none() || (startup && self.options.settings.is_some()) {
                    self.rerun(false);
                }
            }
            Err(e) => self.state.error = Some(e.to_string()),
        }
    }

    pub fn rerun(&mut self, focus: bool) {
        let (Some(w), Some(l)) = (self.worker.as_mut(), self.state.loaded.as_ref()) else {
            return;
        };
        // the last complete run becomes the one the new run's numbers are compared with
        if let Some(c) = self
            .state
            .current
            .as_ref()
            .filter(|c| c.posed.iter().all(|p| *p))
        {
            self.state.previous = Some(c.clone());
        }
        let id = w.submit(RunRequest {
            frames: l.frames.clone(),
            ground_truth: l.ground_truth.clone(),
            settings: self.state.model.settings.clone(),
            focus_frame: focus.then_some(self.state.timeline.frame),
        });
        self.state.model.running = Some(id);
        self.state.model.progress = 0.0;
    }

    fn poll_worker(&mut self) {
        let Some(w) = self.worker.as_mut() else {
            return;
        };
        for ev in w.poll() {
            match ev {
                WorkerEvent::Progress { id, done, total }
                    if Some(id) == self.state.model.running =>
                {
                    self.state.model.progress = done as f32 / total.max(1) as f32;
                }
                WorkerEvent::Result(r) if Some(r.id) == self.state.model.running => {
                    let frames = self.state.frames();
                    let partial = r.partial.is_some();
                    let by_another = (r.model != w.model_name).then(|| r.model.clone());
                    let run = Run::from_result(*r, frames, self.state.current.as_ref());
                    self.state.current = Some(run);
                    if !partial {
                        self.state.model.running = None;
                        self.state.status = match by_another {
                            Some(m) => {
                                format!("poser finished: no UWB in the recording, posed by {m}")
                            }
                            None => "poser finished".into(),
                        };
                        self.frames_after_result = 0;
                    }
                }
                WorkerEvent::Failed { id, error } if Some(id) == self.state.model.running => {
                    self.state.model.running = None;
                    self.state.error = Some(format!("poser failed: {error}"));
                }
                _ => {}
            }
        }
    }

    /// The open recording with the current run's prediction, settings and metrics.
    fn annotated_recording(&self) -> Option<Recording> {
        let l = self.state.loaded.as_ref()?;
        let mut rec = l.to_recording();
        if let Some(run) = self
            .state
            .current
            .as_ref()
            .filter(|r| r.posed.iter().all(|p| *p))
        {
            rec.prediction = Some(crate::record::Prediction {
                motion: run.motion.clone(),
                contacts: vec![[0.0; 4]; run.motion.len()],
                model: run.model.clone(),
                settings: run.settings.clone(),
                driver: crate::settings::DriverKind::Offline,
                inference_ms: vec![
                    (run.seconds * 1000.0 / run.motion.len().max(1) as f64) as f32;
                    run.motion.len()
                ],
            });
            rec.scores = run.per_frame.clone();
            rec.set_meta(
                "model",
                "settings",
                serde_json::to_string(&run.settings).unwrap_or_default(),
            );
            if let Some(s) = &run.summary {
                rec.set_meta(
                    "model",
                    "metrics",
                    serde_json::to_string(s).unwrap_or_default(),
                );
            }
        }
        Some(rec)
    }
}

impl UltraposeApp {
    fn poll_live(&mut self) {
        let Some((client, view)) = self.live.as_mut() else {
            return;
        };
        let mut ended = None;
        for ev in client.rx.try_iter() {
            match ev {
                live::LiveEvent::Frame(f) => view.take(*f),
                live::LiveEvent::RecordingStopped(why) => {
                    view.recording_stopped = true;
                    self.state.error = Some(why);
                }
                live::LiveEvent::RecordingResumed(msg) => {
                    view.recording_stopped = false;
                    self.state.status = msg;
                }
                live::LiveEvent::WithoutUwb(line) => self.state.status = line,
                live::LiveEvent::Ended(r) => ended = Some(r),
            }
        }
        if let Some(r) = ended {
            let record = client.record.clone();
            self.live = None;
            if let Some(s) = self.settings_before_live.take() {
                self.state.model.settings = s;
            }
            match r {
                Ok(summary) => {
                    self.state.status = summary;
                    if let Some(p) = record {
                        self.open(&p);
                    }
                }
                Err(e) => self.state.error = Some(e.to_string()),
            }
        }
    }

    fn live_dialog(&mut self, ctx: &egui::Context) {
        let Some(d) = self.live_dialog.as_mut() else {
            return;
        };
        let mut open = true;
        let mut start = false;
        egui::Window::new("Live capture").open(&mut open).collapsible(false).show(ctx, |ui| {
            ui.horizontal(|ui| {
                ui.label("listen on (UDP)");
                ui.text_edit_singleline(&mut d.listen);
            });
            let slimevr = ui.checkbox(&mut d.slimevr, "SlimeVR trackers (as their server, port 6969)");
            if slimevr.changed() {
                d.listen = if d.slimevr { "127.0.0.1:6969" } else { "127.0.0.1:9870" }.into();
            }
            ui.horizontal(|ui| {
                ui.label("record to (optional .mcap)");
                ui.text_edit_singleline(&mut d.record);
            });
            ui.horizontal(|ui| {
                ui.label("stream to VMC (optional host:port, e.g. 127.0.0.1:39539)");
                ui.text_edit_singleline(&mut d.vmc);
            });
            ui.checkbox(&mut d.rerun, "log each pose to a new Rerun viewer (`rerun` on PATH)");
            ui.label(if d.slimevr {
                "Stop the SlimeVR server and point the trackers here (0.0.0.0:6969 takes them from the network); assign each to its site in the live panel (docs/trackers.md)."
            } else {
                "Send datagrams in the ultrapose live protocol (docs/live-protocol.md), e.g. `ultrapose replay recordings/demo.mcap --to <address>`."
            });
            start = ui.button("start").clicked();
        });
        if start {
            match d.setup() {
                Err(e) => self.state.error = Some(e.to_string()),
                Ok(setup) => match self.start_live(ctx, setup) {
                    Ok(()) => self.live_dialog = None,
                    Err(e) => self.state.error = Some(format!("{e:#}")),
                },
            }
        } else if !open {
            self.live_dialog = None;
        }
    }
}

impl eframe::App for UltraposeApp {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        let ctx = ui.ctx().clone();
        self.poll_jobs();
        self.poll_worker();
        self.poll_live();
        let dropped: Vec<PathBuf> = ctx.input(|i| {
            i.raw
                .dropped_files
                .iter()
                .map(|f| f.path().to_path_buf())
                .collect()
        });
        if let Some(p) = dropped.first() {
            self.open(p);
        }
        self.timeline.keys(&ctx, &mut self.state);
        let dt = ctx.input(|i| i.stable_dt) as f64;
        let fps = self.state.loaded.as_ref().map_or(60.0, |l| l.fps());
        let n = self.state.frames();
        self.state.timeline.advance(dt.min(0.1), fps, n);
        if self.state.timeline.playing || self.state.model.running.is_some() || !self.jobs.idle() {
            ctx.request_repaint();
        }

        // Panels are drawn without fills over one backdrop (see `BackdropCallback`).
        let style = ctx.global_style();
        ctx.layer_painter(egui::LayerId::background()).add(
            eframe::egui_wgpu::Callback::new_paint_callback(
                ctx.content_rect(),
                BackdropCallback {
                    color: style.visuals.panel_fill,
                },
            ),
        );
        let panel_frame = egui::Frame::side_top_panel(&style).fill(egui::Color32::TRANSPARENT);
        let mut view_actions = panels::view::ViewActions::default();
        self.menu_bar(ui, panel_frame);
        egui::Panel::bottom("timeline")
            .frame(panel_frame)
            .show(ui, |ui| self.timeline.ui(ui, &mut self.state));
        egui::Panel::left("view")
            .frame(panel_frame)
            .default_size(230.0)
            .show(ui, |ui| {
                egui::ScrollArea::vertical()
                    .show(ui, |ui| view_actions = self.view.ui(ui, &mut self.state));
            });
        let model_name = self.worker.as_ref().map(|w| w.model_name.clone());
        let mut actions = Default::default();
        let mut live_asked = None;
        egui::Panel::right("model")
            .frame(panel_frame)
            .default_size(380.0)
            .show(ui, |ui| {
                egui::ScrollArea::vertical().show(ui, |ui| {
                    if let Some((client, view)) = &self.live {
                        live_asked = view.ui(ui, client);
                        ui.separator();
                    }
                    actions = self.model.ui(ui, &mut self.state, model_name.as_deref());
                    if self.show_layout {
                        ui.separator();
                        self.layout.ui(ui, &self.state);
                    }
                    if self.state.view.show_trajectory {
                        ui.separator();
                        panels::trajectory::ui(ui, &self.state);
                    }
                });
            });
        let actions: panels::model::ModelActions = actions;
        if let Some((client, _)) = &self.live {
            // while live the panel drives the live poser: its settings go there, not to a re-run
            if actions.changed {
                client.send(crate::live::session::LiveControl::Settings(
                    self.state.model.settings.clone(),
                ));
            }
            if let Some(c) = live_asked {
                client.send(c);
            }
        } else if actions.rerun {
            self.rerun(true);
        }
        if actions.cancel
            && let Some(w) = self.worker.as_mut()
        {
            w.cancel();
            self.state.model.running = None;
        }
        egui::CentralPanel::default()
            .frame(egui::Frame::central_panel(&style).fill(egui::Color32::TRANSPARENT))
            .show(ui, |ui| self.viewport(ui, view_actions.reset_camera));
        if view_actions.open_smpl_model {
            self.files.show(Purpose::OpenSmplModel, "");
        }

        self.file_dialog(&ctx);
        self.folder_window(&ctx);
        // a screenshot is taken one frame after the dialog closed, so the dialog is not in it
        if let Some((path, crop)) = self.screenshot_pending.take() {
            self.request_screenshot(&ctx, path, crop);
        }
        self.live_dialog(&ctx);
        self.vmc_out(&ctx);
        if self.live.is_some() {
            ctx.request_repaint();
        }
        self.error_window(&ctx);
        self.automation(&ctx);
    }
}

/// Opens the app in a window. Without a display it says so and returns an error instead.
pub fn run(options: AppOptions) -> Result<(), AppError> {
    if std::env::var_os("DISPLAY").is_none() && std::env::var_os("WAYLAND_DISPLAY").is_none() {
        return Err(AppError::NoDisplay);
    }
    let native = eframe::NativeOptions {
        renderer: eframe::Renderer::Wgpu,
        viewport: egui::ViewportBuilder::default()
            .with_inner_size([1500.0, 900.0])
            .with_title("ultrapose")
            .with_drag_and_drop(true),
        ..Default::default()
    };
    eframe::run_native(
        "ultrapose",
        native,
        Box::new(move |cc| Ok(Box::new(UltraposeApp::new(cc, options)))),
    )
    .map_err(|e| AppError::Window(e.to_string()))
}
