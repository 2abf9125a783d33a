//! Reading the results archive back: the files a range of days needs, each read with its
//! schema and every row group's CRC-32 checked.

use std::fs::File;
use std::path::{Path, PathBuf};

use arrow_array::RecordBatch;
use inclino_ipc::{EventSample, OrientationSample};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

use super::{ARCHIVE_KEY, CRC_KEY, Row, days_from_civil};
use crate::archive::crc::ColumnHashers;

#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("{path}: cannot read: {reason}")]
    Read { path: PathBuf, reason: String },
    #[error("{path}: not a results archive file: {reason}")]
    Schema { path: PathBuf, reason: String },
    #[error(
        "{path}: row group {group} (rows {first} to {last}) fails its check: CRC-32 {found:08x}, written {expected:08x}: a value in it changed after it was written"
    )]
    Checksum {
        path: PathBuf,
        group: usize,
        first: u64,
        last: u64,
        found: u32,
        expected: u32,
    },
}

/// The Parquet files of an archive folder, by day.
#[derive(Debug, Clone, Default)]
pub struct ArchiveFiles {
    pub results: Vec<PathBuf>,
    pub events: Vec<PathBuf>,
    /// Journals and unfinished files (a writer running or stopped).
    pub unfinished: Vec<PathBuf>,
}

/// The days (since 1970-01-01, inclusive) that hold the Unix times `from <= t < to`
/// (`None`: unbounded): a `to` at midnight needs not that day.
pub fn day_range(from_s: Option<f64>, to_s: Option<f64>) -> (Option<i64>, Option<i64>) {
    (
        from_s.map(|t| (t / 86_400.0).floor() as i64),
        to_s.map(|t| {
            let d = (t / 86_400.0).floor();
            (if d * 86_400.0 == t { d - 1.0 } else { d }) as i64
        }),
    )
}

fn folder_day(name: &str) -> Option<i64> {
    let mut parts = name.splitn(3, '-');
    let y: i64 = parts.next()?.parse().ok()?;
    let m: u32 = parts.next()?.parse().ok()?;
    let d: u32 = parts.next()?.parse().ok()?;
    ((1..=12).contains(&m) && (1..=31).contains(&d)).then(|| days_from_civil(y, m, d))
}

/// The files of the days `from..=to` (days since 1970-01-01; `None`: unbounded), in
/// name order (day, then index): only those folders are listed.
pub fn list_files(
    dir: &Path,
    from_day: Option<i64>,
    to_day: Option<i64>,
) -> Result<ArchiveFiles, ReadError> {
    let err = |p: &Path, e: std::io::Error| ReadError::Read {
        path: p.to_owned(),
        reason: e.to_string(),
    };
    let mut days: Vec<(i64, PathBuf)> = Vec::new();
    for e in std::fs::read_dir(dir).map_err(|e| err(dir, e))? {
        let p = e.map_err(|e| err(dir, e))?.path();
        let name = p
            .file_name()
            .unwrap_or_default()
            .to_string_lossy()
            .into_owned();
        let Some(day) = folder_day(&name) else {
            continue;
        };
        if from_day.is_some_and(|f| day < f) || to_day.is_some_and(|t| day > t) {
            continue;
        }
        if p.is_dir() {
            days.push((day, p));
        }
    }
    days.sort();
    let mut out = ArchiveFiles::default();
    for (_, d) in days {
        let mut names: Vec<PathBuf> = std::fs::read_dir(&d)
            .map_err(|e| err(&d, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .collect();
        names.sort();
        for p in names {
            let name = p
                .file_name()
                .unwrap_or_default()
                .to_string_lossy()
                .into_owned();
            if name.ends_with(".partial") {
                out.unfinished.push(p);
            } else if name.ends_with(".parquet") && name.starts_with("results-") {
                out.results.push(p);
            } else if name.ends_with(".parquet") && name.starts_with("events-") {
                out.events.push(p);
            }
        }
    }
    Ok(out)
}

/// Reads a file's batches (only the `columns` given, every one when `None`), checking its
/// schema against the table's and each row group's CRC-32 (when every column is read).
pub fn read_batches<R: Row>(
    path: &Path,
    mut each: impl FnMut(&RecordBatch) -> Result<(), ReadError>,
) -> Result<u64, ReadError> {
    let read = |reason: String| ReadError::Read {
        path: path.to_owned(),
        reason,
    };
    let schema_err = |reason: String| ReadError::Schema {
        path: path.to_owned(),
        reason,
    };
    let file = File::open(path).map_err(|e| read(e.to_string()))?;
    let builder =
        ParquetRecordBatchReaderBuilder::try_new(file).map_err(|e| read(e.to_string()))?;
    let want = R::schema();
    let got = builder.schema().clone();
    let version = want
        .metadata()
        .get(ARCHIVE_KEY)
        .cloned()
        .unwrap_or_default();
    match got.metadata().get(ARCHIVE_KEY) {
        Some(v) if *v == version => {}
        Some(v) => {
            return Err(schema_err(format!(
                "`{ARCHIVE_KEY}` is `{v}`, this inclino reads `{version}`"
            )));
        }
        None => return Err(schema_err(format!("no `{ARCHIVE_KEY}` in its schema"))),
    }
    if got.fields().len() != want.fields().len() {
        return Err(schema_err(format!(
            "{} columns, `{version}` has {}",
            got.fields().len(),
            want.fields().len()
        )));
    }
    for (g, w) in got.fields().iter().zip(want.fields()) {
        if g.name() != w.name() || g.data_type() != w.data_type() {
            return Err(schema_err(format!(
                "column `{}` ({}) where `{version}` has `{}` ({})",
                g.name(),
                g.data_type(),
                w.name(),
                w.data_type()
            )));
        }
    }
    let meta = builder.metadata().clone();
    let crcs: Vec<u32> = meta
        .file_metadata()
        .key_value_metadata()
        .and_then(|kv| kv.iter().find(|k| k.key == CRC_KEY))
        .and_then(|k| k.value.clone())
        .map(|v| {
            v.split(',')
                .filter(|s| !s.is_empty())
                .map(|s| u32::from_str_radix(s, 16).map_err(|_| ()))
                .collect::<Result<Vec<_>, ()>>()
        })
        .transpose()
        .map_err(|()| schema_err(format!("`{CRC_KEY}` is malformed")))?
        .ok_or_else(|| schema_err(format!("no `{CRC_KEY}` in its metadata")))?;
    let groups = meta.num_row_groups();
    if crcs.len() != groups {
        return Err(schema_err(format!(
            "{groups} row groups, `{CRC_KEY}` has {} checks",
            crcs.len()
        )));
    }
    drop(builder);
    let mut rows = 0u64;
    for (g, expected) in crcs.iter().enumerate() {
        let file = File::open(path).map_err(|e| read(e.to_string()))?;
        let reader = ParquetRecordBatchReaderBuilder::try_new(file)
            .and_then(|b| b.with_row_groups(vec![g]).with_batch_size(65_536).build())
            .map_err(|e| read(e.to_string()))?;
        let mut hashers = ColumnHashers::new(want.fields().len());
        let first = rows;
        let mut batches = Vec::new();
        for batch in reader {
            let batch = batch.map_err(|e| read(format!("row group {g}: {e}")))?;
            hashers.update(&batch);
            rows += batch.num_rows() as u64;
            batches.push(batch);
        }
        let found = hashers.finish();
        if found != *expected {
            return Err(ReadError::Checksum {
                path: path.to_owned(),
                group: g,
                first,
                last: rows.saturating_sub(1),
                found,
                expected: *expected,
            });
        }
        for b in &batches {
            each(b)?;
        }
    }
    Ok(rows)
}

/// Every result of a file, checked.
pub fn read_results(path: &Path) -> Result<Vec<OrientationSample>, ReadError> {
    let mut out = Vec::new();
    read_batches::<OrientationSample>(path, |b| {
        OrientationSample::rows(b, &mut out).map_err(|reason| ReadError::Schema {
            path: path.to_owned(),
            reason,
        })
    })?;
    Ok(out)
}

/// Every event of a file, checked.
pub fn read_events(path: &Path) -> Result<Vec<EventSample>, ReadError> {
    let mut out = Vec::new();
    read_batches::<EventSample>(path, |b| {
        EventSample::rows(b, &mut out).map_err(|reason| ReadError::Schema {
            path: path.to_owned(),
            reason,
        })
    })?;
    Ok(out)
}

/// Checks a results or events file whole (schema, every row group's CRC); its rows.
pub fn verify_file(path: &Path) -> Result<u64, ReadError> {
    let name = path.file_name().unwrap_or_default().to_string_lossy();
    if name.starts_with("events-") {
        read_batches::<EventSample>(path, |_| Ok(()))
    } else {
        read_batches::<OrientationSample>(path, |_| Ok(()))
    }
}
