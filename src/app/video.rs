//! `ultrapose render`: a recording's viewport without a window. The app's own scene (the
//! viewport's `recording_scene`) is drawn frame by frame by its wgpu renderer into the same
//! offscreen target, read back, and encoded as H.264 (Cisco's OpenH264, built from source) in an
//! MP4 (the `mp4` crate): no display, no ffmpeg. The violated pairs' text labels, which egui
//! draws over the app's viewport, are not in the video.

use super::camera::OrbitCamera;
use super::render::{Geometry, SceneCallback, SceneRenderer, VIEWPORT_BACKGROUND};
use super::state::{AppState, Arrangement, Opened, RunsShown};
use super::viewport::{Labels, recording_scene};
use eframe::egui_wgpu::wgpu;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Why a video was not made, naming the file or the option at fault.
#[derive(Debug, thiserror::Error)]
pub enum VideoError {
    #[error("--size {w}x{h}: width and height must be even and at least 16")]
    Size { w: u32, h: u32 },
    #[error("frames {first}..{end}: the recording has {frames}")]
    Frames {
        first: usize,
        end: usize,
        frames: usize,
    },
    #[error("{}: no prediction to draw: pose it first (ultrapose infer {} -o {})", .0.display(), .0.display(), .0.display())]
    NoPrediction(PathBuf),
    #[error("{}: {frames} frames, where {} has {has}: not a run of the same recording", file.display(), of.display())]
    NotTheSameRecording {
        file: PathBuf,
        frames: usize,
        of: PathBuf,
        has: usize,
    },
    #[error("{}: no prediction to compare with", .0.display())]
    NothingToCompare(PathBuf),
    #[error(transparent)]
    Record(#[from] crate::record::mcap_io::RecordError),
    #[error("no graphics adapter (a GPU driver, or Mesa's software Vulkan, lavapipe): {0}")]
    NoAdapter(String),
    #[error("the graphics adapter gave no device: {0}")]
    NoDevice(String),
    #[error(transparent)]
    Readback(#[from] super::render::ReadbackError),
    #[error("the H.264 encoder: {0}")]
    Encoder(#[from] openh264::Error),
    #[error("the encoder's first frame has no SPS/PPS")]
    NoParameterSets,
    #[error("no frame was encoded")]
    NoFrame,
    #[error("{}: {error}", file.display())]
    Mp4 { file: PathBuf, error: String },
}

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
fn headless_device() -> Result<(wgpu::Device, wgpu::Queue), VideoError> {
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle());
    let adapter = pollster::block_on(instance.request_adapter(&Default::default()))
        .map_err(|e| VideoError::NoAdapter(e.to_string()))?;
    pollster::block_on(adapter.request_device(&Default::default()))
        .map_err(|e| VideoError::NoDevice(e.to_string()))
}

/// The recording opened as the app opens it, with its stored prediction as the run.
fn open(
    recording: &Path,
    rec: crate::record::Recording,
    opts: &VideoOptions,
) -> Result<AppState, VideoError> {
    let settings = rec.prediction.as_ref().map(|p| p.settings.clone());
    let Some(settings) = settings else {
        return Err(VideoError::NoPrediction(recording.to_owned()));
    };
    let n = rec.frames.len();
    let mut state = AppState::new(settings);
    state.open(Opened::prepare(recording, rec));
    state.view.arrangement = opts.arrangement;
    state.view.runs = opts.runs;
    if let Some(other) = &opts.compare {
        let (rec, _) = crate::record::read_recording(other)?;
        if rec.frames.len() != n {
            return Err(VideoError::NotTheSameRecording {
                file: other.clone(),
                frames: rec.frames.len(),
                of: recording.to_owned(),
                has: n,
            });
        }
        let run = Opened::prepare(other, rec).into_run();
        let Some(run) = run else {
            return Err(VideoError::NothingToCompare(other.clone()));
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
) -> Result<Rendered, VideoError> {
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
) -> Result<Rendered, VideoError> {
    let [w, h] = opts.size;
    if w % 2 != 0 || h % 2 != 0 || w < 16 || h < 16 {
        return Err(VideoError::Size { w, h });
    }
    let mut state = open(path, rec, opts)?;
    let n = state.frames();
    let (first, end) = opts.frames.unwrap_or((0, n));
    if first >= end || end > n {
        return Err(VideoError::Frames {
            first,
            end,
            frames: n,
        });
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
        let rgba = renderer.read_frame(&device, &queue, &scene)?;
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
    out: PathBuf,
    writer: Option<mp4::Mp4Writer<crate::staged::StagedFile>>,
    /// The MP4, renamed into place only when complete.
    file: Option<crate::staged::StagedFile>,
    size: [u32; 2],
    fps: f32,
    samples: u64,
}

impl Mp4Out {
    fn new(out: &Path, size: [u32; 2], fps: f32) -> Result<Self, VideoError> {
        let file = crate::staged::StagedFile::create(out).map_err(|e| VideoError::Mp4 {
            file: out.to_owned(),
            error: format!("cannot create: {e}"),
        })?;
        Ok(Mp4Out {
            out: out.to_owned(),
            writer: None,
            file: Some(file),
            size,
            fps,
            samples: 0,
        })
    }

    fn error(&self, error: impl std::fmt::Display) -> VideoError {
        VideoError::Mp4 {
            file: self.out.clone(),
            error: error.to_string(),
        }
    }

    fn frame(&mut self, annex_b: &[u8]) -> Result<(), VideoError> {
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
                return Err(VideoError::NoParameterSets);
            };
            self.writer = Some(self.start(sps, pps)?);
        }
        let sample = mp4::Mp4Sample {
            start_time: self.samples,
            duration: 1,
            rendering_offset: 0,
            is_sync: sync,
            bytes: mp4::Bytes::from(sample),
        };
        let w = self.writer.as_mut().expect("started");
        if let Err(e) = w.write_sample(1, &sample) {
            return Err(self.error(e));
        }
        self.samples += 1;
        Ok(())
    }

    fn start(
        &mut self,
        sps: Vec<u8>,
        pps: Vec<u8>,
    ) -> Result<mp4::Mp4Writer<crate::staged::StagedFile>, VideoError> {
        let brand = |s: &str| s.parse::<mp4::FourCC>().expect("four letters");
        let config = mp4::Mp4Config {
            major_brand: brand("isom"),
            minor_version: 512,
            compatible_brands: vec![brand("isom"), brand("iso2"), brand("avc1"), brand("mp41")],
            timescale: 1000,
        };
        let file = self.file.take().expect("once");
        let mut w = mp4::Mp4Writer::write_start(file, &config).map_err(|e| self.error(e))?;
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
        })
        .map_err(|e| self.error(e))?;
        Ok(w)
    }

    fn finish(mut self) -> Result<(), VideoError> {
        let Some(mut w) = self.writer.take() else {
            return Err(VideoError::NoFrame);
        };
        w.write_end().map_err(|e| self.error(e))?;
        w.into_writer().commit().map_err(|e| self.error(e))
    }
}
