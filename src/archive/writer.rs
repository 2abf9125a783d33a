//! Writing rotating archive files. Each record batch is flushed to the OS once written,
//! so a writer that is killed loses only the rows not yet in a batch, and its `.partial`
//! file seals (`super::seal`) up to the last batch.
//!
//! When a write fails (the disk full, most often), the open file is sealed up to its last
//! complete batch, and the writer goes on holding batches in memory, up to a bound (the
//! backlog); beyond it, samples are dropped and counted. `retry` writes the backlog into a
//! new file once the disk takes it again. A failed write never leaves a half-written batch
//! inside a complete file, and never overwrites a file.

use std::collections::VecDeque;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::{ArrayRef, Float64Array, RecordBatch, UInt32Array, UInt64Array};
use arrow_ipc::writer::FileWriter;
use arrow_schema::{ArrowError, Schema};
use inclino_ipc::RawSample;

use super::{ArchiveError, FileName, ROW_BYTES, SealOutcome, schema, seal};

/// The file kept in the folder to be deleted when the disk fills, so that the file then
/// open can still be given its footer (about 33 bytes a batch with its CRC-32: 256 kB seal
/// a file of 7 900).
pub const RESERVE_NAME: &str = ".inclino-reserve";
const RESERVE_BYTES: usize = 256 << 10;

/// Writes the reserve (zeros, so the space is taken, not sparse); `false` if the disk
/// cannot take it.
fn make_reserve(path: &Path) -> bool {
    let ok = std::fs::write(path, vec![0u8; RESERVE_BYTES]).is_ok();
    if !ok {
        let _ = std::fs::remove_file(path);
    }
    ok
}

/// An Arrow write error, as the I/O error it is when it is one (the disk full reads as
/// `cannot write: No space left on device`).
fn arrow_error(path: &Path, source: ArrowError) -> ArchiveError {
    match source {
        ArrowError::IoError(_, source) => ArchiveError::Write {
            path: path.to_owned(),
            source,
        },
        source => ArchiveError::Arrow {
            path: path.to_owned(),
            source,
        },
    }
}

/// When a file is closed and the next one begun.
#[derive(Debug, Clone, Copy)]
pub struct Rotation {
    /// Close a file once this many bytes are written to it.
    pub max_bytes: u64,
    /// Close a file before a sample this many seconds (sample time) after its first.
    pub max_span_s: Option<f64>,
}

impl Default for Rotation {
    fn default() -> Self {
        Self {
            max_bytes: 256 << 20,
            max_span_s: None,
        }
    }
}

/// The file under the buffer: counts the bytes that reached it, and after one failed
/// write refuses every later one, so that nothing (not the buffer's flush on drop) adds
/// bytes after a batch that was cut short.
struct Guard {
    file: File,
    bytes: u64,
    failed: bool,
}

impl Write for Guard {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if self.failed {
            return Err(std::io::Error::other(
                "an earlier write to this file failed",
            ));
        }
        match self.file.write(buf) {
            Ok(n) => {
                self.bytes += n as u64;
                Ok(n)
            }
            Err(e) => {
                self.failed = true;
                Err(e)
            }
        }
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.file.flush()
    }
}

struct OpenFile {
    partial: PathBuf,
    target: PathBuf,
    writer: FileWriter<BufWriter<Guard>>,
    /// Each batch's CRC-32, computed from its columns before they are written.
    crcs: Vec<u32>,
}

/// Column buffers for one record batch.
#[derive(Default)]
struct Columns {
    channel: Vec<u32>,
    seq: Vec<u64>,
    t_s: Vec<f64>,
    flags: Vec<u32>,
    values: [Vec<f64>; 10],
}

impl Columns {
    fn len(&self) -> usize {
        self.channel.len()
    }

    fn push(&mut self, s: &RawSample) {
        self.channel.push(s.channel);
        self.seq.push(s.seq);
        self.t_s.push(s.t_s);
        self.flags.push(s.flags);
        let v = [
            s.accel_raw[0],
            s.accel_raw[1],
            s.accel_raw[2],
            s.mag_raw[0],
            s.mag_raw[1],
            s.mag_raw[2],
            s.gyro_raw[0],
            s.gyro_raw[1],
            s.gyro_raw[2],
            s.temp_c,
        ];
        for (col, x) in self.values.iter_mut().zip(v) {
            col.push(x);
        }
    }

    fn take_batch(&mut self, schema: &Arc<Schema>) -> Result<RecordBatch, ArrowError> {
        let mut arrays: Vec<ArrayRef> = vec![
            Arc::new(UInt32Array::from(std::mem::take(&mut self.channel))),
            Arc::new(UInt64Array::from(std::mem::take(&mut self.seq))),
            Arc::new(Float64Array::from(std::mem::take(&mut self.t_s))),
            Arc::new(UInt32Array::from(std::mem::take(&mut self.flags))),
        ];
        for col in self.values.iter_mut() {
            arrays.push(Arc::new(Float64Array::from(std::mem::take(col))));
        }
        RecordBatch::try_new(schema.clone(), arrays)
    }
}

/// What a writer has done.
#[derive(Debug, Clone, Default)]
pub struct WriteSummary {
    /// Complete files, in order (closed, or sealed after a failed write).
    pub files: Vec<PathBuf>,
    /// Samples given to `push`.
    pub samples: u64,
    /// Samples in record batches written to the files.
    pub archived: u64,
    /// Samples dropped because they could not be written and the backlog was full.
    pub lost: u64,
    /// Sample times of the first and last sample dropped.
    pub lost_t_s: Option<(f64, f64)>,
    /// `.partial` files found when the writer started, and what sealing them did.
    pub recovered: Vec<(PathBuf, SealOutcome)>,
    /// Files that could not be sealed after a failed write (left `.partial`).
    pub unsealed: Vec<PathBuf>,
}

/// What is queued for the files.
enum Item {
    Batch(RecordBatch),
    /// Close the open file (rotation by sample time).
    Close,
}

/// Writes samples into rotating archive files in a folder.
pub struct ArchiveWriter {
    dir: PathBuf,
    rotation: Rotation,
    schema: Arc<Schema>,
    batch_rows: usize,
    next_index: u64,
    open: Option<OpenFile>,
    columns: Columns,
    /// First `t_s` of the file the rows being pushed go to (rotation by sample time).
    segment_first_t_s: Option<f64>,
    queue: VecDeque<Item>,
    queued_rows: u64,
    /// Rows held at most while writes fail.
    backlog_rows: u64,
    /// The error that stopped writing, while it lasts.
    failure: Option<String>,
    /// What became of the file open when writing stopped.
    last_seal: Option<String>,
    summary: WriteSummary,
    /// The reserve file, while it is there.
    reserve: Option<PathBuf>,
    /// Held for the writer's life: one writer a folder.
    _lock: File,
}

impl ArchiveWriter {
    /// Creates `dir` if needed and takes it (one writer a folder); seals the `.partial`
    /// files a writer that stopped without closing them left there; file indices continue
    /// after those already in it.
    pub fn create(dir: &Path, rotation: Rotation) -> Result<Self, ArchiveError> {
        let dir_error = |reason: String| ArchiveError::Dir {
            dir: dir.to_owned(),
            reason,
        };
        std::fs::create_dir_all(dir).map_err(|e| dir_error(format!("cannot create: {e}")))?;
        let lock = File::open(dir).map_err(|e| dir_error(format!("cannot open: {e}")))?;
        lock.try_lock().map_err(|e| {
            dir_error(format!(
                "another process writes archive files into this folder ({e})"
            ))
        })?;
        let mut next_index = 0;
        let mut partials = Vec::new();
        for entry in std::fs::read_dir(dir).map_err(|e| dir_error(format!("cannot list: {e}")))? {
            let entry = entry.map_err(|e| dir_error(format!("cannot list: {e}")))?;
            if let Some(name) = FileName::parse(&entry.file_name().to_string_lossy()) {
                next_index = next_index.max(name.index + 1);
                if name.partial {
                    partials.push(entry.path());
                }
            }
        }
        partials.sort();
        let mut recovered = Vec::new();
        for p in partials {
            let outcome = seal(&p)?;
            recovered.push((p, outcome));
        }
        let reserve = dir.join(RESERVE_NAME);
        let reserve = make_reserve(&reserve).then_some(reserve);
        // A record batch is at most an eighth of a file, so sizes land near the limit.
        let batch_rows = (rotation.max_bytes / ROW_BYTES / 8).clamp(256, 65_536) as usize;
        Ok(Self {
            dir: dir.to_owned(),
            rotation,
            schema: Arc::new(schema()),
            batch_rows,
            next_index,
            open: None,
            columns: Columns::default(),
            segment_first_t_s: None,
            queue: VecDeque::new(),
            queued_rows: 0,
            backlog_rows: u64::MAX,
            failure: None,
            last_seal: None,
            reserve,
            summary: WriteSummary {
                recovered,
                ..Default::default()
            },
            _lock: lock,
        })
    }

    /// Holds at most this many rows in memory while writes fail (default: no bound).
    pub fn with_backlog_rows(mut self, rows: u64) -> Self {
        self.backlog_rows = rows;
        self
    }

    /// The `.partial` files found at start, and what sealing them did.
    pub fn recovered(&self) -> &[(PathBuf, SealOutcome)] {
        &self.summary.recovered
    }

    fn begin(&mut self, first_t_s: f64) -> Result<(), ArchiveError> {
        // (The name's time is only a hint for finding a file by time: see `FileName`.)
        let name = FileName::format(self.next_index, first_t_s);
        let target = self.dir.join(&name);
        let partial = self.dir.join(format!("{name}.partial"));
        self.next_index += 1;
        // `create_new`: never overwrite, whatever is in the folder. Owner-only: a plant's
        // raw data is not for every user of the host.
        let file = File::options()
            .write(true)
            .create_new(true)
            .mode(0o600)
            .open(&partial)
            .map_err(|source| ArchiveError::Write {
                path: partial.clone(),
                source,
            })?;
        let sink = BufWriter::with_capacity(
            1 << 20,
            Guard {
                file,
                bytes: 0,
                failed: false,
            },
        );
        let writer =
            FileWriter::try_new(sink, &self.schema).map_err(|e| arrow_error(&partial, e))?;
        self.open = Some(OpenFile {
            partial,
            target,
            writer,
            crcs: Vec::new(),
        });
        Ok(())
    }

    /// The buffered rows as one record batch, queued (or dropped and counted when writes
    /// fail and the backlog is full).
    fn cut_batch(&mut self) {
        let rows = self.columns.len() as u64;
        if rows == 0 {
            return;
        }
        match self.columns.take_batch(&self.schema) {
            Ok(batch) => {
                self.queued_rows += rows;
                self.queue.push_back(Item::Batch(batch));
            }
            // The columns always match the schema; counted rather than unwrapped.
            Err(_) => self.summary.lost += rows,
        }
    }

    /// Writes what is queued, in order, while writes succeed. An item leaves the queue
    /// only once done, so a failed one is tried again, and a done one never twice.
    fn drain(&mut self) -> Result<(), ArchiveError> {
        if self.failure.is_some() {
            return Ok(());
        }
        while let Some(item) = self.queue.pop_front() {
            let result = match &item {
                Item::Close => self.close_open(),
                Item::Batch(batch) => self.write_one(batch),
            };
            if let Err(e) = result {
                self.queue.push_front(item);
                self.fail(&e);
                return Err(e);
            }
            if let Item::Batch(b) = &item {
                self.queued_rows -= b.num_rows() as u64;
                let full = self
                    .open
                    .as_ref()
                    .is_some_and(|o| o.writer.get_ref().get_ref().bytes >= self.rotation.max_bytes);
                if full {
                    self.queue.push_front(Item::Close);
                    self.segment_first_t_s = None;
                }
            }
        }
        Ok(())
    }

    /// One batch into the open file (begun if needed), flushed to the OS.
    fn write_one(&mut self, batch: &RecordBatch) -> Result<(), ArchiveError> {
        if self.open.is_none() {
            let t_s = batch
                .column(2)
                .as_any()
                .downcast_ref::<Float64Array>()
                .map_or(0.0, |a| a.value(0));
            self.begin(t_s)?;
        }
        let Some(open) = self.open.as_mut() else {
            return Ok(());
        };
        let arrow = |e| arrow_error(&open.partial, e);
        let crc = super::crc::ColumnHashers::of(batch);
        open.writer.write(batch).map_err(arrow)?;
        open.writer.flush().map_err(arrow)?;
        open.crcs.push(crc);
        self.summary.archived += batch.num_rows() as u64;
        Ok(())
    }

    /// Footer, sync, rename to its final name.
    fn close_open(&mut self) -> Result<(), ArchiveError> {
        let Some(open) = self.open.as_mut() else {
            return Ok(());
        };
        let partial = open.partial.clone();
        let arrow = |e| arrow_error(&partial, e);
        let io = |source| ArchiveError::Write {
            path: partial.clone(),
            source,
        };
        let crcs: Vec<String> = open.crcs.iter().map(|c| format!("{c:08x}")).collect();
        open.writer
            .write_metadata(super::BATCH_CRC_KEY, crcs.join(","));
        open.writer.finish().map_err(arrow)?;
        open.writer
            .get_ref()
            .get_ref()
            .file
            .sync_all()
            .map_err(io)?;
        let Some(open) = self.open.take() else {
            return Ok(());
        };
        drop(open.writer);
        std::fs::rename(&open.partial, &open.target).map_err(io)?;
        self.summary.files.push(open.target);
        Ok(())
    }

    /// After a failed write: the open file is given up and sealed up to its last complete
    /// batch (or left `.partial`, cut there, when even its footer cannot be written).
    fn fail(&mut self, e: &ArchiveError) {
        self.failure = Some(e.to_string());
        self.last_seal = None;
        // Space for the footer.
        if let Some(r) = self.reserve.take() {
            let _ = std::fs::remove_file(r);
        }
        if let Some(open) = self.open.take() {
            // The guard refuses the buffer's flush on drop: nothing is added after the
            // last complete batch.
            drop(open.writer);
            self.seal_or_keep(open.partial);
        }
    }

    fn seal_or_keep(&mut self, partial: PathBuf) {
        let said = match seal(&partial) {
            Ok(outcome) => {
                let said = format!("{}: {outcome}", partial.display());
                if let SealOutcome::Sealed { path, .. } = outcome {
                    self.summary.files.push(path);
                }
                said
            }
            Err(e) => {
                let said = format!(
                    "{}: not sealed yet ({e}); it is sealed once the disk takes its footer",
                    partial.display()
                );
                self.summary.unsealed.push(partial);
                said
            }
        };
        self.last_seal = Some(said);
    }

    /// What became of the file that was open when writing last stopped.
    pub fn last_seal(&self) -> Option<&str> {
        self.last_seal.as_deref()
    }

    /// The error that stops writing, while it lasts.
    pub fn failure(&self) -> Option<&str> {
        self.failure.as_deref()
    }

    /// Rows held in memory for the files.
    pub fn queued_rows(&self) -> u64 {
        self.queued_rows + self.columns.len() as u64
    }

    /// While writes fail: seals what is left to seal and tries the queue again. `Ok` once
    /// writing works again; the error while it does not.
    pub fn retry(&mut self) -> Result<(), ArchiveError> {
        for p in std::mem::take(&mut self.summary.unsealed) {
            self.seal_or_keep(p);
        }
        self.failure = None;
        self.drain()?;
        if self.reserve.is_none() {
            let r = self.dir.join(RESERVE_NAME);
            self.reserve = make_reserve(&r).then_some(r);
        }
        Ok(())
    }

    /// Appends one sample, rotating first when it is due. An error means writing has just
    /// stopped (`failure`); the samples are then held (up to the backlog) or counted lost,
    /// and later calls return `Ok` until `retry` succeeds.
    pub fn push(&mut self, s: &RawSample) -> Result<(), ArchiveError> {
        self.summary.samples += 1;
        if self.failure.is_some() && self.queued_rows() >= self.backlog_rows {
            self.summary.lost += 1;
            self.summary.lost_t_s = Some(match self.summary.lost_t_s {
                Some((a, b)) => (a.min(s.t_s), b.max(s.t_s)),
                None => (s.t_s, s.t_s),
            });
            return Ok(());
        }
        if let (Some(first), Some(span)) = (self.segment_first_t_s, self.rotation.max_span_s)
            && s.t_s - first >= span
        {
            self.cut_batch();
            self.queue.push_back(Item::Close);
            self.segment_first_t_s = None;
        }
        if self.segment_first_t_s.is_none() {
            self.segment_first_t_s = Some(s.t_s);
        }
        self.columns.push(s);
        if self.columns.len() >= self.batch_rows {
            self.cut_batch();
        }
        self.drain()
    }

    /// Writes the rows pushed so far as a record batch now, so that they are on disk
    /// (the recorder calls it every `--flush-s`).
    pub fn flush(&mut self) -> Result<(), ArchiveError> {
        self.cut_batch();
        self.drain()
    }

    /// Samples pushed so far.
    pub fn samples(&self) -> u64 {
        self.summary.samples
    }

    /// What has been done so far.
    pub fn summary(&self) -> &WriteSummary {
        &self.summary
    }

    /// Writes what is held, closes the open file and returns what was written; an error
    /// when writes fail (what was written stays, complete or sealed).
    pub fn finish(self) -> Result<WriteSummary, ArchiveError> {
        match self.finish_all() {
            (summary, None) => Ok(summary),
            (_, Some(e)) => Err(e),
        }
    }

    /// Like `finish`, with the summary also when the last writes fail: the rows still held
    /// then are counted lost.
    pub fn finish_all(mut self) -> (WriteSummary, Option<ArchiveError>) {
        self.cut_batch();
        self.queue.push_back(Item::Close);
        let result = if self.failure.is_some() {
            self.retry()
        } else {
            self.drain()
        };
        if let Some(r) = self.reserve.take() {
            let _ = std::fs::remove_file(r);
        }
        let mut summary = std::mem::take(&mut self.summary);
        let error = result.err();
        if error.is_some() {
            summary.lost += self.queued_rows();
        }
        (summary, error)
    }

    /// Removes every file this writer made (the open one and the closed ones): for a
    /// command that failed, so that it leaves nothing behind.
    pub fn abandon(mut self) {
        if let Some(r) = self.reserve.take() {
            let _ = std::fs::remove_file(r);
        }
        if let Some(open) = self.open.take() {
            drop(open.writer);
            let _ = std::fs::remove_file(&open.partial);
        }
        for f in self.summary.files.iter().chain(&self.summary.unsealed) {
            let _ = std::fs::remove_file(f);
        }
    }
}

impl Drop for ArchiveWriter {
    fn drop(&mut self) {
        if let Some(r) = self.reserve.take() {
            let _ = std::fs::remove_file(r);
        }
        // Dropped after an error: what was written stays, under its `.partial` name, and
        // seals when a writer next starts in this folder.
        if let Some(open) = self.open.take() {
            drop(open.writer);
        }
    }
}
