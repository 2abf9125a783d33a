//! Writing the results archive: per day an open journal per table (results, events), a
//! record batch appended at each `flush`, converted to Parquet when the file closes.
//!
//! A failed write (the disk full) leaves the journal as it was before it (the batch's
//! bytes are written at the journal's known end, and cut off there again): the rows stay
//! in memory, up to the backlog, and are written at the next flush that succeeds. A
//! journal whose Parquet file cannot be written yet is kept, and converted at a later
//! flush (or by the next writer on the folder).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufReader;
use std::os::unix::fs::{DirBuilderExt, FileExt, OpenOptionsExt};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_ipc::reader::StreamReader;
use arrow_ipc::writer::StreamWriter;
use arrow_schema::Schema;
use inclino_ipc::{EventSample, OrientationSample};
use parquet::arrow::ArrowWriter;
use parquet::basic::Compression;
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;

use super::{CRC_KEY, ROW_GROUP_ROWS, ResultsArchiveError, Row, day_of};
use crate::archive::crc::ColumnHashers;

const JOURNAL_SUFFIX: &str = ".arrows.partial";

/// What a writer has done.
#[derive(Debug, Clone, Default)]
pub struct WriteSummary {
    /// Parquet files completed, in the order they were.
    pub files: Vec<PathBuf>,
    /// Results and events given to `push_*`.
    pub results: u64,
    pub events: u64,
    /// Rows written into the journals (so into the archive).
    pub archived: u64,
    /// Rows dropped: not writable, and the backlog full.
    pub lost: u64,
    /// What was found and done at start (journals a stopped writer left).
    pub recovered: Vec<String>,
}

struct Journal {
    path: PathBuf,
    target: PathBuf,
    file: File,
    len: u64,
    encoder: StreamWriter<Vec<u8>>,
    touched: bool,
}

struct Table<R: Row> {
    schema: Arc<Schema>,
    /// Per day, rows not yet in a journal.
    pending: BTreeMap<String, Vec<R>>,
    open: BTreeMap<String, Journal>,
    /// Closed journals whose Parquet file is still to be written: (journal, target).
    to_convert: Vec<(PathBuf, PathBuf)>,
    newest_day: Option<String>,
}

fn write_error(path: &Path) -> impl Fn(std::io::Error) -> ResultsArchiveError + '_ {
    move |source| ResultsArchiveError::Write {
        path: path.to_owned(),
        source,
    }
}

fn parquet_error(path: &Path, e: impl std::fmt::Display) -> ResultsArchiveError {
    ResultsArchiveError::Parquet {
        path: path.to_owned(),
        reason: e.to_string(),
    }
}

impl<R: Row> Table<R> {
    fn new() -> Self {
        Self {
            schema: Arc::new(R::schema()),
            pending: BTreeMap::new(),
            open: BTreeMap::new(),
            to_convert: Vec::new(),
            newest_day: None,
        }
    }

    fn pending_rows(&self) -> u64 {
        self.pending.values().map(|v| v.len() as u64).sum()
    }

    fn push(&mut self, row: R) {
        let day = day_of(row.t_s());
        if self.newest_day.as_ref().is_none_or(|d| *d < day) {
            self.newest_day = Some(day.clone());
        }
        self.pending.entry(day).or_default().push(row);
    }

    fn begin(&mut self, dir: &Path, day: &str, index: u64) -> Result<(), ResultsArchiveError> {
        let folder = dir.join(day);
        std::fs::DirBuilder::new()
            .recursive(true)
            .mode(0o700)
            .create(&folder)
            .map_err(write_error(&folder))?;
        let name = format!("{}-{index:06}", R::PREFIX);
        let path = folder.join(format!("{name}{JOURNAL_SUFFIX}"));
        let target = folder.join(format!("{name}.parquet"));
        let file = File::options()
            .write(true)
            .read(true)
            .create_new(true)
            .mode(0o600)
            .open(&path)
            .map_err(write_error(&path))?;
        let mut encoder =
            StreamWriter::try_new(Vec::new(), &self.schema).map_err(|e| parquet_error(&path, e))?;
        let header = std::mem::take(encoder.get_mut());
        if let Err(e) = file.write_all_at(&header, 0) {
            drop(file);
            let _ = std::fs::remove_file(&path);
            return Err(write_error(&path)(e));
        }
        self.open.insert(
            day.to_string(),
            Journal {
                path,
                target,
                file,
                len: header.len() as u64,
                encoder,
                touched: false,
            },
        );
        Ok(())
    }

    /// Writes the pending rows into their days' journals, closes the journals that are
    /// done (size reached, or an earlier day that got nothing since the last flush), and
    /// converts the closed ones.
    fn flush(
        &mut self,
        dir: &Path,
        next_index: &mut u64,
        max_bytes: u64,
        summary: &mut WriteSummary,
    ) -> Result<(), ResultsArchiveError> {
        let days: Vec<String> = self.pending.keys().cloned().collect();
        for day in days {
            if self.pending[&day].is_empty() {
                self.pending.remove(&day);
                continue;
            }
            if !self.open.contains_key(&day) {
                self.begin(dir, &day, *next_index)?;
                *next_index += 1;
            }
            let rows = &self.pending[&day];
            let n = rows.len() as u64;
            let batch = R::batch(rows, &self.schema).map_err(|e| parquet_error(dir, e))?;
            let j = self.open.get_mut(&day).expect("begun above");
            j.encoder
                .write(&batch)
                .map_err(|e| parquet_error(&j.path, e))?;
            let bytes = std::mem::take(j.encoder.get_mut());
            if let Err(e) = j.file.write_all_at(&bytes, j.len) {
                // Cut back to the last complete batch; the rows stay pending.
                let _ = j.file.set_len(j.len);
                return Err(write_error(&j.path)(e));
            }
            j.len += bytes.len() as u64;
            j.touched = true;
            summary.archived += n;
            self.pending.remove(&day);
        }
        let newest = self.newest_day.clone();
        let done: Vec<String> = self
            .open
            .iter()
            .filter(|(day, j)| {
                j.len >= max_bytes || (!j.touched && newest.as_ref().is_some_and(|n| *day < n))
            })
            .map(|(day, _)| day.clone())
            .collect();
        for day in done {
            if let Some(j) = self.open.remove(&day) {
                self.to_convert.push((j.path, j.target));
            }
        }
        for j in self.open.values_mut() {
            j.touched = false;
        }
        self.convert_closed(summary)
    }

    fn convert_closed(&mut self, summary: &mut WriteSummary) -> Result<(), ResultsArchiveError> {
        while let Some((journal, target)) = self.to_convert.first().cloned() {
            if let Some(rows) = convert(&journal, &target, &self.schema)?.rows()
                && rows > 0
            {
                summary.files.push(target);
            }
            self.to_convert.remove(0);
        }
        Ok(())
    }

    fn close_all(&mut self) {
        for (_, j) in std::mem::take(&mut self.open) {
            self.to_convert.push((j.path, j.target));
        }
    }
}

/// What converting a journal did.
pub(super) enum Converted {
    /// The Parquet file, with this many rows, and bytes cut off the journal's end (a batch
    /// whose writing was interrupted).
    File { rows: u64, cut: bool },
    /// The journal held no complete batch: removed.
    Empty,
}

impl Converted {
    fn rows(&self) -> Option<u64> {
        match self {
            Converted::File { rows, .. } => Some(*rows),
            Converted::Empty => None,
        }
    }
}

/// A journal into its Parquet file (`<target>.partial`, synced, renamed), then the
/// journal removed. The journal is read up to its last complete batch.
pub(super) fn convert(
    journal: &Path,
    target: &Path,
    schema: &Arc<Schema>,
) -> Result<Converted, ResultsArchiveError> {
    let partial = PathBuf::from(format!("{}.partial", target.display()));
    let input = File::open(journal).map_err(write_error(journal))?;
    // No schema even: nothing was written.
    let mut batches = StreamReader::try_new(BufReader::new(input), None).ok();
    // A conversion a stopped writer began is begun again.
    let _ = std::fs::remove_file(&partial);
    let file = File::options()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(&partial)
        .map_err(write_error(&partial))?;
    let props = WriterProperties::builder()
        .set_compression(Compression::SNAPPY)
        .set_max_row_group_row_count(None)
        .build();
    let fail = |e: &dyn std::fmt::Display| {
        let _ = std::fs::remove_file(&partial);
        parquet_error(&partial, e)
    };
    let mut writer =
        ArrowWriter::try_new(file, schema.clone(), Some(props)).map_err(|e| fail(&e))?;
    let mut crcs: Vec<String> = Vec::new();
    let mut hashers = ColumnHashers::new(schema.fields().len());
    let mut in_group = 0usize;
    let mut rows = 0u64;
    let mut cut = false;
    if let Some(reader) = batches.as_mut() {
        for batch in reader {
            let Ok(batch) = batch else {
                cut = true;
                break;
            };
            hashers.update(&batch);
            writer.write(&batch).map_err(|e| fail(&e))?;
            in_group += batch.num_rows();
            rows += batch.num_rows() as u64;
            if in_group >= ROW_GROUP_ROWS {
                writer.flush().map_err(|e| fail(&e))?;
                crcs.push(format!("{:08x}", hashers.finish()));
                hashers = ColumnHashers::new(schema.fields().len());
                in_group = 0;
            }
        }
    }
    if rows == 0 {
        drop(writer);
        let _ = std::fs::remove_file(&partial);
        let _ = std::fs::remove_file(journal);
        return Ok(Converted::Empty);
    }
    if in_group > 0 {
        writer.flush().map_err(|e| fail(&e))?;
        crcs.push(format!("{:08x}", hashers.finish()));
    }
    writer.append_key_value_metadata(KeyValue::new(CRC_KEY.to_string(), crcs.join(",")));
    let file = writer.into_inner().map_err(|e| fail(&e))?;
    file.sync_all().map_err(|e| fail(&e))?;
    drop(file);
    std::fs::rename(&partial, target).map_err(|e| fail(&e))?;
    if let Some(folder) = target.parent()
        && let Ok(d) = File::open(folder)
    {
        let _ = d.sync_all();
    }
    let _ = std::fs::remove_file(journal);
    Ok(Converted::File { rows, cut })
}

/// Writes a site's results and events into day-partitioned Parquet files in a folder.
pub struct ResultsArchiveWriter {
    dir: PathBuf,
    max_bytes: u64,
    results: Table<OrientationSample>,
    events: Table<EventSample>,
    next_index: u64,
    backlog_rows: u64,
    failure: Option<String>,
    summary: WriteSummary,
    _lock: File,
}

/// The index in a name `results-<index>...` or `events-<index>...`.
fn index_of(name: &str) -> Option<u64> {
    let rest = name
        .strip_prefix("results-")
        .or_else(|| name.strip_prefix("events-"))?;
    rest.get(..6)?.parse().ok()
}

impl ResultsArchiveWriter {
    /// Creates `dir` if needed and takes it (one writer a folder); converts the journals a
    /// writer that stopped left; file indices continue after those in it.
    pub fn create(dir: &Path, max_bytes: u64) -> Result<Self, ResultsArchiveError> {
        let dir_error = |reason: String| ResultsArchiveError::Dir {
            dir: dir.to_owned(),
            reason,
        };
        std::fs::DirBuilder::new()
            .recursive(true)
            .mode(0o700)
            .create(dir)
            .map_err(|e| dir_error(format!("cannot create: {e}")))?;
        let lock = File::open(dir).map_err(|e| dir_error(format!("cannot open: {e}")))?;
        lock.try_lock().map_err(|e| {
            dir_error(format!(
                "another process writes archive files into this folder ({e})"
            ))
        })?;
        let mut next_index = 0;
        let mut journals = Vec::new();
        let list = |d: &Path| -> Result<Vec<PathBuf>, ResultsArchiveError> {
            let mut out = Vec::new();
            for e in std::fs::read_dir(d).map_err(|e| dir_error(format!("cannot list: {e}")))? {
                out.push(
                    e.map_err(|e| dir_error(format!("cannot list: {e}")))?
                        .path(),
                );
            }
            Ok(out)
        };
        for day in list(dir)? {
            if !day.is_dir() {
                continue;
            }
            for f in list(&day)? {
                let name = f
                    .file_name()
                    .unwrap_or_default()
                    .to_string_lossy()
                    .into_owned();
                if let Some(i) = index_of(&name) {
                    next_index = next_index.max(i + 1);
                    if name.ends_with(JOURNAL_SUFFIX) {
                        journals.push(f);
                    }
                }
            }
        }
        journals.sort();
        let mut recovered = Vec::new();
        for j in journals {
            let name = j
                .file_name()
                .unwrap_or_default()
                .to_string_lossy()
                .into_owned();
            let stem = name.trim_end_matches(JOURNAL_SUFFIX);
            let target = j.with_file_name(format!("{stem}.parquet"));
            if target.exists() {
                // Converted, but the journal was not removed yet.
                let _ = std::fs::remove_file(&j);
                continue;
            }
            let outcome = if stem.starts_with("events-") {
                convert(&j, &target, &Arc::new(super::events_schema()))?
            } else {
                convert(&j, &target, &Arc::new(super::results_schema()))?
            };
            recovered.push(match outcome {
                Converted::File { rows, cut } => format!(
                    "{} was left by a recorder that stopped without closing it: written as {} with {rows} rows{}",
                    j.display(),
                    target.display(),
                    if cut {
                        "; a record batch whose writing was interrupted was cut off"
                    } else {
                        ""
                    }
                ),
                Converted::Empty => format!(
                    "{} was left by a recorder that stopped without closing it: it held no complete batch, removed",
                    j.display()
                ),
            });
        }
        Ok(Self {
            dir: dir.to_owned(),
            max_bytes,
            results: Table::new(),
            events: Table::new(),
            next_index,
            backlog_rows: u64::MAX,
            failure: None,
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

    /// What was found and done at start.
    pub fn recovered(&self) -> &[String] {
        &self.summary.recovered
    }

    fn room(&mut self) -> bool {
        if self.failure.is_some()
            && self.results.pending_rows() + self.events.pending_rows() >= self.backlog_rows
        {
            self.summary.lost += 1;
            return false;
        }
        true
    }

    pub fn push_result(&mut self, r: &OrientationSample) {
        self.summary.results += 1;
        if self.room() {
            self.results.push(*r);
        }
    }

    pub fn push_event(&mut self, e: &EventSample) {
        self.summary.events += 1;
        if self.room() {
            self.events.push(*e);
        }
    }

    /// Writes what is pending (and closes and converts the files that are done). An
    /// error: nothing pending was lost (it stays, up to the backlog), and `failure` says
    /// so until a flush succeeds.
    pub fn flush(&mut self) -> Result<(), ResultsArchiveError> {
        let r = self
            .results
            .flush(
                &self.dir,
                &mut self.next_index,
                self.max_bytes,
                &mut self.summary,
            )
            .and_then(|()| {
                self.events.flush(
                    &self.dir,
                    &mut self.next_index,
                    self.max_bytes,
                    &mut self.summary,
                )
            });
        match &r {
            Ok(()) => self.failure = None,
            Err(e) => self.failure = Some(e.to_string()),
        }
        r
    }

    /// The error that stops writing, while it lasts.
    pub fn failure(&self) -> Option<&str> {
        self.failure.as_deref()
    }

    /// Rows held in memory.
    pub fn pending_rows(&self) -> u64 {
        self.results.pending_rows() + self.events.pending_rows()
    }

    pub fn summary(&self) -> &WriteSummary {
        &self.summary
    }

    /// Writes what is pending, closes every file and returns what was written; with the
    /// error when the last writes failed (the rows still pending then counted lost, the
    /// journals not converted kept for the next writer).
    pub fn finish(mut self) -> (WriteSummary, Option<ResultsArchiveError>) {
        let mut result = self.flush();
        if result.is_ok() {
            self.results.close_all();
            self.events.close_all();
            result = self
                .results
                .convert_closed(&mut self.summary)
                .and_then(|()| self.events.convert_closed(&mut self.summary));
        }
        let mut summary = std::mem::take(&mut self.summary);
        if result.is_err() {
            summary.lost += self.results.pending_rows() + self.events.pending_rows();
        }
        summary.files.sort();
        (summary, result.err())
    }
}
