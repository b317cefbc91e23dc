//! ultrapose: wearable full-body motion capture from six IMUs and UWB ranging.
//!
//! The modules follow the data flow: `body` → `motion_io` → `signals` → `layout` → `poser` →
//! `record` → `eval` → `live` → `app`, each using only those before it (docs/architecture.md;
//! `tests/architecture.rs` checks it).

pub mod allocator;
#[cfg(feature = "app")]
pub mod app;
pub mod assets;
pub mod body;
pub mod bounded;
pub mod eval;
pub mod layout;
pub mod live;
pub mod motion_io;
pub mod poser;
pub mod provenance;
pub mod record;
pub mod settings;
pub mod signals;
pub mod staged;
