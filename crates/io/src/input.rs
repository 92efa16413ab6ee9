//! Reading a file a user names. Only regular files are read: a FIFO would block the tool until
//! something writes to it, and a device such as `/dev/urandom` would stream without end. A size
//! bound per kind of input keeps a wrong file from being read into memory whole.

use std::io::{Error, ErrorKind, Read};
use std::path::Path;

/// The bytes of `path`, a regular file (or a symlink to one) of at most `max_bytes`.
pub fn read_input(path: &Path, max_bytes: u64) -> std::io::Result<Vec<u8>> {
    let meta = std::fs::metadata(path)?;
    if !meta.is_file() {
        return Err(Error::new(ErrorKind::InvalidInput, not_regular(&meta)));
    }
    if meta.len() > max_bytes {
        return Err(too_large(meta.len(), max_bytes));
    }
    // a failed allocation would abort the process; under a memory limit it is an error
    let mut bytes = Vec::new();
    bytes.try_reserve_exact(meta.len() as usize).map_err(|_| {
        Error::new(
            ErrorKind::OutOfMemory,
            format!(
                "is {} bytes, more than this process can allocate",
                meta.len()
            ),
        )
    })?;
    // a file that grows while it is read is held to the bound too
    std::fs::File::open(path)?
        .take(max_bytes + 1)
        .read_to_end(&mut bytes)?;
    if bytes.len() as u64 > max_bytes {
        return Err(too_large(bytes.len() as u64, max_bytes));
    }
    Ok(bytes)
}

/// The first `n` bytes of `path` (fewer where it is shorter), a regular file: a format's magic,
/// checked before the whole file is read.
pub fn read_input_head(path: &Path, n: usize) -> std::io::Result<Vec<u8>> {
    let meta = std::fs::metadata(path)?;
    if !meta.is_file() {
        return Err(Error::new(ErrorKind::InvalidInput, not_regular(&meta)));
    }
    let mut head = Vec::with_capacity(n);
    std::fs::File::open(path)?
        .take(n as u64)
        .read_to_end(&mut head)?;
    Ok(head)
}

/// [`read_input`] as UTF-8 text.
pub fn read_input_text(path: &Path, max_bytes: u64) -> std::io::Result<String> {
    String::from_utf8(read_input(path, max_bytes)?)
        .map_err(|_| Error::new(ErrorKind::InvalidData, "is not UTF-8 text"))
}

fn not_regular(meta: &std::fs::Metadata) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    let t = meta.file_type();
    if t.is_dir() {
        "is a directory, not a file"
    } else if t.is_fifo() {
        "is a FIFO, not a regular file (it would block until written to)"
    } else if t.is_char_device() || t.is_block_device() {
        "is a device, not a regular file"
    } else if t.is_socket() {
        "is a socket, not a regular file"
    } else {
        "is not a regular file"
    }
}

fn too_large(len: u64, max: u64) -> Error {
    Error::new(
        ErrorKind::InvalidInput,
        format!("is {len} bytes, more than the {max} this input may have"),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn regular_files_within_the_bound_are_read_and_others_refused() {
        let dir = std::env::temp_dir().join(format!("phasor-input-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("a.json");
        std::fs::write(&file, b"{}").unwrap();
        assert_eq!(read_input(&file, 2).unwrap(), b"{}");
        let e = read_input(&file, 1).unwrap_err().to_string();
        assert_eq!(e, "is 2 bytes, more than the 1 this input may have");
        let link = dir.join("link.json");
        std::os::unix::fs::symlink(&file, &link).unwrap();
        assert_eq!(read_input_text(&link, 10).unwrap(), "{}");
        let e = read_input(&dir, 10).unwrap_err().to_string();
        assert!(e.contains("is a directory"), "{e}");
        let e = read_input(Path::new("/dev/urandom"), 10)
            .unwrap_err()
            .to_string();
        assert!(e.contains("is a device"), "{e}");
        let fifo = dir.join("fifo");
        let made = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap();
        assert!(made.success());
        // returns at once, without opening (which would block)
        let e = read_input(&fifo, 10).unwrap_err().to_string();
        assert!(e.contains("is a FIFO"), "{e}");
        std::fs::write(&file, [0xff, 0xfe]).unwrap();
        assert!(read_input_text(&file, 10).is_err());
        // the head: at most n bytes, of regular files only
        std::fs::write(&file, b"Pf\n4 4\n-1\n").unwrap();
        assert_eq!(read_input_head(&file, 2).unwrap(), b"Pf");
        assert_eq!(read_input_head(&file, 100).unwrap().len(), 10);
        assert!(read_input_head(&fifo, 2)
            .unwrap_err()
            .to_string()
            .contains("is a FIFO"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
