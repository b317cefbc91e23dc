//! The live path: `live` (receive, pose, record) and `replay` (a recording sent as sensor datagrams).

use super::SamplingArgs;
use std::path::PathBuf;

#[derive(clap::Args)]
pub(super) struct LiveArgs {
    /// Address to receive datagrams on (loopback unless given).
    #[arg(long, default_value = "127.0.0.1:9870")]
    pub(super) listen: std::net::SocketAddr,
    /// Write the session as a recording, flushed every second.
    #[arg(long)]
    pub(super) record: Option<PathBuf>,
    /// Stop after this many seconds.
    #[arg(long)]
    pub(super) duration: Option<f64>,
    /// Stop when no packet arrived for this many seconds.
    #[arg(long, default_value_t = 2.0)]
    pub(super) idle_timeout: f64,
    /// Calibrate on the first second of still data in this pose.
    #[arg(long, value_parser = super::named::<ultrapose::live::calibration::CalibrationPose>())]
    pub(super) calibrate: Option<ultrapose::live::calibration::CalibrationPose>,
    /// Weight of each new pose in each of the online smoother's two stages (1 = none; its lag is
    /// 2(1 − w)/w frames).
    #[arg(long, default_value_t = ultrapose::poser::drive::online::ONLINE_SMOOTHING)]
    pub(super) smoothing: f32,
    /// Frames each pose waits for the frames after it (each adds 1/60 s of latency and smooths
    /// the pose over both sides instead).
    #[arg(long, default_value_t = 0)]
    pub(super) lookahead: usize,
    /// Take only datagrams signed with the key in this file (at least 16 bytes; the senders'
    /// `replay --key` or bridge uses the same file).
    #[arg(long)]
    pub(super) key: Option<PathBuf>,
    /// Take only this device from this address (DEVICE@IP or DEVICE@IP:PORT; repeat for each).
    /// Without it, each device is bound to the address its first datagram comes from.
    /// With --slimevr, DEVICE is the site's tracker: 1 + its index in lw, rw, lk, rk, head, root.
    #[arg(long)]
    pub(super) allow: Vec<ultrapose::live::admission::AllowedSource>,
    /// Be the SlimeVR trackers' server on this address instead (stop the SlimeVR server first;
    /// 127.0.0.1:6969 unless given; 0.0.0.0:6969 takes trackers on the network, which find it
    /// by broadcast). Without UWB the shipped IMU-only model poses, unless --model is given.
    #[arg(long, num_args = 0..=1, default_missing_value = "127.0.0.1:6969", conflicts_with_all = ["listen", "key"])]
    pub(super) slimevr: Option<std::net::SocketAddr>,
    /// A SlimeVR tracker's site: TRACKER=SITE, TRACKER its MAC (the status line lists them) or
    /// IP, with /SENSOR for a tracker's second IMU; SITE one of lw, rw, lk, rk, head, root.
    /// Without it a tracker goes to the body position it was given in the SlimeVR server.
    #[arg(long, requires = "slimevr")]
    pub(super) map: Vec<ultrapose::live::slimevr::server::TrackerAssignment>,
    /// Send each posed frame to a VMC receiver at HOST:PORT (VSeeFace, VMagicMirror, EVMC4U,
    /// VMC4UE, VMC4B; they listen on 39539) as one OSC bundle.
    #[arg(long)]
    pub(super) vmc: Option<std::net::SocketAddr>,
    /// Log each posed frame to a Rerun viewer as it is posed: `spawn` a new one, `connect` to the
    /// running one, or `connect=URL` (e.g. rerun+http://127.0.0.1:9876/proxy). A viewer slower
    /// than the poser loses frames, never delays posing.
    #[cfg(feature = "rerun")]
    #[arg(long)]
    pub(super) rerun: Option<LiveRerunTarget>,
    #[command(flatten)]
    pub(super) sampling: SamplingArgs,
}

#[derive(clap::Args)]
pub(super) struct ReplayArgs {
    pub(super) file: PathBuf,
    #[arg(long, default_value = "127.0.0.1:9870")]
    pub(super) to: std::net::SocketAddr,
    /// Playback speed (2 = twice real time).
    #[arg(long, default_value_t = 1.0)]
    pub(super) rate: f64,
    /// Share of datagrams dropped.
    #[arg(long, default_value_t = 0.0)]
    pub(super) loss: f64,
    /// Random extra delay per datagram, σ in ms.
    #[arg(long, default_value_t = 0.0)]
    pub(super) jitter_ms: f64,
    /// Share of datagrams delayed behind their successor.
    #[arg(long, default_value_t = 0.0)]
    pub(super) reorder: f64,
    #[arg(long, default_value_t = 0)]
    pub(super) seed: u64,
    /// Send UWB every this many frames (3 = 20 Hz).
    #[arg(long, default_value_t = 3)]
    pub(super) uwb_every: usize,
    /// Sign every datagram with the session key in this file.
    #[arg(long, conflicts_with = "as_")]
    pub(super) key: Option<PathBuf>,
    /// Send as six SlimeVR trackers would (to a `live --slimevr` session), without UWB.
    #[arg(long = "as", value_enum, default_value = "ultrapose")]
    pub(super) as_: SenderKind,
    /// With --as slimevr: one tracker silent for a while, SITE@FROM-TO in seconds (it comes
    /// back with a new handshake).
    #[arg(long, requires = "as_")]
    pub(super) outage: Option<ultrapose::live::slimevr::replay::Outage>,
}

/// Where `live --rerun` logs.
#[cfg(feature = "rerun")]
#[derive(Clone, Debug)]
pub(super) enum LiveRerunTarget {
    Spawn,
    Connect(Option<String>),
}

#[cfg(feature = "rerun")]
impl std::str::FromStr for LiveRerunTarget {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s.split_once('=') {
            _ if s == "spawn" => Ok(LiveRerunTarget::Spawn),
            _ if s == "connect" => Ok(LiveRerunTarget::Connect(None)),
            Some(("connect", url)) if !url.is_empty() => {
                Ok(LiveRerunTarget::Connect(Some(url.to_owned())))
            }
            _ => Err(format!(
                "'{s}': expected spawn, connect or connect=URL (e.g. connect=rerun+http://127.0.0.1:9876/proxy)"
            )),
        }
    }
}

#[cfg(feature = "rerun")]
impl LiveRerunTarget {
    fn target(&self) -> ultrapose::record::rerun_log::Target {
        use ultrapose::record::rerun_log::Target;
        match self {
            LiveRerunTarget::Spawn => Target::Spawn,
            LiveRerunTarget::Connect(url) => Target::Connect(url.clone()),
        }
    }
}

/// What a replay sends as.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub(super) enum SenderKind {
    Ultrapose,
    Slimevr,
}

fn session_key(
    file: Option<&PathBuf>,
) -> anyhow::Result<Option<ultrapose::live::protocol::SessionKey>> {
    file.map(|f| ultrapose::live::protocol::SessionKey::from_file(f).map_err(anyhow::Error::msg))
        .transpose()
}

pub(super) fn live(args: LiveArgs) -> anyhow::Result<()> {
    use ultrapose::live::session::{LiveOptions, run_with};
    // the online policy's settings, as `infer --online` poses
    let mut sampling = args.sampling.clone();
    // SlimeVR trackers have no UWB; our own protocol's stream may lack it, and says so
    let imu_only = ultrapose::poser::model::model_without_uwb(&sampling.model);
    let mut without_uwb = (imu_only != sampling.model).then(|| imu_only.clone());
    if args.slimevr.is_some() {
        sampling.model = imu_only;
        without_uwb = None;
    }
    let (poser, settings) = super::load_poser(&sampling, true)?;
    let listen = args.slimevr.unwrap_or(args.listen);
    let opts = LiveOptions {
        listen,
        record: args.record.clone(),
        duration_s: args.duration,
        idle_timeout_s: args.idle_timeout,
        online: ultrapose::poser::drive::online::OnlineSettings {
            sample: settings.clone(),
            smoothing: args.smoothing,
            lookahead: args.lookahead,
        },
        calibrate: args.calibrate,
        fuser: Default::default(),
        status_every_s: 1.0,
        slimevr: args.slimevr.map(|_| args.map.clone()),
        admission: ultrapose::live::session::AdmissionSettings {
            key: session_key(args.key.as_ref())?,
            allow: args.allow.clone(),
        },
        without_uwb,
    };
    let mut meta = ultrapose::record::recording::Metadata::new();
    meta.entry("model".into())
        .or_default()
        .insert("name".into(), poser.model.info.name.clone());
    meta.entry("model".into())
        .or_default()
        .insert("settings".into(), serde_json::to_string(&settings)?);
    println!(
        "listening on {}{} (model {}, online driver, {} {} steps, λ {}, lookahead {} frames: +{:.0} ms latency)",
        listen,
        if args.slimevr.is_some() {
            " as the SlimeVR trackers' server"
        } else {
            ""
        },
        poser.model.info.name,
        settings.sampler,
        settings.steps,
        settings.lambda,
        args.lookahead,
        args.lookahead as f64 * 1000.0 / 60.0
    );
    if let Some(pose) = args.calibrate {
        println!(
            "calibration: get into a {pose:?}; the countdown starts when the sensors are streaming"
        );
    }
    stop_on_interrupt();
    let mut print = EventPrinter::default();
    let mut outputs = Outputs::new(&args)?;
    let r = run_with(&poser, &opts, meta, &STOP, None, &mut |e| {
        outputs.event(&e);
        print.event(e)
    })?;
    outputs.finish()?;
    print_report(&r);
    if r.record_error.is_some() {
        // the error itself, with the path, was said when it happened
        let parts: Vec<String> = r
            .record_parts
            .iter()
            .map(|p| p.display().to_string())
            .collect();
        anyhow::bail!(
            "the recording stopped early; posing went on to the end of the stream; recorded in {}",
            parts.join(", ")
        );
    }
    if let Some(p) = &args.record {
        println!("recorded {}", p.display());
    }
    Ok(())
}

#[derive(clap::Args)]
pub(super) struct RefuseArgs {
    /// A live recording (its raw channel).
    pub(super) file: PathBuf,
    #[arg(short, long)]
    pub(super) out: PathBuf,
    /// How long a slot waits for late packets, ms.
    #[arg(long)]
    pub(super) reorder_ms: Option<f64>,
    /// IMU samples up to this far on both sides of a slot are interpolated, ms.
    #[arg(long)]
    pub(super) imu_gap_ms: Option<f64>,
    /// An IMU sample this close to a slot is held for it, ms.
    #[arg(long)]
    pub(super) imu_hold_ms: Option<f64>,
    /// A UWB distance is held this long, ms.
    #[arg(long)]
    pub(super) uwb_age_ms: Option<f64>,
}

pub(super) fn refuse(a: RefuseArgs) -> anyhow::Result<()> {
    let mut config = ultrapose::live::fuser::FuserConfig::default();
    let ns = |ms: f64| (ms * 1e6).round().max(0.0) as u64;
    for (given, field) in [
        (a.reorder_ms, &mut config.reorder_ns),
        (a.imu_gap_ms, &mut config.imu_gap_ns),
        (a.imu_hold_ms, &mut config.imu_hold_ns),
        (a.uwb_age_ms, &mut config.uwb_age_ns),
    ] {
        if let Some(ms) = given {
            *field = ns(ms);
        }
    }
    let done = ultrapose::live::refuse::refuse(&a.file, &a.out, config)?;
    println!(
        "{}: {} frames fused from {} datagrams of {} ({config:?})",
        a.out.display(),
        done.frames,
        done.packets,
        a.file.display()
    );
    Ok(())
}

/// Set by SIGINT or SIGTERM: the session ends as at the end of the stream, and its recording is
/// finished (summary and footer) before the command exits.
static STOP: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

extern "C" fn on_interrupt(_: libc::c_int) {
    // an atomic store is async-signal-safe
    STOP.store(true, std::sync::atomic::Ordering::Relaxed);
}

fn stop_on_interrupt() {
    let handler = on_interrupt as extern "C" fn(libc::c_int) as libc::sighandler_t;
    // SAFETY: the handler only stores into an atomic
    unsafe {
        libc::signal(libc::SIGINT, handler);
        libc::signal(libc::SIGTERM, handler);
    }
}

pub(super) fn replay(a: ReplayArgs) -> anyhow::Result<()> {
    if a.as_ == SenderKind::Slimevr {
        return replay_slimevr(&a);
    }
    anyhow::ensure!(
        a.outage.is_none(),
        "--outage: only a replay --as slimevr has trackers to cut off"
    );
    let imp = ultrapose::live::replay::Impairments {
        loss: a.loss,
        jitter_ms: a.jitter_ms,
        reorder: a.reorder,
        seed: a.seed,
    };
    let sending = |e: std::io::Error| anyhow::anyhow!("sending to {}: {e}", a.to);
    // frames are sent as they are read: a recording of any length replays in bounded memory
    let mut sender = ultrapose::live::replay::Replayer::new(a.to, a.rate, a.uwb_every, &imp)
        .map_err(sending)?
        .signed(session_key(a.key.as_ref())?);
    ultrapose::record::stream_frames(&a.file, |f| sender.push(&f.sensor).map_err(sending))?;
    let stats = sender.finish().map_err(sending)?;
    println!(
        "sent {} datagrams to {} ({} dropped, {} reordered)",
        stats.sent, a.to, stats.dropped, stats.reordered
    );
    Ok(())
}

/// A recording sent as six SlimeVR trackers.
fn replay_slimevr(a: &ReplayArgs) -> anyhow::Result<()> {
    let sending = |e: std::io::Error| anyhow::anyhow!("sending to {}: {e}", a.to);
    let mut sender =
        ultrapose::live::slimevr::replay::SlimeReplayer::connect(a.to, a.rate, a.outage)
            .map_err(sending)?;
    ultrapose::record::stream_frames(&a.file, |f| sender.push(&f.sensor).map_err(sending))?;
    let stats = sender.finish();
    println!(
        "sent {} bundles as six SlimeVR trackers to {} ({} held back by the outage)",
        stats.sent, a.to, stats.dropped
    );
    Ok(())
}

/// The counts of a finished session.
fn print_report(r: &ultrapose::live::session::LiveReport) {
    use ultrapose::live::session::LiveReport;
    println!(
        "{} frames: {} posed, {} taken while the poser was behind ({} recorded with the next shown frame), {} gaps; {} packets lost, {} malformed, {} dropped from the queue",
        r.frames,
        r.posed,
        r.behind,
        r.posed_late,
        r.gaps,
        r.lost_packets,
        r.malformed,
        r.queue_dropped
    );
    println!(
        "end-to-end latency (capture → pose) median {:.1} ms, p99 {:.1} ms; inference median {:.1} ms, p99 {:.1} ms; CPU {:.0} % of one core over {:.1} s",
        LiveReport::percentile(&r.latency_ms, 0.5),
        LiveReport::percentile(&r.latency_ms, 0.99),
        LiveReport::percentile(&r.inference_ms, 0.5),
        LiveReport::percentile(&r.inference_ms, 0.99),
        100.0 * r.cpu_seconds / r.wall_seconds.max(1e-9),
        r.wall_seconds
    );
    println!("{} datagrams taken from {}", r.taken, r.sources.join(", "));
    if let Some(line) = &r.without_uwb {
        println!("{line}");
    }
    if let Some(deg) = &r.heading_drift_deg {
        println!(
            "{}",
            ultrapose::live::session::estimates::heading_drift_line(deg)
        );
    }
    if r.off_clock + r.invalid_samples > 0 {
        println!(
            "{} packets off the session's clock (refused), {} IMU samples not a rotation or an acceleration (taken as missing)",
            r.off_clock, r.invalid_samples
        );
    }
    if r.refused > 0 {
        println!(
            "refused {} datagrams: {}",
            r.refused,
            r.refused_by_source.join("; ")
        );
    }
}

/// Where a live session's poses go besides its recording: a VMC receiver, a Rerun viewer.
struct Outputs {
    vmc: Option<VmcOut>,
    #[cfg(feature = "rerun")]
    rerun: Option<ultrapose::live::rerun_out::LiveRerun>,
}

impl Outputs {
    fn new(args: &LiveArgs) -> anyhow::Result<Self> {
        Ok(Outputs {
            vmc: args.vmc.map(VmcOut::new).transpose()?,
            #[cfg(feature = "rerun")]
            rerun: args
                .rerun
                .as_ref()
                .map(|t| ultrapose::live::rerun_out::LiveRerun::new(t.target()))
                .transpose()?,
        })
    }

    fn event(&mut self, e: &ultrapose::live::session::SessionEvent) {
        use ultrapose::live::session::SessionEvent;
        if let (Some(v), SessionEvent::Frame(f)) = (&mut self.vmc, e) {
            v.frame(f);
        }
        #[cfg(feature = "rerun")]
        match (&mut self.rerun, e) {
            (Some(r), SessionEvent::Frame(f)) => r.frame(f),
            (Some(r), SessionEvent::Status(line)) => r.status(line),
            _ => {}
        }
    }

    /// Flushes what is still queued and says what went out.
    fn finish(self) -> anyhow::Result<()> {
        #[cfg(feature = "rerun")]
        if let Some(r) = self.rerun {
            let dropped = r.dropped;
            let logged = r.finish()?;
            println!(
                "logged {logged} frames to Rerun ({dropped} dropped while the viewer was behind)"
            );
        }
        if let Some(v) = &self.vmc {
            v.summary();
        }
        Ok(())
    }
}

/// A live session's poses out to a VMC receiver, and how long each took from pose to datagram.
struct VmcOut {
    sender: ultrapose::live::vmc::VmcSender,
    /// Pose ready → datagram sent, ms.
    send_ms: Vec<f64>,
    failed: u64,
}

impl VmcOut {
    fn new(to: std::net::SocketAddr) -> anyhow::Result<Self> {
        let skel = ultrapose::body::Skeleton::smpl_male();
        Ok(VmcOut {
            sender: ultrapose::live::vmc::VmcSender::new(to, skel)
                .map_err(|e| anyhow::anyhow!("VMC output to {to}: {e}"))?,
            send_ms: Vec::new(),
            failed: 0,
        })
    }

    fn frame(&mut self, f: &ultrapose::live::session::LiveFrame) {
        match self.sender.send_frame(f) {
            Ok(ms) => self.send_ms.extend(ms),
            // no receiver (yet): the frame is lost to it, posing goes on
            Err(_) => self.failed += 1,
        }
    }

    fn summary(&self) {
        use ultrapose::live::session::LiveReport;
        println!(
            "sent {} VMC bundles ({} sends failed); pose ready → sent median {:.3} ms, p99 {:.3} ms",
            self.sender.sent,
            self.failed,
            LiveReport::percentile(&self.send_ms, 0.5),
            LiveReport::percentile(&self.send_ms, 0.99)
        );
    }
}

/// Prints a session's status lines and its calibration's steps as they happen.
#[derive(Default)]
struct EventPrinter {
    counting_down: bool,
}

impl EventPrinter {
    fn event(&mut self, event: ultrapose::live::session::SessionEvent) {
        use ultrapose::live::calibration::CalibrationProgress;
        use ultrapose::live::session::SessionEvent;
        match event {
            SessionEvent::Status(line) => println!("{line}"),
            SessionEvent::RecordingStopped(why) => eprintln!("error: {why}"),
            SessionEvent::RecordingResumed(msg) => println!("{msg}"),
            SessionEvent::WithoutUwb(line) => println!("{line}"),
            SessionEvent::Frame(f) => match &f.calibration {
                Some(CalibrationProgress::Countdown { pose, .. }) if !self.counting_down => {
                    self.counting_down = true;
                    println!("calibration: hold the {pose:?} still in 3…");
                }
                Some(CalibrationProgress::Done(c)) => {
                    println!(
                        "calibrated ({:?}, stillness {:.2} m/s²)",
                        c.pose,
                        c.stillness()
                    );
                }
                Some(CalibrationProgress::Failed(e)) => {
                    self.counting_down = false;
                    println!("calibration: {e}");
                }
                _ => {}
            },
        }
    }
}
