//! Driving the app without a person: the `--screenshot`, `--frame` and `--measure-fps` options
//! (the README's screenshots and the redraw-rate check), and saving a PNG of the window.

use super::UltraposeApp;
use std::path::{Path, PathBuf};

impl UltraposeApp {
    /// Each frame: collects a finished screenshot, takes the one asked for once the poser has
    /// run, and ends a redraw-rate measurement.
    pub(super) fn automation(&mut self, ctx: &egui::Context) {
        if self.pending_png.is_some() {
            // the PNG is written after a frame is rendered: keep frames coming until it is
            ctx.request_repaint();
        }
        if let Some(rx) = &self.pending_png
            && let Ok(r) = rx.try_recv()
        {
            self.pending_png = None;
            match r {
                Ok(msg) => {
                    println!("{msg}");
                    self.state.status = msg;
                }
                Err(e) => {
                    eprintln!("error: {e}");
                    self.state.error = Some(e.to_string());
                }
            }
            if self.options.screenshot.is_some() {
                ctx.send_viewport_cmd(egui::ViewportCommand::Close);
            }
        }
        let ready = self.jobs.idle()
            && match &self.live {
                // live: once two seconds of frames have been posed
                Some((_, view)) => view.frames >= 120,
                None => {
                    self.state
                        .current
                        .as_ref()
                        .is_some_and(|r| r.posed.iter().all(|p| *p))
                        || self.worker.is_none()
                        || self.state.loaded.is_none()
                }
            };
        if let Some(path) = self.options.screenshot.clone()
            && self.pending_png.is_none()
            && ready
            && self.state.model.running.is_none()
        {
            self.frames_after_result += 1;
            ctx.request_repaint();
            if self.frames_after_result == 3 {
                self.request_screenshot(ctx, path, None);
            }
        }
        if let Some(secs) = self.options.measure_fps {
            ctx.request_repaint();
            if self.state.model.running.is_none() && ready {
                // keep the poser busy: the measurement is of redraws while inference runs
                self.state.model.settings.seed += 1;
                self.rerun(false);
                if let Some(m) = &mut self.fps {
                    m.2 += 1;
                }
            }
            match &mut self.fps {
                None if self.state.model.running.is_some() => {
                    self.fps = Some((std::time::Instant::now(), 0, 0))
                }
                Some((start, frames, runs)) => {
                    *frames += 1;
                    let el = start.elapsed().as_secs_f32();
                    if el >= secs {
                        println!(
                            "viewport redraw: {:.1} fps over {el:.1} s while the poser ran ({runs} runs finished)",
                            *frames as f32 / el
                        );
                        ctx.send_viewport_cmd(egui::ViewportCommand::Close);
                    }
                }
                None => {}
            }
        }
    }

    pub(super) fn request_screenshot(
        &mut self,
        ctx: &egui::Context,
        path: PathBuf,
        crop: Option<egui::Rect>,
    ) {
        self.screenshot_pending = None;
        let ppp = ctx.pixels_per_point();
        let (tx, rx) = std::sync::mpsc::channel::<Result<String, super::AppError>>();
        ctx.request_screenshot(move |img| {
            let _ = tx.send(save_png(&path, &img, crop.map(|r| r * ppp)));
        });
        // the callback runs after this frame is rendered; collect its answer on a later frame
        self.pending_png = Some(rx);
    }
}

fn save_png(
    path: &Path,
    img: &egui::ColorImage,
    crop: Option<egui::Rect>,
) -> Result<String, super::AppError> {
    let [w, h] = img.size;
    let (x0, y0, x1, y1) = match crop {
        Some(r) => (
            r.min.x.max(0.0) as usize,
            r.min.y.max(0.0) as usize,
            (r.max.x as usize).min(w),
            (r.max.y as usize).min(h),
        ),
        None => (0, 0, w, h),
    };
    let mut out = image::RgbaImage::new((x1 - x0) as u32, (y1 - y0) as u32);
    for y in y0..y1 {
        for x in x0..x1 {
            let c = img.pixels[y * w + x];
            out.put_pixel(
                (x - x0) as u32,
                (y - y0) as u32,
                image::Rgba([c.r(), c.g(), c.b(), 255]),
            );
        }
    }
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).ok();
    }
    out.save(path).map_err(|error| super::AppError::Image {
        file: path.to_owned(),
        error,
    })?;
    Ok(format!("saved {}", path.display()))
}
