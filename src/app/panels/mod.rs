//! The app's panels: each a small struct with a `ui` that reads and changes the app state.

pub mod distances;
pub mod files;
pub mod folder;
pub mod joints;
pub mod layout;
pub mod model;
pub mod timeline;
pub mod trajectory;
pub mod view;

use crate::app::render::BackdropCallback;

/// A plot of the timeline's strip: one frame per x unit, the legend, no zoom or drag of its own
/// (a click seeks instead).
pub fn strip_plot(id: &str) -> egui_plot::Plot<'_> {
    egui_plot::Plot::new(id)
        .height(110.0)
        .legend(egui_plot::Legend::default())
        .allow_scroll(false)
        .allow_zoom(false)
        .allow_drag(false)
        // grid lines closer than 24 px are left out: each is a long thin quad, costly to rasterize
        .grid_spacing(24.0..=300.0)
}

/// Shows `plot` with its background painted by the backdrop pipeline instead of by egui (see
/// `BackdropCallback`): the same look, at a fraction of a software rasterizer's time.
pub fn show_plot<R>(
    ui: &mut egui::Ui,
    plot: egui_plot::Plot<'_>,
    build: impl FnOnce(&mut egui_plot::PlotUi<'_>) -> R,
) -> egui_plot::PlotResponse<R> {
    let background = ui.painter().add(egui::Shape::Noop);
    let response = plot.show_background(false).show(ui, build);
    let rect = *response.transform.frame();
    let visuals = ui.visuals();
    ui.painter().set(
        background,
        egui::Shape::Vec(vec![
            eframe::egui_wgpu::Callback::new_paint_callback(
                rect,
                BackdropCallback {
                    color: visuals.extreme_bg_color,
                },
            )
            .into(),
            egui::epaint::RectShape::stroke(
                rect,
                2,
                visuals.widgets.noninteractive.bg_stroke,
                egui::StrokeKind::Inside,
            )
            .into(),
        ]),
    );
    response
}

/// At most two points per bucket of consecutive points (its lowest and its highest, in frame
/// order): a long recording's plot then costs the renderer what a short one's does (every
/// segment is several triangles), and its peaks stay visible.
pub fn decimate(points: Vec<[f64; 2]>, buckets: usize) -> Vec<[f64; 2]> {
    if points.len() <= 2 * buckets {
        return points;
    }
    points
        .chunks(points.len().div_ceil(buckets))
        .flat_map(|c| {
            let lo = *c.iter().min_by(|a, b| a[1].total_cmp(&b[1])).unwrap();
            let hi = *c.iter().max_by(|a, b| a[1].total_cmp(&b[1])).unwrap();
            if lo[0] <= hi[0] { [lo, hi] } else { [hi, lo] }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimation_keeps_peaks_in_order_and_short_series_whole() {
        let short: Vec<[f64; 2]> = (0..10).map(|k| [k as f64, k as f64]).collect();
        assert_eq!(decimate(short.clone(), 5), short);
        let mut long: Vec<[f64; 2]> = (0..1000).map(|k| [k as f64, 1.0]).collect();
        long[437][1] = 50.0;
        long[438][1] = -3.0;
        let d = decimate(long, 10);
        assert!(d.len() <= 20);
        assert!(d.windows(2).all(|w| w[0][0] <= w[1][0]));
        assert!(d.contains(&[437.0, 50.0]) && d.contains(&[438.0, -3.0]));
    }
}
