//! The bodies of the fuzz targets (`fuzz/`), one per parser of untrusted input. They live in the
//! library so CI's smoke test (`tests/fuzz_smoke.rs`) runs exactly what the fuzzer runs.

use std::path::Path;

/// A BVH file.
pub fn bvh(data: &[u8]) {
    let text = crate::motion_io::asf_amc::latin1(data);
    if let Ok(b) = crate::motion_io::bvh::Bvh::parse(Path::new("fuzz.bvh"), &text) {
        let clip = b.evaluate();
        if let Ok(rig) = crate::motion_io::retarget::detect_rig(&clip.skeleton.names) {
            let _ = crate::motion_io::retarget::retarget(
                &clip,
                rig,
                crate::body::Skeleton::smpl_male(),
            );
        }
    }
}

/// An ASF skeleton and an AMC motion, separated by the first NUL byte.
pub fn asf_amc(data: &[u8]) {
    let split = data.iter().position(|&b| b == 0).unwrap_or(data.len());
    let (asf, amc) = (&data[..split], data.get(split + 1..).unwrap_or(&[]));
    let latin1 = crate::motion_io::asf_amc::latin1;
    if let Ok(a) = crate::motion_io::asf_amc::Asf::parse(Path::new("fuzz.asf"), &latin1(asf)) {
        let _ = a.read_amc(Path::new("fuzz.amc"), &latin1(amc), 120.0);
    }
}

/// An AMASS `.npz`.
pub fn amass_npz(data: &[u8]) {
    if let Ok(mut npz) =
        crate::body::npz::Npz::from_reader(Path::new("fuzz.npz"), std::io::Cursor::new(data))
    {
        let _ = crate::motion_io::amass::import_from(&mut npz, Path::new("fuzz.npz"), None);
    }
}

/// A recording (`.mcap`).
pub fn recording(data: &[u8]) {
    let _ = crate::record::collector::read_recording_from(data, Path::new("fuzz.mcap"));
}

/// A live datagram.
pub fn datagram(data: &[u8]) {
    let _ = crate::live::protocol::decode(data);
}

/// An Xsens DOT relay datagram.
pub fn xsens_relay(data: &[u8]) {
    let _ = crate::live::adapters::xsens_relay(data, &[0, 1, 2, 3, 4, 5], 1, 0);
}

/// A line of the DW3000 distance firmware.
pub fn dw3000_line(data: &[u8]) {
    let map = |id: u32| (id < 6).then_some(id as u8);
    let _ = crate::live::adapters::dw3000_line(&String::from_utf8_lossy(data), 5, &map, 2, 0, 0);
}

/// A research-dataset pickle, read as each format.
pub fn research_pickle(data: &[u8]) {
    use crate::record::research::{ResearchFormat, ResearchOptions, import_research_bytes};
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
        crate::record::sensor_files::SensorTrack,
        crate::record::sensor_files::SensorFileError,
    >,
) {
    use crate::live::file_import::assemble;
    if let Ok(t) = parse(Path::new("Pelvis.txt"), &String::from_utf8_lossy(data)) {
        let sites = [Some(crate::body::sensors::ROOT_SENSOR)];
        let _ = assemble(std::slice::from_ref(&t), &sites, None);
    }
}

/// An Xsens DOT CSV export.
pub fn xsens_dot_csv(data: &[u8]) {
    sensor_file(data, crate::record::sensor_files::xsens_dot::parse);
}

/// An MT Manager (MTw) text export.
pub fn xsens_mtw_txt(data: &[u8]) {
    sensor_file(data, crate::record::sensor_files::xsens_mtw::parse);
}

pub const TARGETS: [(&str, fn(&[u8])); 10] = [
    ("bvh", bvh),
    ("asf_amc", asf_amc),
    ("amass_npz", amass_npz),
    ("recording", recording),
    ("datagram", datagram),
    ("xsens_relay", xsens_relay),
    ("dw3000_line", dw3000_line),
    ("research_pickle", research_pickle),
    ("xsens_dot_csv", xsens_dot_csv),
    ("xsens_mtw_txt", xsens_mtw_txt),
];
