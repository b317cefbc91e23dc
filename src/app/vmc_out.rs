//! "Stream to VMC…": the poses the timeline shows, of the run drawn as the prediction, sent to
//! avatar software (VSeeFace, VMagicMirror, Unity, Unreal, Blender) as the live session sends
//! them (`live::vmc`), so a recording drives an avatar as it plays or is scrubbed. Each frame is
//! sent once as it comes up; a live session streams its own poses instead.

use super::UltraposeApp;
use super::state::Run;
use crate::body::motion::FramePose;
use crate::live::vmc::VmcSender;
use std::net::SocketAddr;

/// The dialog's address while it is open, and the stream once started.
#[derive(Default)]
pub struct VmcOut {
    dialog: Option<String>,
    stream: Option<Stream>,
}

struct Stream {
    sender: VmcSender,
    /// The last frame sent: a frame shown again (paused) is not sent again.
    last: Option<usize>,
    /// Sends that failed (no receiver listening loses the frame, nothing else).
    failed: u64,
}

impl VmcOut {
    /// Streams to `to` from now on.
    pub fn start(&mut self, to: SocketAddr) -> std::io::Result<()> {
        self.stream = Some(Stream {
            sender: VmcSender::new(to, crate::body::Skeleton::smpl_male())?,
            last: None,
            failed: 0,
        });
        Ok(())
    }

    /// Frames sent so far.
    pub fn sent(&self) -> Option<u64> {
        self.stream.as_ref().map(|s| s.sender.sent)
    }

    /// Sends frame `frame` of `run` unless it was the last one sent or is not posed.
    fn show(&mut self, run: &Run, frame: usize) {
        let Some(s) = self.stream.as_mut() else {
            return;
        };
        if s.last == Some(frame) || !run.posed.get(frame).copied().unwrap_or(false) {
            return;
        }
        let pose = FramePose {
            local_rot: run.motion.local_rot[frame],
            root: run.motion.root[frame],
            ..Default::default()
        };
        if s.sender.send(&pose).is_err() {
            s.failed += 1;
        }
        s.last = Some(frame);
    }

    /// The menu's button: "Stream to VMC…" opens the dialog; while streaming, it stops.
    pub fn menu_button(&mut self, ui: &mut egui::Ui, has_recording: bool) {
        match &self.stream {
            Some(s) => {
                let label = format!("Stop VMC ({}, {} sent)", s.sender.to(), s.sender.sent);
                let hover = format!("{} sends failed (no receiver)", s.failed);
                if ui.button(label).on_hover_text(hover).clicked() {
                    self.stream = None;
                }
            }
            None => {
                let button = ui
                    .add_enabled(has_recording, egui::Button::new("Stream to VMC…"))
                    .on_hover_text("the poses shown, as they play, to VSeeFace, Unity, Blender… (VMC over UDP)");
                if button.clicked() {
                    self.dialog = Some("127.0.0.1:39539".into());
                }
            }
        }
    }
}

impl UltraposeApp {
    /// The dialog asking where to stream, and the shown frame sent.
    pub(super) fn vmc_out(&mut self, ctx: &egui::Context) {
        if let Some(addr) = self.vmc.dialog.as_mut() {
            let (mut open, mut start) = (true, false);
            egui::Window::new("Stream to VMC")
                .open(&mut open)
                .collapsible(false)
                .show(ctx, |ui| {
                    ui.horizontal(|ui| {
                        ui.label("receiver (host:port; VSeeFace and EVMC4U listen on 39539)");
                        ui.text_edit_singleline(addr);
                    });
                    start = ui.button("start").clicked();
                });
            if start {
                let parsed = addr.trim().parse::<SocketAddr>().map_err(|e| {
                    format!(
                        "VMC receiver: `{}` is not a host:port address ({e})",
                        addr.trim()
                    )
                });
                match parsed.and_then(|to| self.vmc.start(to).map_err(|e| format!("VMC: {e}"))) {
                    Ok(()) => self.vmc.dialog = None,
                    Err(e) => self.state.error = Some(e),
                }
            } else if !open {
                self.vmc.dialog = None;
            }
        }
        if self.live.is_none()
            && let Some(run) = self.state.shown_runs().0
        {
            self.vmc.show(run, self.state.timeline.frame);
        }
    }
}
