//! Why a live session stops.

use std::net::SocketAddr;

/// Why a live session stopped before its stream ended. A bad datagram or a failed write to the
/// recording is none of these: the session counts it and goes on.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    #[error("cannot listen on {addr}: {error}")]
    Listen {
        addr: SocketAddr,
        error: std::io::Error,
    },
    #[error(transparent)]
    Record(#[from] crate::record::mcap_io::RecordError),
    #[error("the online poser: {0}")]
    Pose(#[from] candle_core::Error),
    #[error("the calibration as metadata: {0}")]
    Metadata(#[from] serde_json::Error),
    #[error("live session: a pose came out for no frame taken")]
    PoseForNoFrame,
}
