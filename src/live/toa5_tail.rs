//! `[source] type = "toa5_tail"` (docs/logger-files.md): follows a Campbell Scientific
//! TOA5 file as the logger (LoggerNet's data file output, a CRBasic `TableFile`) appends
//! to it, row by row, with the TOA5 reader of `inclino import` (`crate::toa5`, the same
//! column mapping). Only complete lines are read: a row the logger is still writing waits
//! for its line end. Rotation: when the file at `path` is replaced (LoggerNet renames the
//! old file to a `.backup` and starts a new one with a fresh header when the table
//! definitions change; a new file after the old one was moved away; the file overwritten
//! in place), the old file is read to its last complete line through the handle still open
//! on it, then the new file from its first data row. The per-channel `seq` runs on across
//! files and runs.
//!
//! A state file (`state`, written atomically after every published batch) holds the file's
//! identity (device and inode), the byte offset after the last row published, its line and
//! record number, and each channel's row count: a restarted run goes on after the last row
//! it published, also when the file was rotated while it was down (the old file is found
//! again in its folder by its inode).

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::os::unix::fs::{FileExt, MetadataExt};
use std::path::{Path, PathBuf};

use inclino_sdk::RawInput;
use serde::{Deserialize, Serialize};
use toml::Spanned;

use super::source::Source;
use crate::site::Site;
use crate::table::{TableError, listed, shown, split_fields};
use crate::toa5::{OURS, Toa5Reader};
use crate::toml_text::{key_at, line_of};

#[derive(Debug, thiserror::Error)]
pub enum TailError {
    #[error("site file {path}: line {line}: [source] {key}: {what}")]
    Config {
        path: PathBuf,
        line: usize,
        key: String,
        what: String,
    },
}

/// The `[source]` table of a TOA5 tail, as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Section {
    #[serde(rename = "type")]
    _kind: String,
    /// The TOA5 file the logger writes, relative to the site file.
    path: Spanned<PathBuf>,
    /// Where the position is kept between runs, relative to the site file.
    state: Spanned<PathBuf>,
    /// Our column names to the logger's field names (`a1 = "AccX"`).
    #[serde(default)]
    map: BTreeMap<String, Spanned<String>>,
    /// Without a mapped `channel` field: the channel of every row (default: the site's
    /// only channel).
    channel: Option<Spanned<u32>>,
    /// How often the file is looked at, ms.
    #[serde(default = "default_poll_ms")]
    poll_ms: Spanned<f64>,
}

fn default_poll_ms() -> Spanned<f64> {
    Spanned::new(0..0, 100.0)
}

#[derive(Deserialize)]
struct Whole {
    source: Section,
}

/// Where a run stopped: written after every published batch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct TailState {
    /// The file's path when it was written (it may have been renamed since).
    pub file: PathBuf,
    pub dev: u64,
    pub ino: u64,
    /// Bytes of the file consumed: the header and every row published.
    pub offset: u64,
    /// The line of the last line consumed (1-based).
    pub line: usize,
    /// The logger's record number of the last row published.
    pub last_record: Option<u64>,
    /// Rows published per channel (the next `seq` of each), all files together.
    pub rows: BTreeMap<u32, u64>,
    /// The last line consumed, without its line end: a file found by its inode must end
    /// there at `offset` (an inode is reused once a file is deleted).
    #[serde(default)]
    pub last_line: String,
}

/// The file being followed.
struct Followed {
    file: File,
    path: PathBuf,
    dev: u64,
    ino: u64,
    reader: Toa5Reader,
    offset: u64,
    line: usize,
    last_line: String,
}

/// The TOA5 tail source.
pub struct Toa5Tail {
    path: PathBuf,
    state_path: PathBuf,
    mapping: HashMap<String, String>,
    channel: u32,
    slots: HashMap<u32, u32>,
    poll_s: f64,
    current: Followed,
    last_record: Option<u64>,
    /// Rows handed out since the state was last written.
    unsaved: bool,
    published: u64,
    files: u64,
    resumed: String,
    left_partial: u64,
}

type ErrorAt<'a> = dyn Fn(usize, &str, String) -> TailError + 'a;

/// Opens the `[source] type = "toa5_tail"` of a site (its text is in `site.source_text`).
pub fn open(site: &Site) -> Result<Toa5Tail, TailError> {
    let text = site.source_text.as_deref().unwrap_or("");
    let error = |offset: usize, key: &str, what: String| TailError::Config {
        path: site.path.clone(),
        line: line_of(text, offset),
        key: key.to_string(),
        what,
    };
    let whole: Whole = toml::from_str(text).map_err(|e| {
        let offset = e.span().map_or(0, |s| s.start);
        let key = key_at(text, offset).unwrap_or_else(|| "[source]".into());
        error(offset, &key, crate::table::clipped(e.message().trim(), 300))
    })?;
    let s = whole.source;
    let base = site.path.parent().unwrap_or(Path::new("."));
    let path = base.join(s.path.get_ref());
    let state_path = base.join(s.state.get_ref());
    let poll_ms = *s.poll_ms.get_ref();
    if !(poll_ms.is_finite() && poll_ms > 0.0 && poll_ms <= 60_000.0) {
        return Err(error(
            s.poll_ms.span().start,
            "poll_ms",
            format!("{poll_ms} is not a number of milliseconds in (0, 60000]"),
        ));
    }
    let mapping = mapping_of(&s, &error)?;
    let ids: Vec<u32> = site.context.channels.iter().map(|c| c.id).collect();
    let channel = channel_of(&s, &ids, &mapping, &error)?;
    // The file must be there, readable and a TOA5 file with the mapped fields.
    let file = File::open(&path).map_err(|e| {
        error(
            s.path.span().start,
            "path",
            format!("cannot open {}: {e}", path.display()),
        )
    })?;
    let header = read_header(&file).map_err(|e| {
        error(
            s.path.span().start,
            "path",
            format!("cannot read {}: {e}", path.display()),
        )
    })?;
    let Some((header_len, header_lines, names)) = header else {
        return Err(error(
            s.path.span().start,
            "path",
            format!(
                "{} has no complete TOA5 header (four lines) yet",
                path.display()
            ),
        ));
    };
    check_mapping(&s.map, &names, &path, &error)?;
    let state_dir = state_path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    if !state_dir.is_dir() {
        return Err(error(
            s.state.span().start,
            "state",
            format!("the folder {} does not exist", state_dir.display()),
        ));
    }
    let saved = saved_state(&state_path, &s, &error)?;
    let slots = ids
        .iter()
        .enumerate()
        .map(|(slot, id)| (*id, slot as u32))
        .collect();
    let reader = reader_of(&path, &file, header_len, &mapping, channel)
        .map_err(|e| error(s.path.span().start, "path", e.to_string()))?;
    let meta = file.metadata().map_err(|e| {
        error(
            s.path.span().start,
            "path",
            format!("cannot read {}: {e}", path.display()),
        )
    })?;
    let fresh = Followed {
        dev: meta.dev(),
        ino: meta.ino(),
        file,
        path: path.clone(),
        reader,
        offset: header_len,
        line: header_lines,
        last_line: String::new(),
    };
    let mut tail = Toa5Tail {
        path,
        state_path,
        mapping,
        channel,
        slots,
        poll_s: poll_ms / 1000.0,
        current: fresh,
        last_record: None,
        unsaved: false,
        published: 0,
        files: 1,
        resumed: String::new(),
        left_partial: 0,
    };
    if let Some(state) = saved {
        tail.resume(state)
            .map_err(|e| error(s.state.span().start, "state", e))?;
    }
    Ok(tail)
}

/// `map`: our column names to the file's fields, each ours checked.
fn mapping_of(s: &Section, error: &ErrorAt<'_>) -> Result<HashMap<String, String>, TailError> {
    let mut mapping = HashMap::new();
    for (ours, theirs) in &s.map {
        if !OURS.contains(&ours.as_str()) {
            return Err(error(
                theirs.span().start,
                &format!("map.{ours}"),
                format!("`{ours}` is not one of our columns ({})", OURS.join(", ")),
            ));
        }
        mapping.insert(ours.clone(), theirs.get_ref().clone());
    }
    Ok(mapping)
}

/// The channel of the file's rows: `channel`, the site's only one, or (with a mapped
/// `channel` field) from the rows.
fn channel_of(
    s: &Section,
    ids: &[u32],
    mapping: &HashMap<String, String>,
    error: &ErrorAt<'_>,
) -> Result<u32, TailError> {
    Ok(match &s.channel {
        Some(c) => {
            if !ids.contains(c.get_ref()) {
                return Err(error(
                    c.span().start,
                    "channel",
                    format!(
                        "channel {} is not one of the site's channels ({})",
                        c.get_ref(),
                        listed(&ids.iter().map(|i| i.to_string()).collect::<Vec<_>>())
                    ),
                ));
            }
            *c.get_ref()
        }
        None if ids.len() == 1 || mapping.contains_key("channel") => ids[0],
        None => {
            return Err(error(
                0,
                "channel",
                format!(
                    "the site has {} channels: say which one the file's rows are (channel = ID), or map the file's channel field (map.channel = \"NAME\")",
                    ids.len()
                ),
            ));
        }
    })
}

/// The position a previous run saved, if there is one.
fn saved_state(
    state_path: &Path,
    s: &Section,
    error: &ErrorAt<'_>,
) -> Result<Option<TailState>, TailError> {
    Ok(match std::fs::read(state_path) {
        Ok(bytes) => Some(serde_json::from_slice::<TailState>(&bytes).map_err(|e| {
            error(
                s.state.span().start,
                "state",
                format!(
                    "{} is not a toa5_tail state file: {e} (remove it to start at the beginning of the file)",
                    state_path.display()
                ),
            )
        })?),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
        Err(e) => {
            return Err(error(
                s.state.span().start,
                "state",
                format!("cannot read {}: {e}", state_path.display()),
            ));
        }
    })
}

/// A mapped field the file does not have is an error naming its key.
fn check_mapping(
    map: &BTreeMap<String, Spanned<String>>,
    names: &[String],
    path: &Path,
    error: &ErrorAt<'_>,
) -> Result<(), TailError> {
    for (ours, theirs) in map {
        if !names.iter().any(|n| n == theirs.get_ref()) {
            return Err(error(
                theirs.span().start,
                &format!("map.{ours}"),
                format!(
                    "{} has no field `{}` (fields: {})",
                    path.display(),
                    shown(theirs.get_ref()),
                    listed(names)
                ),
            ));
        }
    }
    Ok(())
}

/// The header of a TOA5 file: its length in bytes, its lines, and the field names; `None`
/// while its four lines are not all complete.
fn read_header(file: &File) -> std::io::Result<Option<(u64, usize, Vec<String>)>> {
    let mut buf = vec![0u8; 64 * 1024];
    let mut n = 0;
    loop {
        let got = file.read_at(&mut buf[n..], n as u64)?;
        if got == 0 {
            break;
        }
        n += got;
        if n == buf.len() {
            break;
        }
    }
    let bytes = &buf[..n];
    let (mut pos, mut lines, mut header) = (0usize, 0usize, 0usize);
    let mut names = Vec::new();
    while header < 4 {
        let Some(end) = bytes[pos..].iter().position(|b| *b == b'\n') else {
            return Ok(None);
        };
        let text = String::from_utf8_lossy(&bytes[pos..pos + end]);
        let text = text.trim_end_matches('\r');
        pos += end + 1;
        lines += 1;
        if text.trim().is_empty() {
            continue;
        }
        header += 1;
        if header == 2 {
            split_fields(text, &mut names);
        }
    }
    Ok(Some((pos as u64, lines, names)))
}

/// A TOA5 reader on the first `header_len` bytes of `file` (its header).
fn reader_of(
    path: &Path,
    file: &File,
    header_len: u64,
    mapping: &HashMap<String, String>,
    channel: u32,
) -> Result<Toa5Reader, TableError> {
    let mut header = vec![0u8; header_len as usize];
    file.read_exact_at(&mut header, 0)
        .map_err(|source| TableError::Io {
            path: path.to_owned(),
            source,
        })?;
    Toa5Reader::from_reader(
        path,
        Box::new(std::io::Cursor::new(header)),
        mapping,
        channel,
    )
}

impl Toa5Tail {
    /// Goes on where a state file says the last run stopped.
    fn resume(&mut self, state: TailState) -> Result<(), String> {
        let rows: HashMap<u32, u64> = state.rows.iter().map(|(c, n)| (*c, *n)).collect();
        let here = (self.current.dev, self.current.ino) == (state.dev, state.ino);
        let found = if here {
            Some(self.path.clone())
        } else {
            find_inode(&self.path, state.dev, state.ino)
        }
        .filter(|p| ends_with(p, state.offset, &state.last_line));
        self.last_record = state.last_record;
        match found {
            Some(old) => {
                let file =
                    File::open(&old).map_err(|e| format!("cannot open {}: {e}", old.display()))?;
                let meta = file.metadata().map_err(|e| e.to_string())?;
                let header = read_header(&file).map_err(|e| e.to_string())?;
                let Some((header_len, _, _)) = header else {
                    return Err(format!(
                        "{} has lost its TOA5 header: remove the state file to start at the beginning of {}",
                        old.display(),
                        self.path.display()
                    ));
                };
                if meta.len() < state.offset || state.offset < header_len {
                    // Overwritten in place since: its rows are new ones.
                    self.resumed = format!(
                        "{} is shorter than the state's offset {}: overwritten, read from its first row",
                        old.display(),
                        state.offset
                    );
                    self.current.reader.set_rows(rows);
                    return Ok(());
                }
                let mut reader = reader_of(&old, &file, header_len, &self.mapping, self.channel)
                    .map_err(|e| e.to_string())?;
                reader.set_rows(rows);
                self.resumed = format!(
                    "resumed {} at byte {} (line {}, record {})",
                    old.display(),
                    state.offset,
                    state.line,
                    state.last_record.map_or("-".into(), |r| r.to_string())
                );
                self.current = Followed {
                    file,
                    path: old,
                    dev: state.dev,
                    ino: state.ino,
                    reader,
                    offset: state.offset,
                    line: state.line,
                    last_line: state.last_line.clone(),
                };
            }
            None => {
                self.resumed = format!(
                    "the state's file {} (inode {}) is gone: its rows after byte {} were not published; read {} from its first row",
                    state.file.display(),
                    state.ino,
                    state.offset,
                    self.path.display()
                );
                eprintln!("[inclino] toa5_tail: {}", self.resumed);
                self.current.reader.set_rows(rows);
            }
        }
        Ok(())
    }

    /// Reads the complete lines after the offset of the followed file.
    fn drain(&mut self, out: &mut Vec<RawInput>) -> Result<(), TableError> {
        let f = &mut self.current;
        let mut buf = vec![0u8; 256 * 1024];
        loop {
            let got = f
                .file
                .read_at(&mut buf, f.offset)
                .map_err(|source| TableError::Io {
                    path: f.path.clone(),
                    source,
                })?;
            if got == 0 {
                return Ok(());
            }
            let chunk = &buf[..got];
            let Some(last) = chunk.iter().rposition(|b| *b == b'\n') else {
                // A partial line (or one longer than the buffer, which no logger writes).
                return Ok(());
            };
            for raw in chunk[..last].split(|b| *b == b'\n') {
                f.line += 1;
                let text = String::from_utf8_lossy(raw);
                let text = text.trim_end_matches('\r');
                if !text.trim().is_empty() {
                    f.last_line = text.to_string();
                }
                if let Some(s) = f.reader.parse_line(text, f.line)? {
                    let slot = *self.slots.get(&s.channel).ok_or_else(|| TableError::Line {
                        path: f.path.clone(),
                        line: f.line,
                        message: format!("channel {} is not one of the site's channels", s.channel),
                    })?;
                    self.last_record = f.reader.record();
                    out.push(crate::convert::raw_input(&s, slot));
                }
            }
            f.offset += last as u64 + 1;
            if got < buf.len() {
                return Ok(());
            }
        }
    }

    /// Whether `path` now holds another file than the one followed (or the same one cut
    /// shorter); the new file once its header is complete.
    fn successor(&self) -> Result<Option<(File, u64, usize)>, TableError> {
        let Ok(meta) = std::fs::metadata(&self.path) else {
            // Moved away, the new one not there yet.
            return Ok(None);
        };
        let same = (meta.dev(), meta.ino()) == (self.current.dev, self.current.ino);
        if same && meta.len() >= self.current.offset {
            return Ok(None);
        }
        let Ok(file) = File::open(&self.path) else {
            return Ok(None);
        };
        let io = |source| TableError::Io {
            path: self.path.clone(),
            source,
        };
        match read_header(&file).map_err(io)? {
            Some((len, lines, _)) => Ok(Some((file, len, lines))),
            None => Ok(None),
        }
    }

    /// Writes the state file (atomically).
    fn save(&self) -> Result<(), TableError> {
        let f = &self.current;
        let state = TailState {
            file: f.path.clone(),
            dev: f.dev,
            ino: f.ino,
            offset: f.offset,
            line: f.line,
            last_record: self.last_record,
            rows: f.reader.rows().iter().map(|(c, n)| (*c, *n)).collect(),
            last_line: f.last_line.clone(),
        };
        let mut text = serde_json::to_string_pretty(&state).expect("a state serialises");
        text.push('\n');
        crate::atomic::write_atomic(&self.state_path, text.as_bytes()).map_err(|source| {
            TableError::Io {
                path: self.state_path.clone(),
                source,
            }
        })
    }
}

/// Whether the file at `path` has `last_line` (and its line end) just before `offset`.
fn ends_with(path: &Path, offset: u64, last_line: &str) -> bool {
    if last_line.is_empty() {
        return true;
    }
    let Ok(file) = File::open(path) else {
        return false;
    };
    let start = offset.saturating_sub(last_line.len() as u64 + 2);
    let mut buf = vec![0u8; (offset - start) as usize];
    if file.read_exact_at(&mut buf, start).is_err() {
        return false;
    }
    let Some(text) = buf.strip_suffix(b"\n") else {
        return false;
    };
    let text = text.strip_suffix(b"\r").unwrap_or(text);
    text.ends_with(last_line.as_bytes())
}

/// The file in `path`'s folder with this device and inode (the followed file renamed).
fn find_inode(path: &Path, dev: u64, ino: u64) -> Option<PathBuf> {
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::read_dir(dir).ok()?.find_map(|e| {
        let e = e.ok()?;
        let m = e.metadata().ok()?;
        ((m.dev(), m.ino()) == (dev, ino) && m.is_file()).then(|| e.path())
    })
}

impl Source for Toa5Tail {
    fn next_tick(&mut self, out: &mut Vec<RawInput>) -> Result<bool, TableError> {
        out.clear();
        self.drain(out)?;
        if let Some((file, len, lines)) = self.successor()? {
            // What the logger wrote to the old file before it let go of it.
            self.drain(out)?;
            let size = self.current.file.metadata().map_or(0, |m| m.len());
            self.left_partial += size.saturating_sub(self.current.offset);
            let meta = file.metadata().map_err(|source| TableError::Io {
                path: self.path.clone(),
                source,
            })?;
            let mut reader = reader_of(&self.path, &file, len, &self.mapping, self.channel)?;
            reader.set_rows(self.current.reader.rows().clone());
            self.current = Followed {
                file,
                path: self.path.clone(),
                dev: meta.dev(),
                ino: meta.ino(),
                reader,
                offset: len,
                line: lines,
                last_line: String::new(),
            };
            self.files += 1;
            self.unsaved = true;
            self.drain(out)?;
        }
        self.published += out.len() as u64;
        self.unsaved |= !out.is_empty();
        Ok(true)
    }

    fn pacing(&self) -> (f64, f64) {
        (self.poll_s, 1.0)
    }

    fn published(&mut self) -> Result<(), TableError> {
        if self.unsaved {
            self.save()?;
            self.unsaved = false;
        }
        Ok(())
    }

    fn report(&self) -> String {
        let mut s = format!(
            "  toa5_tail                  {} rows from {} file(s); now {} at byte {} (line {})\n",
            self.published,
            self.files,
            self.current.path.display(),
            self.current.offset,
            self.current.line
        );
        if !self.resumed.is_empty() {
            s.push_str(&format!("  toa5_tail                  {}\n", self.resumed));
        }
        if self.left_partial > 0 {
            s.push_str(&format!(
                "  toa5_tail                  {} byte(s) of an unfinished last line left in replaced files\n",
                self.left_partial
            ));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    const HEADER: &str = "\"TOA5\",\"S\",\"CR1000X\",\"1\",\"OS\",\"P\",\"1\",\"Incl\"\r\n\"TIMESTAMP\",\"RECORD\",\"AccX\",\"AccY\",\"AccZ\",\"PTemp\"\r\n\"TS\",\"RN\",\"V\",\"V\",\"V\",\"Deg C\"\r\n\"\",\"\",\"Smp\",\"Smp\",\"Smp\",\"Smp\"\r\n";

    fn row(k: u64, record: u64) -> String {
        format!("\"2026-12-13 00:00:{k:02}\",{record},{k}.0,0.0,1.0,14.5\r\n")
    }

    fn site(d: &Path) -> Site {
        let sensor =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("config/example/sensors/INC-0001.toml");
        let text = format!(
            "[site]\nname = \"t\"\nlatitude_deg = 48.46\nlongitude_deg = 35.04\nheight_m = 100.0\ndate = \"2026-12-13\"\n\n[[channels]]\nid = 3\nsensor = \"{}\"\n\n[source]\ntype = \"toa5_tail\"\npath = \"Incl.dat\"\nstate = \"tail.json\"\nmap = {{ a1 = \"AccX\", a2 = \"AccY\", a3 = \"AccZ\", temp_c = \"PTemp\" }}\n",
            sensor.display()
        );
        let p = d.join("site.toml");
        std::fs::write(&p, text).unwrap();
        Site::load(&p).unwrap()
    }

    fn append(path: &Path, text: &str) {
        let mut f = std::fs::OpenOptions::new()
            .append(true)
            .create(true)
            .open(path)
            .unwrap();
        f.write_all(text.as_bytes()).unwrap();
    }

    /// (seq, a1) of a tick's samples.
    fn tick(tail: &mut Toa5Tail) -> Vec<(u64, f64)> {
        let mut out = Vec::new();
        tail.next_tick(&mut out).unwrap();
        tail.published().unwrap();
        out.iter().map(|s| (s.seq, s.accel[0])).collect()
    }

    #[test]
    fn a_partial_line_waits_and_a_rotation_while_stopped_loses_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let site = site(d);
        let data = d.join("Incl.dat");
        append(&data, HEADER);
        append(&data, &(row(0, 0) + &row(1, 1) + &row(2, 2)));
        let partial = row(3, 3);
        append(&data, &partial[..10]);
        let mut tail = open(&site).unwrap();
        assert_eq!(tick(&mut tail), vec![(0, 0.0), (1, 1.0), (2, 2.0)]);
        assert_eq!(tick(&mut tail), vec![]);
        drop(tail);
        // While stopped: the row completed, one more, the file rotated, two in the new one.
        append(&data, &partial[10..]);
        append(&data, &row(4, 4));
        std::fs::rename(&data, d.join("Incl.dat.1.backup")).unwrap();
        append(&data, HEADER);
        append(&data, &(row(5, 0) + &row(6, 1)));
        let mut tail = open(&site).unwrap();
        assert!(tail.report().contains("resumed"), "{}", tail.report());
        assert_eq!(
            tick(&mut tail),
            vec![(3, 3.0), (4, 4.0), (5, 5.0), (6, 6.0)]
        );
        append(&data, &row(7, 2));
        assert_eq!(tick(&mut tail), vec![(7, 7.0)]);
        // A third run: the state points into the new file.
        drop(tail);
        let mut tail = open(&site).unwrap();
        assert_eq!(tick(&mut tail), vec![]);
        append(&data, &row(8, 3));
        assert_eq!(tick(&mut tail), vec![(8, 8.0)]);
        let state: TailState =
            serde_json::from_slice(&std::fs::read(d.join("tail.json")).unwrap()).unwrap();
        assert_eq!(state.last_record, Some(3));
        assert_eq!(state.rows[&3], 9);
        assert_eq!(state.offset, std::fs::metadata(&data).unwrap().len());
    }

    #[test]
    fn a_file_overwritten_in_place_is_read_from_its_first_row() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let site = site(d);
        let data = d.join("Incl.dat");
        append(&data, HEADER);
        append(&data, &(row(0, 0) + &row(1, 1)));
        let mut tail = open(&site).unwrap();
        assert_eq!(tick(&mut tail), vec![(0, 0.0), (1, 1.0)]);
        // LoggerNet's "overwrite existing file": same file, a fresh header, fewer bytes.
        std::fs::write(&data, HEADER.to_string() + &row(2, 0)).unwrap();
        assert_eq!(tick(&mut tail), vec![(2, 2.0)]);
        // The state file's old file gone: the new one from its first row.
        drop(tail);
        std::fs::remove_file(&data).unwrap();
        append(&data, HEADER);
        append(&data, &row(3, 0));
        let mut tail = open(&site).unwrap();
        assert!(tail.report().contains("is gone"), "{}", tail.report());
        assert_eq!(tick(&mut tail), vec![(3, 3.0)]);
    }
}
