//! Reads archive files message by message, as a stream, so that a truncated or damaged
//! file gives up every record batch before the damage and says where the damage is.
//!
//! An Arrow IPC file is the magic `ARROW1\0\0`, the stream (a schema message, then record
//! batch messages, each `0xFFFFFFFF`, a 4-byte metadata length, the flatbuffer metadata
//! and the body), an end-of-stream marker, the footer, its length and `ARROW1`. A file
//! still being written (`.partial`), or cut short, has no footer; the footer only indexes
//! the messages, so it is checked against them rather than trusted. Every length read
//! from the file is checked against what is left of the file before anything is
//! allocated: a damaged length is reported, never allocated.

use std::fs::File;
use std::io::{BufReader, ErrorKind, Read};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::{Array, Float64Array, RecordBatch, UInt32Array, UInt64Array};
use arrow_buffer::Buffer;
use arrow_ipc::reader::FileDecoder;
use arrow_ipc::{Block, MessageHeader, MetadataVersion};
use arrow_schema::{DataType, Schema};
use inclino_ipc::RawSample;

use super::{ArchiveError, F64_COLUMNS};

/// The first and last bytes of an Arrow IPC file.
pub(super) const MAGIC: &[u8; 6] = b"ARROW1";
/// The marker before every message's metadata length.
const CONTINUATION: [u8; 4] = [0xff; 4];
/// The largest message metadata taken (ours is under 1 kB; a length above this is damage).
const MAX_METADATA_BYTES: u64 = 16 << 20;
/// The largest footer taken.
const MAX_FOOTER_BYTES: u64 = 64 << 20;

/// Where a file stops being readable, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Damage {
    /// Byte offset in the file where the unreadable part starts.
    pub offset: u64,
    /// Record batches read before it (the damaged one, if any, has this index from 0).
    pub batches: usize,
    /// Samples in those batches.
    pub rows: u64,
    /// Bytes of the file from `offset` on.
    pub bytes_after: u64,
    /// The file ends early (cut short, or left by a recorder that stopped without closing
    /// it): what came before is sound. Otherwise the bytes at `offset` are malformed.
    pub truncated: bool,
    pub reason: String,
}

impl std::fmt::Display for Damage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} at byte {} (record batch {}): {}; the {} record batch(es) before it ({} samples) \
             are sound, the last {} bytes are not readable",
            if self.truncated {
                "ends early"
            } else {
                "damaged"
            },
            self.offset,
            self.batches,
            self.reason,
            self.batches,
            self.rows,
            self.bytes_after
        )
    }
}

/// How a read ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Ending {
    /// Still reading.
    Open,
    /// The end-of-stream marker and a footer that indexes exactly the batches read.
    Complete,
    Damaged(Damage),
}

/// The record batch messages read so far: `(offset, metadata length with its prefix, body
/// length)`, what a footer must list.
type Blocks = Vec<(u64, u64, u64)>;

/// Reads an archive file record batch by record batch.
pub struct ArchiveReader<R: Read = BufReader<File>> {
    path: PathBuf,
    input: R,
    /// The file's length in bytes.
    len: u64,
    /// Bytes consumed from the start.
    offset: u64,
    decoder: FileDecoder,
    schema: Arc<Schema>,
    columns: [usize; 14],
    blocks: Blocks,
    rows: u64,
    /// Each record batch's CRC-32, as read.
    crcs: Vec<u32>,
    /// The CRC-32s the footer lists (`None`: a file written before them).
    written_crcs: Option<Vec<u32>>,
    /// Where the schema message ends.
    after_schema: u64,
    ending: Ending,
}

/// A message's framing and metadata, read but not yet decoded.
struct Message {
    offset: u64,
    /// Prefix (8 bytes), metadata and body, as one buffer.
    bytes: Vec<u8>,
    meta_len: u64,
    body_len: u64,
}

/// What stopped a message from being read.
struct Bad {
    truncated: bool,
    reason: String,
}

fn bad(reason: String) -> Bad {
    Bad {
        truncated: false,
        reason,
    }
}

fn short(reason: String) -> Bad {
    Bad {
        truncated: true,
        reason,
    }
}

impl ArchiveReader {
    /// Opens a file and reads its schema. A file cut short before its first record batch
    /// is `ArchiveError::Damaged` with nothing recovered.
    pub fn open(path: &Path) -> Result<Self, ArchiveError> {
        let read_error = |source| ArchiveError::Read {
            path: path.to_owned(),
            source,
        };
        let file = File::open(path).map_err(read_error)?;
        let len = file.metadata().map_err(read_error)?.len();
        Self::from_reader(path, BufReader::new(file), len)
    }
}

impl<R: Read> ArchiveReader<R> {
    /// Reads an archive of `len` bytes from `input`; `path` names it in messages.
    pub fn from_reader(path: &Path, mut input: R, len: u64) -> Result<Self, ArchiveError> {
        let not_arrow = |reason: String| ArchiveError::NotArrow {
            path: path.to_owned(),
            reason,
        };
        let damaged = |offset: u64, b: Bad| ArchiveError::Damaged {
            path: path.to_owned(),
            damage: Damage {
                offset,
                batches: 0,
                rows: 0,
                bytes_after: len.saturating_sub(offset),
                truncated: b.truncated,
                reason: b.reason,
            },
        };
        let mut head = [0u8; 8];
        let got = read_up_to(&mut input, &mut head).map_err(|source| ArchiveError::Read {
            path: path.to_owned(),
            source,
        })?;
        let magic_ok = head[..got.min(6)] == MAGIC[..got.min(6)];
        if !magic_ok {
            return Err(not_arrow(format!(
                "it starts with {:?}, not `ARROW1`",
                String::from_utf8_lossy(&head[..got])
            )));
        }
        if got < 8 {
            return Err(damaged(
                0,
                short(format!(
                    "{got} bytes: the file ends before its 8-byte header"
                )),
            ));
        }
        let mut reader = ArchiveReader {
            path: path.to_owned(),
            input,
            len,
            offset: 8,
            decoder: FileDecoder::new(Arc::new(Schema::empty()), MetadataVersion::V5),
            schema: Arc::new(Schema::empty()),
            columns: [0; 14],
            blocks: Vec::new(),
            rows: 0,
            crcs: Vec::new(),
            written_crcs: None,
            after_schema: 8,
            ending: Ending::Open,
        };
        // The magic is padded with zeros to the writer's alignment (8 bytes for pyarrow,
        // 64 for arrow-rs); the schema message starts at the first 8 bytes that are not.
        let mut first = [0u8; 8];
        while first == [0u8; 8] {
            if reader.offset >= 256 {
                return Err(damaged(
                    8,
                    bad("no schema message in the first 256 bytes".into()),
                ));
            }
            let got =
                read_up_to(&mut reader.input, &mut first).map_err(|source| ArchiveError::Read {
                    path: path.to_owned(),
                    source,
                })?;
            reader.offset += got as u64;
            if got < 8 {
                return Err(damaged(
                    reader.offset,
                    short("the file ends before its schema message".into()),
                ));
            }
        }
        let schema_at = reader.offset - 8;
        let message = match reader.read_message(Some(first)) {
            Ok(Some(m)) => m,
            Ok(None) => {
                return Err(damaged(
                    schema_at,
                    bad("the stream ends before its schema message".into()),
                ));
            }
            Err(b) => return Err(damaged(schema_at, b)),
        };
        let meta = &message.bytes[8..8 + message.meta_len as usize];
        let parsed = arrow_ipc::root_as_message(meta).map_err(|e| {
            damaged(
                schema_at,
                bad(format!("the schema message is malformed: {}", one_line(e))),
            )
        })?;
        let version = parsed.version();
        let schema = parsed
            .header_as_schema()
            .ok_or_else(|| {
                damaged(
                    schema_at,
                    bad(format!(
                        "the first message is a {:?}, not the schema",
                        parsed.header_type()
                    )),
                )
            })
            .and_then(|s| {
                arrow_ipc::convert::try_fb_to_schema(s).map_err(|e| {
                    damaged(
                        schema_at,
                        bad(format!("the schema is malformed: {}", one_line(e))),
                    )
                })
            })?;
        if message.body_len != 0 {
            return Err(damaged(
                schema_at,
                bad("the schema message has a body".into()),
            ));
        }
        reader.after_schema = reader.offset;
        reader.columns = check_schema(path, &schema)?;
        reader.schema = Arc::new(schema);
        reader.decoder = FileDecoder::new(reader.schema.clone(), version);
        Ok(reader)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// How the read ended (`Ending::Open` until `next_batch` has returned `false` or an
    /// error).
    pub fn ending(&self) -> &Ending {
        &self.ending
    }

    /// Record batches and samples read so far.
    pub fn batches(&self) -> usize {
        self.blocks.len()
    }

    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Byte offset just after the last record batch read (where a sealed file's
    /// end-of-stream marker goes).
    pub(crate) fn end_of_batches(&self) -> u64 {
        self.blocks
            .last()
            .map_or(self.after_schema, |(o, m, b)| o + m + b)
    }

    /// The batches read, as footer blocks.
    pub(super) fn blocks(&self) -> &Blocks {
        &self.blocks
    }

    pub(super) fn schema(&self) -> &Arc<Schema> {
        &self.schema
    }

    fn read_exactly(&mut self, n: u64, what: &str, out: &mut Vec<u8>) -> Result<(), Bad> {
        let left = self.len.saturating_sub(self.offset);
        if n > left {
            return Err(short(format!(
                "{what} of {n} bytes, but the file has {left} bytes left"
            )));
        }
        let start = out.len();
        out.resize(start + n as usize, 0);
        self.input
            .read_exact(&mut out[start..])
            .map_err(|e| match e.kind() {
                ErrorKind::UnexpectedEof => short(format!("the file ends inside {what}")),
                _ => bad(format!("cannot read {what}: {}", one_line(e))),
            })?;
        self.offset += n;
        Ok(())
    }

    /// The next message's bytes, `None` at the end-of-stream marker; `first`: its first 8
    /// bytes when already read.
    fn read_message(&mut self, first: Option<[u8; 8]>) -> Result<Option<Message>, Bad> {
        let mut bytes = Vec::with_capacity(8);
        let offset = match first {
            Some(first) => {
                bytes.extend_from_slice(&first);
                self.offset - 8
            }
            None => {
                let offset = self.offset;
                let left = self.len.saturating_sub(offset);
                if left == 0 {
                    return Err(short(
                        "the file ends without an end-of-stream marker and footer (not closed)"
                            .into(),
                    ));
                }
                if left < 8 {
                    return Err(short("the file ends inside a message header".into()));
                }
                self.read_exactly(8, "a message header", &mut bytes)?;
                offset
            }
        };
        if bytes[..4] != CONTINUATION {
            return Err(bad(format!(
                "expected a message marker 0xFFFFFFFF, found {:02x?}",
                &bytes[..4]
            )));
        }
        let meta_len = i32::from_le_bytes([bytes[4], bytes[5], bytes[6], bytes[7]]);
        if meta_len == 0 {
            return Ok(None);
        }
        if meta_len < 0 || meta_len as u64 > MAX_METADATA_BYTES {
            return Err(bad(format!(
                "a message metadata length of {meta_len} bytes"
            )));
        }
        let meta_len = meta_len as u64;
        self.read_exactly(meta_len, "a message's metadata", &mut bytes)?;
        let body_len = {
            let message = arrow_ipc::root_as_message(&bytes[8..]).map_err(|e| {
                bad(format!(
                    "a message's metadata is malformed: {}",
                    one_line(e)
                ))
            })?;
            message.bodyLength()
        };
        if body_len < 0 {
            return Err(bad(format!("a message body length of {body_len} bytes")));
        }
        let body_len = body_len as u64;
        self.read_exactly(body_len, "a message's body", &mut bytes)?;
        Ok(Some(Message {
            offset,
            bytes,
            meta_len,
            body_len,
        }))
    }

    /// Marks the read damaged at `offset`, returning the error to give.
    fn damaged(&mut self, offset: u64, b: Bad) -> ArchiveError {
        let damage = Damage {
            offset,
            batches: self.blocks.len(),
            rows: self.rows,
            bytes_after: self.len.saturating_sub(offset),
            truncated: b.truncated,
            reason: b.reason,
        };
        self.ending = Ending::Damaged(damage.clone());
        ArchiveError::Damaged {
            path: self.path.clone(),
            damage,
        }
    }

    /// The next record batch as Arrow arrays, `None` at the end of a complete file. After
    /// damage it returns `ArchiveError::Damaged` (once; then `None`).
    pub(crate) fn next_record_batch(&mut self) -> Result<Option<RecordBatch>, ArchiveError> {
        if self.ending != Ending::Open {
            return Ok(None);
        }
        let offset = self.offset;
        let message = match self.read_message(None) {
            Ok(Some(m)) => m,
            Ok(None) => {
                return match self.read_footer() {
                    Ok(()) => {
                        self.ending = Ending::Complete;
                        self.check_crcs()?;
                        Ok(None)
                    }
                    Err(b) => Err(self.damaged(offset + 8, b)),
                };
            }
            Err(b) => return Err(self.damaged(offset, b)),
        };
        let block = (message.offset, 8 + message.meta_len, message.body_len);
        let decoded = self.decode(message);
        let batch = decoded.map_err(|b| self.damaged(offset, b))?;
        self.blocks.push(block);
        self.rows += batch.num_rows() as u64;
        self.crcs.push(super::crc::ColumnHashers::of(&batch));
        Ok(Some(batch))
    }

    /// Each record batch's CRC-32 as read (for the footer of a sealed file).
    pub(super) fn crcs(&self) -> &[u32] {
        &self.crcs
    }

    /// Whether the footer lists the batches' CRC-32s (files written before them do not).
    pub fn checked(&self) -> bool {
        self.written_crcs.is_some()
    }

    /// At the end of a complete file: each batch's CRC-32 against the footer's.
    fn check_crcs(&self) -> Result<(), ArchiveError> {
        let Some(written) = &self.written_crcs else {
            return Ok(());
        };
        for (batch, (found, expected)) in self.crcs.iter().zip(written).enumerate() {
            if found != expected {
                return Err(ArchiveError::Checksum {
                    path: self.path.clone(),
                    batch,
                    found: *found,
                    expected: *expected,
                });
            }
        }
        Ok(())
    }

    fn decode(&self, message: Message) -> Result<RecordBatch, Bad> {
        let header = arrow_ipc::root_as_message(&message.bytes[8..8 + message.meta_len as usize])
            .map_err(|e| bad(format!("malformed metadata: {}", one_line(e))))?
            .header_type();
        if header != MessageHeader::RecordBatch {
            return Err(bad(format!(
                "a {header:?} message where a record batch was expected"
            )));
        }
        let block = Block::new(
            message.offset as i64,
            (8 + message.meta_len) as i32,
            message.body_len as i64,
        );
        let buffer = Buffer::from_vec(message.bytes);
        let batch = self
            .decoder
            .read_record_batch(&block, &buffer)
            .map_err(|e| bad(format!("the record batch does not decode: {}", one_line(e))))?
            .ok_or_else(|| bad("an empty message where a record batch was expected".into()))?;
        for (k, name) in ["channel", "seq", "t_s", "flags"].iter().enumerate() {
            if batch.column(self.columns[k]).null_count() > 0 {
                return Err(bad(format!("column `{name}` has null values")));
            }
        }
        Ok(batch)
    }

    /// After the end-of-stream marker: the footer, its length and the magic, and a footer
    /// that lists exactly the batches read.
    fn read_footer(&mut self) -> Result<(), Bad> {
        let left = self.len.saturating_sub(self.offset);
        if left == 0 {
            return Err(short(
                "the file ends after the end-of-stream marker, without its footer".into(),
            ));
        }
        if left > MAX_FOOTER_BYTES {
            return Err(bad(format!(
                "{left} bytes after the end-of-stream marker, more than a footer"
            )));
        }
        let mut tail = Vec::new();
        self.read_exactly(left, "the footer", &mut tail)?;
        if tail.len() < 10 || &tail[tail.len() - 6..] != MAGIC {
            return Err(short(
                "the file ends inside its footer (no closing `ARROW1`)".into(),
            ));
        }
        let n = tail.len();
        let footer_len = i32::from_le_bytes([tail[n - 10], tail[n - 9], tail[n - 8], tail[n - 7]]);
        if footer_len < 0 || footer_len as usize != n - 10 {
            return Err(bad(format!(
                "a footer length of {footer_len} bytes where {} are",
                n - 10
            )));
        }
        let footer = arrow_ipc::root_as_footer(&tail[..n - 10])
            .map_err(|e| bad(format!("the footer is malformed: {}", one_line(e))))?;
        let listed: Vec<(u64, u64, u64)> = footer
            .recordBatches()
            .map(|b| {
                b.iter()
                    .map(|b| {
                        (
                            b.offset() as u64,
                            b.metaDataLength() as u64,
                            b.bodyLength() as u64,
                        )
                    })
                    .collect()
            })
            .unwrap_or_default();
        if listed != self.blocks {
            return Err(bad(format!(
                "the footer lists {} record batches that are not the {} in the file",
                listed.len(),
                self.blocks.len()
            )));
        }
        if footer.dictionaries().is_some_and(|d| !d.is_empty()) {
            return Err(bad("the footer lists dictionary batches".into()));
        }
        let crcs = footer.custom_metadata().and_then(|kv| {
            kv.iter()
                .find(|k| k.key() == Some(super::BATCH_CRC_KEY))
                .map(|k| k.value().unwrap_or_default().to_string())
        });
        if let Some(text) = crcs {
            let parsed: Result<Vec<u32>, _> = text
                .split(',')
                .filter(|s| !s.is_empty())
                .map(|s| u32::from_str_radix(s, 16))
                .collect();
            let parsed = parsed.map_err(|_| {
                bad(format!(
                    "the footer's `{}` is malformed",
                    super::BATCH_CRC_KEY
                ))
            })?;
            if parsed.len() != self.blocks.len() {
                return Err(bad(format!(
                    "the footer's `{}` has {} checks for {} record batches",
                    super::BATCH_CRC_KEY,
                    parsed.len(),
                    self.blocks.len()
                )));
            }
            self.written_crcs = Some(parsed);
        }
        Ok(())
    }

    /// Appends the next record batch's samples to `out`; `false` at the end.
    pub fn next_batch(&mut self, out: &mut Vec<RawSample>) -> Result<bool, ArchiveError> {
        let Some(batch) = self.next_record_batch()? else {
            return Ok(false);
        };
        append_samples(&batch, &self.columns, out);
        Ok(true)
    }

    /// Appends the samples of a record batch this reader gave to `out`.
    pub(crate) fn append_samples(&self, batch: &RecordBatch, out: &mut Vec<RawSample>) {
        append_samples(batch, &self.columns, out);
    }
}

/// An error of a library (a flatbuffer verifier's spans several lines) as one short line.
fn one_line(e: impl std::fmt::Display) -> String {
    let text = e.to_string();
    let first = text.lines().next().unwrap_or("").trim();
    match first.char_indices().nth(200) {
        Some((i, _)) => format!("{}...", &first[..i]),
        None => first.to_string(),
    }
}

/// `read` until `buf` is full or the input ends; how many bytes were read.
fn read_up_to(input: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match input.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

/// The index of every column by name, each of its type.
fn check_schema(path: &Path, schema: &Schema) -> Result<[usize; 14], ArchiveError> {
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
    Ok(columns)
}

/// The samples of a decoded batch (types checked against the schema when the file was
/// opened; a null reading, a foreign writer's way to say absent, is NaN as on the wire).
fn append_samples(batch: &RecordBatch, c: &[usize; 14], out: &mut Vec<RawSample>) {
    let u32s = |i: usize| batch.column(c[i]).as_any().downcast_ref::<UInt32Array>();
    let f64s = |i: usize| batch.column(c[i]).as_any().downcast_ref::<Float64Array>();
    let (Some(channel), Some(flags), Some(t_s)) = (u32s(0), u32s(3), f64s(2)) else {
        return;
    };
    let Some(seq) = batch.column(c[1]).as_any().downcast_ref::<UInt64Array>() else {
        return;
    };
    let values: Vec<&Float64Array> = (0..10).filter_map(|k| f64s(4 + k)).collect();
    if values.len() != 10 {
        return;
    }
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
}

/// What could be read of a file.
#[derive(Debug)]
pub struct Recovered {
    pub samples: Vec<RawSample>,
    /// `None` for a complete file.
    pub damage: Option<Damage>,
}

/// Every sample of a complete file; a damaged or unclosed file is an error.
pub fn read_all(path: &Path) -> Result<Vec<RawSample>, ArchiveError> {
    let mut reader = ArchiveReader::open(path)?;
    let mut out = Vec::new();
    while reader.next_batch(&mut out)? {}
    Ok(out)
}

/// Every sample up to the first damage, and the damage: for replaying what a truncated
/// file, or one left `.partial` by a recorder that was killed, still holds. A file that
/// is no archive at all (another format, other columns) is still an error.
pub fn read_recover(path: &Path) -> Result<Recovered, ArchiveError> {
    let mut reader = match ArchiveReader::open(path) {
        Ok(r) => r,
        Err(ArchiveError::Damaged { damage, .. }) => {
            return Ok(Recovered {
                samples: Vec::new(),
                damage: Some(damage),
            });
        }
        Err(e) => return Err(e),
    };
    let mut samples = Vec::new();
    loop {
        match reader.next_batch(&mut samples) {
            Ok(true) => {}
            Ok(false) => {
                return Ok(Recovered {
                    samples,
                    damage: None,
                });
            }
            Err(ArchiveError::Damaged { damage, .. }) => {
                return Ok(Recovered {
                    samples,
                    damage: Some(damage),
                });
            }
            Err(e) => return Err(e),
        }
    }
}
