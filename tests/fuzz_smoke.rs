//! CI's short run of every fuzz target (the long campaign is `cargo fuzz run`, see `fuzz/README.md`):
//! the committed seeds, each also mutated a few thousand ways (bit flips, cuts, splices), must go
//! through the parsers without a panic.

use rand::{Rng, SeedableRng};
use std::path::Path;
#[path = "../fuzz/targets.rs"]
mod targets;
use targets::TARGETS;

fn mutate(rng: &mut impl Rng, seed: &[u8]) -> Vec<u8> {
    let mut b = seed.to_vec();
    for _ in 0..rng.random_range(1..6) {
        match rng.random_range(0..4) {
            0 if !b.is_empty() => {
                let k = rng.random_range(0..b.len());
                b[k] ^= 1 << rng.random_range(0..8);
            }
            1 if !b.is_empty() => {
                let k = rng.random_range(0..b.len());
                b.truncate(k);
            }
            2 => {
                let k = rng.random_range(0..=b.len());
                let extra: Vec<u8> = (0..rng.random_range(1..16)).map(|_| rng.random()).collect();
                b.splice(k..k, extra);
            }
            _ if !b.is_empty() => {
                // a byte set to an extreme value (lengths, counts)
                let k = rng.random_range(0..b.len());
                b[k] = [0u8, 0x7f, 0x80, 0xff][rng.random_range(0..4)];
            }
            _ => {}
        }
    }
    b
}

#[test]
fn every_fuzz_target_survives_its_seeds_and_their_mutations() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(2026);
    for (name, target) in TARGETS {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("fuzz/corpus")
            .join(name);
        let seeds: Vec<Vec<u8>> = std::fs::read_dir(&dir)
            .unwrap()
            .flatten()
            .map(|e| std::fs::read(e.path()).unwrap())
            .collect();
        assert!(!seeds.is_empty(), "{name}: no seeds in {}", dir.display());
        let runs = if ["bvh", "asf_amc", "recording", "research_pickle"].contains(&name) {
            300
        } else {
            3000
        };
        for s in &seeds {
            target(s);
            for _ in 0..runs {
                target(&mutate(&mut rng, s));
            }
        }
    }
}

/// Inputs the fuzzer found that once crashed a parser; each must now fail cleanly.
#[test]
fn fuzzer_findings_stay_fixed() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/fuzz");
    // an MCAP header whose string length claims 4 GB (the reader used to reserve it)
    let data = std::fs::read(dir.join("recording-oom-string-length.mcap")).unwrap();
    let err = ultrapose::record::collector::read_recording_from(
        std::io::Cursor::new(&data[..]),
        Path::new("x.mcap"),
    )
    .unwrap_err()
    .to_string();
    assert!(err.starts_with("x.mcap: not a readable recording"), "{err}");
    // a DW3000 line that is only its prefix (used to index past the fields)
    targets::dw3000_line(b"Interval:");
}

/// The same run under a 4 GB address-space limit (`ulimit -v 4000000`), in a child of this test
/// binary: an input that allocates past what its bytes hold aborts the child and fails here.
#[test]
fn every_fuzz_target_runs_within_a_memory_cap() {
    if std::env::var_os("ULTRAPOSE_FUZZ_CAPPED").is_some() {
        return; // the child: it runs the smoke test alone
    }
    let exe = std::env::current_exe().unwrap();
    let out = std::process::Command::new("sh")
        .arg("-c")
        .arg(format!(
            "ulimit -v 4000000 && exec '{}' --exact every_fuzz_target_survives_its_seeds_and_their_mutations",
            exe.display()
        ))
        .env("ULTRAPOSE_FUZZ_CAPPED", "1")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("1 passed"));
}
