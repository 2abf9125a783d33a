//! The raw archive: Apache Arrow IPC files (the "file" format, with a footer) of raw
//! samples, one row per sample, lossless (`NaN` kept, flag bits kept), so pyarrow, polars
//! and the Arrow tools read them directly.
//!
//! Schema (every column non-null; README "Record and replay"):
//! `channel` u32, `seq` u64, `t_s` f64, `flags` u32, `a1 a2 a3` f64, `m1 m2 m3` f64,
//! `w1 w2 w3` f64, `temp_c` f64; schema metadata `inclino.archive = raw/1`.
//!
//! Files are written as `raw-<index>-<first t_s>.arrow.partial` and renamed to
//! `raw-<index>-<first t_s>.arrow` only once closed (footer written, synced): a file
//! without `.partial` is complete. They rotate by size (bytes written) or by sample time
//! (`t_s` of a sample minus the file's first `t_s`).

use std::fs::File;
use std::io::{BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::{Array, ArrayRef, Float64Array, RecordBatch, UInt32Array, UInt64Array};
use arrow_ipc::reader::FileReader;
use arrow_ipc::writer::FileWriter;
use arrow_schema::{ArrowError, DataType, Field, Schema};
use inclino_ipc::RawSample;

/// The schema's metadata key and value.
pub const ARCHIVE_KEY: &str = "inclino.archive";
pub const ARCHIVE_VERSION: &str = "raw/1";

/// The f64 columns after `flags`, in order.
pub const F64_COLUMNS: [&str; 10] = [
    "a1", "a2", "a3", "m1", "m2", "m3", "w1", "w2", "w3", "temp_c",
];

/// Bytes of one row in the column buffers (the size estimate behind rotation by size).
pub const ROW_BYTES: u64 = 4 + 8 + 8 + 4 + 10 * 8;

/// The archive's Arrow schema.
pub fn schema() -> Schema {
    let mut fields = vec![
        Field::new("channel", DataType::UInt32, false),
        Field::new("seq", DataType::UInt64, false),
        Field::new("t_s", DataType::Float64, false),
        Field::new("flags", DataType::UInt32, false),
    ];
    for name in F64_COLUMNS {
        fields.push(Field::new(name, DataType::Float64, false));
    }
    Schema::new(fields).with_metadata(
        [(ARCHIVE_KEY.to_string(), ARCHIVE_VERSION.to_string())]
            .into_iter()
            .collect::<std::collections::HashMap<_, _>>(),
    )
}

#[derive(Debug, thiserror::Error)]
pub enum ArchiveError {
    #[error("{path}: cannot write: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: cannot write the Arrow file: {source}")]
    Arrow { path: PathBuf, source: ArrowError },
    #[error("{path}: cannot read: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(
        "{path}: not a complete Arrow IPC file ({reason}); a truncated or still-written (.partial) recording cannot be replayed"
    )]
    NotArrow { path: PathBuf, reason: String },
    #[error("{path}: record batch {batch}: {reason}")]
    Batch {
        path: PathBuf,
        batch: usize,
        reason: String,
    },
    #[error("{path}: column `{column}`: {reason}")]
    Column {
        path: PathBuf,
        column: String,
        reason: String,
    },
    #[error("{dir}: {reason}")]
    Dir { dir: PathBuf, reason: String },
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

/// Counts what goes through to the file.
struct Counting<W> {
    inner: W,
    bytes: u64,
}

impl<W: Write> Write for Counting<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.bytes += n as u64;
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

struct OpenFile {
    partial: PathBuf,
    target: PathBuf,
    writer: FileWriter<Counting<BufWriter<File>>>,
    first_t_s: f64,
    rows: u64,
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
    /// Complete files, in order.
    pub files: Vec<PathBuf>,
    pub samples: u64,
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
    summary: WriteSummary,
}

/// The index in a name `raw-<index>-...arrow[.partial]`.
fn index_of(name: &str) -> Option<u64> {
    let rest = name.strip_prefix("raw-")?;
    let (index, _) = rest.split_once('-')?;
    index.parse().ok()
}

impl ArchiveWriter {
    /// Creates `dir` if needed; file indices continue after those already in it.
    pub fn create(dir: &Path, rotation: Rotation) -> Result<Self, ArchiveError> {
        let dir_error = |reason: String| ArchiveError::Dir {
            dir: dir.to_owned(),
            reason,
        };
        std::fs::create_dir_all(dir).map_err(|e| dir_error(format!("cannot create: {e}")))?;
        let mut next_index = 0;
        for entry in std::fs::read_dir(dir).map_err(|e| dir_error(format!("cannot list: {e}")))? {
            let entry = entry.map_err(|e| dir_error(format!("cannot list: {e}")))?;
            if let Some(i) = index_of(&entry.file_name().to_string_lossy()) {
                next_index = next_index.max(i + 1);
            }
        }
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
            summary: WriteSummary::default(),
        })
    }

    fn begin(&mut self, first_t_s: f64) -> Result<(), ArchiveError> {
        let name = format!("raw-{:06}-{first_t_s:.3}.arrow", self.next_index);
        let target = self.dir.join(&name);
        let partial = self.dir.join(format!("{name}.partial"));
        self.next_index += 1;
        let file = File::create(&partial).map_err(|source| ArchiveError::Write {
            path: partial.clone(),
            source,
        })?;
        let sink = Counting {
            inner: BufWriter::with_capacity(1 << 20, file),
            bytes: 0,
        };
        let writer =
            FileWriter::try_new(sink, &self.schema).map_err(|source| ArchiveError::Arrow {
                path: partial.clone(),
                source,
            })?;
        self.open = Some(OpenFile {
            partial,
            target,
            writer,
            first_t_s,
            rows: 0,
        });
        Ok(())
    }

    /// Writes the buffered rows as one record batch of the open file.
    fn write_batch(&mut self) -> Result<(), ArchiveError> {
        let Some(open) = self.open.as_mut() else {
            return Ok(());
        };
        if self.columns.len() == 0 {
            return Ok(());
        }
        let arrow = |source| ArchiveError::Arrow {
            path: open.partial.clone(),
            source,
        };
        let rows = self.columns.len() as u64;
        let batch = self.columns.take_batch(&self.schema).map_err(arrow)?;
        open.writer.write(&batch).map_err(arrow)?;
        open.rows += rows;
        Ok(())
    }

    /// Closes the open file: footer, sync, rename to its final name.
    pub fn close_file(&mut self) -> Result<(), ArchiveError> {
        self.write_batch()?;
        let Some(mut open) = self.open.take() else {
            return Ok(());
        };
        let partial = open.partial.clone();
        let arrow = |source| ArchiveError::Arrow {
            path: partial.clone(),
            source,
        };
        let io = |source| ArchiveError::Write {
            path: partial.clone(),
            source,
        };
        open.writer.finish().map_err(arrow)?;
        let sink = open.writer.into_inner().map_err(arrow)?;
        let file = sink.inner.into_inner().map_err(|e| io(e.into_error()))?;
        file.sync_all().map_err(io)?;
        drop(file);
        std::fs::rename(&open.partial, &open.target).map_err(io)?;
        self.summary.files.push(open.target);
        Ok(())
    }

    /// Appends one sample, rotating first when it is due.
    pub fn push(&mut self, s: &RawSample) -> Result<(), ArchiveError> {
        if let (Some(open), Some(span)) = (&self.open, self.rotation.max_span_s)
            && s.t_s - open.first_t_s >= span
        {
            self.close_file()?;
        }
        if self.open.is_none() {
            self.begin(s.t_s)?;
        }
        self.columns.push(s);
        self.summary.samples += 1;
        if self.columns.len() >= self.batch_rows {
            self.write_batch()?;
            let written = self.open.as_ref().map_or(0, |o| o.writer.get_ref().bytes);
            if written >= self.rotation.max_bytes {
                self.close_file()?;
            }
        }
        Ok(())
    }

    /// Samples so far.
    pub fn samples(&self) -> u64 {
        self.summary.samples
    }

    /// Closes the open file and returns what was written.
    pub fn finish(mut self) -> Result<WriteSummary, ArchiveError> {
        self.close_file()?;
        Ok(std::mem::take(&mut self.summary))
    }
}

impl ArchiveWriter {
    /// Removes every file this writer made (the open one and the closed ones): for a
    /// command that failed, so that it leaves nothing behind.
    pub fn abandon(mut self) {
        if let Some(open) = self.open.take() {
            drop(open.writer);
            let _ = std::fs::remove_file(&open.partial);
        }
        for f in &self.summary.files {
            let _ = std::fs::remove_file(f);
        }
    }
}

impl Drop for ArchiveWriter {
    fn drop(&mut self) {
        // Dropped after an error: what was written stays, under its `.partial` name.
        if let Some(open) = self.open.take() {
            drop(open.writer);
        }
    }
}

/// Reads an archive file record batch by record batch.
pub struct ArchiveReader {
    path: PathBuf,
    reader: FileReader<BufReader<File>>,
    columns: [usize; 14],
    batch: usize,
}

impl ArchiveReader {
    /// Opens a file and checks its schema: every column by name, with its type.
    pub fn open(path: &Path) -> Result<Self, ArchiveError> {
        let file = File::open(path).map_err(|source| ArchiveError::Read {
            path: path.to_owned(),
            source,
        })?;
        let reader = FileReader::try_new(BufReader::new(file), None).map_err(|e| {
            ArchiveError::NotArrow {
                path: path.to_owned(),
                reason: e.to_string(),
            }
        })?;
        let schema = reader.schema();
        let mut wanted: Vec<(&str, DataType)> = vec![
            ("channel", DataType::UInt32),
            ("seq", DataType::UInt64),
            ("t_s", DataType::Float64),
            ("flags", DataType::UInt32),
        ];
        wanted.extend(F64_COLUMNS.iter().map(|n| (*n, DataType::Float64)));
        let mut columns = [0; 14];
        for (k, (name, ty)) in wanted.iter().enumerate() {
            let column_error = |reason: String| ArchiveError::Column {
                path: path.to_owned(),
                column: name.to_string(),
                reason,
            };
            let (i, field) = schema
                .column_with_name(name)
                .ok_or_else(|| column_error("missing".into()))?;
            if field.data_type() != ty {
                return Err(column_error(format!(
                    "type {}, expected {ty}",
                    field.data_type()
                )));
            }
            columns[k] = i;
        }
        Ok(Self {
            path: path.to_owned(),
            reader,
            columns,
            batch: 0,
        })
    }

    /// Appends the next record batch's samples to `out`; `false` at the end.
    pub fn next_batch(&mut self, out: &mut Vec<RawSample>) -> Result<bool, ArchiveError> {
        let Some(batch) = self.reader.next() else {
            return Ok(false);
        };
        let index = self.batch;
        self.batch += 1;
        let batch_error = |reason: String| ArchiveError::Batch {
            path: self.path.clone(),
            batch: index,
            reason,
        };
        let batch = batch.map_err(|e| batch_error(e.to_string()))?;
        let c = &self.columns;
        let u32s = |i: usize, name: &str| -> Result<&UInt32Array, ArchiveError> {
            let a = batch.column(c[i]);
            if a.null_count() > 0 {
                return Err(batch_error(format!("column `{name}` has null values")));
            }
            a.as_any()
                .downcast_ref::<UInt32Array>()
                .ok_or_else(|| batch_error(format!("column `{name}` is not u32")))
        };
        let channel = u32s(0, "channel")?;
        let flags = u32s(3, "flags")?;
        let seq_col = batch.column(c[1]);
        if seq_col.null_count() > 0 {
            return Err(batch_error("column `seq` has null values".into()));
        }
        let seq = seq_col
            .as_any()
            .downcast_ref::<UInt64Array>()
            .ok_or_else(|| batch_error("column `seq` is not u64".into()))?;
        let f64s = |i: usize| -> Result<&Float64Array, ArchiveError> {
            batch
                .column(c[i])
                .as_any()
                .downcast_ref::<Float64Array>()
                .ok_or_else(|| batch_error("a float column is not f64".into()))
        };
        let t_s = f64s(2)?;
        if t_s.null_count() > 0 {
            return Err(batch_error("column `t_s` has null values".into()));
        }
        let mut values = Vec::with_capacity(10);
        for k in 0..10 {
            values.push(f64s(4 + k)?);
        }
        // A null reading (a foreign writer's way to say absent) is NaN, as on the wire.
        let v = |k: usize, row: usize| {
            let a = values[k];
            if a.is_null(row) {
                f64::NAN
            } else {
                a.value(row)
            }
        };
        out.reserve(batch.num_rows());
        for row in 0..batch.num_rows() {
            out.push(RawSample {
                t_s: t_s.value(row),
                seq: seq.value(row),
                channel: channel.value(row),
                flags: flags.value(row),
                accel_raw: [v(0, row), v(1, row), v(2, row)],
                mag_raw: [v(3, row), v(4, row), v(5, row)],
                gyro_raw: [v(6, row), v(7, row), v(8, row)],
                temp_c: v(9, row),
            });
        }
        Ok(true)
    }
}

/// Every sample of a file.
pub fn read_all(path: &Path) -> Result<Vec<RawSample>, ArchiveError> {
    let mut reader = ArchiveReader::open(path)?;
    let mut out = Vec::new();
    while reader.next_batch(&mut out)? {}
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(i: u64) -> RawSample {
        RawSample {
            t_s: 100.0 + i as f64 * 0.1,
            seq: i / 3,
            channel: (i % 3) as u32 + 1,
            flags: if i.is_multiple_of(7) { 32 } else { 0 },
            accel_raw: [i as f64 * 1e-3, f64::NAN, -0.5],
            mag_raw: [0.1, 0.2, f64::from_bits(0x7ff8_0000_0000_1234)],
            gyro_raw: [f64::NAN; 3],
            temp_c: -3.25,
        }
    }

    fn same(a: &RawSample, b: &RawSample) -> bool {
        let bits = |s: &RawSample| {
            let mut v = vec![s.t_s.to_bits(), s.seq, s.channel as u64, s.flags as u64];
            v.extend(s.accel_raw.iter().map(|x| x.to_bits()));
            v.extend(s.mag_raw.iter().map(|x| x.to_bits()));
            v.extend(s.gyro_raw.iter().map(|x| x.to_bits()));
            v.push(s.temp_c.to_bits());
            v
        };
        bits(a) == bits(b)
    }

    #[test]
    fn round_trip_is_lossless_and_rotates_by_size_and_time() {
        let dir = tempfile::tempdir().unwrap();
        let rotation = Rotation {
            max_bytes: 64 * 1024,
            max_span_s: None,
        };
        let mut w = ArchiveWriter::create(dir.path(), rotation).unwrap();
        let all: Vec<RawSample> = (0..5000).map(sample).collect();
        for s in &all {
            w.push(s).unwrap();
        }
        let summary = w.finish().unwrap();
        // 5000 rows of 104 bytes is about 520 kB: several files of about 64 kB.
        assert!(summary.files.len() >= 5, "{:?}", summary.files);
        let mut back = Vec::new();
        for f in &summary.files {
            assert!(f.extension().unwrap() == "arrow");
            back.extend(read_all(f).unwrap());
        }
        assert_eq!(back.len(), all.len());
        assert!(all.iter().zip(&back).all(|(a, b)| same(a, b)));

        let dir2 = tempfile::tempdir().unwrap();
        let rotation = Rotation {
            max_bytes: u64::MAX,
            max_span_s: Some(10.0),
        };
        let mut w = ArchiveWriter::create(dir2.path(), rotation).unwrap();
        for s in &all {
            w.push(s).unwrap();
        }
        let summary = w.finish().unwrap();
        // 500 s of samples in files of 10 s each.
        assert_eq!(summary.files.len(), 50);
        let first = read_all(&summary.files[1]).unwrap();
        assert_eq!(first.len(), 100);
        assert!(
            summary.files[1]
                .to_string_lossy()
                .ends_with("raw-000001-110.000.arrow")
        );
    }

    #[test]
    fn indices_continue_and_a_truncated_file_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        for _ in 0..2 {
            let mut w = ArchiveWriter::create(dir.path(), Rotation::default()).unwrap();
            for i in 0..10 {
                w.push(&sample(i)).unwrap();
            }
            w.finish().unwrap();
        }
        let mut names: Vec<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(
            names,
            ["raw-000000-100.000.arrow", "raw-000001-100.000.arrow"]
        );
        let path = dir.path().join(&names[0]);
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
        let e = read_all(&path).unwrap_err().to_string();
        assert!(e.contains("raw-000000-100.000.arrow"), "{e}");
        assert!(e.contains("not a complete Arrow IPC file"), "{e}");
    }
}
