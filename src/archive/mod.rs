//! The raw archive: Apache Arrow IPC files (the "file" format, with a footer) of raw
//! samples, one row per sample, lossless (`NaN` kept, flag bits kept), so pyarrow, polars
//! and the Arrow tools read them directly.
//!
//! Schema (every column non-null; docs/record-replay-resume.md):
//! `channel` u32, `seq` u64, `t_s` f64, `flags` u32, `a1 a2 a3` f64, `m1 m2 m3` f64,
//! `w1 w2 w3` f64, `temp_c` f64; schema metadata `inclino.archive = raw/1`.
//!
//! Files are written as `raw-<index>-<first t_s>.arrow.partial` and renamed to
//! `raw-<index>-<first t_s>.arrow` only once closed (footer written, synced): a file
//! without `.partial` is complete. A `.partial` left by a writer that stopped without
//! closing it (killed, or the disk full) is sealed (`seal`): cut after its last complete
//! record batch and given its footer in place.
//!
//! - `writer`: rotating files, batches flushed to the OS as they are written, and a
//!   bounded backlog in memory while the disk cannot take them;
//! - `reader`: message by message, so that a damaged file yields what is before the damage;
//! - `seal`: a `.partial` made complete.

pub(crate) mod crc;
mod names;
mod reader;
mod seal;
mod writer;

use std::path::PathBuf;

use arrow_schema::{ArrowError, DataType, Field, Schema};

pub use names::{FileName, list as list_files};
pub use reader::{ArchiveReader, Damage, Ending, Recovered, read_all, read_recover};
pub use seal::{SealOutcome, seal};
pub use writer::{ArchiveWriter, RESERVE_NAME, Rotation, WriteSummary};

/// The archive's list of the files imported into it, one a line:
/// `<fnv1a-64 of the content, hex>\t<bytes>\t<the path given>`.
pub const IMPORTED_LIST: &str = "imported.tsv";
/// The schema's metadata key and value.
pub(crate) const ARCHIVE_KEY: &str = "inclino.archive";
pub(crate) const ARCHIVE_VERSION: &str = "raw/1";

/// The footer's custom metadata key of the record batches' CRC-32s (8 hex digits each,
/// comma separated, in batch order): each batch's columns in schema order, each column's
/// values as little-endian bytes. Files written before it have none and are read
/// unchecked.
pub(crate) const BATCH_CRC_KEY: &str = "inclino.batch_crc32";

/// The f64 columns after `flags`, in order.
pub(crate) const F64_COLUMNS: [&str; 10] = [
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
    #[error("{path}: not an Arrow IPC file: {reason}")]
    NotArrow { path: PathBuf, reason: String },
    #[error("{path}: {damage}")]
    Damaged { path: PathBuf, damage: Damage },
    #[error("{path}: column `{column}`: {reason}")]
    Column {
        path: PathBuf,
        column: String,
        reason: String,
    },
    #[error("{dir}: {reason}")]
    Dir { dir: PathBuf, reason: String },
    #[error(
        "{path}: record batch {batch} fails its check: CRC-32 {found:08x}, written {expected:08x}: a value in it changed after it was written"
    )]
    Checksum {
        path: PathBuf,
        batch: usize,
        found: u32,
        expected: u32,
    },
}

impl ArchiveError {
    /// The I/O error behind a failed write, if that is what it is.
    pub fn io_error(&self) -> Option<&std::io::Error> {
        match self {
            ArchiveError::Write { source, .. } => Some(source),
            ArchiveError::Arrow {
                source: ArrowError::IoError(_, e),
                ..
            } => Some(e),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests;
