//! Bad input reaches the user as one line that names the file and what is wrong, with a non-zero
//! exit and no panic.

mod common;

use std::path::Path;
use std::process::Command;

fn run(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_ultrapose"))
        .args(args)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr).trim().to_string();
    assert!(!err.contains("panicked"), "{err}");
    (out.status.success(), err)
}

fn expect_error(args: &[&str], file: &Path, what: &str) {
    let (ok, err) = run(args);
    assert!(!ok, "{args:?} should fail");
    assert_eq!(err.lines().count(), 1, "one line: {err}");
    assert!(
        err.contains(&file.display().to_string()),
        "names the file: {err}"
    );
    assert!(err.contains(what), "says '{what}': {err}");
}

const BVH: &str = "HIERARCHY\nROOT hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n JOINT knee\n {\n  OFFSET 0 -1 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n  End Site\n  {\n   OFFSET 0 -1 0\n  }\n }\n}\nMOTION\nFrames: 2\nFrame Time: 0.0333333\n0 1 0 0 0 0 0 0 0\n1 1 0 90 0 0 0 0 0\n";

#[test]
fn bad_motion_files_fail_with_one_clear_line() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    // truncated BVH
    let real = ultrapose::motion_io::read_bytes(&common::fixture("cmu/bvh_iclone/06/06_01.bvh.gz"))
        .unwrap();
    std::fs::write(p("cut.bvh"), &real[..real.len() * 2 / 3]).unwrap();
    expect_error(
        &["import", p("cut.bvh").to_str().unwrap()],
        &p("cut.bvh"),
        "truncated",
    );
    // NaN in a file
    std::fs::write(p("nan.bvh"), BVH.replace("1 1 0 90", "1 NaN 0 90")).unwrap();
    expect_error(
        &["import", p("nan.bvh").to_str().unwrap()],
        &p("nan.bvh"),
        "not a finite number",
    );
    // wrong frame rate
    std::fs::write(p("rate.bvh"), BVH.replace("0.0333333", "-0.01")).unwrap();
    expect_error(
        &["import", p("rate.bvh").to_str().unwrap()],
        &p("rate.bvh"),
        "frame time",
    );
    std::fs::write(p("ok.bvh"), BVH).unwrap();
    expect_error(
        &["import", p("ok.bvh").to_str().unwrap(), "--fps", "5000"],
        &p("ok.bvh"),
        "frame rate 5000",
    );
    // unknown joint names (a valid BVH of a rig nobody maps)
    expect_error(
        &["import", p("ok.bvh").to_str().unwrap()],
        &p("ok.bvh"),
        "unknown skeleton",
    );
    // AMC without its ASF
    std::fs::create_dir_all(p("lonely")).unwrap();
    std::fs::write(
        p("lonely/77_01.amc"),
        ":FULLY-SPECIFIED\n:DEGREES\n1\nroot 0 0 0 0 0 0\n",
    )
    .unwrap();
    expect_error(
        &["import", p("lonely/77_01.amc").to_str().unwrap()],
        &p("lonely/77_01.amc"),
        "no skeleton",
    );
    // not a motion file at all
    std::fs::write(p("notes.txt"), "hello").unwrap();
    expect_error(
        &["import", p("notes.txt").to_str().unwrap()],
        &p("notes.txt"),
        "unsupported file type",
    );
    // a missing file
    expect_error(
        &["import", p("missing.bvh").to_str().unwrap()],
        &p("missing.bvh"),
        "cannot read",
    );
    // a recording that is not one
    std::fs::write(p("fake.mcap"), "not mcap").unwrap();
    expect_error(
        &["info", p("fake.mcap").to_str().unwrap()],
        &p("fake.mcap"),
        "not a readable recording",
    );
    // a bad noise model name
    let (ok, err) = run(&[
        "synth",
        p("ok.bvh").to_str().unwrap(),
        "--noise",
        "fog",
        "-o",
        p("x.mcap").to_str().unwrap(),
    ]);
    assert!(!ok && err.contains("unknown noise model 'fog'"), "{err}");
}

#[test]
fn info_on_the_demo_recording_prints_its_frames_and_duration() {
    let out = Command::new(env!("CARGO_BIN_EXE_ultrapose"))
        .args(["info", "recordings/demo.mcap"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    let (rec, _) = ultrapose::record::read_recording(Path::new("recordings/demo.mcap")).unwrap();
    let want = format!(
        "frames      {} ({:.2} s at 60 fps)",
        rec.frames.len(),
        rec.duration_s()
    );
    assert!(text.contains(&want), "{want} in:\n{text}");
    assert!(text.contains("/world/gt/skeleton") && text.contains("foxglove.SceneUpdate"));
}

#[test]
fn amass_npz_export_imports_back() {
    use ultrapose::body::rotation::angle_between;
    let dir = tempfile::tempdir().unwrap();
    let (rec, _) = ultrapose::record::read_recording(Path::new("recordings/demo.mcap")).unwrap();
    let gt = rec.ground_truth.unwrap().slice(0..120);
    let npz = dir.path().join("walk.npz");
    ultrapose::record::export::write_amass_npz(&npz, &gt, false).unwrap();
    let back = ultrapose::motion_io::import(&npz, &Default::default())
        .unwrap()
        .motion;
    assert_eq!(back.len(), gt.len());
    for f in 0..gt.len() {
        for j in 0..24 {
            let a = angle_between(back.local_rot[f][j], gt.local_rot[f][j]);
            assert!(
                a < 1e-3,
                "frame {f} joint {j}: {a} rad, {:?} vs {:?}",
                back.local_rot[f][j],
                gt.local_rot[f][j]
            );
        }
        // the importer puts feet on the floor: only the height may shift, by one constant
        let d = back.root[f] - gt.root[f];
        assert!(d.x.abs() < 1e-4 && d.z.abs() < 1e-4);
        assert!((d.y - (back.root[0] - gt.root[0]).y).abs() < 1e-4);
    }
}

#[test]
fn bad_sensor_files_fail_with_one_clear_line() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.mcap");
    let real = common::real_fixture("xsens-dot/Pelvis_20210820_202113_836.csv");
    let text = std::fs::read_to_string(&real).unwrap();
    let p = |n: &str, body: String| {
        let f = dir.path().join(n);
        std::fs::write(&f, body).unwrap();
        f
    };
    let import = |f: &Path| {
        vec![
            "import-sensors".to_string(),
            f.display().to_string(),
            "-o".into(),
            out.display().to_string(),
        ]
    };
    let check = |f: &Path, what: &str| {
        let a = import(f);
        expect_error(&a.iter().map(String::as_str).collect::<Vec<_>>(), f, what);
    };
    let f = p("Pelvis_cut.csv", text.replace("FreeAcc_Y", "Free_Y"));
    check(&f, "no acceleration (FreeAcc_X…Z or Acc_X…Z) column");
    let f = p(
        "Pelvis_rate.csv",
        text.replace("OutputRate:,60Hz", "OutputRate:,120Hz"),
    );
    check(&f, "states 120 Hz but its samples are 16.7 ms apart");
    let f = p("notes.txt", "hello\n".into());
    check(&f, "neither an Xsens DOT CSV export");
    // one row: no frame of time (it used to say the file was not recorded with itself)
    let column_line = text.find("PacketCounter").unwrap();
    let first_row = text[column_line..]
        .lines()
        .take(2)
        .collect::<Vec<_>>()
        .join("\n");
    let f = p(
        "Pelvis_one.csv",
        format!("{}{first_row}\n", &text[..column_line]),
    );
    check(&f, "1 sample spanning less than one 60 Hz frame");
    assert!(!out.exists(), "nothing written on a refused import");
    // a locale that writes `sep=;` and decimal commas reads as the comma file does
    let semicolons: String = text
        .lines()
        .map(|l| {
            if l.starts_with("sep=") {
                "sep=;".to_string()
            } else {
                l.replace(',', ";").replace('.', ",")
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    let f = p("Pelvis_semicolon.csv", semicolons);
    let (ok, err) = run(&import(&f).iter().map(String::as_str).collect::<Vec<_>>());
    assert!(ok, "{err}");
    let (a, _) = ultrapose::record::read_recording(&out).unwrap();
    let b = dir.path().join("comma.mcap");
    let (ok, err) = run(&[
        "import-sensors",
        real.to_str().unwrap(),
        "-o",
        b.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let (b, _) = ultrapose::record::read_recording(&b).unwrap();
    assert_eq!(a.frames, b.frames);
    std::fs::remove_file(&out).unwrap();
}
