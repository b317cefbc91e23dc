//! The top-down trajectory (as the reference visualiser plots it): the pelvis path of the ground
//! truth and of the shown runs over the whole recording, seen from above (x across, z up the
//! plot), each run's first frame put where the truth starts, and where each is at the cursor.

use crate::app::scene::{GT_COLOR, PRED_COLOR, RUN_B_COLOR};
use crate::app::state::AppState;
use egui_plot::{Line, Plot, Points};
use glam::Vec3;

fn color(c: [f32; 4]) -> egui::Color32 {
    egui::Rgba::from_rgba_unmultiplied(c[0], c[1], c[2], c[3]).into()
}

pub fn ui(ui: &mut egui::Ui, state: &AppState) {
    let Some(l) = &state.loaded else { return };
    ui.heading("Trajectory (top down)");
    let f = state.timeline.frame;
    let top = |p: Vec3| [p.x as f64, p.z as f64];
    let start = l
        .ground_truth
        .as_ref()
        .and_then(|g| g.root.first().copied());
    let mut paths: Vec<(&str, Vec<[f64; 2]>, egui::Color32)> = Vec::new();
    if let Some(g) = &l.ground_truth {
        paths.push((
            "ground truth",
            g.root.iter().map(|&p| top(p)).collect(),
            color(GT_COLOR),
        ));
    }
    let (a, b) = state.shown_runs();
    for (name, run, c) in [("prediction", a, PRED_COLOR), ("run B", b, RUN_B_COLOR)] {
        let Some(r) = run else { continue };
        let first = r.motion.root.first().copied().unwrap_or(Vec3::ZERO);
        let shift = start.map_or(Vec3::ZERO, |s| (s - first) * Vec3::new(1.0, 0.0, 1.0));
        let path = r
            .motion
            .root
            .iter()
            .zip(&r.posed)
            .filter(|(_, posed)| **posed)
            .map(|(&p, _)| top(p + shift))
            .collect();
        paths.push((name, path, color(c)));
    }
    let plot = Plot::new("trajectory")
        .height(220.0)
        .data_aspect(1.0)
        .allow_scroll(false)
        .legend(egui_plot::Legend::default());
    super::show_plot(ui, plot, |p| {
        for (name, path, c) in paths {
            let here = path.get(f).copied();
            p.line(Line::new(format!("{name} (m)"), path).color(c));
            if let Some(h) = here {
                p.points(
                    Points::new(format!("{name} at frame {f}"), vec![h])
                        .color(c)
                        .radius(4.0),
                );
            }
        }
    });
}
