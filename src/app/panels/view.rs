//! What the viewport shows: ground truth and prediction (overlaid or side by side), the error
//! colouring and its legend, sensors, the UWB violation overlay with its threshold, follow-root,
//! which runs, the top-down trajectory.

use crate::app::scene::{ERROR_SCALE_CM, GT_COLOR, PRED_COLOR, RUN_B_COLOR, heat};
use crate::app::state::{AppState, Arrangement, RunsShown};

#[derive(Default)]
pub struct ViewPanel;

/// What the user asked the app to do from this panel.
#[derive(Default)]
pub struct ViewActions {
    pub reset_camera: bool,
    pub open_smpl_model: bool,
}

fn swatch(ui: &mut egui::Ui, c: [f32; 4], text: &str) {
    ui.horizontal(|ui| {
        let (r, _) = ui.allocate_exact_size(egui::vec2(14.0, 14.0), egui::Sense::hover());
        ui.painter().rect_filled(
            r,
            2.0,
            egui::Rgba::from_rgba_unmultiplied(c[0], c[1], c[2], c[3]),
        );
        ui.label(text);
    });
}

impl ViewPanel {
    pub fn ui(&mut self, ui: &mut egui::Ui, state: &mut AppState) -> ViewActions {
        let mut actions = ViewActions::default();
        let v = &mut state.view;
        ui.heading("View");
        ui.checkbox(&mut v.show_gt, "ground truth");
        ui.checkbox(&mut v.show_pred, "prediction");
        ui.horizontal(|ui| {
            ui.selectable_value(&mut v.arrangement, Arrangement::SideBySide, "side by side");
            ui.selectable_value(&mut v.arrangement, Arrangement::Overlaid, "overlaid");
        });
        ui.horizontal(|ui| {
            ui.label("runs");
            ui.selectable_value(&mut v.runs, RunsShown::A, "A")
                .on_hover_text("the current run (key A)");
            ui.selectable_value(&mut v.runs, RunsShown::B, "B")
                .on_hover_text("the run before it (key B)");
            ui.selectable_value(&mut v.runs, RunsShown::Both, "A and B")
                .on_hover_text("both: B drawn in blue over A, both runs' curves in the plot");
        });
        ui.horizontal(|ui| {
            ui.add_enabled(
                state.body_mesh.is_some(),
                egui::Checkbox::new(&mut v.show_mesh, "body mesh"),
            )
            .on_disabled_hover_text("needs an SMPL model file");
            if ui
                .button("SMPL model…")
                .on_hover_text(
                    "an .npz converted once from the official SMPL .pkl (see the README)",
                )
                .clicked()
            {
                actions.open_smpl_model = true;
            }
        });
        ui.checkbox(&mut v.color_by_error, "colour the prediction by its error");
        ui.checkbox(&mut v.show_sensors, "sensors (orientation axes)");
        ui.checkbox(&mut v.show_accel, "acceleration arrows");
        ui.checkbox(&mut v.show_uwb, "UWB violation overlay");
        ui.add(
            egui::Slider::new(&mut v.uwb_threshold_cm, 0.5..=30.0)
                .text("threshold (cm)")
                .logarithmic(true),
        );
        ui.checkbox(&mut v.follow_root, "follow root");
        ui.checkbox(&mut v.show_trajectory, "top-down trajectory");
        if ui.button("reset camera").clicked() {
            actions.reset_camera = true;
        }
        ui.separator();
        ui.label("Legend");
        swatch(ui, GT_COLOR, "ground truth");
        swatch(ui, PRED_COLOR, "prediction");
        if v.runs == RunsShown::Both {
            swatch(ui, RUN_B_COLOR, "run B (the run before)");
        }
        ui.horizontal(|ui| {
            ui.label("error 0");
            let (r, _) = ui.allocate_exact_size(egui::vec2(100.0, 12.0), egui::Sense::hover());
            for k in 0..20 {
                let c = heat(k as f32 / 19.0);
                let x0 = r.left() + r.width() * k as f32 / 20.0;
                let rr = egui::Rect::from_min_max(
                    egui::pos2(x0, r.top()),
                    egui::pos2(x0 + r.width() / 20.0 + 0.5, r.bottom()),
                );
                ui.painter()
                    .rect_filled(rr, 0.0, egui::Rgba::from_rgb(c[0], c[1], c[2]));
            }
            ui.label(format!("≥ {ERROR_SCALE_CM:.0} cm"));
        });
        ui.label(format!("UWB pair colour: |d̂ − d| from 0 (green) to {:.1} cm (red); pairs above it are labelled", v.uwb_threshold_cm));
        if let Some(l) = &state.loaded {
            ui.separator();
            ui.label(egui::RichText::new(l.path.display().to_string()).small());
            ui.label(format!(
                "{} frames, {:.1} s, {}",
                l.len(),
                l.duration_s(),
                if l.ground_truth.is_some() {
                    "with ground truth"
                } else {
                    "no ground truth"
                }
            ));
            if let Some(noise) = l.recording.meta("capture", "noise_model") {
                ui.label(format!("noise model: {noise}"));
            }
        }
        if let Some(m) = &state.body_mesh {
            ui.label(egui::RichText::new(format!("SMPL model {}", m.path.display())).small());
        }
        actions
    }
}
