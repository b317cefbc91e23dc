//! The importers' checks on small made-up files: clocks that wrap, and each clear error.

use super::*;
use crate::body::sensors::ROOT_SENSOR;
use crate::record::sensor_files::{assign_sites, parse_map_entry, xsens_dot};
use glam::Vec3;

/// A DOT export of `n` samples from `t0` µs, `step` µs apart, with `sync` and `rate` in its
/// metadata and `columns` as its acceleration.
fn dot(t0: u64, step: u64, n: usize, sync: &str, rate: &str, acc: &str) -> String {
    let mut s = format!(
        "sep=,\nDeviceTag:,x\nSyncStatus:,{sync}\nOutputRate:,{rate}\n\n\
         PacketCounter,SampleTimeFine,Quat_W,Quat_X,Quat_Y,Quat_Z,{acc}_X,{acc}_Y,{acc}_Z,Status\n"
    );
    for i in 0..n {
        let t = (t0 + i as u64 * step) % (1 << 32);
        s += &format!("{},{t},1,0,0,0,0,0,0.1,0\n", i + 1);
    }
    s
}

fn track(name: &str, text: &str) -> Result<SensorTrack, SensorFileError> {
    xsens_dot::parse(Path::new(name), text)
}

fn assemble_named(files: &[(&str, String)]) -> Result<Imported, SensorFileError> {
    let tracks: Vec<_> = files
        .iter()
        .map(|(n, t)| track(n, t))
        .collect::<Result<_, _>>()?;
    let (sites, _) = assign_sites(&tracks, &[])?;
    assemble(&tracks, &sites, None)
}

#[test]
fn the_clock_wrapping_past_32_bits_is_followed_across_files() {
    let near = (1u64 << 32) - 20 * 16_667;
    let a = dot(near, 16_667, 120, "Synced", "60Hz", "FreeAcc");
    let b = dot(near + 3 * 16_667, 16_667, 120, "Synced", "60Hz", "FreeAcc");
    let done = assemble_named(&[("Pelvis.csv", a), ("LTibia.csv", b)]).unwrap();
    // the span both cover: 117 samples of 16.667 ms
    assert_eq!(done.recording.frames.len(), 117);
    let o = &done.recording.origins;
    assert!(
        o.iter()
            .all(|o| o.imu[ROOT_SENSOR] == SampleOrigin::Measured)
    );
    assert!(o.iter().all(|o| o.imu[2] == SampleOrigin::Measured));
    // the acceleration's ENU z became our y
    let f = &done.recording.frames[5];
    assert!((f.acc[ROOT_SENSOR] - Vec3::new(0.0, 0.1, 0.0)).length() < 1e-6);
}

#[test]
fn acceleration_with_gravity_in_the_sensor_frame_is_rotated_and_gravity_removed() {
    let mut t = dot(0, 16_667, 40, "Synced", "60Hz", "Acc");
    let g = crate::signals::GRAVITY;
    t = t.replace(",0,0,0.1,0\n", &format!(",0,0,{g},0\n"));
    let tr = track("Pelvis.csv", &t).unwrap();
    assert!(tr.samples.iter().all(|s| s.acc.length() < 1e-5));
}

fn err_of(r: Result<Imported, SensorFileError>) -> String {
    match r {
        Ok(_) => panic!("should fail"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn unsynced_files_are_refused() {
    let a = dot(0, 16_667, 60, "Synced", "60Hz", "FreeAcc");
    let b = dot(0, 16_667, 60, "Unsynced", "60Hz", "FreeAcc");
    let e = err_of(assemble_named(&[("Pelvis.csv", a), ("LTibia.csv", b)]));
    assert!(
        e.starts_with("LTibia.csv: ") && e.contains("not synchronised"),
        "{e}"
    );
}

#[test]
fn files_that_do_not_overlap_are_refused() {
    let a = dot(0, 16_667, 60, "Synced", "60Hz", "FreeAcc");
    let b = dot(5_000_000, 16_667, 60, "Synced", "60Hz", "FreeAcc");
    let e = err_of(assemble_named(&[("Pelvis.csv", a), ("LTibia.csv", b)]));
    assert!(e.contains("not recorded together"), "{e}");
}

#[test]
fn a_rate_the_samples_do_not_keep_is_refused() {
    let a = dot(0, 33_333, 60, "Synced", "60Hz", "FreeAcc");
    let e = err_of(assemble_named(&[("Pelvis.csv", a)]));
    assert!(
        e.contains("states 60 Hz but its samples are 33.3 ms apart (30.0 Hz)"),
        "{e}"
    );
}

#[test]
fn missing_columns_and_bad_values_are_named() {
    let t = dot(0, 16_667, 10, "Synced", "60Hz", "Gyr");
    let e = track("Pelvis.csv", &t).unwrap_err().to_string();
    assert_eq!(
        e,
        "Pelvis.csv: no acceleration (FreeAcc_X…Z or Acc_X…Z) column"
    );
    let t = dot(0, 16_667, 10, "Synced", "60Hz", "FreeAcc").replace("\n3,", "\nx,");
    let e = track("Pelvis.csv", &t).unwrap_err().to_string();
    assert!(
        e.contains("line 9, column PacketCounter: 'x' is not a counter"),
        "{e}"
    );
    let t = dot(0, 16_667, 10, "Synced", "60Hz", "FreeAcc").replacen(",1,0,0,0,", ",1,0,0,zz,", 3);
    let e = track("Pelvis.csv", &t).unwrap_err().to_string();
    assert!(
        e.contains("line 7, column Quat_Z: 'zz' is not a number"),
        "{e}"
    );
    let t = dot(0, 16_667, 10, "Synced", "sixty", "FreeAcc");
    let e = track("Pelvis.csv", &t).unwrap_err().to_string();
    assert!(e.contains("OutputRate 'sixty'"), "{e}");
}

#[test]
fn sites_come_from_names_or_the_map_and_the_pelvis_is_required() {
    let t = dot(0, 16_667, 40, "Synced", "60Hz", "FreeAcc");
    let tracks: Vec<_> = ["Pelvis_1.csv", "RShank_2.csv", "LFemur_3.csv"]
        .iter()
        .map(|n| track(n, &t).unwrap())
        .collect();
    let (sites, notes) = assign_sites(&tracks, &[]).unwrap();
    assert_eq!(sites, vec![Some(ROOT_SENSOR), Some(3), None]);
    assert_eq!(notes.len(), 1);
    let map = vec![parse_map_entry("LFemur=lk").unwrap()];
    let (sites, _) = assign_sites(&tracks, &map).unwrap();
    assert_eq!(sites[2], Some(2));
    let map = vec![parse_map_entry("Pelvis=skip").unwrap()];
    let e = assign_sites(&tracks, &map).unwrap_err().to_string();
    assert!(e.contains("no file is the pelvis"), "{e}");
    let map = vec![parse_map_entry("LFemur=rk").unwrap()];
    let e = assign_sites(&tracks, &map).unwrap_err().to_string();
    assert!(
        e.starts_with("LFemur_3.csv: site rk is RShank_2.csv's already"),
        "{e}"
    );
    assert!(parse_map_entry("x=elbow").is_err());
}

#[test]
fn a_long_loss_is_missing_and_marked_as_a_gap() {
    let a = dot(0, 16_667, 120, "Synced", "60Hz", "FreeAcc");
    // the shank's samples 40..70 (half a second) lost
    let b: String = dot(0, 16_667, 120, "Synced", "60Hz", "FreeAcc")
        .lines()
        .enumerate()
        .filter(|(i, _)| !(46..76).contains(i))
        .map(|(_, l)| format!("{l}\n"))
        .collect();
    let done = assemble_named(&[("Pelvis.csv", a), ("LTibia.csv", b)]).unwrap();
    let rec = &done.recording;
    let missing: Vec<usize> = (0..rec.frames.len())
        .filter(|&k| rec.origins[k].imu[2] == SampleOrigin::Missing)
        .collect();
    // 30 lost samples; those within the fuser's 20 ms hold of a neighbour are held
    assert!((26..=30).contains(&missing.len()), "{missing:?}");
    assert!(missing.iter().all(|&k| !rec.frames[k].imu_valid[2]));
    assert_eq!(rec.gaps.len(), 1);
    assert_eq!(rec.gaps[0].frames as usize, missing.len());
    assert_eq!(rec.gaps[0].frame as usize, missing[0]);
    assert!(
        rec.gaps[0]
            .what
            .starts_with("lk missing: no sample in LTibia.csv")
    );
}
