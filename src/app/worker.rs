//! The poser on a worker thread, behind a small API: submit a run, receive progress and results,
//! cancel. A newer submission cancels the one in flight. The UI never touches tensors. Frames
//! without a single UWB range are posed by the IMU-only model where the worker has one (loaded
//! the first time such frames come): the shipped model leans on the ranges.

use crate::body::motion::Motion;
use crate::body::sensors::SensorSites;
use crate::body::skeleton::Skeleton;
use crate::eval::{FrameMetrics, SequenceMetrics, evaluate_sequence, per_frame};
use crate::poser::drive::offline::{Hooks, PoseError, PosedSequence, Poser};
use crate::poser::model::LoadedModel;
use crate::settings::SampleSettings;
use crate::signals::SensorFrame;
use crossbeam_channel::{Receiver, Sender, unbounded};
use std::ops::Range;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

#[derive(Clone)]
pub struct RunRequest {
    pub frames: Arc<Vec<SensorFrame>>,
    pub ground_truth: Option<Arc<Motion>>,
    pub settings: SampleSettings,
    /// Pose the window around this frame first and report it before the rest.
    pub focus_frame: Option<usize>,
}

pub struct RunResult {
    pub id: u64,
    /// The model that posed it (the IMU-only one for frames without UWB).
    pub model: String,
    pub settings: SampleSettings,
    pub sequence: PosedSequence,
    pub per_frame: Vec<FrameMetrics>,
    pub summary: Option<SequenceMetrics>,
    /// `Some(range)`: only these frames were posed (the preview of a run still going).
    pub partial: Option<Range<usize>>,
}

pub enum WorkerEvent {
    Progress { id: u64, done: usize, total: usize },
    Result(Box<RunResult>),
    Failed { id: u64, error: String },
}

pub struct Worker {
    jobs: Sender<(u64, RunRequest, Arc<AtomicBool>)>,
    events: Receiver<WorkerEvent>,
    next_id: u64,
    in_flight: Option<(u64, Arc<AtomicBool>)>,
    pub model_name: String,
    pub default_settings: SampleSettings,
}

impl Worker {
    /// Starts the thread; `notify` is called whenever an event is ready (e.g. to repaint).
    /// `without_uwb`: the IMU-only model's directory, for frames without UWB.
    pub fn spawn(
        model: LoadedModel,
        without_uwb: Option<std::path::PathBuf>,
        notify: impl Fn() + Send + Sync + 'static,
    ) -> Self {
        let model_name = model.info.name.clone();
        let default_settings = model.info.sampling.clone();
        let (jobs, job_rx) = unbounded::<(u64, RunRequest, Arc<AtomicBool>)>();
        let (tx, events) = unbounded();
        std::thread::Builder::new()
            .name("poser".into())
            .spawn(move || {
                // below the UI and the renderer: on Linux the nice value is per thread, and the
                // compute pool the poser starts from here inherits it
                #[cfg(target_os = "linux")]
                // SAFETY: setpriority on the calling thread only reads its arguments
                unsafe {
                    libc::setpriority(libc::PRIO_PROCESS, 0, 10);
                }
                let poser = Poser::new(model);
                // loaded once, the first time frames without UWB come (`None`: it did not load)
                let imu_only: std::cell::OnceCell<Option<Poser>> = std::cell::OnceCell::new();
                let skel = Skeleton::smpl_male().clone();
                let sites = SensorSites::from_offsets(&skel);
                while let Ok(mut job) = job_rx.recv() {
                    // only the newest request matters
                    while let Ok(newer) = job_rx.try_recv() {
                        job = newer;
                    }
                    let ranged = job.1.frames.iter().any(|f| f.valid_pairs() > 0);
                    let load =
                        |dir: &std::path::PathBuf| LoadedModel::load(dir).ok().map(Poser::new);
                    let imu = match (&without_uwb, ranged) {
                        (Some(dir), false) => imu_only.get_or_init(|| load(dir)).as_ref(),
                        _ => None,
                    };
                    // a model that did not load leaves the frames to the worker's own
                    let chosen = imu.unwrap_or(&poser);
                    run(chosen, &skel, &sites, job, &tx, &notify);
                }
            })
            .expect("spawn poser thread");
        Worker {
            jobs,
            events,
            next_id: 1,
            in_flight: None,
            model_name,
            default_settings,
        }
    }

    pub fn submit(&mut self, req: RunRequest) -> u64 {
        self.cancel();
        let id = self.next_id;
        self.next_id += 1;
        let flag = Arc::new(AtomicBool::new(false));
        self.in_flight = Some((id, flag.clone()));
        let _ = self.jobs.send((id, req, flag));
        id
    }

    pub fn cancel(&mut self) {
        if let Some((_, flag)) = self.in_flight.take() {
            flag.store(true, Ordering::Relaxed);
        }
    }

    pub fn busy(&self) -> Option<u64> {
        self.in_flight.as_ref().map(|(id, _)| *id)
    }

    pub fn poll(&mut self) -> Vec<WorkerEvent> {
        let events: Vec<WorkerEvent> = self.events.try_iter().collect();
        for e in &events {
            let done = match e {
                WorkerEvent::Result(r) => r.partial.is_none().then_some(r.id),
                WorkerEvent::Failed { id, .. } => Some(*id),
                _ => None,
            };
            if done.is_some() && self.in_flight.as_ref().map(|(i, _)| *i) == done {
                self.in_flight = None;
            }
        }
        events
    }
}

/// A closed app does not go on posing: the run in flight stops at its next check.
impl Drop for Worker {
    fn drop(&mut self) {
        self.cancel();
    }
}

fn run(
    poser: &Poser,
    skel: &Skeleton,
    sites: &SensorSites,
    (id, req, cancel): (u64, RunRequest, Arc<AtomicBool>),
    tx: &Sender<WorkerEvent>,
    notify: &(dyn Fn() + Sync),
) {
    let frames = &req.frames[..];
    let n = frames.len();
    let score = |seq: &PosedSequence, range: Range<usize>| {
        let gt = req.ground_truth.as_ref().map(|g| g.slice(range.clone()));
        let per = per_frame(
            &seq.motion,
            gt.as_ref(),
            Some(&frames[range.clone()]),
            skel,
            sites,
        );
        let summary = gt.as_ref().map(|g| {
            evaluate_sequence(
                "current",
                &seq.motion,
                g,
                Some(&frames[range.clone()]),
                skel,
                sites,
            )
        });
        (per, summary)
    };
    if let Some(f) = req.focus_frame.filter(|&f| f < n) {
        let w = poser.model.info.config.window;
        let range = (f / w) * w..((f / w) * w + w).min(n);
        if let Ok(seq) = poser.pose_sequence(
            &frames[range.clone()],
            &req.settings,
            Hooks {
                progress: None,
                cancel: Some(&cancel),
            },
        ) {
            let (per_frame, summary) = score(&seq, range.clone());
            let _ = tx.send(WorkerEvent::Result(Box::new(RunResult {
                id,
                model: poser.model.info.name.clone(),
                settings: req.settings.clone(),
                sequence: seq,
                per_frame,
                summary,
                partial: Some(range),
            })));
            notify();
        }
    }
    let progress = |done: usize, total: usize| {
        let _ = tx.send(WorkerEvent::Progress { id, done, total });
        notify();
    };
    match poser.pose_sequence(
        frames,
        &req.settings,
        Hooks {
            progress: Some(&progress),
            cancel: Some(&cancel),
        },
    ) {
        Ok(seq) => {
            let (per_frame, summary) = score(&seq, 0..n);
            let _ = tx.send(WorkerEvent::Result(Box::new(RunResult {
                id,
                model: poser.model.info.name.clone(),
                settings: req.settings,
                sequence: seq,
                per_frame,
                summary,
                partial: None,
            })));
        }
        Err(PoseError::Cancelled) => {}
        Err(e) => {
            let _ = tx.send(WorkerEvent::Failed {
                id,
                error: e.to_string(),
            });
        }
    }
    notify();
}
