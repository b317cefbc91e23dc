//! The 3D viewport: camera interaction, the scene built from the app's state and camera (the
//! recording's bodies, sensors and UWB pairs, or the live pose), the wgpu paint callback, and the
//! labels of violated UWB pairs.

use super::UltraposeApp;
use super::camera::OrbitCamera;
use super::render::{Geometry, SceneCallback};
use super::scene;
use super::state::{AppState, Arrangement, Run};
use crate::body::SensorSites;
use crate::body::skeleton::NUM_JOINTS;
use crate::body::{PAIRS, Pose};
use crate::signals::SensorFrame;
use glam::Vec3;
use std::sync::Arc;

/// Labels drawn over the scene: a point in the world and its text.
pub type Labels = Vec<(Vec3, String)>;

impl UltraposeApp {
    pub(super) fn viewport(&mut self, ui: &mut egui::Ui, reset_camera: bool) {
        // a partial sensor set says so above the scene, for as long as it is open
        if self.live.is_none()
            && let Some(banner) = self.state.loaded.as_ref().and_then(|l| l.missing.as_ref())
        {
            ui.label(egui::RichText::new(banner).color(egui::Color32::from_rgb(240, 190, 90)));
        }
        let rect = ui.available_rect_before_wrap();
        self.viewport_rect = Some(rect);
        let resp = ui.allocate_rect(rect, egui::Sense::click_and_drag());
        if reset_camera || resp.double_clicked() {
            self.camera = OrbitCamera::default();
        }
        self.camera_bookmarks(ui.ctx());
        let d = resp.drag_delta();
        if resp.dragged_by(egui::PointerButton::Primary) {
            self.camera.orbit(d.x, d.y);
        } else if resp.dragged_by(egui::PointerButton::Secondary)
            || resp.dragged_by(egui::PointerButton::Middle)
        {
            self.camera.pan(d.x, d.y);
        }
        if resp.hovered() {
            let scroll = ui.input(|i| i.smooth_scroll_delta.y);
            if scroll != 0.0 {
                self.camera.zoom(scroll);
            }
        }
        let mut g = Geometry::default();
        let mut labels = Labels::new();
        if self.live.is_some() {
            self.live_geometry(&mut g, &mut labels);
        } else if self.state.loaded.is_some() {
            self.recording_geometry(&mut g, &mut labels);
        } else {
            g.grid(Vec3::ZERO, 12, 0.5);
        }
        self.drawn_triangles = g.triangles.len() / 3;
        self.paint(ui, rect, g, labels);
    }

    /// Ctrl+1…4 keeps the current view, 1…4 goes back to it.
    fn camera_bookmarks(&mut self, ctx: &egui::Context) {
        if ctx.egui_wants_keyboard_input() {
            return;
        }
        let keys = [
            egui::Key::Num1,
            egui::Key::Num2,
            egui::Key::Num3,
            egui::Key::Num4,
        ];
        ctx.input(|i| {
            for (k, key) in keys.iter().enumerate() {
                if !i.key_pressed(*key) {
                    continue;
                }
                if i.modifiers.command {
                    self.bookmarks[k] = Some(self.camera);
                    self.state.status = format!("camera view {} kept", k + 1);
                } else if let Some(c) = self.bookmarks[k] {
                    self.camera = c;
                }
            }
        });
    }

    /// The live session's latest pose, its sensors and UWB pairs.
    fn live_geometry(&mut self, g: &mut Geometry, labels: &mut Labels) {
        let Some((_, view)) = self.live.as_mut() else {
            return;
        };
        view.drawing();
        let v = &self.state.view;
        let Some(p) = &view.pose else {
            g.grid(Vec3::ZERO, 12, 0.5);
            return;
        };
        if v.follow_root {
            self.camera.target = Vec3::new(p.joints[0].x, 0.9, p.joints[0].z);
        }
        g.grid(self.camera.target, 12, 0.5);
        g.skeleton(p, Vec3::ZERO, scene::PRED_COLOR, None);
        if let Some(frame) = &view.frame {
            let sites = self.sites.positions(p);
            if v.show_sensors {
                g.sensors(&sites, frame, Vec3::ZERO, v.show_accel);
            }
            if v.show_uwb {
                uwb_overlay(g, labels, &sites, frame, v.uwb_threshold_cm, Vec3::ZERO);
            }
        }
    }

    /// The loaded recording at the current frame (see [`recording_scene`]).
    fn recording_geometry(&mut self, g: &mut Geometry, labels: &mut Labels) {
        recording_scene(&self.state, &mut self.camera, &self.sites, g, labels);
    }

    /// Hands the scene to the wgpu callback and draws the labels and the empty-state hint.
    fn paint(&self, ui: &mut egui::Ui, rect: egui::Rect, g: Geometry, labels: Labels) {
        let ppp = ui.ctx().pixels_per_point();
        let aspect = rect.width() / rect.height().max(1.0);
        let cb = SceneCallback {
            geometry: Arc::new(g),
            view_proj: self.camera.view_proj(aspect),
            background: super::render::VIEWPORT_BACKGROUND,
            size_px: [(rect.width() * ppp) as u32, (rect.height() * ppp) as u32],
        };
        ui.painter()
            .add(eframe::egui_wgpu::Callback::new_paint_callback(rect, cb));
        let painter = ui.painter_at(rect);
        for (p, text) in labels {
            if let Some((x, y)) = self.camera.project(aspect, p) {
                let pos = egui::pos2(
                    rect.left() + x * rect.width(),
                    rect.top() + y * rect.height(),
                );
                painter.text(
                    pos,
                    egui::Align2::CENTER_CENTER,
                    text,
                    egui::FontId::proportional(12.0),
                    egui::Color32::from_rgb(255, 120, 100),
                );
            }
        }
        if self.state.loaded.is_none() {
            painter.text(
                rect.center(),
                egui::Align2::CENTER_CENTER,
                "Open a recording (the Open… button, or drop a file here)",
                egui::FontId::proportional(16.0),
                egui::Color32::GRAY,
            );
        }
    }
}

/// The UWB pairs between the sensor sites, coloured by how far the pose's distance is from the
/// measured one, and a label on each pair at or above `threshold_cm`.
fn uwb_overlay(
    g: &mut Geometry,
    labels: &mut Labels,
    sites: &[Vec3; crate::body::sensors::NUM_SENSORS],
    frame: &SensorFrame,
    threshold_cm: f32,
    offset: Vec3,
) {
    let viol = frame.uwb_violations(sites);
    g.uwb_pairs(sites, &viol, threshold_cm / 100.0, offset);
    for (k, &(i, j)) in PAIRS.iter().enumerate() {
        if let Some(x) = viol[k].filter(|x| *x * 100.0 >= threshold_cm) {
            labels.push((
                0.5 * (sites[i] + sites[j]) + offset,
                format!("{:.1} cm", x * 100.0),
            ));
        }
    }
}

/// Each joint's colour by its error against the truth, both bodies root-aligned.
fn joint_error_colors(p: &Pose, truth: &Pose) -> [[f32; 4]; NUM_JOINTS] {
    let align = truth.joints[0] - p.joints[0];
    std::array::from_fn(|j| scene::error_color((p.joints[j] + align - truth.joints[j]).length()))
}

/// The loaded recording at the current frame: ground truth and the shown run's
/// prediction (overlaid or side by side, as bones or skinned), coloured by error if asked.
pub fn recording_scene(
    state: &AppState,
    camera: &mut OrbitCamera,
    sites: &SensorSites,
    g: &mut Geometry,
    labels: &mut Labels,
) {
    let Some(l) = &state.loaded else {
        return;
    };
    let f = state.timeline.frame;
    let v = state.view.clone();
    let gt = l.gt_pose(f);
    let gt = gt.as_ref();
    let posed = |r: &&Run| r.posed.get(f).copied().unwrap_or(false);
    let (run, second) = state.shown_runs();
    let (run, second) = (run.filter(posed), second.filter(posed));
    // the prediction starts at the origin; put its first frame where the truth starts
    let align = match (l.ground_truth.as_ref(), run) {
        (Some(t), Some(r)) => (t.root[0] - r.motion.root[0]) * Vec3::new(1.0, 0.0, 1.0),
        _ => Vec3::ZERO,
    };
    let right = {
        let fwd = (camera.target - camera.eye()) * Vec3::new(1.0, 0.0, 1.0);
        fwd.normalize_or(Vec3::Z).cross(Vec3::Y)
    };
    let side_by_side = v.arrangement == Arrangement::SideBySide && gt.is_some();
    let pred_offset = align
        + if side_by_side && v.show_gt {
            right
        } else {
            Vec3::ZERO
        };
    let focus = gt
        .map(|p| p.joints[0])
        .or(run.map(|r| r.pose(f).joints[0] + pred_offset));
    if v.follow_root
        && let Some(c) = focus
    {
        let between = if side_by_side && run.is_some() {
            right * 0.5
        } else {
            Vec3::ZERO
        };
        camera.target = Vec3::new(c.x, 0.9, c.z) + between;
    }
    g.grid(camera.target, 12, 0.5);
    let frame = &l.frames[f];
    // with an SMPL model file the bodies are drawn skinned instead of as bones
    let mesh = state.body_mesh.as_ref().filter(|_| v.show_mesh);
    let gt_mesh = mesh
        .filter(|_| v.show_gt || (v.show_pred && v.color_by_error))
        .zip(l.ground_truth.as_deref().filter(|_| gt.is_some()))
        .map(|(m, t)| m.vertices(t, f));
    if v.show_gt
        && let Some(p) = gt
    {
        match (mesh, &gt_mesh) {
            (Some(m), Some((verts, _))) => {
                g.mesh(verts, m.faces(), |_| scene::GT_COLOR, Vec3::ZERO)
            }
            _ => g.skeleton(p, Vec3::ZERO, scene::GT_COLOR, None),
        }
        if v.show_sensors && run.is_none() {
            g.sensors(&sites.positions(p), frame, Vec3::ZERO, v.show_accel);
        }
    }
    let Some(r) = run.filter(|_| v.show_pred) else {
        return;
    };
    let p = &r.pose(f);
    // errors with both bodies root-aligned
    match mesh {
        Some(m) => {
            let (verts, root) = m.vertices(&r.motion, f);
            let truth = gt_mesh.as_ref().filter(|_| v.color_by_error);
            let color = |i: usize| match truth {
                Some((t, t_root)) => {
                    scene::error_color(((verts[i] - root) - (t[i] - *t_root)).length())
                }
                None => scene::PRED_COLOR,
            };
            g.mesh(&verts, m.faces(), color, pred_offset);
        }
        None => {
            let colors = gt
                .filter(|_| v.color_by_error)
                .map(|t| joint_error_colors(p, t));
            g.skeleton(p, pred_offset, scene::PRED_COLOR, colors.as_ref());
        }
    }
    if let Some(b) = second {
        g.skeleton(&b.pose(f), pred_offset, scene::RUN_B_COLOR, None);
    }
    let sites = sites.positions(p);
    if v.show_sensors {
        g.sensors(&sites, frame, pred_offset, v.show_accel);
    }
    if v.show_uwb {
        uwb_overlay(g, labels, &sites, frame, v.uwb_threshold_cm, pred_offset);
    }
}
