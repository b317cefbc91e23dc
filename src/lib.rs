//! ultrapose: wearable full-body motion capture from six IMUs and UWB ranging.
//!
//! The modules follow the data flow: `body` → `motion_io` → `signals` → `layout` → `poser` →
//! `eval` / `record` → `live` → `app`.

#[cfg(feature = "app")]
pub mod app;
pub mod assets;
pub mod bench;
pub mod body;
pub mod cli;
pub mod eval;
pub mod fuzz_targets;
pub mod layout;
pub mod live;
pub mod motion_io;
pub mod poser;
pub mod provenance;
pub mod record;
pub mod results;
pub mod signals;
