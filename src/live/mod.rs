//! Live capture: the wire format, adapters for existing hardware streams, who may feed a session
//! and the sequence windows that refuse replays, the clocks, aligning packets onto the model
//! clock, calibration, the receiver, the online session that poses and records, and the replay
//! sender that makes the whole path testable without hardware.

pub mod adapters;
pub mod admission;
pub mod calibration;
pub mod clock;
pub mod file_import;
pub mod fuser;
pub mod protocol;
mod receiver;
pub mod recorder;
pub mod refuse;
pub mod replay;
#[cfg(feature = "rerun")]
pub mod rerun_out;
pub mod sequence;
pub mod session;
pub mod slimevr;
pub mod vmc;
