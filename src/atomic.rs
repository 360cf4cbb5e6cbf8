//! Outputs that appear whole or not at all: a folder written under a temporary name, flushed to disk, then renamed into place.
use std::path::Path;

use crate::io_error::IoError;

type Result<T> = std::result::Result<T, IoError>;

/// Writes `bytes` to `path` through a temporary file beside it and a rename: readers see
/// the old file or the new one, never a half-written one.
pub fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp"));
    std::fs::write(&tmp, bytes)
        .map_err(|e| IoError::new(format!("writing {}", tmp.display()), e))?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        IoError::new(
            format!("renaming {} to {}", tmp.display(), path.display()),
            e,
        )
    })
}

/// Flushes every file under `dir` and the folders themselves to disk (`fsync`), so a rename
/// that follows publishes complete contents even across a power loss.
pub fn sync_tree(dir: &Path) -> Result<()> {
    let io = |what: &str, p: &Path, e| IoError::new(format!("{what} {}", p.display()), e);
    for entry in std::fs::read_dir(dir).map_err(|e| io("reading", dir, e))? {
        let p = entry.map_err(|e| io("reading", dir, e))?.path();
        if p.is_dir() {
            sync_tree(&p)?;
        } else {
            std::fs::File::open(&p)
                .and_then(|f| f.sync_all())
                .map_err(|e| io("flushing", &p, e))?;
        }
    }
    sync_dir(dir)
}

/// Flushes a folder's entries (its renames and new files) to disk.
pub fn sync_dir(dir: &Path) -> Result<()> {
    std::fs::File::open(dir)
        .and_then(|f| f.sync_all())
        .map_err(|e| IoError::new(format!("flushing folder {}", dir.display()), e))
}

/// Publishes the complete folder `part` as `dest`: flushed, then renamed. An existing `dest`
/// (an earlier result) is moved aside first and removed only after the new one is in
/// place, so at every moment `dest` is either the old folder or the new one (after a crash
/// between the two renames the old one remains as `dest.old`).
pub fn publish_dir(part: &Path, dest: &Path) -> Result<()> {
    sync_tree(part)?;
    let old = dest.with_file_name(format!(
        "{}.old",
        dest.file_name().unwrap_or_default().to_string_lossy()
    ));
    let rename = |a: &Path, b: &Path| {
        std::fs::rename(a, b)
            .map_err(|e| IoError::new(format!("renaming {} to {}", a.display(), b.display()), e))
    };
    let replaced = dest.exists();
    if replaced {
        if old.exists() {
            std::fs::remove_dir_all(&old)
                .map_err(|e| IoError::new(format!("removing {}", old.display()), e))?;
        }
        rename(dest, &old)?;
    }
    rename(part, dest)?;
    if let Some(parent) = dest.parent().filter(|p| !p.as_os_str().is_empty()) {
        sync_dir(parent)?;
    }
    if replaced {
        std::fs::remove_dir_all(&old)
            .map_err(|e| IoError::new(format!("removing {}", old.display()), e))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_published_folder_replaces_the_old_one_whole() {
        let t = tempfile::tempdir().unwrap();
        let dest = t.path().join("out");
        std::fs::create_dir_all(&dest).unwrap();
        std::fs::write(dest.join("stale.txt"), "old").unwrap();
        let part = t.path().join("out.part");
        std::fs::create_dir_all(part.join("sub")).unwrap();
        std::fs::write(part.join("sub/a.txt"), "new").unwrap();
        publish_dir(&part, &dest).unwrap();
        assert_eq!(
            std::fs::read_to_string(dest.join("sub/a.txt")).unwrap(),
            "new"
        );
        assert!(!dest.join("stale.txt").exists() && !part.exists());
        assert!(!t.path().join("out.old").exists());
    }
}
