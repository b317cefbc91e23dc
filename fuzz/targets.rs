//! The bodies of the fuzz targets, one per parser of untrusted input. Each target in
//! `fuzz_targets/` and CI's smoke test (`tests/fuzz_smoke.rs`) include this file, so the smoke
//! test runs exactly what the fuzzer runs; each fuzz binary uses one body of it.
#![allow(dead_code)]

use std::path::Path;

/// A BVH file.
pub fn bvh(data: &[u8]) {
    let text = ultrapose::motion_io::asf_amc::latin1(data);
    if let Ok(b) = ultrapose::motion_io::bvh::Bvh::parse(Path::new("fuzz.bvh"), &text) {
        let clip = b.evaluate();
        if let Ok(rig) = ultrapose::motion_io::retarget::detect_rig(&clip.skeleton.names) {
            let _ = ultrapose::motion_io::retarget::retarget(
                &clip,
                rig,
                ultrapose::body::Skeleton::smpl_male(),
            );
        }
    }
}

/// An ASF skeleton and an AMC motion, separated by the first NUL byte.
pub fn asf_amc(data: &[u8]) {
    let split = data.iter().position(|&b| b == 0).unwrap_or(data.len());
    let (asf, amc) = (&data[..split], data.get(split + 1..).unwrap_or(&[]));
    let latin1 = ultrapose::motion_io::asf_amc::latin1;
    if let Ok(a) = ultrapose::motion_io::asf_amc::Asf::parse(Path::new("fuzz.asf"), &latin1(asf)) {
        let _ = a.read_amc(Path::new("fuzz.amc"), &latin1(amc), 120.0);
    }
}

/// An AMASS `.npz`.
pub fn amass_npz(data: &[u8]) {
    if let Ok(mut npz) =
        ultrapose::body::npz::Npz::from_reader(Path::new("fuzz.npz"), std::io::Cursor::new(data))
    {
        let _ = ultrapose::motion_io::amass::import_from(&mut npz, Path::new("fuzz.npz"), None);
    }
}

/// A recording (`.mcap`).
pub fn recording(data: &[u8]) {
    let _ = ultrapose::record::collector::read_recording_from(
        std::io::Cursor::new(data),
        Path::new("fuzz.mcap"),
    );
}

/// A live datagram.
pub fn datagram(data: &[u8]) {
    let _ = ultrapose::live::protocol::decode(data);
}

/// A sequence of datagrams with their arrival times through the live fuser: each record is an
/// arrival step (`u32`, µs), a length (`u8`) and that many bytes of datagram. Whatever the times
/// and contents, the fuser makes no more frames than the time that passed can hold (plus what a
/// sender's clock may run ahead: half a second a packet at most) and nothing non-finite.
pub fn fuser(data: &[u8]) {
    use ultrapose::live::fuser::{Fuser, FuserConfig, SLOT_NS};
    let mut fuser = Fuser::new(FuserConfig::default());
    let (mut rest, mut at, mut packets, mut frames) = (data, 1_000_000_000u64, 0u64, Vec::new());
    while rest.len() >= 5 {
        let step = u32::from_le_bytes(rest[..4].try_into().expect("4 bytes")) as u64;
        let len = (rest[4] as usize).min(rest.len() - 5);
        let datagram = &rest[5..5 + len];
        rest = &rest[5 + len..];
        at += step * 1_000;
        if let Ok(p) = ultrapose::live::protocol::decode(datagram) {
            packets += 1;
            fuser.push(&p, at);
            frames.extend(fuser.ready());
        }
    }
    frames.extend(fuser.finish());
    let span_slots = (at - 1_000_000_000) / SLOT_NS;
    // each packet may carry the clock ahead by at most what it lets a capture time run ahead
    let ahead_slots = ultrapose::live::clock::AHEAD_NS as u64 / SLOT_NS + 1;
    assert!(
        frames.len() as u64 <= span_slots + ahead_slots * packets + 1,
        "{} frames from {packets} packets over {span_slots} slots",
        frames.len()
    );
    for f in &frames {
        assert!(
            f.frame.ori.iter().all(|q| q.is_finite()) && f.frame.acc.iter().all(|a| a.is_finite())
        );
        assert!(f.frame.dist.iter().all(|d| d.is_finite()));
    }
}

/// An Xsens DOT relay datagram.
pub fn xsens_relay(data: &[u8]) {
    let _ = ultrapose::live::adapters::xsens_relay(data, &[0, 1, 2, 3, 4, 5], 1, 0);
}

/// SlimeVR datagrams from one tracker that has shaken hands: `data` cut at each 0xA5 byte into
/// datagrams, a millisecond apart, into the trackers' server, its packets encoded as the session
/// records them.
pub fn slimevr(data: &[u8]) {
    use ultrapose::live::slimevr::{packets, server::SlimeServer};
    let mut server = SlimeServer::new(vec![]);
    let from = std::net::SocketAddr::from(([127, 0, 0, 1], packets::PORT));
    let hello = packets::Handshake {
        protocol: 22,
        firmware: "0.6.0".into(),
        ..Default::default()
    };
    server.take(&packets::tracker::handshake(&hello), from, 0);
    for (k, d) in data.split(|&b| b == 0xA5).enumerate() {
        let now = (k as u64 + 1) * 1_000_000;
        for p in server.take(d, from, now).packets {
            ultrapose::live::protocol::encode(&p);
        }
        server.keepalive(now);
    }
    let _ = (server.trackers(), server.take_events());
}

/// A line of the DW3000 distance firmware.
pub fn dw3000_line(data: &[u8]) {
    let map = |id: u32| (id < 6).then_some(id as u8);
    let _ =
        ultrapose::live::adapters::dw3000_line(&String::from_utf8_lossy(data), 5, &map, 2, 0, 0);
}

/// A research-dataset pickle, read as each format.
pub fn research_pickle(data: &[u8]) {
    use ultrapose::record::research::{ResearchFormat, ResearchOptions, import_research_bytes};
    for format in [
        ResearchFormat::DipImu,
        ResearchFormat::TotalCapture,
        ResearchFormat::UipDb,
        ResearchFormat::ProcessedPt,
    ] {
        let opts = ResearchOptions {
            format,
            sensor_order: None,
            acc_unit: Default::default(),
        };
        let _ = import_research_bytes(Path::new("fuzz.pkl"), data, &opts);
    }
}

/// Every target, by name (for the smoke test and `fuzz/`).
/// One sensor file of an IMU export, parsed and fused as the pelvis sensor's track.
fn sensor_file(
    data: &[u8],
    parse: fn(
        &Path,
        &str,
    ) -> Result<
        ultrapose::record::sensor_files::SensorTrack,
        ultrapose::record::sensor_files::SensorFileError,
    >,
) {
    use ultrapose::live::file_import::assemble;
    if let Ok(t) = parse(Path::new("Pelvis.txt"), &String::from_utf8_lossy(data)) {
        let sites = [Some(ultrapose::body::sensors::ROOT_SENSOR)];
        let _ = assemble(std::slice::from_ref(&t), &sites, None);
    }
}

/// An Xsens DOT CSV export.
pub fn xsens_dot_csv(data: &[u8]) {
    sensor_file(data, ultrapose::record::sensor_files::xsens_dot::parse);
}

/// An MT Manager (MTw) text export.
pub fn xsens_mtw_txt(data: &[u8]) {
    sensor_file(data, ultrapose::record::sensor_files::xsens_mtw::parse);
}

pub const TARGETS: [(&str, fn(&[u8])); 12] = [
    ("bvh", bvh),
    ("asf_amc", asf_amc),
    ("amass_npz", amass_npz),
    ("recording", recording),
    ("datagram", datagram),
    ("fuser", fuser),
    ("xsens_relay", xsens_relay),
    ("slimevr", slimevr),
    ("dw3000_line", dw3000_line),
    ("research_pickle", research_pickle),
    ("xsens_dot_csv", xsens_dot_csv),
    ("xsens_mtw_txt", xsens_mtw_txt),
];
