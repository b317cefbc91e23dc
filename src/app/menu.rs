//! The menu bar (files, live, status and the file jobs in flight), the file dialog's answers, and
//! the error window.

use super::UltraposeApp;
use super::panels::files::Purpose;

impl UltraposeApp {
    pub(super) fn menu_bar(&mut self, ui: &mut egui::Ui, panel_frame: egui::Frame) {
        egui::Panel::top("menu").frame(panel_frame).show(ui, |ui| {
            ui.horizontal(|ui| {
                if ui.button("Open…").clicked() {
                    self.files.show(Purpose::OpenRecording, "");
                }
                if ui
                    .button("Open folder…")
                    .on_hover_text("a table of the folder's recordings with their metrics")
                    .clicked()
                {
                    self.files.show(Purpose::OpenFolder, "");
                }
                let has = self.state.loaded.is_some();
                if ui
                    .add_enabled(has, egui::Button::new("Save recording…"))
                    .clicked()
                {
                    self.files.show(Purpose::SaveRecording, "annotated.mcap");
                }
                if ui
                    .add_enabled(has, egui::Button::new("Export to Rerun…"))
                    .on_hover_text(
                        "a .rrd file with the skeletons, sensors, UWB pairs, layout and plots",
                    )
                    .clicked()
                {
                    self.files.show(Purpose::ExportRerun, "annotated.rrd");
                }
                if ui
                    .add_enabled(has, egui::Button::new("Screenshot…"))
                    .clicked()
                {
                    self.files.show(Purpose::SaveScreenshot, "viewport.png");
                }
                if ui
                    .add_enabled(has, egui::Button::new("Export video…"))
                    .on_hover_text("the viewport of every frame as an H.264 MP4 (1280×720)")
                    .clicked()
                {
                    self.files.show(Purpose::ExportVideo, "viewport.mp4");
                }
                self.vmc.menu_button(ui, has);
                ui.toggle_value(&mut self.show_layout, "Spatial layout");
                if let Some((client, _)) = &self.live {
                    if ui.button("Stop live").clicked() {
                        client.stop();
                    }
                } else if ui.button("Live…").clicked() {
                    self.live_dialog = Some(super::live::LiveDialog::default());
                }
                ui.separator();
                ui.label(&self.state.status);
                for (doing, since) in self.jobs.running() {
                    ui.separator();
                    ui.spinner();
                    ui.label(format!("{doing}… {:.1} s", since.as_secs_f32()));
                }
            });
        });
    }

    /// Does what the file dialog was closed with.
    pub(super) fn file_dialog(&mut self, ctx: &egui::Context) {
        if let Some((purpose, path)) = self.files.ui(ctx) {
            match purpose {
                Purpose::OpenRecording => self.open(&path),
                Purpose::OpenSmplModel => self.open_smpl_model(&path),
                Purpose::SaveRecording => self.save_recording(&path),
                Purpose::ExportRerun => self.export_rerun(&path),
                Purpose::OpenFolder => self.open_folder(&path),
                Purpose::ExportVideo => self.export_video(&path),
                Purpose::SaveScreenshot => {
                    let crop = self.viewport_rect;
                    self.screenshot_pending = Some((path, crop));
                }
            }
        }
    }

    /// The folder table, while it is open; a click on a recording opens it.
    pub(super) fn folder_window(&mut self, ctx: &egui::Context) {
        if let Some(p) = self.folder.ui(ctx) {
            self.open(&p);
        }
    }

    /// The last error, until the user closes it.
    pub(super) fn error_window(&mut self, ctx: &egui::Context) {
        if let Some(err) = self.state.error.clone() {
            let mut open = true;
            egui::Window::new("Error")
                .open(&mut open)
                .collapsible(false)
                .show(ctx, |ui| {
                    ui.colored_label(egui::Color32::from_rgb(255, 110, 100), err);
                });
            if !open {
                self.state.error = None;
            }
        }
    }
}
