//! Hostile files, each built from the bytes the red-team report gives, read by the real binary
//! under a 4 GB address-space limit (`ulimit -v 4000000`): each fails with exit code 1 and one
//! line that names the limit or the field it broke; none aborts.

mod common;

use std::io::Write;
use std::path::Path;
use std::process::Command;

/// `ultrapose ARGS` under the memory limit: (exit code, stdout, stderr).
fn run_capped(args: &[&str]) -> (i32, String, String) {
    let bin = env!("CARGO_BIN_EXE_ultrapose");
    let quoted: Vec<String> = args.iter().map(|a| format!("'{a}'")).collect();
    let out = Command::new("sh")
        .arg("-c")
        .arg(format!(
            "ulimit -v 4000000 && exec '{bin}' {}",
            quoted.join(" ")
        ))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr).trim().to_string();
    assert!(!err.contains("panicked"), "{err}");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        err,
    )
}

/// The file fails with exit 1 and one line that names it and says `what`.
fn refused(args: &[&str], file: &Path, what: &str) {
    let (code, _, err) = run_capped(args);
    assert_eq!(code, 1, "{args:?}: {err}");
    assert_eq!(err.lines().count(), 1, "one line: {err}");
    assert!(
        err.contains(&file.display().to_string()),
        "names the file: {err}"
    );
    assert!(err.contains(what), "says '{what}': {err}");
}

fn import(file: &Path, what: &str) {
    refused(&["import", file.to_str().unwrap()], file, what);
}

fn gzip(bytes: impl Fn(&mut dyn Write)) -> Vec<u8> {
    let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    bytes(&mut gz);
    gz.finish().unwrap()
}

/// Writes a gigabyte and a bit of zeros.
fn a_gigabyte_of_zeros(w: &mut dyn Write) {
    let block = vec![0u8; 1 << 20];
    for _ in 0..1100 {
        w.write_all(&block).unwrap();
    }
}

#[test]
fn motion_files_that_ask_for_more_than_their_bytes_hold_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    // 127 bytes: a skeleton without channels and a billion frames
    let bvh = "HIERARCHY\nROOT hips\n{\n OFFSET 0 0 0\n CHANNELS 0\n End Site\n {\n  OFFSET 0 1 0\n }\n}\nMOTION\nFrames: 999999999\nFrame Time: 0.0083333\n";
    std::fs::write(p("no-channels.bvh"), bvh).unwrap();
    import(&p("no-channels.bvh"), "joint-frames");
    std::fs::write(p("no-channels-1.bvh"), bvh.replace("999999999", "1")).unwrap();
    import(&p("no-channels-1.bvh"), "no channels");
    // ten thousand joints and a million frames
    let mut many = String::from("HIERARCHY\nROOT hips\n{\n OFFSET 0 0 0\n CHANNELS 1 Xposition\n");
    for j in 0..10_000 {
        many += &format!(
            " JOINT j{j}\n {{\n  OFFSET 0 1 0\n  CHANNELS 0\n  End Site\n  {{\n   OFFSET 0 1 0\n  }}\n }}\n"
        );
    }
    many += "}\nMOTION\nFrames: 1000000\nFrame Time: 0.0083333\n";
    std::fs::write(p("many.bvh"), &many).unwrap();
    import(&p("many.bvh"), "the limit on joints");
    // an ASF of ten thousand bones
    let mut asf = String::from(
        ":version 1.10\n:name big\n:units\n  angle deg\n:root\n  order TX TY TZ RX RY RZ\n  axis XYZ\n  position 0 0 0\n  orientation 0 0 0\n:bonedata\n",
    );
    for b in 0..10_000 {
        asf += &format!(
            "  begin\n    id {b}\n    name b{b}\n    direction 0 1 0\n    length 1\n    axis 0 0 0 XYZ\n    dof rx\n    limits (-180 180)\n  end\n"
        );
    }
    asf += ":hierarchy\n  begin\n    root b0\n  end\n";
    std::fs::write(p("big.asf"), asf).unwrap();
    let mut amc = String::from(":FULLY-SPECIFIED\n:DEGREES\n");
    for f in 1..=100_000 {
        amc += &format!("{f}\nroot 0 0 0 0 0 0\n");
    }
    std::fs::write(p("big.amc"), amc).unwrap();
    let amc = p("big.amc");
    refused(
        &[
            "import",
            amc.to_str().unwrap(),
            "--asf",
            p("big.asf").to_str().unwrap(),
        ],
        &p("big.asf"),
        "the limit on joints",
    );
    // a gzip that inflates past the limit
    std::fs::write(p("bomb.bvh.gz"), gzip(a_gigabyte_of_zeros)).unwrap();
    import(&p("bomb.bvh.gz"), "the most a compressed file may hold");
}

#[test]
fn archives_and_pickles_that_inflate_or_nest_without_bound_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    // an AMASS npz whose `poses` member inflates past the limit
    let mut zip = zip::ZipWriter::new(std::fs::File::create(p("bomb.npz")).unwrap());
    let deflated = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated)
        .large_file(true);
    zip.start_file("poses.npy", deflated).unwrap();
    a_gigabyte_of_zeros(&mut zip);
    zip.finish().unwrap();
    import(&p("bomb.npz"), "the most a compressed file may hold");
    // a processed .pt split whose pickle member does the same
    let mut zip = zip::ZipWriter::new(std::fs::File::create(p("bomb.pt")).unwrap());
    zip.start_file("bomb/data.pkl", deflated).unwrap();
    a_gigabyte_of_zeros(&mut zip);
    zip.finish().unwrap();
    let out = p("out.mcap");
    let dataset = |file: &Path, format: &str| {
        vec![
            "import-dataset".to_string(),
            file.display().to_string(),
            "--format".into(),
            format.into(),
            "-o".into(),
            out.display().to_string(),
        ]
    };
    let args = dataset(&p("bomb.pt"), "processed-pt");
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    refused(&args, &p("bomb.pt"), "the most a compressed file may hold");
    // 100 000 nested lists, tuples and dicts (about 200 KB each)
    let n = 100_000;
    let lists = [
        b"\x80\x02".repeat(1),
        b"]".repeat(n),
        b"a".repeat(n - 1),
        b".".to_vec(),
    ]
    .concat();
    let tuples = [b"\x80\x02)".to_vec(), b"\x85".repeat(n), b".".to_vec()].concat();
    let dicts = [
        b"\x80\x02}".to_vec(),
        b"K\x01}".repeat(n),
        b"s".repeat(n),
        b".".to_vec(),
    ]
    .concat();
    for (name, bytes) in [("lists", lists), ("tuples", tuples), ("dicts", dicts)] {
        let f = p(&format!("{name}.pkl"));
        std::fs::write(&f, bytes).unwrap();
        let args = dataset(&f, "dip-imu");
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        refused(&args, &f, "the limit on nesting");
    }
    assert!(!out.exists(), "no output from a refused input");
}

/// Item 4's importer half and item 5's long file: a DOT export with accelerations of 3e38 and
/// 1e39 imports with those samples missing and counted (the recording holds nothing
/// non-finite); one of a million rows imports within the memory limit.
#[test]
fn sensor_files_with_overflowing_values_or_a_million_rows_import_within_bounds() {
    let dir = tempfile::tempdir().unwrap();
    let real = common::real_fixture("xsens-dot/Pelvis_20210820_202113_836.csv");
    let text = std::fs::read_to_string(&real).unwrap();
    let header_end = text.find("PacketCounter").unwrap();
    let (head, body) = text.split_at(header_end);
    let mut rows: Vec<String> = body.lines().map(str::to_owned).collect();
    for (k, v) in [(10, "3e38"), (20, "1e39")] {
        let mut fields: Vec<String> = rows[k].split(',').map(str::to_owned).collect();
        fields[6] = v.into();
        rows[k] = fields.join(",");
    }
    let file = dir.path().join("Pelvis_overflow.csv");
    std::fs::write(&file, format!("{head}{}\n", rows.join("\n"))).unwrap();
    let out = dir.path().join("overflow.mcap");
    let stdout = import_sensors(&file, &out);
    assert!(
        stdout.contains("2 not a rotation or an acceleration"),
        "{stdout}"
    );
    let (rec, _) = ultrapose::record::read_recording(&out).unwrap();
    assert!(
        rec.frames
            .iter()
            .all(|f| f.acc.iter().all(|a| a.is_finite()))
    );

    // a million rows: the first row's values, counters counting on
    let first: Vec<&str> = rows[1].split(',').collect();
    let mut long = String::from(head);
    long += rows[0].as_str();
    long.push('\n');
    for k in 0..1_000_000u64 {
        let tick = 1_000_000 + k * 16_667;
        long += &format!(
            "{},{},{}\n",
            k % 65_536,
            tick % (1 << 32),
            first[2..].join(",")
        );
    }
    let file = dir.path().join("Pelvis_long.csv");
    std::fs::write(&file, long).unwrap();
    let stdout = import_sensors(&file, &dir.path().join("long.mcap"));
    assert!(stdout.contains("1000000 samples"), "{stdout}");
}

/// `import-sensors FILE -o OUT` under the memory limit, which succeeds: what it printed.
fn import_sensors(file: &Path, out: &Path) -> String {
    let (code, stdout, err) = run_capped(&[
        "import-sensors",
        file.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    stdout
}
