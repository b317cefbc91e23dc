//! Recordings and exports: the `.mcap` recording format every part of ultrapose reads and writes,
//! the research datasets' takes imported as recordings, Rerun logging, and exports to BVH,
//! AMASS-style npz and CSV.

pub mod collector;
pub mod foxglove_geometry;
pub mod frame_stream;
pub mod frame_writer;
mod latched;
pub mod mcap_io;
pub mod mcap_read;
pub mod pose_settings;
pub mod proto;
pub mod recording;
pub mod recover;
pub mod research;
pub mod research_splits;
pub mod sensor_files;

pub use collector::{read_recording, read_training_pairs};
pub use frame_stream::{StreamedFrame, scan_frames, stream_frames};
pub use frame_writer::{FrameWriter, write_recording};
pub use mcap_io::RecordingWriter;
pub use mcap_read::ReadReport;
pub use recording::{Prediction, Recording};

/// Channel topics; they mirror the Rerun entity tree.
pub mod topics {
    pub const IMU: &str = "/imu";
    pub const UWB: &str = "/uwb";
    pub const GT_POSE: &str = "/gt/pose";
    pub const PRED_POSE: &str = "/pred/pose";
    pub const PRED_SCORE: &str = "/plots/pred";
    pub const GAPS: &str = "/events/gaps";
    pub const SETTINGS: &str = "/events/settings";
    pub const ESTIMATES: &str = "/events/estimates";
    pub const TF: &str = "/tf";
    pub const GT_SKELETON: &str = "/world/gt/skeleton";
    pub const PRED_SKELETON: &str = "/world/pred/skeleton";
    pub const SENSORS: &str = "/world/sensors";
    pub const UWB_PAIRS: &str = "/world/uwb/pairs";
    pub const RAW_PACKETS: &str = "/raw/packets";
}
pub mod export;
pub mod export_stream;
#[cfg(feature = "rerun")]
pub mod rerun_log;
