//! One UWB pair over the whole recording: the measured distance (where the pair has a valid
//! sample), the distance between the prediction's sensor sites and between the ground truth's.
//! This is the quantity the guidance works on; the frames without a measurement (dropout,
//! rejected ranges) are marked along the bottom. A click seeks.

use super::decimate;
use crate::app::state::AppState;
use crate::body::sensors::{NUM_PAIRS, PAIRS, SENSOR_NAMES};
use egui_plot::{Line, Points, VLine};

/// `lw–rw`.
pub fn pair_name(k: usize) -> String {
    let (i, j) = PAIRS[k];
    format!("{}–{}", SENSOR_NAMES[i], SENSOR_NAMES[j])
}

/// The pair chooser, for the transport row.
pub fn pair_choice(ui: &mut egui::Ui, state: &mut AppState) {
    egui::ComboBox::from_label("UWB pair")
        .width(80.0)
        .selected_text(state.pair.map_or("none".into(), pair_name))
        .show_ui(ui, |ui| {
            ui.selectable_value(&mut state.pair, None, "none");
            for k in 0..NUM_PAIRS {
                ui.selectable_value(&mut state.pair, Some(k), pair_name(k));
            }
        })
        .response
        .on_hover_text("plot a pair's measured, predicted and true distance over the recording");
}

/// The three distances of pair `k` at frame `f`, m (`None` where there is none).
pub fn distances_at(state: &AppState, k: usize, f: usize) -> [Option<f32>; 3] {
    let Some(l) = &state.loaded else {
        return [None; 3];
    };
    let measured = l
        .frames
        .get(f)
        .filter(|x| x.uwb_valid[k])
        .map(|x| x.dist[k]);
    let predicted = state
        .current
        .as_ref()
        .and_then(|r| r.site_distances().get(f).copied().flatten())
        .map(|d| d[k]);
    let truth = l
        .gt_site_distances()
        .and_then(|g| g.get(f).copied().flatten())
        .map(|d| d[k]);
    [measured, predicted, truth]
}

/// The chosen pair's plot and, under it, its three values at the cursor.
pub fn pair_plot(ui: &mut egui::Ui, state: &mut AppState, n: usize) {
    let Some(k) = state.pair else { return };
    let Some(l) = &state.loaded else { return };
    let buckets = (ui.available_width() / 8.0).max(1.0) as usize;
    let series = |d: Option<&[Option<[f32; NUM_PAIRS]>]>| -> Vec<[f64; 2]> {
        let points = d.map_or(Vec::new(), |d| {
            d.iter()
                .enumerate()
                .filter_map(|(f, x)| x.map(|x| [f as f64, x[k] as f64]))
                .collect()
        });
        decimate(points, buckets)
    };
    let measured: Vec<[f64; 2]> = l
        .frames
        .iter()
        .enumerate()
        .filter(|(_, x)| x.uwb_valid[k])
        .map(|(f, x)| [f as f64, x.dist[k] as f64])
        .collect();
    let low = measured.iter().map(|p| p[1]).fold(f64::INFINITY, f64::min);
    let invalid: Vec<[f64; 2]> = l
        .frames
        .iter()
        .enumerate()
        .filter(|(_, x)| !x.uwb_valid[k])
        .map(|(f, _)| [f as f64, if low.is_finite() { low } else { 0.0 }])
        .collect();
    let predicted = series(state.current.as_ref().map(|r| r.site_distances()));
    let truth = series(l.gt_site_distances());
    let measured = decimate(measured, buckets);
    let invalid = decimate(invalid, buckets);
    let cursor = state.timeline.frame as f64;
    let mut seek = None;
    let plot = super::strip_plot("pair distance");
    super::show_plot(ui, plot, |p| {
        p.points(Points::new("measured (m)", measured).radius(1.5));
        p.line(Line::new("prediction (m)", predicted));
        p.line(Line::new("ground truth (m)", truth));
        p.points(
            Points::new("no measurement", invalid)
                .radius(1.5)
                .color(egui::Color32::from_rgb(200, 60, 60)),
        );
        p.vline(VLine::new("frame", cursor).color(egui::Color32::WHITE));
        if p.response().clicked() {
            seek = p.pointer_coordinate().map(|c| c.x.max(0.0) as usize);
        }
    });
    let f = state.timeline.frame;
    let show = |v: Option<f32>| v.map_or("–".to_string(), |v| format!("{v:.3} m"));
    let [m, p, g] = distances_at(state, k, f);
    ui.label(format!(
        "{} at frame {f}: measured {}, prediction {}, ground truth {}",
        pair_name(k),
        show(m),
        show(p),
        show(g)
    ));
    if let Some(f) = seek {
        state.timeline.seek(f, n);
    }
}
