//! Atomic file output: readers see the old file or the whole new one, never a part.
//!
//! An existing output that is a symlink is written through (the link stays, its target is
//! replaced); one that is not a regular file (a directory, FIFO, socket or device) is refused
//! rather than replaced by a regular file.

use std::io::{Error, ErrorKind, Write};
use std::path::{Path, PathBuf};

/// Writes `bytes` to a temporary file beside `path`'s target, syncs it, then renames it over the
/// target.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    write_atomic_all(&[(path, bytes)]).map_err(|(_, e)| e)
}

/// Writes several files all or nothing: every temporary file is written and synced before any is
/// renamed into place, so a failure to write one (a missing folder, a full disk, a refused
/// target) leaves every output as it was. On error, the path it concerns comes with it.
pub fn write_atomic_all(files: &[(&Path, &[u8])]) -> Result<(), (PathBuf, Error)> {
    let mut staged: Vec<(PathBuf, PathBuf)> = Vec::with_capacity(files.len());
    let mut targets: Vec<(PathBuf, &Path)> = Vec::with_capacity(files.len());
    for (path, _) in files {
        let target = target_of(path).map_err(|e| (path.to_path_buf(), e))?;
        let key = same_file_key(&target);
        if let Some((_, first)) = targets.iter().find(|(k, _)| *k == key) {
            // both would stage beside one target, and one would silently replace the other
            let message = format!(
                "is the same file as the output {} (through a symbolic link); give each output its own file",
                first.display()
            );
            return Err((
                path.to_path_buf(),
                Error::new(ErrorKind::InvalidInput, message),
            ));
        }
        targets.push((key, path));
    }
    let result = (|| {
        for (path, bytes) in files {
            let target = target_of(path).map_err(|e| (path.to_path_buf(), e))?;
            let tmp = temporary_beside(&target).map_err(|e| (path.to_path_buf(), e))?;
            // recorded first, so that a partly written temporary file is removed too
            staged.push((tmp.clone(), target));
            write_synced(&tmp, bytes).map_err(|e| (path.to_path_buf(), e))?;
        }
        for (i, (tmp, target)) in staged.iter().enumerate() {
            std::fs::rename(tmp, target).map_err(|e| (files[i].0.to_path_buf(), e))?;
        }
        Ok(())
    })();
    if result.is_err() {
        for (tmp, _) in &staged {
            let _ = std::fs::remove_file(tmp);
        }
    }
    result
}

/// A target's identity for comparing outputs: its folder resolved (the target itself need not
/// exist yet), then its name.
fn same_file_key(target: &Path) -> PathBuf {
    let name = target
        .file_name()
        .map(|n| n.to_os_string())
        .unwrap_or_default();
    let dir = match target.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::canonicalize(&dir).unwrap_or(dir).join(name)
}

fn write_synced(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut f = std::fs::File::create(path)?;
    f.write_all(bytes)?;
    f.sync_all()
}

/// The file to replace: `path` itself, or the end of its symlink chain (which need not exist).
fn target_of(path: &Path) -> std::io::Result<PathBuf> {
    let mut current = path.to_path_buf();
    // Linux's own limit on symlinks followed in one lookup
    for _ in 0..40 {
        match std::fs::symlink_metadata(&current) {
            Err(e) if e.kind() == ErrorKind::NotFound => return Ok(current),
            Err(e) => return Err(e),
            Ok(m) if m.file_type().is_symlink() => {
                let link = std::fs::read_link(&current)?;
                current = match current.parent() {
                    Some(dir) if link.is_relative() => dir.join(link),
                    _ => link,
                };
            }
            Ok(m) if m.is_file() => return Ok(current),
            Ok(m) => {
                let what = if m.is_dir() {
                    "is a directory"
                } else {
                    "is not a regular file (a FIFO, socket or device), and is not replaced"
                };
                return Err(Error::new(ErrorKind::InvalidInput, what));
            }
        }
    }
    Err(Error::new(
        ErrorKind::InvalidInput,
        "too many levels of symbolic links",
    ))
}

/// Removes the temporary files a killed writer left beside `path`'s target: `.NAME.tmpPID` where
/// no process PID is running. Another writer's live temporary file is left alone. Best effort: a
/// file that cannot be listed or removed is skipped. (Called for single large outputs such as
/// models; a folder of many outputs would be listed once per file.)
pub fn remove_stale_temporaries(path: &Path) {
    let Ok(target) = target_of(path) else { return };
    let Ok(tmp) = temporary_beside(&target) else {
        return;
    };
    let (Some(dir), Some(ours)) = (tmp.parent(), tmp.file_name().and_then(|n| n.to_str())) else {
        return;
    };
    let own_pid = std::process::id().to_string();
    let Some(prefix) = ours.strip_suffix(own_pid.as_str()) else {
        return;
    };
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let name = entry.file_name();
        let Some(pid) = name.to_str().and_then(|n| n.strip_prefix(prefix)) else {
            continue;
        };
        let is_pid = !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit());
        if is_pid && pid != own_pid && !Path::new("/proc").join(pid).exists() {
            let _ = std::fs::remove_file(entry.path());
        }
    }
}

fn temporary_beside(target: &Path) -> std::io::Result<PathBuf> {
    let dir = match target.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = target
        .file_name()
        .ok_or_else(|| Error::new(ErrorKind::InvalidInput, "the path names no file"))?;
    Ok(dir.join(format!(
        ".{}.tmp{}",
        name.to_string_lossy(),
        std::process::id()
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn symlinks_are_written_through_and_special_files_refused() {
        let dir = std::env::temp_dir().join(format!("phasor-atomic-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("sub")).unwrap();
        let target = dir.join("sub/real.bin");
        std::fs::write(&target, b"old").unwrap();
        let link = dir.join("link.bin");
        std::os::unix::fs::symlink("sub/real.bin", &link).unwrap();
        write_atomic(&link, b"new").unwrap();
        assert!(std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink());
        assert_eq!(std::fs::read(&target).unwrap(), b"new");

        // a dangling link creates its target
        let dangling = dir.join("dangling.bin");
        std::os::unix::fs::symlink("sub/created.bin", &dangling).unwrap();
        write_atomic(&dangling, b"x").unwrap();
        assert_eq!(std::fs::read(dir.join("sub/created.bin")).unwrap(), b"x");

        let e = write_atomic(&dir.join("sub"), b"x").unwrap_err();
        assert!(e.to_string().contains("is a directory"), "{e}");
        let e = write_atomic(Path::new("/dev/null"), b"x").unwrap_err();
        assert!(e.to_string().contains("not a regular file"), "{e}");
        use std::os::unix::fs::FileTypeExt;
        assert!(std::fs::symlink_metadata("/dev/null")
            .unwrap()
            .file_type()
            .is_char_device());

        // all or nothing: the second file's folder is missing, so the first is untouched
        let first = dir.join("first.bin");
        std::fs::write(&first, b"before").unwrap();
        let (failed, _) = write_atomic_all(&[
            (first.as_path(), b"after".as_slice()),
            (dir.join("missing/second.bin").as_path(), b"y".as_slice()),
        ])
        .unwrap_err();
        assert_eq!(failed, dir.join("missing/second.bin"));
        assert_eq!(std::fs::read(&first).unwrap(), b"before");
        let left: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.contains(".tmp"))
            .collect();
        assert!(left.is_empty(), "temporary files left: {left:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn two_outputs_that_are_one_file_through_a_link_are_refused_and_nothing_is_written() {
        let dir = std::env::temp_dir().join(format!("phasor-same-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("sub")).unwrap();
        let depth = dir.join("sub/depth.pfm");
        let ply = dir.join("cloud.ply");
        // a dangling link to the other output's (not yet written) path
        std::os::unix::fs::symlink("sub/depth.pfm", &ply).unwrap();
        let (failed, e) = write_atomic_all(&[
            (depth.as_path(), b"depth".as_slice()),
            (ply.as_path(), b"ply".as_slice()),
        ])
        .unwrap_err();
        assert_eq!(failed, ply);
        assert!(
            e.to_string().contains("is the same file as the output"),
            "{e}"
        );
        assert!(!depth.exists(), "nothing was written");
        // ./ and a second spelling of one folder are one file too
        let e = write_atomic_all(&[
            (dir.join("sub/a.bin").as_path(), b"1".as_slice()),
            (dir.join("sub/../sub/a.bin").as_path(), b"2".as_slice()),
        ])
        .unwrap_err();
        assert!(e.1.to_string().contains("same file"), "{}", e.1);
        // distinct outputs still go through
        write_atomic_all(&[
            (depth.as_path(), b"d".as_slice()),
            (dir.join("other.ply").as_path(), b"p".as_slice()),
        ])
        .unwrap();
        assert_eq!(std::fs::read(&depth).unwrap(), b"d");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_killed_writers_temporary_file_is_removed_and_a_live_ones_kept() {
        let dir = std::env::temp_dir().join(format!("phasor-stale-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let out = dir.join("model.onnx");
        // pid 1 is always running; 4294967295 is above every pid_max, so never running
        let live = dir.join(".model.onnx.tmp1");
        let stale = dir.join(".model.onnx.tmp4294967295");
        let other = dir.join(".other.onnx.tmp4294967295");
        let odd = dir.join(".model.onnx.tmpx1");
        for p in [&live, &stale, &other, &odd] {
            std::fs::write(p, b"part").unwrap();
        }
        remove_stale_temporaries(&out);
        assert!(!stale.exists());
        assert!(live.exists() && other.exists() && odd.exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
