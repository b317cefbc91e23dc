//! Spatial layout panel: the current frame's MDS layout in its canonical frame with the mirrored
//! candidate, beside the true and predicted sensor positions brought into the same frame; and the
//! Rotation Estimator's oriented layout beside the pelvis-relative sensor positions. Where the
//! markers part, the layout and the pose disagree.

use crate::app::state::AppState;
use crate::body::sensors::{NUM_SENSORS, ROOT_SENSOR, SENSOR_NAMES, SensorSites};
use crate::layout::{Layout, canonicalize};
use egui_plot::{MarkerShape, Plot, Points};
use glam::Vec3;

#[derive(Default)]
pub struct LayoutPanel;

fn project(l: &Layout, top: bool) -> Vec<[f64; 2]> {
    l.iter()
        .map(|p| {
            if top {
                [p.x as f64, p.z as f64]
            } else {
                [p.x as f64, p.y as f64]
            }
        })
        .collect()
}

fn plot(
    ui: &mut egui::Ui,
    id: &str,
    sets: &[(&str, Layout, egui::Color32, MarkerShape)],
    top: bool,
) {
    let plot = Plot::new(id)
        .height(170.0)
        .width(170.0)
        .data_aspect(1.0)
        .show_axes(false)
        .allow_scroll(false);
    super::show_plot(ui, plot, |p| {
        for (name, l, c, shape) in sets {
            p.points(
                Points::new(*name, project(l, top))
                    .color(*c)
                    .shape(*shape)
                    .radius(4.0),
            );
        }
    });
}

fn legend(ui: &mut egui::Ui, sets: &[(&str, Layout, egui::Color32, MarkerShape)]) {
    ui.horizontal_wrapped(|ui| {
        for (name, _, c, _) in sets {
            ui.colored_label(*c, *name);
        }
    });
}

impl LayoutPanel {
    pub fn ui(&mut self, ui: &mut egui::Ui, state: &AppState) {
        ui.heading("Spatial layout");
        let Some(l) = &state.loaded else { return };
        let f = state.timeline.frame;
        let sites = SensorSites::from_offsets(crate::body::Skeleton::smpl_male());
        let gt = l.gt_pose(f).map(|p| sites.positions(&p));
        let pred = state
            .current
            .as_ref()
            .filter(|r| r.posed.get(f).copied().unwrap_or(false))
            .map(|r| sites.positions(&r.pose(f)));
        let mut canon: Vec<(&str, Layout, egui::Color32, MarkerShape)> = Vec::new();
        match l.layouts.get(f).copied().flatten() {
            Some(pair) => {
                canon.push((
                    "MDS layout",
                    pair.resolved,
                    egui::Color32::from_rgb(90, 150, 255),
                    MarkerShape::Circle,
                ));
                canon.push((
                    "mirrored",
                    pair.mirrored,
                    egui::Color32::GRAY,
                    MarkerShape::Diamond,
                ));
            }
            None => {
                ui.label("no layout this frame (UWB missing)");
            }
        }
        if let Some(g) = gt {
            canon.push((
                "true sensors",
                canonicalize(&g),
                egui::Color32::from_rgb(80, 200, 110),
                MarkerShape::Square,
            ));
        }
        if let Some(p) = pred {
            canon.push((
                "predicted sensors",
                canonicalize(&p),
                egui::Color32::from_rgb(250, 150, 40),
                MarkerShape::Cross,
            ));
        }
        legend(ui, &canon);
        ui.label("canonical frame (pelvis at 0, head up, left wrist on +x): front | top");
        ui.horizontal(|ui| {
            plot(ui, "canon-front", &canon, false);
            plot(ui, "canon-top", &canon, true);
        });
        let rel = |s: &[Vec3; NUM_SENSORS]| -> Layout { s.map(|p| p - s[ROOT_SENSOR]) };
        let mut world: Vec<(&str, Layout, egui::Color32, MarkerShape)> = Vec::new();
        if let Some(o) = state
            .current
            .as_ref()
            .and_then(|r| r.oriented.get(f))
            .filter(|o| o.iter().any(|p| *p != Vec3::ZERO))
        {
            world.push((
                "oriented layout (Rotation Estimator)",
                *o,
                egui::Color32::from_rgb(190, 110, 255),
                MarkerShape::Circle,
            ));
        }
        if let Some(g) = gt {
            world.push((
                "true sensors",
                rel(&g),
                egui::Color32::from_rgb(80, 200, 110),
                MarkerShape::Square,
            ));
        }
        if let Some(p) = pred {
            world.push((
                "predicted sensors",
                rel(&p),
                egui::Color32::from_rgb(250, 150, 40),
                MarkerShape::Cross,
            ));
        }
        legend(ui, &world);
        ui.label("world axes, pelvis sensor at 0: front | top");
        ui.horizontal(|ui| {
            plot(ui, "world-front", &world, false);
            plot(ui, "world-top", &world, true);
        });
        ui.label(egui::RichText::new(format!("sensors: {}", SENSOR_NAMES.join(", "))).small());
    }
}
