//! The results archive: a site's results and events, losslessly (every payload field, to
//! the bit), in Parquet files partitioned by day (docs/results-archive.md).
//!
//! Layout: `DIR/<YYYY-MM-DD>/results-<index>.parquet` and `DIR/<YYYY-MM-DD>/events-<index>.parquet`,
//! the day the UTC date of the rows' `t_s` (every row of a file is of its folder's day).
//! Schema metadata `inclino.archive = results/1` (`events/1`); each row group's CRC-32
//! in the file's key-value metadata `inclino.row_group_crc32` (checked on read).
//!
//! Rows go first to a journal beside the file, `<name>.arrows.partial` (Arrow IPC stream
//! format, a record batch a flush), so a writer killed loses at most one flush; the journal
//! becomes the Parquet file when the file is closed (the day over, the size reached, the
//! writer stopped), written as `<name>.parquet.partial` and renamed once synced. A writer
//! started on the folder converts the journals a stopped one left.
//!
//! - `writer`: per-day files, journals, backlog while the disk refuses writes;
//! - `read`: listing by day, reading back with the checks.

pub mod aggregate;
pub(crate) mod read;
mod writer;

use std::path::PathBuf;
use std::sync::Arc;

use arrow_array::{ArrayRef, Float64Array, RecordBatch, UInt32Array, UInt64Array};
use arrow_schema::{ArrowError, DataType, Field, Schema};
use inclino_ipc::{EventSample, OrientationSample};

pub use read::{
    ArchiveFiles, ReadError, day_range, list_files, read_batches, read_events, read_results,
    verify_file,
};
pub use writer::{ResultsArchiveWriter, WriteSummary};

/// The schema's metadata key (the same as the raw archive's).
pub(crate) const ARCHIVE_KEY: &str = crate::archive::ARCHIVE_KEY;
pub(crate) const RESULTS_VERSION: &str = "results/1";
pub(crate) const EVENTS_VERSION: &str = "events/1";
/// The file metadata key of the row groups' CRC-32s.
pub(crate) const CRC_KEY: &str = "inclino.row_group_crc32";
/// Rows a row group holds at most.
pub(crate) const ROW_GROUP_ROWS: usize = 131_072;

/// A result's f64 fields in `RESULT_F64` order.
pub fn result_values(o: &OrientationSample) -> [f64; 21] {
    f64_values(o)
}

/// The column names of a result's f64 fields and the reading and writing of them, all
/// from the one list below.
macro_rules! f64_fields {
    ($($field:ident),* $(,)?) => {
        /// The f64 columns of a result after `flags`, in order: the payload's fields,
        /// named as in `OrientationSample`.
        pub const RESULT_F64: [&str; 21] = [$(stringify!($field)),*];

        fn f64_values(o: &OrientationSample) -> [f64; 21] {
            [$(o.$field),*]
        }

        fn set_f64_values(o: &mut OrientationSample, v: &[f64; 21]) {
            [$(o.$field),*] = *v;
        }
    };
}

f64_fields!(
    zenith_deg,
    azimuth_deg,
    sighting_deg,
    heading_deg,
    tilt1_deg,
    tilt2_deg,
    gravity_g,
    field_nt,
    dip_deg,
    true_azimuth_deg,
    gyro_azimuth_deg,
    temp_c,
    zenith_sd_deg,
    azimuth_sd_deg,
    sighting_sd_deg,
    tilt1_change_deg,
    tilt2_change_deg,
    tilt_change_deg,
    tilt_change_direction_deg,
    tilt_change_rate_deg_per_day,
    displacement_mm,
);

/// A result of zeros (filled in field by field).
const ZERO_RESULT: OrientationSample = OrientationSample {
    t_s: 0.0,
    seq: 0,
    channel: 0,
    flags: 0,
    zenith_deg: 0.0,
    azimuth_deg: 0.0,
    sighting_deg: 0.0,
    heading_deg: 0.0,
    tilt1_deg: 0.0,
    tilt2_deg: 0.0,
    gravity_g: 0.0,
    field_nt: 0.0,
    dip_deg: 0.0,
    true_azimuth_deg: 0.0,
    gyro_azimuth_deg: 0.0,
    temp_c: 0.0,
    zenith_sd_deg: 0.0,
    azimuth_sd_deg: 0.0,
    sighting_sd_deg: 0.0,
    tilt1_change_deg: 0.0,
    tilt2_change_deg: 0.0,
    tilt_change_deg: 0.0,
    tilt_change_direction_deg: 0.0,
    tilt_change_rate_deg_per_day: 0.0,
    displacement_mm: 0.0,
    alarm_level: 0,
    reserved: 0,
};

fn metadata(version: &str) -> std::collections::HashMap<String, String> {
    [(ARCHIVE_KEY.to_string(), version.to_string())]
        .into_iter()
        .collect()
}

/// The results files' Arrow schema (every column non-null).
pub fn results_schema() -> Schema {
    let mut fields = vec![
        Field::new("channel", DataType::UInt32, false),
        Field::new("seq", DataType::UInt64, false),
        Field::new("t_s", DataType::Float64, false),
        Field::new("flags", DataType::UInt32, false),
    ];
    for name in RESULT_F64 {
        fields.push(Field::new(name, DataType::Float64, false));
    }
    fields.push(Field::new("alarm_level", DataType::UInt32, false));
    Schema::new(fields).with_metadata(metadata(RESULTS_VERSION))
}

/// The events files' Arrow schema (every column non-null).
pub(crate) fn events_schema() -> Schema {
    let mut fields = vec![
        Field::new("channel", DataType::UInt32, false),
        Field::new("seq", DataType::UInt64, false),
        Field::new("t_s", DataType::Float64, false),
        Field::new("kind", DataType::UInt32, false),
        Field::new("level", DataType::UInt32, false),
    ];
    for i in 1..=6 {
        fields.push(Field::new(format!("value{i}"), DataType::Float64, false));
    }
    Schema::new(fields).with_metadata(metadata(EVENTS_VERSION))
}

/// A row of one of the archive's two tables.
pub trait Row: Copy + Send + 'static {
    /// The file name's prefix: `results` or `events`.
    const PREFIX: &'static str;
    fn schema() -> Schema;
    fn t_s(&self) -> f64;
    fn batch(rows: &[Self], schema: &Arc<Schema>) -> Result<RecordBatch, ArrowError>;
    /// The rows of a batch of this table's schema, appended to `out`.
    fn rows(batch: &RecordBatch, out: &mut Vec<Self>) -> Result<(), String>;
}

fn u32s<T>(rows: &[T], f: impl Fn(&T) -> u32) -> ArrayRef {
    Arc::new(UInt32Array::from(rows.iter().map(f).collect::<Vec<_>>()))
}
fn u64s<T>(rows: &[T], f: impl Fn(&T) -> u64) -> ArrayRef {
    Arc::new(UInt64Array::from(rows.iter().map(f).collect::<Vec<_>>()))
}
fn f64s<T>(rows: &[T], f: impl Fn(&T) -> f64) -> ArrayRef {
    Arc::new(Float64Array::from(rows.iter().map(f).collect::<Vec<_>>()))
}

fn column<'a, A: 'static>(b: &'a RecordBatch, name: &str) -> Result<&'a A, String> {
    b.column_by_name(name)
        .and_then(|c| c.as_any().downcast_ref::<A>())
        .ok_or_else(|| format!("column `{name}` is missing or not of the archive's type"))
}

impl Row for OrientationSample {
    const PREFIX: &'static str = "results";
    fn schema() -> Schema {
        results_schema()
    }
    fn t_s(&self) -> f64 {
        self.t_s
    }
    fn batch(rows: &[Self], schema: &Arc<Schema>) -> Result<RecordBatch, ArrowError> {
        let mut arrays = vec![
            u32s(rows, |r| r.channel),
            u64s(rows, |r| r.seq),
            f64s(rows, |r| r.t_s),
            u32s(rows, |r| r.flags),
        ];
        for k in 0..RESULT_F64.len() {
            arrays.push(f64s(rows, |r| f64_values(r)[k]));
        }
        arrays.push(u32s(rows, |r| r.alarm_level));
        RecordBatch::try_new(schema.clone(), arrays)
    }
    fn rows(b: &RecordBatch, out: &mut Vec<Self>) -> Result<(), String> {
        let channel = column::<UInt32Array>(b, "channel")?;
        let seq = column::<UInt64Array>(b, "seq")?;
        let t_s = column::<Float64Array>(b, "t_s")?;
        let flags = column::<UInt32Array>(b, "flags")?;
        let alarm = column::<UInt32Array>(b, "alarm_level")?;
        let values: Vec<&Float64Array> = RESULT_F64
            .iter()
            .map(|n| column::<Float64Array>(b, n))
            .collect::<Result<_, _>>()?;
        out.reserve(b.num_rows());
        for i in 0..b.num_rows() {
            let mut o = OrientationSample {
                t_s: t_s.value(i),
                seq: seq.value(i),
                channel: channel.value(i),
                flags: flags.value(i),
                alarm_level: alarm.value(i),
                ..ZERO_RESULT
            };
            let mut v = [0.0; 21];
            for (x, c) in v.iter_mut().zip(&values) {
                *x = c.value(i);
            }
            set_f64_values(&mut o, &v);
            out.push(o);
        }
        Ok(())
    }
}

impl Row for EventSample {
    const PREFIX: &'static str = "events";
    fn schema() -> Schema {
        events_schema()
    }
    fn t_s(&self) -> f64 {
        self.t_s
    }
    fn batch(rows: &[Self], schema: &Arc<Schema>) -> Result<RecordBatch, ArrowError> {
        let mut arrays = vec![
            u32s(rows, |r| r.channel),
            u64s(rows, |r| r.seq),
            f64s(rows, |r| r.t_s),
            u32s(rows, |r| r.kind),
            u32s(rows, |r| r.level),
        ];
        for k in 0..6 {
            arrays.push(f64s(rows, |r| r.values[k]));
        }
        RecordBatch::try_new(schema.clone(), arrays)
    }
    fn rows(b: &RecordBatch, out: &mut Vec<Self>) -> Result<(), String> {
        let channel = column::<UInt32Array>(b, "channel")?;
        let seq = column::<UInt64Array>(b, "seq")?;
        let t_s = column::<Float64Array>(b, "t_s")?;
        let kind = column::<UInt32Array>(b, "kind")?;
        let level = column::<UInt32Array>(b, "level")?;
        let values: Vec<&Float64Array> = (1..=6)
            .map(|i| column::<Float64Array>(b, &format!("value{i}")))
            .collect::<Result<_, _>>()?;
        for i in 0..b.num_rows() {
            let mut e = EventSample {
                t_s: t_s.value(i),
                seq: seq.value(i),
                channel: channel.value(i),
                kind: kind.value(i),
                level: level.value(i),
                reserved: 0,
                values: [0.0; 6],
            };
            for (x, c) in e.values.iter_mut().zip(&values) {
                *x = c.value(i);
            }
            out.push(e);
        }
        Ok(())
    }
}

/// The UTC date of `t_s` (Unix seconds) as `YYYY-MM-DD`: the day folder of a row.
/// A time that is no date (NaN, infinite, beyond a million years) is `undated`.
pub(crate) fn day_of(t_s: f64) -> String {
    if !(t_s.is_finite() && t_s.abs() < 3.0e13) {
        return "undated".into();
    }
    let (y, m, d) = civil_from_days((t_s / 86_400.0).floor() as i64);
    format!("{y:04}-{m:02}-{d:02}")
}

/// Days since 1970-01-01 to (year, month, day), proleptic Gregorian (H. Hinnant's
/// algorithm).
pub fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (if m <= 2 { y + 1 } else { y }, m, d)
}

/// (year, month, day) to days since 1970-01-01 (the inverse of `civil_from_days`).
pub fn days_from_civil(y: i64, m: u32, d: u32) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y.rem_euclid(400);
    let m = i64::from(m);
    let doy = (153 * (if m > 2 { m - 3 } else { m + 9 }) + 2) / 5 + i64::from(d) - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

#[derive(Debug, thiserror::Error)]
pub enum ResultsArchiveError {
    #[error("{path}: cannot write: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: cannot write the Parquet file: {reason}")]
    Parquet { path: PathBuf, reason: String },
    #[error("{dir}: {reason}")]
    Dir { dir: PathBuf, reason: String },
    #[error(transparent)]
    Read(#[from] ReadError),
}

impl ResultsArchiveError {
    /// The I/O error behind a failed write, if that is what it is.
    pub fn io_error(&self) -> Option<&std::io::Error> {
        match self {
            ResultsArchiveError::Write { source, .. } => Some(source),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests;
