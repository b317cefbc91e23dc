//! `export` and `infer` killed at random moments (SIGKILL, as a crash or `kill -9` would): the
//! final names hold a complete file or none, never a truncated one; the next run replaces what a
//! killed one left beside them.

use rand::{Rng, SeedableRng};
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

/// Runs `args` once to time it, then `kills` times killed at a random moment of that time;
/// after each kill `check` sees the output folder.
fn kill_at_random(args: &[&str], kills: usize, seed: u64, check: impl Fn(usize)) {
    let bin = env!("CARGO_BIN_EXE_ultrapose");
    let start = Instant::now();
    let ok = Command::new(bin).args(args).output().unwrap();
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let whole = start.elapsed();
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    for k in 0..kills {
        let mut child = Command::new(bin)
            .args(args)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(whole.mul_f64(rng.random_range(0.05..1.0)));
        child.kill().unwrap();
        child.wait().unwrap();
        check(k);
    }
}

/// A BVH whose header's frame count matches the frame lines that follow.
fn complete_bvh(p: &Path) -> bool {
    let text = std::fs::read_to_string(p).unwrap();
    let Some(motion) = text.split("Frame Time:").nth(1) else {
        return false;
    };
    let frames: usize = text
        .split("Frames:")
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    let lines = motion
        .lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .count();
    frames > 0 && lines == frames
}

#[test]
fn export_killed_anywhere_leaves_a_whole_file_or_none() {
    let dir = tempfile::tempdir().unwrap();
    let bvh = dir.path().join("demo.bvh");
    let npz = dir.path().join("demo.npz");
    let csv = dir.path().join("demo");
    let args = [
        "export",
        "recordings/demo.mcap",
        "--bvh",
        bvh.to_str().unwrap(),
        "--npz",
        npz.to_str().unwrap(),
        "--csv",
        csv.to_str().unwrap(),
    ];
    kill_at_random(&args, 20, 7, |k| {
        if bvh.exists() {
            assert!(
                complete_bvh(&bvh),
                "kill {k}: a truncated BVH under its name"
            );
        }
        if npz.exists() {
            let mut f = ultrapose::body::npz::Npz::open(&npz).unwrap();
            assert!(f.array("poses").is_ok(), "kill {k}: a broken npz");
        }
        for part in ["demo_joints.csv", "demo_sensors.csv"] {
            let p = dir.path().join(part);
            if p.exists() {
                let text = std::fs::read_to_string(&p).unwrap();
                assert!(text.ends_with('\n'), "kill {k}: {part} cut mid-line");
            }
        }
    });
    // the next run replaces what the killed ones left
    let out = Command::new(env!("CARGO_BIN_EXE_ultrapose"))
        .args(args)
        .output()
        .unwrap();
    assert!(out.status.success());
    let left: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().ends_with(".partial"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
    assert!(complete_bvh(&bvh));
}

#[test]
fn infer_killed_anywhere_leaves_the_old_output_or_a_whole_one() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("posed.mcap");
    let args = [
        "infer",
        "recordings/demo.mcap",
        "-o",
        out.to_str().unwrap(),
        "--steps",
        "2",
    ];
    kill_at_random(&args, 20, 11, |k| {
        // the first run's output stays readable whole until a run completes
        let (rec, report) = ultrapose::record::read_recording(&out).unwrap();
        assert!(
            !report.truncated,
            "kill {k}: a cut-off recording under its name"
        );
        assert!(rec.prediction.is_some());
    });
    std::thread::sleep(Duration::from_millis(10));
}
