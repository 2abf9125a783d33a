//! Output files appear whole or not at all: written to a temporary file beside the target
//! and renamed over it on `commit`; dropped uncommitted, the temporary file is removed.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

pub struct AtomicFile {
    target: PathBuf,
    temp: PathBuf,
    writer: Option<BufWriter<File>>,
}

impl AtomicFile {
    /// Creates the temporary file for `target`.
    pub fn create(target: &Path) -> std::io::Result<Self> {
        Self::create_with(target, None)
    }

    /// Creates the temporary file for `target` readable and writable by its owner only.
    pub(crate) fn create_private(target: &Path) -> std::io::Result<Self> {
        Self::create_with(target, Some(0o600))
    }

    fn create_with(target: &Path, mode: Option<u32>) -> std::io::Result<Self> {
        use std::os::unix::fs::OpenOptionsExt;
        let name = target
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "output".into());
        let temp = target.with_file_name(format!(".{name}.partial-{}", std::process::id()));
        let mut options = std::fs::OpenOptions::new();
        options.write(true).create(true).truncate(true);
        if let Some(mode) = mode {
            options.mode(mode);
        }
        let file = options.open(&temp)?;
        Ok(Self {
            target: target.to_owned(),
            temp,
            writer: Some(BufWriter::with_capacity(1 << 20, file)),
        })
    }

    pub fn writer(&mut self) -> &mut BufWriter<File> {
        self.writer.as_mut().expect("writer present until commit")
    }

    /// Flushes, syncs and renames the file into place.
    pub fn commit(mut self) -> std::io::Result<()> {
        let writer = self.writer.take().expect("writer present until commit");
        let file = writer.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        drop(file);
        std::fs::rename(&self.temp, &self.target)
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.writer().write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.writer().flush()
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.writer.take().is_some() {
            let _ = std::fs::remove_file(&self.temp);
        }
    }
}

/// Writes `contents` to `target` atomically.
pub fn write_atomic(target: &Path, contents: &[u8]) -> std::io::Result<()> {
    let mut f = AtomicFile::create(target)?;
    f.write_all(contents)?;
    f.commit()
}

/// Writes `contents` to `target` atomically, readable and writable by its owner only.
pub(crate) fn write_atomic_private(target: &Path, contents: &[u8]) -> std::io::Result<()> {
    let mut f = AtomicFile::create_private(target)?;
    f.write_all(contents)?;
    f.commit()
}

/// Refuses outputs that would destroy an input or each other (docs/operating-mistakes.md):
/// an output that is an input file (same device and inode: the same path, a hard or
/// symbolic link), and two outputs that are one path. `inputs` and `outputs` are
/// (option, path) pairs; the message names both options.
pub fn refuse_clobber(inputs: &[(&str, &Path)], outputs: &[(&str, &Path)]) -> Result<(), String> {
    use std::os::unix::fs::MetadataExt;
    let identity = |p: &Path| std::fs::metadata(p).ok().map(|m| (m.dev(), m.ino()));
    // Where a path would be written: its folder resolved, and its name.
    let resolved = |p: &Path| -> PathBuf {
        let parent = p.parent().filter(|d| !d.as_os_str().is_empty());
        let dir = parent
            .map(|d| d.canonicalize().unwrap_or_else(|_| d.to_owned()))
            .unwrap_or_else(|| std::env::current_dir().unwrap_or_default());
        dir.join(p.file_name().unwrap_or_default())
    };
    for (k, (out_key, out)) in outputs.iter().enumerate() {
        if let Some(id) = identity(out) {
            for (in_key, input) in inputs {
                if identity(input) == Some(id) {
                    return Err(format!(
                        "{out_key} {} is the same file as {in_key} {}: writing it would destroy the input; give another path",
                        out.display(),
                        input.display()
                    ));
                }
            }
        }
        for (other_key, other) in &outputs[..k] {
            if resolved(out) == resolved(other) {
                return Err(format!(
                    "{out_key} {} and {other_key} {} are the same file: each would overwrite the other; give two paths",
                    out.display(),
                    other.display()
                ));
            }
        }
    }
    Ok(())
}
