//! File input and output helpers: every file the crate reads comes through [`read_limited`]
//! (or [`open_limited`] for readers that stream), with a size limit suited to what the file
//! holds, checked before a byte is read; anything that is not a regular file (`/dev/zero`,
//! a FIFO, a directory) is refused. Outputs are written atomically.

/// Encodes `img` as PNG and writes it with [`write_atomic`].
pub fn write_png_atomic(path: &std::path::Path, img: &image::DynamicImage) -> crate::Result<()> {
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|e| crate::Error::Image {
            path: path.to_path_buf(),
            msg: e.to_string(),
        })?;
    write_atomic(path, &png)
}

/// Writes `bytes` to `path` atomically: a temporary file beside it, then a rename, so a
/// reader never sees a half-written file and a failure leaves the old file intact.
pub fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> crate::Result<()> {
    // One implementation of the temporary-file-and-rename dance: AtomicFile's.
    let mut f = AtomicFile::create(path)?;
    f.write_all(bytes)?;
    f.commit()
}

/// A file written in pieces and published atomically, like [`write_atomic`]: the pieces go
/// to a temporary file beside `path`; [`AtomicFile::commit`] renames it into place. Dropped
/// without a commit (an error part-way), the temporary file is removed and `path` is left as
/// it was. Memory stays bounded however much is written.
pub struct AtomicFile {
    path: std::path::PathBuf,
    tmp: std::path::PathBuf,
    file: Option<std::io::BufWriter<std::fs::File>>,
}

impl AtomicFile {
    /// Creates the temporary file beside `path`.
    pub fn create(path: &std::path::Path) -> crate::Result<AtomicFile> {
        let dir = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(std::path::Path::new("."));
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let tmp = dir.join(format!(".{name}.tmp{}", std::process::id()));
        let file = std::fs::File::create(&tmp).map_err(|e| crate::Error::io(path, e))?;
        Ok(AtomicFile {
            path: path.to_path_buf(),
            tmp,
            file: Some(std::io::BufWriter::new(file)),
        })
    }

    /// Appends `bytes`.
    pub fn write_all(&mut self, bytes: &[u8]) -> crate::Result<()> {
        use std::io::Write;
        let f = self.file.as_mut().expect("not committed");
        f.write_all(bytes)
            .map_err(|e| crate::Error::io(&self.path, e))
    }

    /// Flushes, syncs and renames the file into place.
    pub fn commit(mut self) -> crate::Result<()> {
        let f = self.file.take().expect("not committed");
        let res = f
            .into_inner()
            .map_err(|e| e.into_error())
            .and_then(|f| f.sync_all())
            .and_then(|()| std::fs::rename(&self.tmp, &self.path));
        if res.is_err() {
            let _ = std::fs::remove_file(&self.tmp);
        }
        res.map_err(|e| crate::Error::io(&self.path, e))
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.file.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// What a file holds and the most bytes the crate reads of such a file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limit {
    /// What the file is, as messages name it ("weights file", "map YAML", ...).
    pub what: &'static str,
    /// Largest size accepted, in bytes.
    pub max_bytes: u64,
}

const MIB: u64 = 1 << 20;

/// Weights (`.safetensors`, `.pth`): the engine's network is 27 MiB in f32; 2 GiB leaves room
/// for checkpoints that carry an optimiser state besides the weights.
pub const WEIGHTS: Limit = Limit {
    what: "weights file",
    max_bytes: 2048 * MIB,
};
/// Input images (PNG/JPEG patches and photographs); the decoded size has its own limits
/// ([`crate::preprocess::MAX_PIXELS`]).
pub const IMAGE: Limit = Limit {
    what: "image",
    max_bytes: 512 * MIB,
};
/// Segment masks (PNG label images).
pub const MASK: Limit = Limit {
    what: "mask",
    max_bytes: 512 * MIB,
};
/// A cost map's YAML: a dozen `key: value` lines (a terrain cost table has at most 256).
pub const MAP_YAML: Limit = Limit {
    what: "map YAML",
    max_bytes: MIB,
};
/// A camera YAML (ROS camera_info keys plus a pose): a few dozen lines.
pub const CAMERA_YAML: Limit = Limit {
    what: "camera file",
    max_bytes: MIB,
};
/// A point cloud (`.pcd`, `.ply`): 2 GiB holds the reader's 2·10⁷-point cap even as ASCII.
pub const POINT_CLOUD: Limit = Limit {
    what: "point cloud",
    max_bytes: 2048 * MIB,
};
/// A cost map's image.
pub const MAP_IMAGE: Limit = Limit {
    what: "map image",
    max_bytes: 512 * MIB,
};
/// A dataset's `index.csv`.
pub const DATASET_INDEX: Limit = Limit {
    what: "dataset index",
    max_bytes: 256 * MIB,
};
/// A dataset's `spectra.f32` (rows × 1550 × 4 bytes: 8 GiB is 1.3 million rows); its
/// exact size is also checked against the rows before reading.
pub const DATASET_SPECTRA: Limit = Limit {
    what: "dataset spectra",
    max_bytes: 8192 * MIB,
};

/// `n` bytes for a message: `100 bytes`, `4.0 KiB`, `12.0 MiB`.
pub fn fmt_bytes(n: u64) -> String {
    if n < 1024 {
        format!("{n} bytes")
    } else if n < MIB {
        format!("{:.1} KiB", n as f64 / 1024.0)
    } else if n < 1024 * MIB {
        format!("{:.1} MiB", n as f64 / MIB as f64)
    } else {
        format!("{:.1} GiB", n as f64 / (1024 * MIB) as f64)
    }
}

fn file_err(limit: &Limit, path: &std::path::Path, msg: String) -> crate::Error {
    crate::Error::File {
        what: limit.what,
        path: path.to_path_buf(),
        msg,
        source: None,
    }
}

/// A [`file_err`] caused by the file system, which keeps the `io::Error` as its source.
fn file_io_err(
    limit: &Limit,
    path: &std::path::Path,
    msg: String,
    e: std::io::Error,
) -> crate::Error {
    crate::Error::File {
        what: limit.what,
        path: path.to_path_buf(),
        msg,
        source: Some(e),
    }
}

/// Opens `path` for reading after checking that it is a regular file of at most
/// `limit.max_bytes`; returns the file and its size. Nothing is read.
pub fn open_limited(path: &std::path::Path, limit: &Limit) -> crate::Result<(std::fs::File, u64)> {
    let check = |m: std::fs::Metadata| -> crate::Result<u64> {
        if !m.is_file() {
            let kind = if m.is_dir() {
                "a directory"
            } else {
                "a device, FIFO or socket"
            };
            return Err(file_err(
                limit,
                path,
                format!("is {kind}, not a regular file: refusing to read it"),
            ));
        }
        if m.len() > limit.max_bytes {
            return Err(file_err(
                limit,
                path,
                format!(
                    "is {}, over the limit of {} for a {}",
                    fmt_bytes(m.len()),
                    fmt_bytes(limit.max_bytes),
                    limit.what
                ),
            ));
        }
        Ok(m.len())
    };
    let open_err = |e: std::io::Error| {
        let msg = match e.kind() {
            std::io::ErrorKind::NotFound => format!("does not exist ({e})"),
            _ => format!("cannot be read: {e}"),
        };
        file_io_err(limit, path, msg, e)
    };
    // Checked before opening: opening a FIFO would block until a writer comes.
    check(std::fs::metadata(path).map_err(open_err)?)?;
    let f = std::fs::File::open(path).map_err(open_err)?;
    // Checked again on the open file, in case the path was swapped in between.
    let len = check(f.metadata().map_err(open_err)?)?;
    Ok((f, len))
}

/// Reads all of `path` after the checks of [`open_limited`]; never more than
/// `limit.max_bytes`, even when the file grows while it is read.
pub fn read_limited(path: &std::path::Path, limit: &Limit) -> crate::Result<Vec<u8>> {
    use std::io::Read;
    let (f, len) = open_limited(path, limit)?;
    let mut buf = Vec::with_capacity(len as usize);
    f.take(limit.max_bytes + 1)
        .read_to_end(&mut buf)
        .map_err(|e| file_io_err(limit, path, format!("cannot be read: {e}"), e))?;
    if buf.len() as u64 > limit.max_bytes {
        return Err(file_err(
            limit,
            path,
            format!(
                "grew past the limit of {} while being read",
                fmt_bytes(limit.max_bytes)
            ),
        ));
    }
    Ok(buf)
}

/// [`read_limited`] for text: the file must be UTF-8.
pub fn read_text_limited(path: &std::path::Path, limit: &Limit) -> crate::Result<String> {
    String::from_utf8(read_limited(path, limit)?).map_err(|e| {
        file_err(
            limit,
            path,
            format!(
                "is not UTF-8 text (invalid byte at offset {})",
                e.utf8_error().valid_up_to()
            ),
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limits_and_non_regular_files_are_refused_before_reading() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.bin");
        std::fs::write(&p, [7u8; 100]).unwrap();
        let small = Limit {
            what: "test file",
            max_bytes: 99,
        };
        let e = read_limited(&p, &small).unwrap_err().to_string();
        assert!(
            e.contains("100 bytes, over the limit of 99 bytes for a test file"),
            "{e}"
        );
        assert_eq!(read_limited(&p, &WEIGHTS).unwrap(), vec![7u8; 100]);
        let e = read_limited(dir.path(), &WEIGHTS).unwrap_err().to_string();
        assert!(e.contains("a directory, not a regular file"), "{e}");
        #[cfg(unix)]
        {
            let e = read_limited(std::path::Path::new("/dev/zero"), &WEIGHTS)
                .unwrap_err()
                .to_string();
            assert!(e.starts_with("weights file /dev/zero: is a device"), "{e}");
        }
        let e = read_limited(&dir.path().join("none"), &MAP_YAML).unwrap_err();
        // the io::Error stays the source, so callers can tell a missing file from bad content
        assert!(
            matches!(&e, crate::Error::File { source: Some(s), .. } if s.kind() == std::io::ErrorKind::NotFound),
            "{e:?}"
        );
        let e = e.to_string();
        assert!(
            e.contains("map YAML") && e.contains("does not exist"),
            "{e}"
        );
        let e = read_limited(dir.path(), &WEIGHTS).unwrap_err();
        assert!(
            matches!(e, crate::Error::File { source: None, .. }),
            "{e:?}"
        );
        std::fs::write(&p, [0xffu8, 0xfe]).unwrap();
        let e = read_text_limited(&p, &MAP_YAML).unwrap_err().to_string();
        assert!(e.contains("not UTF-8"), "{e}");
    }
}
