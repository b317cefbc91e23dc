//! A live session logged to Rerun as it poses, checked by the real Rerun tool: a Rerun server
//! (`rerun --save`) receives what `live --rerun connect=…` sends while the demo is replayed into
//! it; what it saved, made a complete file by `rerun rrd merge`, passes `rerun rrd verify` and
//! holds a predicted skeleton for every frame the session logged.

mod common;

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
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let received = dir.path().join("received.rrd");
    let grpc = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let mut server = Command::new("rerun")
        .args(["--port", &grpc.to_string(), "--save"])
        .arg(&received)
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", grpc)).is_err() {
        assert!(start.elapsed() < Duration::from_secs(30), "no Rerun server");
        std::thread::sleep(Duration::from_millis(100));
    }
    let live = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap();
    let session = Command::new(env!("CARGO_BIN_EXE_ultrapose"))
        .current_dir(root)
        .args(["live", "--idle-timeout", "1.5", "--duration", "60"])
        .args(["--listen", &live.to_string()])
        .args([
            "--rerun",
            &format!("connect=rerun+http://127.0.0.1:{grpc}/proxy"),
        ])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));
    common::ultrapose_in(
        None,
        &[
            "replay",
            "recordings/demo.mcap",
            "--to",
            &live.to_string(),
            "--rate",
            "2",
        ],
    );
    let out = session.wait_with_output().unwrap();
    let printed = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{printed}");
    let line = printed
        .lines()
        .find(|l| l.starts_with("logged "))
        .unwrap_or_else(|| panic!("no Rerun summary in {printed}"));
    eprintln!("{line}");
    let logged: usize = line.split_whitespace().nth(1).unwrap().parse().unwrap();
    assert!(logged > 250, "{line}");
    // the server writes its file out when interrupted, as a user stops it
    std::thread::sleep(Duration::from_secs(1));
    // SAFETY: a signal to the child we started
    unsafe { libc::kill(server.id() as libc::pid_t, libc::SIGINT) };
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
}
