//! Output files written whole or not at all. Each is written to its temporary beside it
//! (`NAME.partial`, the same folder so the rename stays on one file system) and renamed over its
//! name once complete, so a run killed at any moment never leaves a truncated file under the
//! final name: the old file stays, or none. A temporary a killed run left behind is truncated and
//! replaced by the next write to that name, and removed when a write fails.

use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// Where `path` is written before it is complete.
pub fn temporary(path: &Path) -> PathBuf {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".partial");
    PathBuf::from(tmp)
}

/// A final name whose content is being written to its [`temporary`]: renamed into place by
/// [`commit`](Self::commit); dropped uncommitted (an error on the way), the temporary is removed.
/// Whatever writes the temporary (a buffer of ours, a library's own file sink) stages through it.
pub struct Staged {
    path: PathBuf,
    committed: bool,
}

impl Staged {
    pub fn new(path: &Path) -> Self {
        Staged {
            path: path.to_owned(),
            committed: false,
        }
    }

    /// The final name.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Where the content goes until it is complete.
    pub fn temporary(&self) -> PathBuf {
        temporary(&self.path)
    }

    /// Renames the complete temporary over the final name.
    pub fn commit(mut self) -> std::io::Result<()> {
        std::fs::rename(self.temporary(), &self.path)?;
        self.committed = true;
        Ok(())
    }
}

impl Drop for Staged {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_file(self.temporary());
        }
    }
}

/// Writes `path` through its temporary: `write` fills the temporary, which is renamed over
/// `path` when it returns Ok and removed when it fails.
pub fn replace_file<E: From<std::io::Error>>(
    path: &Path,
    write: impl FnOnce(&Path) -> Result<(), E>,
) -> Result<(), E> {
    let staged = Staged::new(path);
    write(&staged.temporary())?;
    Ok(staged.commit()?)
}

/// A file written through a buffer into its temporary, renamed into place by
/// [`commit`](Self::commit); dropped uncommitted, the temporary is removed.
pub struct StagedFile {
    // (closed before the stage removes its temporary)
    out: BufWriter<File>,
    staged: Staged,
}

impl StagedFile {
    pub fn create(path: &Path) -> std::io::Result<Self> {
        let staged = Staged::new(path);
        Ok(StagedFile {
            out: BufWriter::new(File::create(staged.temporary())?),
            staged,
        })
    }

    /// The final name.
    pub fn path(&self) -> &Path {
        self.staged.path()
    }

    /// Flushes the file to disk and renames it over its final name.
    pub fn commit(self) -> std::io::Result<()> {
        let StagedFile { out, staged } = self;
        out.into_inner().map_err(|e| e.into_error())?.sync_all()?;
        staged.commit()
    }
}

impl Write for StagedFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.out.write(buf)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}

/// Archives (an `.npz`) seek back to write their directory.
impl Seek for StagedFile {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.out.seek(pos)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_appears_only_when_complete_and_an_abandoned_one_leaves_nothing() {
        let dir = std::env::temp_dir().join(format!("ultrapose-staged-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("out.bvh");
        std::fs::write(&path, "old").unwrap();
        let mut f = StagedFile::create(&path).unwrap();
        f.write_all(b"new, half").unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "old");
        drop(f);
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "old");
        assert!(!temporary(&path).exists(), "abandoned: removed");
        let mut f = StagedFile::create(&path).unwrap();
        f.write_all(b"new, whole").unwrap();
        f.commit().unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "new, whole");
        assert!(!temporary(&path).exists());
        // a temporary a killed run left is replaced by the next write
        std::fs::write(temporary(&path), "stale").unwrap();
        replace_file(&path, |tmp| std::fs::write(tmp, "newer")).unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "newer");
        assert!(!temporary(&path).exists());
        let failed: std::io::Result<()> = replace_file(&path, |tmp| {
            std::fs::write(tmp, "x")?;
            Err(std::io::Error::other("failed"))
        });
        assert!(failed.is_err() && !temporary(&path).exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
