//! `ultrapose render`: a recording's viewport without a window. The app's own scene (the
//! viewport's `recording_scene`) is drawn frame by frame by its wgpu renderer into the same
//! offscreen target, read back, and encoded as H.264 (Cisco's OpenH264, built from source) in an
//! MP4 (the `mp4` crate): no display, no ffmpeg. The violated pairs' text labels, which egui
//! draws over the app's viewport, are not in the video.

use super::camera::OrbitCamera;
use super::render::{Geometry, SceneCallback, SceneRenderer, VIEWPORT_BACKGROUND};
use super::state::{AppState, Arrangement, Opened, RunsShown};
use super::viewport::{Labels, recording_scene};
use anyhow::{Context, bail};
use eframe::egui_wgpu::wgpu;
use std::path::Path;
use std::sync::Arc;

#[derive(Clone, Debug)]
pub struct VideoOptions {
    /// Width and height in pixels (even: the encoder's chroma is subsampled).
    pub size: [u32; 2],
    pub arrangement: Arrangement,
    pub runs: RunsShown,
    /// The first frame and the frame after the last (default: all).
    pub frames: Option<(usize, usize)>,
    /// A second posed recording of the same frames: its prediction drawn as run B.
    pub compare: Option<std::path::PathBuf>,
}

pub struct Rendered {
    pub frames: usize,
    pub seconds: f64,
}

/// A wgpu device without a window: the same adapter the app would take, or a software one.
fn headless_device() -> anyhow::Result<(wgpu::Device, wgpu::Queue)> {
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle());
    let adapter = pollster::block_on(instance.request_adapter(&Default::default()))
        .context("no graphics adapter (a GPU driver, or Mesa's software Vulkan, lavapipe)")?;
    pollster::block_on(adapter.request_device(&Default::default()))
        .context("the graphics adapter gave no device")
}

/// The recording opened as the app opens it, with its stored prediction as the run.
fn open(
    recording: &Path,
    rec: crate::record::Recording,
    opts: &VideoOptions,
) -> anyhow::Result<AppState> {
    let settings = rec.prediction.as_ref().map(|p| p.settings.clone());
    let Some(settings) = settings else {
        bail!(
            "{}: no prediction to draw: pose it first (ultrapose infer {0} -o {0})",
            recording.display()
        );
    };
    let n = rec.frames.len();
    let mut state = AppState::new(settings);
    state.open(Opened::prepare(recording, rec));
    state.view.arrangement = opts.arrangement;
    state.view.runs = opts.runs;
    if let Some(other) = &opts.compare {
        let (rec, _) = crate::record::read_recording(other)?;
        if rec.frames.len() != n {
            bail!(
                "{}: {} frames, where {} has {n}: not a run of the same recording",
                other.display(),
                rec.frames.len(),
                recording.display()
            );
        }
        let run = Opened::prepare(other, rec).into_run();
        let Some(run) = run else {
            bail!("{}: no prediction to compare with", other.display());
        };
        state.previous = Some(run);
        state.view.runs = RunsShown::Both;
    }
    Ok(state)
}

/// `Annex B` NAL units (start codes) of one encoded frame, without their start codes.
fn nal_units(stream: &[u8]) -> impl Iterator<Item = &[u8]> {
    openh264::nal_units(stream).map(|n| {
        let start = n.iter().position(|&b| b != 0).map_or(n.len(), |i| i + 1);
        &n[start.min(n.len())..]
    })
}

/// Renders the recording file `recording` to `out`; `progress(done, total)` after each frame.
pub fn render_video(
    recording: &Path,
    out: &Path,
    opts: &VideoOptions,
    progress: impl FnMut(usize, usize),
) -> anyhow::Result<Rendered> {
    let (rec, _) = crate::record::read_recording(recording)?;
    render_recording(recording, rec, out, opts, progress)
}

/// Renders `rec` (read from, or to be saved as, `path`) to `out`.
pub fn render_recording(
    path: &Path,
    rec: crate::record::Recording,
    out: &Path,
    opts: &VideoOptions,
    mut progress: impl FnMut(usize, usize),
) -> anyhow::Result<Rendered> {
    let [w, h] = opts.size;
    if w % 2 != 0 || h % 2 != 0 || w < 16 || h < 16 {
        bail!("--size {w}x{h}: width and height must be even and at least 16");
    }
    let mut state = open(path, rec, opts)?;
    let n = state.frames();
    let (first, end) = opts.frames.unwrap_or((0, n));
    if first >= end || end > n {
        bail!("frames {first}..{end}: the recording has {n}");
    }
    let fps = state.loaded.as_ref().map_or(60.0, |l| l.fps());
    let (device, queue) = headless_device()?;
    let mut renderer = SceneRenderer::headless(&device);
    let mut camera = OrbitCamera::default();
    let skel = crate::body::Skeleton::smpl_male();
    let sites = crate::body::SensorSites::from_offsets(skel);
    // every frame kept (no rate control that would skip some), quality from the QP range
    let config = openh264::encoder::EncoderConfig::new()
        .max_frame_rate(openh264::encoder::FrameRate::from_hz(fps))
        .rate_control_mode(openh264::encoder::RateControlMode::Off)
        .skip_frames(false);
    let api = openh264::OpenH264API::from_source();
    let mut encoder = openh264::encoder::Encoder::with_api_config(api, config)?;
    let mut mp4 = Mp4Out::new(out, [w, h], fps)?;
    let mut yuv = openh264::formats::YUVBuffer::new(w as usize, h as usize);
    let start = std::time::Instant::now();
    for f in first..end {
        state.timeline.seek(f, n);
        let mut g = Geometry::default();
        recording_scene(&state, &mut camera, &sites, &mut g, &mut Labels::new());
        let scene = SceneCallback {
            geometry: Arc::new(g),
            view_proj: camera.view_proj(w as f32 / h as f32),
            background: VIEWPORT_BACKGROUND,
            size_px: [w, h],
        };
        let rgba = renderer
            .read_frame(&device, &queue, &scene)
            .map_err(|e| anyhow::anyhow!("reading a frame back: {e}"))?;
        yuv.read_rgb(openh264::formats::RgbaSliceU8::new(
            &rgba,
            (w as usize, h as usize),
        ));
        let bits = encoder.encode(&yuv)?.to_vec();
        mp4.frame(&bits)?;
        progress(f + 1 - first, end - first);
    }
    mp4.finish()?;
    Ok(Rendered {
        frames: end - first,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// The MP4 file: one H.264 track whose decoder configuration (SPS, PPS) comes from the first
/// frame, each frame one sample of 1/fps.
struct Mp4Out {
    writer: Option<mp4::Mp4Writer<crate::staged::StagedFile>>,
    /// The MP4, renamed into place only when complete.
    file: Option<crate::staged::StagedFile>,
    size: [u32; 2],
    fps: f32,
    samples: u64,
}

impl Mp4Out {
    fn new(out: &Path, size: [u32; 2], fps: f32) -> anyhow::Result<Self> {
        let file = crate::staged::StagedFile::create(out)
            .with_context(|| format!("{}: cannot create", out.display()))?;
        Ok(Mp4Out {
            writer: None,
            file: Some(file),
            size,
            fps,
            samples: 0,
        })
    }

    fn frame(&mut self, annex_b: &[u8]) -> anyhow::Result<()> {
        let (mut sps, mut pps, mut sample, mut sync) = (None, None, Vec::new(), false);
        for nal in nal_units(annex_b).filter(|n| !n.is_empty()) {
            match nal[0] & 0x1f {
                7 => sps = Some(nal.to_vec()),
                8 => pps = Some(nal.to_vec()),
                t => {
                    sync |= t == 5;
                    // MP4 keeps each NAL unit behind its length, not a start code
                    sample.extend_from_slice(&(nal.len() as u32).to_be_bytes());
                    sample.extend_from_slice(nal);
                }
            }
        }
        if self.writer.is_none() {
            let (Some(sps), Some(pps)) = (sps, pps) else {
                bail!("the encoder's first frame has no SPS/PPS");
            };
            self.writer = Some(self.start(sps, pps)?);
        }
        let w = self.writer.as_mut().expect("started");
        w.write_sample(
            1,
            &mp4::Mp4Sample {
                start_time: self.samples,
                duration: 1,
                rendering_offset: 0,
                is_sync: sync,
                bytes: mp4::Bytes::from(sample),
            },
        )?;
        self.samples += 1;
        Ok(())
    }

    fn start(
        &mut self,
        sps: Vec<u8>,
        pps: Vec<u8>,
    ) -> anyhow::Result<mp4::Mp4Writer<crate::staged::StagedFile>> {
        let brand = |s: &str| s.parse::<mp4::FourCC>().expect("four letters");
        let config = mp4::Mp4Config {
            major_brand: brand("isom"),
            minor_version: 512,
            compatible_brands: vec![brand("isom"), brand("iso2"), brand("avc1"), brand("mp41")],
            timescale: 1000,
        };
        let file = self.file.take().expect("once");
        let mut w = mp4::Mp4Writer::write_start(file, &config)?;
        w.add_track(&mp4::TrackConfig {
            track_type: mp4::TrackType::Video,
            timescale: self.fps.round() as u32,
            language: "und".into(),
            media_conf: mp4::MediaConfig::AvcConfig(mp4::AvcConfig {
                width: self.size[0] as u16,
                height: self.size[1] as u16,
                seq_param_set: sps,
                pic_param_set: pps,
            }),
        })?;
        Ok(w)
    }

    fn finish(mut self) -> anyhow::Result<()> {
        let Some(mut w) = self.writer.take() else {
            bail!("no frame was encoded");
        };
        w.write_end()?;
        let file = w.into_writer();
        let path = file.path().to_owned();
        file.commit()
            .with_context(|| format!("{}: cannot write", path.display()))
    }
}
