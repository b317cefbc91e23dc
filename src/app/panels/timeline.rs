//! Timeline: play/pause, speed, step, scrub, go to a frame, loop a range, gap markers, and a plot
//! strip of per-frame JPE, SIP and distance violation (and a chosen UWB pair's distances) that
//! follows the cursor and seeks on click. Keys as in aitviewer: space (play/pause), `,` / `.`
//! (step), Home / End; G goes to a typed frame, `[` and `]` set the loop's ends, Escape clears it.

use crate::app::state::{AppState, RunsShown};
use egui_plot::{Line, VLine};

#[derive(Default)]
pub struct TimelinePanel {
    /// The frame being typed after G (go to frame), while its field is open.
    goto: Option<String>,
    joints: super::joints::JointHeatmap,
}

impl TimelinePanel {
    pub fn keys(&mut self, ctx: &egui::Context, state: &mut AppState) {
        let n = state.frames();
        if n == 0 || ctx.egui_wants_keyboard_input() {
            return;
        }
        let t = &mut state.timeline;
        ctx.input(|i| {
            if i.key_pressed(egui::Key::Space) {
                t.playing = !t.playing;
            }
            if i.key_pressed(egui::Key::Comma) {
                t.playing = false;
                t.seek(t.frame.saturating_sub(1), n);
            }
            if i.key_pressed(egui::Key::Period) {
                t.playing = false;
                t.seek(t.frame + 1, n);
            }
            if i.key_pressed(egui::Key::Home) {
                t.seek(0, n);
            }
            if i.key_pressed(egui::Key::End) {
                t.seek(n - 1, n);
            }
            if i.key_pressed(egui::Key::A) {
                state.view.runs = RunsShown::A;
            }
            if i.key_pressed(egui::Key::B) {
                state.view.runs = RunsShown::B;
            }
            if i.key_pressed(egui::Key::G) {
                self.goto = Some(String::new());
            }
            if i.key_pressed(egui::Key::OpenBracket) {
                let end = t.loop_range.map_or(n - 1, |r| r.1).max(t.frame);
                t.loop_range = Some((t.frame, end));
            }
            if i.key_pressed(egui::Key::CloseBracket) {
                let start = t.loop_range.map_or(0, |r| r.0).min(t.frame);
                t.loop_range = Some((start, t.frame));
            }
            if i.key_pressed(egui::Key::Escape) {
                t.loop_range = None;
            }
        });
    }

    pub fn ui(&mut self, ui: &mut egui::Ui, state: &mut AppState) {
        let n = state.frames();
        if n == 0 {
            ui.label("No recording open.");
            return;
        }
        transport(ui, state, n, &mut self.goto);
        scrub_bar(ui, state, n);
        metrics_plot(ui, state, n);
        self.joints.ui(ui, state, n);
        super::distances::pair_plot(ui, state, n);
    }
}

/// The go-to-frame field G opens: typed digits, Enter seeks, Escape or a click away closes it.
fn goto_field(ui: &mut egui::Ui, state: &mut AppState, n: usize, goto: &mut Option<String>) {
    let Some(text) = goto else { return };
    let resp = ui.add(
        egui::TextEdit::singleline(text)
            .desired_width(60.0)
            .hint_text("go to frame"),
    );
    if !resp.has_focus() && !resp.lost_focus() {
        resp.request_focus();
    }
    if resp.lost_focus() {
        if ui.input(|i| i.key_pressed(egui::Key::Enter))
            && let Ok(f) = text.trim().parse::<usize>()
        {
            state.timeline.playing = false;
            state.timeline.seek(f, n);
        }
        *goto = None;
    }
}

/// The transport row: first, previous, play, next, last, speed, frame and time, the loop, the
/// UWB pair to plot.
fn transport(ui: &mut egui::Ui, state: &mut AppState, n: usize, goto: &mut Option<String>) {
    let fps = state.loaded.as_ref().map_or(60.0, |l| l.fps());
    ui.horizontal(|ui| {
        let t = &mut state.timeline;
        if ui
            .button("|<")
            .on_hover_text("first frame (Home)")
            .clicked()
        {
            t.seek(0, n);
        }
        if ui.button("<").on_hover_text("previous frame (,)").clicked() {
            t.playing = false;
            t.seek(t.frame.saturating_sub(1), n);
        }
        if ui
            .button(if t.playing { "pause" } else { "play" })
            .on_hover_text("play / pause (space)")
            .clicked()
        {
            t.playing = !t.playing;
        }
        if ui.button(">").on_hover_text("next frame (.)").clicked() {
            t.playing = false;
            t.seek(t.frame + 1, n);
        }
        if ui.button(">|").on_hover_text("last frame (End)").clicked() {
            t.seek(n - 1, n);
        }
        egui::ComboBox::from_label("speed")
            .width(60.0)
            .selected_text(format!("{}×", t.speed))
            .show_ui(ui, |ui| {
                for s in [0.1, 0.25, 0.5, 1.0, 2.0] {
                    ui.selectable_value(&mut t.speed, s, format!("{s}×"));
                }
            });
        let mut f = t.frame;
        ui.add(
            egui::DragValue::new(&mut f)
                .range(0..=n - 1)
                .prefix("frame "),
        );
        if f != t.frame {
            t.seek(f, n);
        }
        ui.label(format!(
            "{:.2} s / {:.2} s",
            t.frame as f32 / fps,
            n as f32 / fps
        ));
        if let Some((a, b)) = t.loop_range {
            ui.label(format!("loop {a}–{b}"));
            if ui
                .small_button("×")
                .on_hover_text("stop looping (Esc)")
                .clicked()
            {
                t.loop_range = None;
            }
        }
        goto_field(ui, state, n, goto);
        super::distances::pair_choice(ui, state);
        ui.toggle_value(&mut state.joint_heatmap, "joints")
            .on_hover_text("each joint's error over the recording, a row per joint");
    });
}

/// The scrub bar, with the gaps in the data and the frames without UWB marked.
fn scrub_bar(ui: &mut egui::Ui, state: &mut AppState, n: usize) {
    let gaps: Vec<(usize, usize)> = state.loaded.as_ref().map_or(Vec::new(), |l| {
        l.recording
            .gaps
            .iter()
            .map(|g| (g.frame as usize, g.frames.max(1) as usize))
            .collect()
    });
    let (rect, resp) = ui.allocate_exact_size(
        egui::vec2(ui.available_width(), 18.0),
        egui::Sense::click_and_drag(),
    );
    let painter = ui.painter_at(rect);
    painter.rect_filled(rect, 3.0, ui.visuals().extreme_bg_color);
    let x_of = |f: usize| rect.left() + rect.width() * f as f32 / n.max(1) as f32;
    // frames without UWB over the whole bar; frames with a made-up IMU sample as its lower third
    let lower = rect.bottom() - rect.height() / 3.0..=rect.bottom();
    let marks = |runs: &[std::ops::Range<usize>], y: egui::Rangef, color: egui::Color32| {
        for (a, b) in merged_spans(runs, &x_of) {
            painter.rect_filled(egui::Rect::from_x_y_ranges(a..=b, y), 0.0, color);
        }
    };
    if let Some(l) = &state.loaded {
        marks(
            &l.no_uwb,
            rect.y_range(),
            egui::Color32::from_rgb(120, 90, 40),
        );
        marks(
            &l.filled_imu,
            lower.into(),
            egui::Color32::from_rgb(210, 170, 60),
        );
    }
    for (g, len) in &gaps {
        painter.rect_filled(
            egui::Rect::from_x_y_ranges(
                x_of(*g)..=x_of(g + len).max(x_of(*g) + 2.0),
                rect.y_range(),
            ),
            0.0,
            egui::Color32::from_rgb(200, 60, 60),
        );
    }
    let cx = x_of(state.timeline.frame);
    painter.line_segment(
        [egui::pos2(cx, rect.top()), egui::pos2(cx, rect.bottom())],
        egui::Stroke::new(2.0, ui.visuals().strong_text_color()),
    );
    if let Some(p) = resp
        .interact_pointer_pos()
        .filter(|_| resp.dragged() || resp.clicked())
    {
        let f = (((p.x - rect.left()) / rect.width()) * n as f32) as usize;
        state.timeline.seek(f, n);
    }
    resp.on_hover_text(
        "scrub; red = gaps in the data, brown = frames without UWB, yellow below = frames with an IMU sample the receiver interpolated or held",
    );
}

/// The x-spans of `runs` of frames, runs less than a pixel apart drawn as one rectangle.
fn merged_spans(runs: &[std::ops::Range<usize>], x_of: &dyn Fn(usize) -> f32) -> Vec<(f32, f32)> {
    let mut spans: Vec<(f32, f32)> = Vec::new();
    for r in runs {
        let (a, b) = (x_of(r.start), x_of(r.end));
        match spans.last_mut() {
            Some(last) if a - last.1 < 1.0 => last.1 = b,
            _ => spans.push((a, b)),
        }
    }
    spans
}

/// The shown runs' per-frame metrics (A's, B's, or both with their names); a click seeks.
fn metrics_plot(ui: &mut egui::Ui, state: &mut AppState, n: usize) {
    let runs: Vec<(&crate::app::state::Run, &str)> = match state.shown_runs() {
        (Some(a), Some(b)) => vec![(a, " A"), (b, " B")],
        (Some(a), None) => vec![(a, "")],
        _ => return,
    };
    let buckets = (ui.available_width() / 8.0).max(1.0) as usize;
    let series = |run: &crate::app::state::Run, f: fn(&crate::eval::FrameMetrics) -> f32| {
        let points = run
            .per_frame
            .iter()
            .enumerate()
            .filter(|(k, _)| run.posed.get(*k).copied().unwrap_or(false))
            .map(|(k, m)| [k as f64, f(m) as f64])
            .collect();
        super::decimate(points, buckets)
    };
    let has_gt = state
        .loaded
        .as_ref()
        .is_some_and(|l| l.ground_truth.is_some());
    let cursor = state.timeline.frame as f64;
    let mut seek = None;
    let plot = super::strip_plot("per-frame metrics");
    super::show_plot(ui, plot, |p| {
        for (run, name) in &runs {
            if has_gt {
                p.line(Line::new(
                    format!("JPE{name} (cm)"),
                    series(run, |m| m.jpe_cm),
                ));
                p.line(Line::new(
                    format!("SIP{name} (°)"),
                    series(run, |m| m.sip_deg),
                ));
            }
            p.line(Line::new(
                format!("UWB violation{name} (cm)"),
                series(run, |m| m.uwb_violation_cm),
            ));
        }
        p.vline(VLine::new("frame", cursor).color(egui::Color32::WHITE));
        if p.response().clicked() {
            seek = p.pointer_coordinate().map(|c| c.x.max(0.0) as usize);
        }
    });
    if let Some(f) = seek {
        state.timeline.seek(f, n);
    }
}
