#![cfg(feature = "app")]
//! `ultrapose render` without a display: the MP4 it writes is what ffprobe (Debian's ffmpeg)
//! calls H.264 with the recording's frame count and duration, and a frame ffmpeg decodes from it
//! looks like the app's own viewport at that frame (colour histograms compared).

mod common;

use egui_kittest::Harness;
use std::path::{Path, PathBuf};
use std::process::Command;
use ultrapose::app::{AppOptions, UltraposeApp};

/// ffprobe and ffmpeg, or `None` (said) where they are not installed, unless they are required.
fn ffmpeg_tools() -> Option<()> {
    let have = ["ffprobe", "ffmpeg"].iter().all(|t| {
        Command::new(t)
            .arg("-version")
            .output()
            .is_ok_and(|o| o.status.success())
    });
    if !have {
        assert!(
            std::env::var_os("ULTRAPOSE_REQUIRE_TOOLS").is_none(),
            "ffprobe and ffmpeg are required (ULTRAPOSE_REQUIRE_TOOLS is set)"
        );
        eprintln!("skipped: ffprobe/ffmpeg not installed (apt install ffmpeg)");
    }
    have.then_some(())
}

fn render(out: &Path, extra: &[&str]) -> String {
    let mut args = vec![
        "render",
        "recordings/demo.mcap",
        "-o",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let out = Command::new(env!("CARGO_BIN_EXE_ultrapose"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(&args)
        // no display: the render must not need one
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// `ffprobe`'s `codec,frames,duration` of the first video stream.
fn probe(file: &Path) -> (String, usize, f64) {
    let out = Command::new("ffprobe")
        .args(["-v", "error", "-select_streams", "v:0", "-count_frames"])
        .args(["-show_entries", "stream=codec_name,nb_read_frames,duration"])
        .args(["-of", "default=noprint_wrappers=1"])
        .arg(file)
        .output()
        .unwrap();
    let text = String::from_utf8(out.stdout).unwrap();
    let field = |k: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix(&format!("{k}=")))
            .unwrap_or_else(|| panic!("no {k} in {text}"))
            .to_string()
    };
    (
        field("codec_name"),
        field("nb_read_frames").parse().unwrap(),
        field("duration").parse().unwrap(),
    )
}

/// Frame `k` of a video, decoded by ffmpeg.
fn decode_frame(video: &Path, k: usize, png: &Path) -> image::RgbaImage {
    let status = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-i"])
        .arg(video)
        .args(["-vf", &format!("select=eq(n\\,{k})"), "-vframes", "1"])
        .arg(png)
        .status()
        .unwrap();
    assert!(status.success());
    image::open(png).unwrap().to_rgba8()
}

/// Normalised histogram of 4 levels per channel (64 bins).
fn histogram(img: &image::RgbaImage) -> Vec<f64> {
    let mut h = vec![0.0; 64];
    for p in img.pixels() {
        let b = |c: u8| (c / 64) as usize;
        h[b(p[0]) * 16 + b(p[1]) * 4 + b(p[2])] += 1.0;
    }
    let n = (img.width() * img.height()) as f64;
    h.iter_mut().for_each(|x| *x /= n);
    h
}

#[test]
fn the_demo_renders_to_an_h264_mp4_without_a_display() {
    if ffmpeg_tools().is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo.mp4");
    let printed = render(&out, &["--size", "640x360"]);
    assert!(
        printed.contains("611 frames") && printed.contains("ms/frame"),
        "{printed}"
    );
    let (codec, frames, duration) = probe(&out);
    assert_eq!(codec, "h264");
    assert_eq!(frames, 611, "the recording's frame count");
    assert!((duration - 611.0 / 60.0).abs() < 1.0 / 60.0, "{duration} s");
}

#[test]
fn a_video_frame_looks_like_the_apps_viewport() {
    if ffmpeg_tools().is_none() {
        return;
    }
    // the app at frame 240, as it opens the demo (its stored prediction)
    let mut h = Harness::builder()
        .with_size([1400.0, 860.0])
        .wgpu()
        .build_eframe(|cc| {
            UltraposeApp::new(
                cc,
                AppOptions {
                    recording: Some(PathBuf::from("recordings/demo.mcap")),
                    model: PathBuf::from(ultrapose::poser::model::DEFAULT_MODEL),
                    frame: Some(240),
                    ..Default::default()
                },
            )
        });
    let start = std::time::Instant::now();
    while !h.state().jobs.idle() || h.state().state.current.is_none() {
        assert!(start.elapsed().as_secs() < 120, "the demo did not open");
        h.step();
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    h.run_steps(3);
    assert_eq!(h.state().state.timeline.frame, 240);
    let rect = h.state().viewport_rect.unwrap();
    let window = h.render().unwrap();
    let ppp = window.width() as f32 / 1400.0;
    let (x, y) = ((rect.left() * ppp) as u32, (rect.top() * ppp) as u32);
    let (w, hgt) = (
        ((rect.width() * ppp) as u32) & !1,
        ((rect.height() * ppp) as u32) & !1,
    );
    let app = image::imageops::crop_imm(&window, x, y, w, hgt).to_image();
    // the same frame rendered to a video of the viewport's size
    let dir = tempfile::tempdir().unwrap();
    let video = dir.path().join("frame.mp4");
    render(
        &video,
        &["--size", &format!("{w}x{hgt}"), "--frames", "240..241"],
    );
    let decoded = decode_frame(&video, 0, &dir.path().join("frame.png"));
    assert_eq!((decoded.width(), decoded.height()), (w, hgt));
    let (a, b) = (histogram(&app), histogram(&decoded));
    let l1: f64 = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).sum();
    eprintln!("colour histogram L1 distance, video frame against the app: {l1:.4}");
    assert!(l1 < 0.1, "histogram distance {l1}");
}

/// `--compare`: a second run of the same recording drawn beside the first; a run of another
/// recording is refused with one line.
#[test]
fn two_runs_render_together() {
    if ffmpeg_tools().is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let other = dir.path().join("lambda0.mcap");
    common::ultrapose_in(
        None,
        &[
            "infer",
            "recordings/demo.mcap",
            "-o",
            other.to_str().unwrap(),
            "--lambda",
            "0",
        ],
    );
    let out = dir.path().join("both.mp4");
    let o = other.to_str().unwrap();
    render(
        &out,
        &["--size", "320x180", "--frames", "0..30", "--compare", o],
    );
    assert_eq!(probe(&out).1, 30);
    let short = dir.path().join("short.mcap");
    common::ultrapose_in(
        None,
        &[
            "synth",
            "tests/data/motion/cmu/bvh_iclone/06/06_01.bvh.gz",
            "-o",
            short.to_str().unwrap(),
            "--seconds",
            "1",
        ],
    );
    let err = Command::new(env!("CARGO_BIN_EXE_ultrapose"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args([
            "render",
            "recordings/demo.mcap",
            "-o",
            out.to_str().unwrap(),
        ])
        .args(["--compare", short.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!err.status.success());
    let msg = String::from_utf8_lossy(&err.stderr);
    assert!(msg.contains("not a run of the same recording"), "{msg}");
}
