//! Evaluation: the paper's metric protocol (SIP, angle, joint-position and jitter errors,
//! cumulative translation error) and our UWB distance violation, per sequence and as a report,
//! and the runs that produce them.

pub mod infer;
pub mod metrics;
pub mod plausibility;
pub mod report;
pub mod run;
pub mod uwb_noise;

pub use infer::infer_recording;
pub use metrics::{
    FrameMetrics, SequenceMetrics, evaluate_sequence, frame_score, per_frame, score_recording,
};
pub use report::EvalReport;
pub use run::{EvalPass, evaluate_clips, predict};

/// Why an evaluation or a posing pass stopped.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("{}: {reason}", file.display())]
    Lacks {
        file: std::path::PathBuf,
        reason: &'static str,
    },
    #[error(transparent)]
    Record(#[from] crate::record::mcap_io::RecordError),
    #[error(transparent)]
    Model(#[from] crate::poser::model::ModelError),
    #[error("posing: {0}")]
    Pose(#[from] candle_core::Error),
    #[error("the settings as metadata: {0}")]
    Metadata(#[from] serde_json::Error),
    #[error(transparent)]
    Io(#[from] std::io::Error),
    #[error("evaluation workers: {0}")]
    Workers(String),
}
