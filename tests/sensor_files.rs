//! Real IMU exports in (`import-sensors`): the Xsens DOT CSV and MT Manager MTw files become one
//! recording per set, checked against the files themselves: frame count and duration from their
//! clocks, unit quaternions, a still sensor's acceleration with gravity removed, and the pelvis
//! heading against the file's own orientation column, read here independently.

mod common;

use glam::{Mat3, Quat, Vec3};
use std::path::{Path, PathBuf};
use ultrapose::body::sensors::{NUM_SENSORS, ROOT_SENSOR};
use ultrapose::record::read_recording;
use ultrapose::signals::SampleOrigin;

/// The MTw set's placements (OpenSim's example code); the other sensors have no site of ours.
const MTW_MAP: [&str; 8] = [
    "00B42279=root",
    "00B4227D=rk",
    "00B421ED=lk",
    "00B42268=skip",
    "00B4227C=skip",
    "00B421EE=skip",
    "00B421EF=skip",
    "00B421E6=skip",
];

fn files_in(dir: &Path, ext: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == ext))
        .filter(|p| !p.display().to_string().contains("LICENSE"))
        .collect();
    v.sort();
    v
}

/// Imports with the binary, as a user does; returns the recording and what it printed.
fn import(files: &[PathBuf], extra: &[&str]) -> (ultrapose::record::Recording, String) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rec.mcap");
    let mut args: Vec<String> = vec!["import-sensors".into()];
    args.extend(files.iter().map(|f| f.display().to_string()));
    for m in extra {
        args.push(m.to_string());
    }
    args.extend(["-o".into(), out.display().to_string()]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let printed = common::ultrapose_in(None, &args);
    (read_recording(&out).unwrap().0, printed)
}

fn map_args(map: &[&str]) -> Vec<String> {
    map.iter()
        .flat_map(|m| ["--map".to_string(), m.to_string()])
        .collect()
}

/// A column of a file as numbers, read plainly: (header line index, rows of fields).
fn column_rows(file: &Path, sep: char, first: &str) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(file).unwrap();
    let mut lines = text.lines().skip_while(|l| !l.starts_with(first));
    let header: Vec<String> = lines
        .next()
        .unwrap()
        .split(sep)
        .map(|s| s.to_string())
        .collect();
    let rows = lines
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.split(sep).map(|s| s.trim().to_string()).collect())
        .collect();
    (header, rows)
}

fn col(header: &[String], name: &str) -> usize {
    header.iter().position(|h| h == name).unwrap()
}

/// The sensor axis closest to horizontal in the file's first orientation: the one whose
/// heading is well defined.
fn level_axis(r: Mat3) -> usize {
    (0..3)
        .min_by(|&a, &b| r.col(a).z.abs().total_cmp(&r.col(b).z.abs()))
        .unwrap()
}

/// Heading of sensor axis `a` in the file's ENU frame (east → north), radians.
fn enu_heading(r: Mat3, a: usize) -> f32 {
    let x = r.col(a);
    x.y.atan2(x.x)
}

/// The same heading from an orientation in ultrapose's Y-up world (x east, z south).
fn y_up_heading(q: Quat, a: usize) -> f32 {
    let x = Mat3::from_quat(q).col(a);
    (-x.z).atan2(x.x)
}

fn angle_diff(a: f32, b: f32) -> f32 {
    let d = (a - b).rem_euclid(std::f32::consts::TAU);
    d.min(std::f32::consts::TAU - d)
}

/// Frames the 60 Hz clock has over a span of `span_s` seconds (both ends in).
fn frames_over(span_s: f64) -> usize {
    (span_s * 60.0 + 0.06).floor() as usize + 1
}

fn check_common(rec: &ultrapose::record::Recording, present: &[usize]) {
    for f in &rec.frames {
        for s in 0..NUM_SENSORS {
            if f.imu_valid[s] {
                assert!((f.ori[s].length() - 1.0).abs() < 1e-4, "unit quaternions");
            }
        }
        assert_eq!(f.valid_pairs(), 0, "no UWB in these files");
    }
    for s in 0..NUM_SENSORS {
        let has = rec
            .origins
            .iter()
            .any(|o| o.imu[s] != SampleOrigin::Missing);
        assert_eq!(has, present.contains(&s), "site {s} present as mapped");
    }
    // still at the start (both sets begin standing): gravity removed leaves < 0.3 m/s²
    for &s in present {
        let worst = rec.frames[..30]
            .iter()
            .map(|f| f.acc[s].length())
            .fold(0.0, f32::max);
        assert!(worst < 0.3, "site {s} standing still reads {worst} m/s²");
    }
}

/// The DOT pelvis file's orientations (from its own quaternions), with the sample times in
/// seconds from the span start.
fn dot_pelvis_orientations(file: &Path, start_us: u64) -> Vec<(f64, Mat3)> {
    let (h, rows) = column_rows(file, ',', "PacketCounter");
    let [t, w, x, y, z] =
        ["SampleTimeFine", "Quat_W", "Quat_X", "Quat_Y", "Quat_Z"].map(|n| col(&h, n));
    rows.iter()
        .map(|r| {
            let v = |c: usize| r[c].parse::<f32>().unwrap();
            let q = Quat::from_xyzw(v(x), v(y), v(z), v(w));
            let tt = (r[t].parse::<u64>().unwrap() as f64 - start_us as f64) * 1e-6;
            (tt, Mat3::from_quat(q))
        })
        .collect()
}

fn dot_set(dir: &Path) {
    let files = files_in(dir, "csv");
    let (rec, printed) = import(&files, &[]);
    assert!(
        printed.contains("LFemur") && printed.contains("skipped"),
        "{printed}"
    );
    // the span all mapped files cover, from their SampleTimeFine columns
    let spans: Vec<(u64, u64)> = files
        .iter()
        .filter(|f| !f.display().to_string().contains("Femur"))
        .map(|f| {
            let (h, rows) = column_rows(f, ',', "PacketCounter");
            let c = col(&h, "SampleTimeFine");
            let t: Vec<u64> = rows.iter().map(|r| r[c].parse().unwrap()).collect();
            (t[0], *t.last().unwrap())
        })
        .collect();
    let start = spans.iter().map(|s| s.0).max().unwrap();
    let end = spans.iter().map(|s| s.1).min().unwrap();
    let span_s = (end - start) as f64 * 1e-6;
    assert_eq!(rec.frames.len(), frames_over(span_s));
    assert!((rec.duration_s() - (span_s + 1.0 / 60.0)).abs() < 1.0 / 60.0);
    let named = |w: &str| files.iter().any(|f| f.display().to_string().contains(w));
    let present: Vec<usize> = [("LTibia", 2), ("RTibia", 3), ("Pelvis", ROOT_SENSOR)]
        .into_iter()
        .filter_map(|(w, s)| named(w).then_some(s))
        .collect();
    check_common(&rec, &present);
    assert!(
        rec.meta("capture", "missing_sites")
            .unwrap()
            .starts_with("lw,rw")
    );
    // the pelvis heading, frame by frame, is the file's own at the same time
    let pelvis = files
        .iter()
        .find(|f| f.display().to_string().contains("Pelvis"))
        .unwrap();
    let file_ori = dot_pelvis_orientations(pelvis, start);
    let axis = level_axis(file_ori[0].1);
    for (k, f) in rec.frames.iter().enumerate().step_by(7) {
        let (_, r) = file_ori
            .iter()
            .min_by(|a, b| (a.0 - f.time).abs().total_cmp(&(b.0 - f.time).abs()))
            .unwrap();
        let (got, want) = (
            y_up_heading(f.ori[ROOT_SENSOR], axis),
            enu_heading(*r, axis),
        );
        assert!(
            angle_diff(got, want) < 1f32.to_radians(),
            "frame {k}: {got} vs {want}"
        );
    }
}

#[test]
fn dot_export_fixture_imports_as_one_recording() {
    dot_set(&common::real_fixture("xsens-dot"));
}

#[test]
fn every_real_dot_file_imports() {
    if let Some(dir) = common::shared_real("xsens-dot") {
        dot_set(&dir);
    }
}

fn mtw_set(dir: &Path) {
    let files = files_in(dir, "txt");
    let present: Vec<&str> = MTW_MAP
        .iter()
        .copied()
        .filter(|m| {
            files
                .iter()
                .any(|f| f.display().to_string().contains(&m[..8]))
        })
        .collect();
    let args = map_args(&present);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (rec, _) = import(&files, &args);
    // PacketCounter at 100 Hz: the span every mapped file covers
    let mapped: Vec<&PathBuf> = files
        .iter()
        .filter(|f| {
            let n = f.display().to_string();
            ["00B42279", "00B4227D", "00B421ED"]
                .iter()
                .any(|s| n.contains(s))
        })
        .collect();
    let counters: Vec<(u64, u64)> = mapped
        .iter()
        .map(|f| {
            let (_, rows) = column_rows(f, '\t', "PacketCounter");
            (
                rows[0][0].parse().unwrap(),
                rows.last().unwrap()[0].parse().unwrap(),
            )
        })
        .collect();
    let start = counters.iter().map(|c| c.0).max().unwrap();
    let end = counters.iter().map(|c| c.1).min().unwrap();
    let span_s = (end - start) as f64 / 100.0;
    assert_eq!(rec.frames.len(), frames_over(span_s));
    let present_sites: Vec<usize> = [2, 3, ROOT_SENSOR]
        .into_iter()
        .filter(|s| {
            rec.origins
                .iter()
                .any(|o| o.imu[*s] != SampleOrigin::Missing)
        })
        .collect();
    check_common(&rec, &present_sites);
    // the pelvis heading against the file's rotation matrices
    let pelvis = mapped
        .iter()
        .find(|f| f.display().to_string().contains("00B42279"))
        .unwrap();
    let (h, rows) = column_rows(pelvis, '\t', "PacketCounter");
    let m0 = col(&h, "Mat[1][1]");
    let matrix = |i: usize| {
        let r = &rows[i];
        let m: Vec<f32> = (0..9).map(|c| r[m0 + c].parse().unwrap()).collect();
        Mat3::from_cols_slice(&m)
    };
    let first = (start - counters[0].0) as usize;
    let axis = level_axis(matrix(first));
    // 60 Hz frame k is at 100 Hz sample 5k/3: compare on the frames that fall on a sample
    for (k, f) in rec.frames.iter().enumerate().step_by(33) {
        let want = enu_heading(matrix(first + 5 * k / 3), axis);
        let got = y_up_heading(f.ori[ROOT_SENSOR], axis);
        assert!(
            angle_diff(got, want) < 1f32.to_radians(),
            "frame {k}: {got} vs {want}"
        );
    }
}

#[test]
fn mtw_export_fixture_imports_as_one_recording() {
    mtw_set(&common::real_fixture("xsens-mtw"));
}

#[test]
fn every_real_mtw_file_imports() {
    if let Some(dir) = common::shared_real("xsens-mtw") {
        mtw_set(&dir);
    }
}

/// The N-pose calibration on the first still second: a residual per sensor, the pelvis facing
/// +z at the start, and its heading changes over the recording those of the file.
#[test]
fn calibration_runs_on_the_real_files() {
    let Some(dir) = common::shared_real("xsens-mtw") else {
        return;
    };
    let files = files_in(&dir, "txt");
    let mut args = map_args(&MTW_MAP);
    args.extend(["--calibrate".into(), "n-pose".into()]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (cal, printed) = import(&files, &args);
    let (raw, _) = {
        let a = map_args(&MTW_MAP);
        import(&files, &a.iter().map(String::as_str).collect::<Vec<_>>())
    };
    assert!(printed.contains("calibration residual"), "{printed}");
    assert!(
        cal.meta("capture", "calibration")
            .unwrap()
            .contains("NPose")
    );
    let fwd = cal.frames[30].ori[ROOT_SENSOR] * Vec3::Z;
    assert!(
        fwd.x.atan2(fwd.z).abs() < 3f32.to_radians(),
        "faces +z: {fwd}"
    );
    // the calibrated bones stand straight in the still second: each present bone's y axis up
    for s in [2, 3, ROOT_SENSOR] {
        let up = cal.frames[30].ori[s] * Vec3::Y;
        assert!(up.y > 0.99, "site {s} up {up}");
    }
    // the pelvis bone's forward (+z) and the sensor's most level axis turn alike
    let axis = level_axis(Mat3::from_quat(
        Quat::from_mat3(&ultrapose::record::sensor_files::enu_to_y_up()).inverse()
            * raw.frames[0].ori[ROOT_SENSOR],
    ));
    let forward = |q: Quat| {
        let f = q * Vec3::Z;
        f.x.atan2(f.z)
    };
    let side = |q: Quat| y_up_heading(q, axis);
    for k in (0..cal.frames.len()).step_by(97) {
        let a = forward(cal.frames[k].ori[ROOT_SENSOR]) - forward(cal.frames[0].ori[ROOT_SENSOR]);
        let b = side(raw.frames[k].ori[ROOT_SENSOR]) - side(raw.frames[0].ori[ROOT_SENSOR]);
        assert!(
            angle_diff(a, b) < 3f32.to_radians(),
            "frame {k}: {a} vs {b}"
        );
    }
}

/// The DOT thigh's file lost one packet in two in places (runs of up to 5, 83 ms): mapped to a
/// site, the frames of the lost packets are interpolated from the samples around them, as the
/// live fuser does for gaps up to twice its 60 ms limit, and say so.
#[test]
fn dropped_packets_are_interpolated_and_say_so() {
    let dir = common::real_fixture("xsens-dot");
    let files = files_in(&dir, "csv");
    let (rec, _) = import(&files, &["--map", "LFemur=lk", "--map", "LTibia=skip"]);
    let (h, rows) = column_rows(
        &dir.join("LFemur_20210820_202113_831.csv"),
        ',',
        "PacketCounter",
    );
    let c = col(&h, "PacketCounter");
    let counters: Vec<u64> = rows.iter().map(|r| r[c].parse().unwrap()).collect();
    let lost_in_span = counters
        .windows(2)
        .filter(|w| w[1] <= rec.frames.len() as u64)
        .map(|w| w[1] - w[0] - 1)
        .sum::<u64>();
    let lk: Vec<SampleOrigin> = rec.origins.iter().map(|o| o.imu[2]).collect();
    let interpolated = lk
        .iter()
        .filter(|o| **o == SampleOrigin::Interpolated)
        .count() as u64;
    assert!(
        lost_in_span > 20,
        "the fixture loses packets: {lost_in_span}"
    );
    assert!(
        interpolated.abs_diff(lost_in_span) <= 2,
        "{interpolated} vs {lost_in_span}"
    );
    assert!(lk.iter().all(|o| *o != SampleOrigin::Missing));
    assert!(rec.gaps.is_empty());
}
