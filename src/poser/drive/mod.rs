//! The drivers: sensor frames in, poses out. The offline driver (`offline`: windows after their
//! history, smoothed over both sides) and the online one (`online`: one pose per frame, no
//! lookahead), either behind `frame_driver`; what both do around the sampler: the root held on
//! the feet in contact (`contact_root`) and each sensor's heading drift read off its hinge
//! (`heading_drift`).

pub mod contact_root;
pub mod frame_driver;
pub mod heading_drift;
pub mod offline;
pub mod online;
