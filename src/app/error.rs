//! The app's errors, shown in its error window.

use std::path::PathBuf;

/// Why the app could not open, or could not open a file or start a session.
#[derive(Debug, thiserror::Error)]
pub enum AppError {
    #[error(
        "no display ($DISPLAY and $WAYLAND_DISPLAY are unset): use the headless commands, e.g. `ultrapose infer recordings/demo.mcap -o out.mcap && ultrapose metrics out.mcap`, or run under xvfb-run"
    )]
    NoDisplay,
    #[error("cannot open the window: {0}")]
    Window(String),
    #[error(transparent)]
    Record(#[from] crate::record::mcap_io::RecordError),
    #[error(transparent)]
    Import(#[from] crate::motion_io::ImportError),
    #[error(transparent)]
    Noise(#[from] crate::signals::noise::UnknownNoise),
    #[error("cannot open a socket to stream VMC from: {0}")]
    Vmc(std::io::Error),
    #[error("cannot start the live session's thread: {0}")]
    Thread(std::io::Error),
    #[error(transparent)]
    Rerun(#[from] crate::record::rerun_log::RerunError),
    #[error(transparent)]
    Video(#[from] super::video::VideoError),
    #[error(transparent)]
    Model(#[from] crate::poser::model::ModelError),
    #[error(transparent)]
    Live(#[from] crate::live::session::LiveError),
    #[error(transparent)]
    SmplModel(#[from] crate::body::smpl_model::SmplModelError),
    #[error("{}: no faces (`f`, (F,3)) in the model file; the body mesh needs them", .0.display())]
    NoFaces(PathBuf),
    #[error("{}: {error}", file.display())]
    File {
        file: PathBuf,
        error: std::io::Error,
    },
    #[error("{}: {error}", file.display())]
    Image {
        file: PathBuf,
        error: image::ImageError,
    },
    #[error("{what} '{text}': {error}")]
    Address {
        what: &'static str,
        text: String,
        error: std::net::AddrParseError,
    },
}
