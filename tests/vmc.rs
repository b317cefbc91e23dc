//! Live VMC output checked by a real OSC parser: python-osc (`.ci/check_vmc.py`) receives what a
//! live session sends while the demo is replayed into it, one VMC bundle per posed frame.

mod common;

use std::process::{Command, Stdio};

fn free_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

#[test]
fn python_osc_receives_one_vmc_bundle_per_posed_frame_of_a_replayed_session() {
    if !common::has_python(&["pythonosc"]) {
        return;
    }
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let summary = dir.path().join("vmc.json");
    let (vmc, live) = (free_port(), free_port());
    let receiver = Command::new("python3")
        .current_dir(root)
        .args([
            ".ci/check_vmc.py",
            "--port",
            &vmc.to_string(),
            "--idle",
            "2",
        ])
        .arg("--out")
        .arg(&summary)
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(500));
    let session = Command::new(env!("CARGO_BIN_EXE_ultrapose"))
        .current_dir(root)
        .args(["live", "--idle-timeout", "1.5", "--duration", "60"])
        .args(["--listen", &format!("127.0.0.1:{live}")])
        .args(["--vmc", &format!("127.0.0.1:{vmc}")])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(500));
    common::ultrapose_in(
        None,
        &[
            "replay",
            "recordings/demo.mcap",
            "--to",
            &format!("127.0.0.1:{live}"),
            "--rate",
            "2",
        ],
    );
    let out = session.wait_with_output().unwrap();
    let printed = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{printed}");
    let line = printed
        .lines()
        .find(|l| l.starts_with("sent ") && l.contains("VMC bundles"))
        .unwrap_or_else(|| panic!("no VMC summary in {printed}"));
    eprintln!("{line}");
    let sent: u64 = line.split_whitespace().nth(1).unwrap().parse().unwrap();
    assert!(receiver.wait_with_output().unwrap().status.success());
    let got: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert!(sent > 250, "{line}");
    assert_eq!(got["bundles"], sent, "one bundle per posed frame");
    let bones = got["bones"].as_array().unwrap();
    assert_eq!(
        bones.len(),
        ultrapose::live::vmc::UNITY_BONES.len(),
        "{got}"
    );
}
