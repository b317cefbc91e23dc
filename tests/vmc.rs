//! Live VMC output checked by a real OSC parser: python-osc (`.ci/check_vmc.py`) receives what a
//! live session sends while the demo is replayed into it, one VMC bundle per posed frame.

mod common;

use std::process::Command;

#[test]
fn python_osc_receives_one_vmc_bundle_per_posed_frame_of_a_replayed_session() {
    if !common::has_python(&["pythonosc"]) {
        return;
    }
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let summary = dir.path().join("vmc.json");
    let vmc = common::free_udp_addr().port();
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
    let printed = common::live_session_on_the_demo(&["--vmc", &format!("127.0.0.1:{vmc}")]);
    let sent = common::count_on_line(&printed, "sent ");
    assert!(receiver.wait_with_output().unwrap().status.success());
    let got: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert!(sent > 250, "{sent} bundles");
    assert_eq!(got["bundles"], sent, "one bundle per posed frame");
    let bones = got["bones"].as_array().unwrap();
    assert_eq!(
        bones.len(),
        ultrapose::live::vmc::UNITY_BONES.len(),
        "{got}"
    );
}
