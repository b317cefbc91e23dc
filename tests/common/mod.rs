//! Helpers shared by the integration tests (each test crate uses some of them).
#![allow(dead_code)]

pub mod smpl;

use std::process::Command;

/// Runs a Python check script; `Ok(false)` when Python or its modules are missing here.
pub fn python(script: &str, args: &[&str], modules: &[&str]) -> bool {
    let probe = format!("import {}", modules.join(", "));
    let have = Command::new("python3")
        .args(["-c", &probe])
        .output()
        .is_ok_and(|o| o.status.success());
    if !have {
        assert!(
            std::env::var_os("ULTRAPOSE_REQUIRE_TOOLS").is_none(),
            "python3 with {modules:?} is required (ULTRAPOSE_REQUIRE_TOOLS is set)"
        );
        eprintln!("skipped: python3 with {modules:?} not installed (run .ci/run to install)");
        return false;
    }
    let out = Command::new("python3")
        .arg(script)
        .args(args)
        .output()
        .unwrap();
    eprintln!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "{script} failed");
    true
}

/// A motion clip kept in `tests/data/motion` (CMU clips, some cut short; see `ATTRIBUTION.md`).
pub fn fixture(rel: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/motion")
        .join(rel)
}

/// A path in the whole mocap corpus (`../shared/motion`, beside a development checkout; a user's
/// clone does not have it). `None`, said plainly, when the corpus is absent, unless
/// ULTRAPOSE_REQUIRE_CORPUS is set (CI), where its absence fails the test.
pub fn corpus(rel: &str) -> Option<std::path::PathBuf> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/motion");
    if root.is_dir() {
        return Some(root.join(rel));
    }
    assert!(
        std::env::var_os("ULTRAPOSE_REQUIRE_CORPUS").is_none(),
        "the mocap corpus {} is required (ULTRAPOSE_REQUIRE_CORPUS is set)",
        root.display()
    );
    eprintln!(
        "skipped: the mocap corpus ({}) is not beside this checkout",
        root.display()
    );
    None
}
