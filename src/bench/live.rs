//! The live bench: the demo replayed into an in-process live session, each pose also sent as a
//! VMC bundle.

use super::{OnlineSettings, Poser, Recording};

/// The demo replayed at 60 Hz over loopback into an in-process live session.
pub(super) fn live_latency(
    poser: &Poser,
    rec: &Recording,
    online: &OnlineSettings,
    push: &mut impl FnMut(&str, f64, &str, String),
) -> anyhow::Result<()> {
    use ultrapose::live::session::{LiveOptions, LiveReport};
    let port = std::net::UdpSocket::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    let listen: std::net::SocketAddr = format!("127.0.0.1:{port}").parse()?;
    let opts = LiveOptions {
        listen,
        record: None,
        duration_s: Some(60.0),
        idle_timeout_s: 1.0,
        online: online.clone(),
        calibrate: None,
        fuser: Default::default(),
        status_every_s: 1e9,
        slimevr: None,
        admission: Default::default(),
        without_uwb: None,
    };
    let stop = std::sync::atomic::AtomicBool::new(false);
    // each pose also goes out as a VMC bundle, to a socket that takes it as a receiver would
    let sink = std::net::UdpSocket::bind("127.0.0.1:0")?;
    let mut vmc = ultrapose::live::vmc::VmcSender::new(
        sink.local_addr()?,
        ultrapose::body::Skeleton::smpl_male(),
    )?;
    let mut vmc_ms = Vec::new();
    let mut on_event = |e| {
        if let ultrapose::live::session::SessionEvent::Frame(f) = e {
            vmc_ms.extend(vmc.send_frame(&f).ok().flatten());
        }
    };
    let report = std::thread::scope(|s| -> anyhow::Result<LiveReport> {
        let h = s.spawn(|| {
            ultrapose::live::session::run_with(
                poser,
                &opts,
                Default::default(),
                &stop,
                None,
                &mut on_event,
            )
        });
        std::thread::sleep(std::time::Duration::from_millis(200));
        ultrapose::live::replay::replay(rec, listen, 1.0, 3, &Default::default())?;
        Ok(h.join()
            .map_err(|_| anyhow::anyhow!("live session panicked"))??)
    })?;
    drop(sink);
    push(
        "live end-to-end latency, median",
        LiveReport::percentile(&report.latency_ms, 0.5),
        "ms",
        format!(
            "{} frames at 60 Hz over loopback UDP, capture to pose, late poses included",
            report.frames
        ),
    );
    push(
        "live frames posed on arrival",
        100.0 * report.posed as f64 / report.frames.max(1) as f64,
        "%",
        format!(
            "{} waited while the poser was behind; {} of them recorded with the next shown frame",
            report.behind, report.posed_late
        ),
    );
    push(
        "live end-to-end latency, p99",
        LiveReport::percentile(&report.latency_ms, 0.99),
        "ms",
        String::new(),
    );
    push(
        "live pose ready to VMC datagram sent, p99",
        LiveReport::percentile(&vmc_ms, 0.99),
        "ms",
        format!(
            "median {:.3} ms over {} bundles",
            LiveReport::percentile(&vmc_ms, 0.5),
            vmc_ms.len()
        ),
    );
    push(
        "live CPU",
        100.0 * report.cpu_seconds / report.wall_seconds.max(1e-9),
        "% of a core",
        String::new(),
    );
    Ok(())
}
