//! Per-joint error over time: a row per joint, the frames across, each cell coloured by the
//! current run's error at that joint (the viewport's error scale, the worst frame of the cell's
//! frames). Hovering names the joint and the error; a click seeks to the cell's frame.

use crate::app::scene::error_color;
use crate::app::state::AppState;
use crate::body::skeleton::{JOINT_NAMES, NUM_JOINTS};

/// Rows drawn this tall, px.
const ROW_PX: f32 = 4.0;

/// The texture of the last run drawn, keyed by that run's errors (a new run, a new key).
#[derive(Default)]
pub struct JointHeatmap {
    texture: Option<(usize, usize, egui::TextureHandle)>,
}

impl JointHeatmap {
    pub fn ui(&mut self, ui: &mut egui::Ui, state: &mut AppState, n: usize) {
        if !state.joint_heatmap {
            return;
        }
        let (Some(l), Some(run)) = (&state.loaded, &state.current) else {
            return;
        };
        let Some(truth) = l.ground_truth.as_deref() else {
            ui.label("per-joint error: the recording has no ground truth");
            return;
        };
        let errors = run.joint_errors(truth);
        let cols = (ui.available_width().max(1.0) as usize).min(errors.len().max(1));
        let key = (errors.as_ptr() as usize, cols);
        if self.texture.as_ref().is_none_or(|t| (t.0, t.1) != key) {
            let image = heat_image(errors, cols);
            let tex = ui
                .ctx()
                .load_texture("joint errors", image, egui::TextureOptions::NEAREST);
            self.texture = Some((key.0, key.1, tex));
        }
        let (_, _, tex) = self.texture.as_ref().expect("made above");
        let size = egui::vec2(ui.available_width(), ROW_PX * NUM_JOINTS as f32);
        let resp = ui.add(egui::Image::new((tex.id(), size)).sense(egui::Sense::click()));
        resp.widget_info(|| egui::WidgetInfo::labeled(egui::Role::Image, true, "per-joint error"));
        let cell = |p: egui::Pos2| {
            let x = ((p.x - resp.rect.left()) / resp.rect.width()).clamp(0.0, 1.0);
            let y = ((p.y - resp.rect.top()) / ROW_PX) as usize;
            let f = ((x * n as f32) as usize).min(n - 1);
            (f.min(errors.len().saturating_sub(1)), y.min(NUM_JOINTS - 1))
        };
        if let Some(p) = resp.hover_pos() {
            let (f, j) = cell(p);
            let e = errors
                .get(f)
                .copied()
                .flatten()
                .map_or("–".into(), |e| format!("{:.1} cm", e[j]));
            resp.clone()
                .on_hover_text(format!("{} at frame {f}: {e}", JOINT_NAMES[j]));
        }
        if let Some(p) = resp.interact_pointer_pos().filter(|_| resp.clicked()) {
            state.timeline.seek(cell(p).0, n);
        }
    }
}

/// `cols` columns of frames, a row per joint: each cell the worst error of its frames.
fn heat_image(errors: &[Option<[f32; NUM_JOINTS]>], cols: usize) -> egui::ColorImage {
    let per = errors.len().div_ceil(cols).max(1);
    let mut pixels = vec![egui::Color32::TRANSPARENT; cols * NUM_JOINTS];
    for (c, chunk) in errors.chunks(per).enumerate().take(cols) {
        for j in 0..NUM_JOINTS {
            let worst = chunk
                .iter()
                .flatten()
                .map(|e| e[j])
                .fold(None, |a: Option<f32>, e| Some(a.map_or(e, |a| a.max(e))));
            if let Some(cm) = worst {
                let [r, g, b, _] = error_color(cm / 100.0);
                pixels[j * cols + c] = egui::Color32::from_rgb(
                    (r * 255.0) as u8,
                    (g * 255.0) as u8,
                    (b * 255.0) as u8,
                );
            }
        }
    }
    egui::ColorImage::new([cols, NUM_JOINTS], pixels)
}
