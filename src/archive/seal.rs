//! Sealing a `.partial` archive file in place: it is cut just after its last complete
//! record batch (what follows is a batch whose writing was interrupted: it cannot be
//! decoded) and given the end-of-stream marker and the footer that `FileWriter::finish`
//! would have written, then synced and renamed to its final name. It needs only the
//! footer's few bytes of free space, so it works on a disk that has just filled up.
//!
//! A file whose bytes after the last good batch are malformed rather than cut short is
//! not cut: it is renamed `<name>.damaged`, unchanged, and reported.

use std::fs::OpenOptions;
use std::io::Write;
use std::path::{Path, PathBuf};

use arrow_ipc::convert::IpcSchemaEncoder;
use arrow_ipc::{Block, FooterBuilder, MetadataVersion};

use super::reader::MAGIC;
use super::{ArchiveError, ArchiveReader, Ending};

/// What sealing did.
#[derive(Debug, Clone, PartialEq)]
pub enum SealOutcome {
    /// Complete now, under its final name.
    Sealed {
        path: PathBuf,
        batches: usize,
        rows: u64,
        /// Bytes of an interrupted batch cut off its end.
        cut_bytes: u64,
    },
    /// It held no complete record batch: removed.
    Empty { bytes: u64 },
    /// Malformed inside: kept unchanged as `path` (`.damaged`).
    Damaged {
        path: PathBuf,
        batches: usize,
        rows: u64,
        reason: String,
    },
}

impl std::fmt::Display for SealOutcome {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SealOutcome::Sealed {
                path,
                batches,
                rows,
                cut_bytes,
            } => write!(
                f,
                "sealed as {} with {batches} record batch(es), {rows} samples{}",
                path.display(),
                if *cut_bytes > 0 {
                    format!(
                        "; the {cut_bytes} bytes of a record batch whose writing was interrupted were cut off"
                    )
                } else {
                    String::new()
                }
            ),
            SealOutcome::Empty { bytes } => {
                write!(f, "held no complete record batch ({bytes} bytes): removed")
            }
            SealOutcome::Damaged {
                path,
                batches,
                rows,
                reason,
            } => write!(
                f,
                "is damaged inside ({reason}): kept unchanged as {} ({batches} readable record batch(es), {rows} samples; `inclino replay --allow-damaged` replays them)",
                path.display()
            ),
        }
    }
}

/// The final name of `raw-....arrow.partial`.
fn final_name(partial: &Path) -> Option<PathBuf> {
    let name = partial.file_name()?.to_str()?;
    Some(partial.with_file_name(name.strip_suffix(".partial")?))
}

/// Seals `partial` (a `....arrow.partial` file) in place; see the module.
pub fn seal(partial: &Path) -> Result<SealOutcome, ArchiveError> {
    let target = final_name(partial).ok_or_else(|| ArchiveError::Dir {
        dir: partial.to_owned(),
        reason: "not a `.partial` file".into(),
    })?;
    let io = |source| ArchiveError::Write {
        path: partial.to_owned(),
        source,
    };
    let bytes = std::fs::metadata(partial)
        .map_err(|source| ArchiveError::Read {
            path: partial.to_owned(),
            source,
        })?
        .len();
    let mut reader = match ArchiveReader::open(partial) {
        Ok(r) => r,
        Err(ArchiveError::Damaged { damage, .. }) if damage.truncated => {
            // Not even its schema was written: it holds no sample.
            std::fs::remove_file(partial).map_err(io)?;
            return Ok(SealOutcome::Empty { bytes });
        }
        Err(e) => return Err(e),
    };
    loop {
        match reader.next_record_batch() {
            Ok(Some(_)) => {}
            Ok(None) | Err(ArchiveError::Damaged { .. }) => break,
            Err(e) => return Err(e),
        }
    }
    let (batches, rows) = (reader.batches(), reader.rows());
    match reader.ending().clone() {
        Ending::Complete => {
            // Closed but not yet renamed when the writer stopped.
            std::fs::rename(partial, &target).map_err(io)?;
            return Ok(SealOutcome::Sealed {
                path: target,
                batches,
                rows,
                cut_bytes: 0,
            });
        }
        Ending::Damaged(d) if !d.truncated => {
            let kept = partial.with_file_name(format!(
                "{}.damaged",
                target.file_name().unwrap_or_default().to_string_lossy()
            ));
            std::fs::rename(partial, &kept).map_err(io)?;
            return Ok(SealOutcome::Damaged {
                path: kept,
                batches,
                rows,
                reason: d.to_string(),
            });
        }
        _ => {}
    }
    if batches == 0 {
        std::fs::remove_file(partial).map_err(io)?;
        return Ok(SealOutcome::Empty { bytes });
    }
    let end = reader.end_of_batches();
    let footer = footer(&reader);
    drop(reader);
    let mut file = OpenOptions::new().write(true).open(partial).map_err(io)?;
    file.set_len(end).map_err(io)?;
    use std::io::Seek;
    file.seek(std::io::SeekFrom::Start(end)).map_err(io)?;
    let mut tail = Vec::with_capacity(footer.len() + 18);
    tail.extend_from_slice(&[0xff, 0xff, 0xff, 0xff, 0, 0, 0, 0]);
    tail.extend_from_slice(&footer);
    tail.extend_from_slice(&(footer.len() as i32).to_le_bytes());
    tail.extend_from_slice(MAGIC);
    file.write_all(&tail).map_err(io)?;
    file.sync_all().map_err(io)?;
    drop(file);
    // Checked before it takes its final name: it reads as complete, with every batch.
    let mut check = ArchiveReader::open(partial)?;
    while check.next_record_batch()?.is_some() {}
    if check.ending() != &Ending::Complete || check.rows() != rows {
        return Err(ArchiveError::Dir {
            dir: partial.to_owned(),
            reason: "the sealed file does not read back whole".into(),
        });
    }
    std::fs::rename(partial, &target).map_err(io)?;
    Ok(SealOutcome::Sealed {
        path: target,
        batches,
        rows,
        cut_bytes: bytes - end,
    })
}

/// The footer of the batches `reader` read: version, schema, no dictionaries, the blocks.
fn footer<R: std::io::Read>(reader: &ArchiveReader<R>) -> Vec<u8> {
    let mut fbb = flatbuffers::FlatBufferBuilder::new();
    let blocks: Vec<Block> = reader
        .blocks()
        .iter()
        .map(|(o, m, b)| Block::new(*o as i64, *m as i32, *b as i64))
        .collect();
    let dictionaries = fbb.create_vector::<Block>(&[]);
    let record_batches = fbb.create_vector(&blocks);
    let schema = IpcSchemaEncoder::new().schema_to_fb_offset(&mut fbb, reader.schema());
    // The batches' CRC-32s, from the batches as read now (`writer` computes them before
    // writing; for a sealed file they date from the seal).
    let crcs: Vec<String> = reader.crcs().iter().map(|c| format!("{c:08x}")).collect();
    let key = fbb.create_string(super::BATCH_CRC_KEY);
    let value = fbb.create_string(&crcs.join(","));
    let kv = arrow_ipc::KeyValue::create(
        &mut fbb,
        &arrow_ipc::KeyValueArgs {
            key: Some(key),
            value: Some(value),
        },
    );
    let custom = fbb.create_vector(&[kv]);
    let mut builder = FooterBuilder::new(&mut fbb);
    builder.add_custom_metadata(custom);
    builder.add_version(MetadataVersion::V5);
    builder.add_schema(schema);
    builder.add_dictionaries(dictionaries);
    builder.add_recordBatches(record_batches);
    let root = builder.finish();
    fbb.finish(root, None);
    fbb.finished_data().to_vec()
}
