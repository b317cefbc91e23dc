//! A live session logged to Rerun as it poses, checked by the real Rerun tool: a Rerun server
//! (`rerun --save`) receives what `live --rerun connect=…` sends while the demo is replayed into
//! it; what it saved, made a complete file by `rerun rrd merge`, passes `rerun rrd verify` and
//! holds a predicted skeleton for every frame the session logged, and its sensor estimates.

mod common;

use std::os::unix::process::CommandExt;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn rerun(args: &[&str]) -> String {
    let out = Command::new("rerun").args(args).output().unwrap();
    assert!(
        out.status.success(),
        "rerun {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn a_rerun_server_receives_every_frame_a_live_session_logs() {
    if !common::has_python(&["rerun"]) {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let received = dir.path().join("received.rrd");
    let grpc = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    // in a group of its own: `rerun` is a wrapper that starts the server as its child
    let mut server = Command::new("rerun")
        .args(["--port", &grpc.to_string(), "--save"])
        .arg(&received)
        .stderr(Stdio::null())
        .process_group(0)
        .spawn()
        .unwrap();
    let start = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", grpc)).is_err() {
        assert!(start.elapsed() < Duration::from_secs(30), "no Rerun server");
        std::thread::sleep(Duration::from_millis(100));
    }
    let url = format!("connect=rerun+http://127.0.0.1:{grpc}/proxy");
    let printed = common::live_session_on_the_demo(&["--rerun", &url]);
    let logged = common::count_on_line(&printed, "logged ") as usize;
    assert!(logged > 250, "{logged} frames");
    // the server has written what it received once the session has flushed and gone; stopped,
    // its file lacks only the footer, which `rrd merge` writes
    std::thread::sleep(Duration::from_secs(1));
    // SAFETY: a signal to the process group of the child we started
    unsafe { libc::kill(-(server.id() as libc::pid_t), libc::SIGTERM) };
    server.wait().unwrap();
    let merged = dir.path().join("merged.rrd");
    rerun(&[
        "rrd",
        "merge",
        received.to_str().unwrap(),
        "-o",
        merged.to_str().unwrap(),
    ]);
    rerun(&["rrd", "verify", merged.to_str().unwrap()]);
    let printed = rerun(&[
        "rrd",
        "print",
        "--entity",
        "/world/pred/skeleton",
        merged.to_str().unwrap(),
    ]);
    let rows: usize = printed
        .lines()
        .filter(|l| l.starts_with("Chunk(") && l.contains("/world/pred/skeleton"))
        .map(|l| {
            let (_, after) = l.split_once(" with ").unwrap();
            after
                .split_whitespace()
                .next()
                .unwrap()
                .parse::<usize>()
                .unwrap()
        })
        .sum();
    assert_eq!(rows, logged, "a predicted skeleton for every frame logged");
    // and the session's estimates of its sensors, as they came
    let noise = "/plots/estimates/pair_noise_cm/head-root";
    let printed = rerun(&["rrd", "print", "--entity", noise, merged.to_str().unwrap()]);
    assert!(
        printed
            .lines()
            .any(|l| l.starts_with("Chunk(") && l.contains(noise)),
        "no {noise} in {printed}"
    );
}
