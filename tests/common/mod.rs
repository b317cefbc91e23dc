//! Helpers shared by the integration tests (each test crate uses some of them).
#![allow(dead_code)]

pub mod smpl;

use std::process::Command;

/// Runs the ultrapose binary with `args` in `dir` (the repository root where `None`); it must
/// succeed. Returns what it printed.
pub fn ultrapose_in(dir: Option<&std::path::Path>, args: &[&str]) -> String {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = Command::new(env!("CARGO_BIN_EXE_ultrapose"))
        .current_dir(dir.unwrap_or(root))
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "ultrapose {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// A loopback UDP address nothing listens on (at the time of asking).
pub fn free_udp_addr() -> std::net::SocketAddr {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
}

/// A session on `listen` recording to `out`, ending a second after the stream.
pub fn recording_session(
    listen: std::net::SocketAddr,
    out: &std::path::Path,
) -> ultrapose::live::session::LiveOptions {
    ultrapose::live::session::LiveOptions {
        listen,
        record: Some(out.to_owned()),
        duration_s: Some(60.0),
        idle_timeout_s: 1.0,
        online: Default::default(),
        calibrate: None,
        fuser: Default::default(),
        status_every_s: 1.0,
        slimevr: None,
        admission: Default::default(),
        without_uwb: None,
    }
}

/// Runs `ultrapose live` with `args` on a free address while the demo is replayed into it at
/// twice real time; the session must succeed. Returns what it printed.
pub fn live_session_on_the_demo(args: &[&str]) -> String {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let listen = free_udp_addr().to_string();
    let session = Command::new(env!("CARGO_BIN_EXE_ultrapose"))
        .current_dir(root)
        .args([
            "live",
            "--idle-timeout",
            "1.5",
            "--duration",
            "60",
            "--listen",
            &listen,
        ])
        .args(args)
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(500));
    let replay = [
        "replay",
        "recordings/demo.mcap",
        "--to",
        &listen,
        "--rate",
        "2",
    ];
    ultrapose_in(None, &replay);
    let out = session.wait_with_output().unwrap();
    let printed = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(out.status.success(), "{printed}");
    printed
}

/// The number after `prefix` on the line of `printed` that starts with it (`sent 303 VMC…`).
pub fn count_on_line(printed: &str, prefix: &str) -> u64 {
    let line = printed
        .lines()
        .find(|l| l.starts_with(prefix))
        .unwrap_or_else(|| panic!("no line starting '{prefix}' in {printed}"));
    eprintln!("{line}");
    line[prefix.len()..]
        .split_whitespace()
        .next()
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no count after '{prefix}' in {line}"))
}

/// Runs a Python check script; `Ok(false)` when Python or its modules are missing here.
pub fn python(script: &str, args: &[&str], modules: &[&str]) -> bool {
    if !has_python(modules) {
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

/// Whether python3 with `modules` is here; where it is not, said, and a failure when
/// ULTRAPOSE_REQUIRE_TOOLS is set (CI).
pub fn has_python(modules: &[&str]) -> bool {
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
    true
}

/// A motion clip kept in `tests/data/motion` (CMU clips, some cut short; see `ATTRIBUTION.md`).
pub fn fixture(rel: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/motion")
        .join(rel)
}

/// `../shared/<folder>` beside a development checkout (a user's clone does not have it), joined
/// with `rel`. `None`, said plainly, when it is absent, unless ULTRAPOSE_REQUIRE_CORPUS is set
/// (CI), where its absence fails the test.
fn shared(folder: &str, what: &str, rel: &str) -> Option<std::path::PathBuf> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared")
        .join(folder);
    if root.is_dir() {
        return Some(root.join(rel));
    }
    assert!(
        std::env::var_os("ULTRAPOSE_REQUIRE_CORPUS").is_none(),
        "{what} {} is required (ULTRAPOSE_REQUIRE_CORPUS is set)",
        root.display()
    );
    eprintln!(
        "skipped: {what} ({}) is not beside this checkout",
        root.display()
    );
    None
}

/// A path in the whole mocap corpus (`../shared/motion`).
pub fn corpus(rel: &str) -> Option<std::path::PathBuf> {
    shared("motion", "the mocap corpus", rel)
}

/// A path in the real sensor files (`../shared/real`).
pub fn shared_real(rel: &str) -> Option<std::path::PathBuf> {
    shared("real", "the real sensor files", rel)
}

/// The chunk records of an MCAP file: (offset of the record, body length, first and last
/// message log time from the chunk header).
pub fn mcap_chunks(bytes: &[u8]) -> Vec<(usize, usize, u64, u64)> {
    let mut out = Vec::new();
    let mut at = 8; // after the magic
    while at + 9 <= bytes.len() {
        let op = bytes[at];
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        let body = &bytes[at + 9..at + 9 + len];
        match op {
            0x06 => out.push((
                at,
                len,
                u64::from_le_bytes(body[..8].try_into().unwrap()),
                u64::from_le_bytes(body[8..16].try_into().unwrap()),
            )),
            0x02 => break,
            _ => {}
        }
        at += 9 + len;
    }
    out
}

/// Flips 50 bytes in the middle of a chunk's compressed records (as `mcap_chunks` lists it).
pub fn damage_chunk(bytes: &mut [u8], (at, len, ..): (usize, usize, u64, u64)) {
    for b in &mut bytes[at + 9 + len / 2..][..50] {
        *b ^= 0xff;
    }
}

/// A real sensor-file fixture kept in `tests/data/real` (see its README).
pub fn real_fixture(rel: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/real")
        .join(rel)
}
