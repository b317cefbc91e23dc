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
