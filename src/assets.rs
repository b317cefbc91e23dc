//! The files ultrapose ships (the model, the demo recording), found wherever the binary runs. A
//! shipped path such as `assets/models/udp-compact` that does not exist relative to the working
//! directory is looked up, in order, under the data directory (`--data-dir`, or the
//! `ULTRAPOSE_DATA` environment variable), beside the executable and in `../share/ultrapose` from
//! it (as installers lay data out), and in the source tree the binary was built from (so a
//! `cargo install --path .` runs from any directory while its clone stays).

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

static DATA_DIR: OnceLock<PathBuf> = OnceLock::new();

/// The data directory to look in first (the command line's `--data-dir`); set once, at start.
pub fn set_data_dir(dir: PathBuf) {
    let _ = DATA_DIR.set(dir);
}

/// Where the shipped files may lie, most specific first.
fn roots() -> Vec<PathBuf> {
    let mut roots: Vec<PathBuf> = DATA_DIR.get().cloned().into_iter().collect();
    roots.extend(std::env::var_os("ULTRAPOSE_DATA").map(PathBuf::from));
    if let Some(exe_dir) = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(Path::to_owned))
    {
        roots.push(exe_dir.join("../share/ultrapose"));
        roots.push(exe_dir);
    }
    roots.push(PathBuf::from(env!("CARGO_MANIFEST_DIR")));
    roots
}

/// `path` itself where it exists or is not a shipped path (under `assets/` or `recordings/`),
/// else the first copy of it under the roots above (or `path`, for the error to name).
pub fn resolve(path: &Path) -> PathBuf {
    let shipped =
        path.is_relative() && (path.starts_with("assets") || path.starts_with("recordings"));
    if path.exists() || !shipped {
        return path.to_owned();
    }
    roots()
        .into_iter()
        .map(|r| r.join(path))
        .find(|p| p.exists())
        .unwrap_or_else(|| path.to_owned())
}
