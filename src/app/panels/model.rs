//! Model panel: sampler, steps, λ, guided step range and seed; re-run and live re-run on change;
//! the current run's metrics next to the previous run's.

use crate::app::state::AppState;
use crate::eval::SequenceMetrics;
use crate::settings::Sampler;

#[derive(Default)]
pub struct ModelPanel;

/// What the user asked for this frame.
#[derive(Default, PartialEq, Eq)]
pub struct ModelActions {
    pub rerun: bool,
    pub cancel: bool,
    /// A sampling setting changed this frame.
    pub changed: bool,
}

fn metrics_rows(
    ui: &mut egui::Ui,
    current: Option<&SequenceMetrics>,
    previous: Option<&SequenceMetrics>,
) {
    let opt = |m: Option<&SequenceMetrics>, f: fn(&SequenceMetrics) -> Option<f64>, p: usize| {
        m.and_then(f)
            .map_or("–".to_string(), |v| format!("{v:.p$}"))
    };
    egui::Grid::new("metrics").striped(true).show(ui, |ui| {
        ui.label("");
        ui.label("current");
        ui.label("previous");
        ui.end_row();
        let rows: [(&str, fn(&SequenceMetrics) -> Option<f64>, usize); 6] = [
            ("JPE (cm)", |m| Some(m.jpe_cm), 2),
            ("SIP (°)", |m| Some(m.sip_deg), 2),
            ("angle (°)", |m| Some(m.angle_deg), 2),
            ("jitter (km/s³)", |m| Some(m.jitter), 3),
            ("UWB violation (cm)", |m| m.uwb_violation_mean_cm, 2),
            ("TE@2m (m)", |m| m.te_2m, 3),
        ];
        for (name, f, p) in rows {
            ui.label(name);
            ui.label(opt(current, f, p));
            ui.label(opt(previous, f, p));
            ui.end_row();
        }
    });
}

impl ModelPanel {
    pub fn ui(
        &mut self,
        ui: &mut egui::Ui,
        state: &mut AppState,
        model_name: Option<&str>,
    ) -> ModelActions {
        let mut act = ModelActions::default();
        ui.heading("Model");
        ui.label(model_name.map_or("no model loaded".to_string(), |n| format!("model: {n}")));
        let before = state.model.settings.clone();
        let s = &mut state.model.settings;
        ui.horizontal(|ui| {
            ui.label("sampler");
            ui.selectable_value(&mut s.sampler, Sampler::Ddim, "DDIM");
            ui.selectable_value(&mut s.sampler, Sampler::Ddpm, "DDPM");
        });
        ui.add(egui::Slider::new(&mut s.steps, 1..=50).text("steps"));
        ui.add(
            egui::Slider::new(&mut s.lambda, 0.0..=2000.0)
                .text("guidance λ")
                .logarithmic(true)
                .smallest_positive(1.0),
        );
        ui.add(egui::Slider::new(&mut s.guided_max_step, 0..=49).text("guided steps ≤"));
        ui.add(egui::Slider::new(&mut s.refine_steps, 0..=400).text("refine steps"));
        ui.add(egui::Slider::new(&mut s.orientation_weight, 0.0..=50.0).text("orientation weight"));
        ui.add(egui::Slider::new(&mut s.hinge_weight, 0.0..=50.0).text("hinge weight"))
            .on_hover_text(doc("hinge_weight"));
        ui.add(
            egui::Slider::new(&mut s.guidance_sigma, 0.0..=12.0)
                .text("guidance smoothing σ (frames)"),
        );
        ui.checkbox(&mut s.noise_aware, "noise-aware distances")
            .on_hover_text(doc("noise_aware"));
        ui.checkbox(&mut s.heading_drift, "heading-drift correction")
            .on_hover_text(doc("heading_drift"));
        ui.checkbox(&mut s.orientation_filter, "filter noisy orientations")
            .on_hover_text(doc("orientation_filter"));
        ui.add(egui::DragValue::new(&mut s.seed).prefix("seed "));
        let changed = *s != before;
        ui.horizontal(|ui| {
            act.rerun = ui
                .add_enabled(
                    model_name.is_some() && state.loaded.is_some(),
                    egui::Button::new("re-run"),
                )
                .clicked();
            ui.checkbox(&mut state.model.live, "live re-run on change");
        });
        act.changed = changed;
        if changed && state.model.live {
            act.rerun = true;
        }
        if state.model.running.is_some() {
            ui.horizontal(|ui| {
                ui.add(
                    egui::ProgressBar::new(state.model.progress)
                        .show_percentage()
                        .desired_width(140.0),
                );
                act.cancel = ui.button("cancel").clicked();
            });
        }
        if let Some(run) = &state.current {
            ui.label(format!(
                "last run: {} {} steps, λ {}, {:.2} s{}",
                run.settings.sampler,
                run.settings.steps,
                run.settings.lambda,
                run.seconds,
                if run.imu_only_frames > 0 {
                    format!(", {} frames IMU-only (no UWB)", run.imu_only_frames)
                } else {
                    String::new()
                }
            ));
        }
        metrics_rows(
            ui,
            state.current.as_ref().and_then(|r| r.summary.as_ref()),
            state.previous.as_ref().and_then(|r| r.summary.as_ref()),
        );
        act
    }
}

/// A setting's hover text: its doc, as the command line's help gives it.
fn doc(name: &str) -> String {
    crate::settings::Setting::named(name).map_or_else(String::new, |s| s.text())
}
