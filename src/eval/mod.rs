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
