//! A pipeline that stops (killed, crashed, upgraded) and starts again loses nothing and
//! repeats nothing a subscriber keeps:
//!
//! - the checkpoint (`run --checkpoint FILE`): the newest sample of each channel whose
//!   result was published, written atomically about every second and at exit, after the
//!   results it covers were published; so it never claims more than was published, and
//!   after a SIGKILL it is at most a second behind;
//! - the catch-up (`run --resume-from ARCHIVE`): the new pipeline subscribes live first,
//!   holds what arrives, and takes the recorder's archive (`inclino record`) from the
//!   checkpoint on, until the archive reaches the first sample it holds live; then the
//!   live ones, those the archive gave already dropped as repeats. The recorder writes a
//!   batch about every `--flush-s`, so the catch-up waits up to `--resume-wait-s` for it.
//!   Samples neither the archive nor the live stream has are a counted `gap`.
//! - the warm-up: the archive's `--warmup-s` before each channel's checkpoint go through
//!   the stages again, unpublished, so the stages' memory (spike medians, stuck runs, the
//!   tilt rate's window) is what it was; the results after the checkpoint are the ones an
//!   uninterrupted pipeline would have published.
//!
//! Results published again after a SIGKILL (up to a second's) are repeats a subscriber
//! drops by `pipeline::already_taken`, as `inclino subscribe` does.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use inclino_ipc::{BatchPublisher, BatchSubscriber, EventSample, OrientationSample, RawSample};

use super::{Positions, ResumeOptions, RunError, Worker};
use crate::archive::{ArchiveError, ArchiveReader};
use crate::pipeline::already_taken;

/// The first line of a checkpoint file.
const HEADER: &str =
    "# inclino checkpoint: per channel, the newest sample whose result was published";
const COLUMNS: &str = "channel,seq,t_s";
const LEARNED_COLUMNS: &str = "stage,type,channel,learned";

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("{path}: cannot read the checkpoint: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path} line {line}: {reason}")]
    Parse {
        path: PathBuf,
        line: usize,
        reason: String,
    },
    #[error("{path}: the checkpoint is of site `{found}`, not `{expected}`")]
    OtherSite {
        path: PathBuf,
        found: String,
        expected: String,
    },
    #[error("{path}: {reason}")]
    Unsafe { path: PathBuf, reason: String },
    #[error("{path}: cannot write the checkpoint: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// Per channel id, the newest sample published: (seq, t_s); and what stages learned.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Checkpoint {
    pub site: String,
    pub positions: Vec<(u32, u64, f64)>,
    pub learned: Vec<Learned>,
}

/// What stage `stage` (its index in the site's `[[stages]]`, of type `type_name`) learned
/// for `channel` (`Stage::learned`).
#[derive(Debug, Clone, PartialEq)]
pub struct Learned {
    pub stage: usize,
    pub type_name: String,
    pub channel: u32,
    pub text: String,
    /// Its line in the file (0 when not read from one).
    pub line: usize,
}

impl Checkpoint {
    /// The file's text: a header, the site, then `channel,seq,t_s` rows (times in the
    /// shortest form that reads back to the same number).
    pub fn to_text(&self) -> String {
        let mut out = format!("{HEADER}\n# site = {}\n{COLUMNS}\n", self.site);
        for (channel, seq, t_s) in &self.positions {
            let _ = writeln!(out, "{channel},{seq},{t_s:?}");
        }
        if !self.learned.is_empty() {
            let _ = writeln!(out, "{LEARNED_COLUMNS}");
            for l in &self.learned {
                let _ = writeln!(out, "{},{},{},{}", l.stage, l.type_name, l.channel, l.text);
            }
        }
        out
    }

    /// Writes the file atomically (a reader sees the old one or the new one, whole),
    /// owner-only: it decides what a restarted pipeline publishes.
    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        crate::atomic::write_atomic_private(path, self.to_text().as_bytes()).map_err(|source| {
            CheckpointError::Write {
                path: path.to_owned(),
                source,
            }
        })
    }

    /// Reads `path`; `None` when there is none yet (a first start). A checkpoint decides
    /// which results a restarted pipeline publishes (one claiming a channel's samples up
    /// to a far `seq` would hide them), so one that another user owns or could have
    /// written is refused, as ssh refuses such a key.
    pub fn load(path: &Path, site: &str) -> Result<Option<Checkpoint>, CheckpointError> {
        use std::os::unix::fs::PermissionsExt;
        if let Ok(meta) = std::fs::metadata(path) {
            let unsafe_file = |reason: String| CheckpointError::Unsafe {
                path: path.to_owned(),
                reason,
            };
            if let Some(owner) = inclino_ipc::access::foreign_owner(path) {
                return Err(unsafe_file(format!(
                    "the checkpoint belongs to user id {owner}, not to the user that runs the pipeline; refused"
                )));
            }
            let mode = meta.permissions().mode() & 0o777;
            if mode & 0o022 != 0 {
                return Err(unsafe_file(format!(
                    "the checkpoint is writable by others (mode {mode:03o}), so it cannot be trusted; check it and `chmod 600` it"
                )));
            }
        }
        let text = match std::fs::read_to_string(path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(source) => {
                return Err(CheckpointError::Read {
                    path: path.to_owned(),
                    source,
                });
            }
        };
        let checkpoint = Self::parse(path, &text)?;
        if checkpoint.site != site {
            return Err(CheckpointError::OtherSite {
                path: path.to_owned(),
                found: checkpoint.site,
                expected: site.to_string(),
            });
        }
        Ok(Some(checkpoint))
    }

    pub fn parse(path: &Path, text: &str) -> Result<Checkpoint, CheckpointError> {
        let bad = |line: usize, reason: String| CheckpointError::Parse {
            path: path.to_owned(),
            line,
            reason,
        };
        let mut site = None;
        let mut columns_seen = false;
        let mut learned_seen = false;
        let mut positions = Vec::new();
        let mut learned = Vec::new();
        for (i, raw) in text.lines().enumerate() {
            let line = i + 1;
            let row = raw.trim();
            if row.is_empty() {
                continue;
            }
            if let Some(comment) = row.strip_prefix('#') {
                if let Some(name) = comment.trim().strip_prefix("site = ") {
                    site = Some(name.trim().to_string());
                }
                continue;
            }
            if !columns_seen {
                if row != COLUMNS {
                    return Err(bad(line, format!("expected the header `{COLUMNS}`")));
                }
                columns_seen = true;
                continue;
            }
            if row == LEARNED_COLUMNS {
                learned_seen = true;
                continue;
            }
            if learned_seen {
                let cells: Vec<&str> = row.splitn(4, ',').collect();
                let [stage, type_name, channel, text] = cells[..] else {
                    return Err(bad(
                        line,
                        format!("{} cells; expected 4 ({LEARNED_COLUMNS})", cells.len()),
                    ));
                };
                let stage: usize = cell(path, line, "stage", stage, "a stage index")?;
                let channel: u32 = cell(path, line, "channel", channel, "a channel id")?;
                learned.push(Learned {
                    stage,
                    type_name: type_name.to_string(),
                    channel,
                    text: text.to_string(),
                    line,
                });
                continue;
            }
            let cells: Vec<&str> = row.split(',').collect();
            let [channel, seq, t_s] = cells[..] else {
                return Err(bad(
                    line,
                    format!("{} cells; expected 3 ({COLUMNS})", cells.len()),
                ));
            };
            let channel: u32 = cell(path, line, "channel", channel, "a channel id")?;
            let seq: u64 = cell(path, line, "seq", seq, "a sequence number")?;
            let t_s: f64 = t_s
                .parse()
                .ok()
                .filter(|t: &f64| t.is_finite())
                .ok_or_else(|| bad(line, format!("t_s `{t_s}` is not a finite time")))?;
            if positions.iter().any(|(c, _, _)| *c == channel) {
                return Err(bad(line, format!("channel {channel} is given twice")));
            }
            positions.push((channel, seq, t_s));
        }
        if !columns_seen {
            return Err(bad(
                text.lines().count(),
                format!("no `{COLUMNS}` header: not an inclino checkpoint"),
            ));
        }
        let site = site.ok_or_else(|| bad(1, "no `# site = NAME` line".into()))?;
        Ok(Checkpoint {
            site,
            positions,
            learned,
        })
    }
}

/// A number in a checkpoint's cell, or an error naming the line, the column and what the
/// text is not.
fn cell<T: std::str::FromStr>(
    path: &Path,
    line: usize,
    column: &str,
    text: &str,
    what: &str,
) -> Result<T, CheckpointError> {
    text.parse().map_err(|_| CheckpointError::Parse {
        path: path.to_owned(),
        line,
        reason: format!("{column} `{text}` is not {what}"),
    })
}

/// The archive's files in order: (index, first t_s, path).
fn archive_files(dir: &Path) -> Result<Vec<(u64, f64, PathBuf)>, ArchiveError> {
    let files = crate::archive::list_files(dir).map_err(|e| ArchiveError::Dir {
        dir: dir.to_owned(),
        reason: format!("cannot list: {e}"),
    })?;
    Ok(files
        .into_iter()
        .map(|(name, path)| (name.index, name.first_t_s, path))
        .collect())
}

/// Reads an archive folder forward from a time, again and again as the recorder adds to
/// it, giving each batch once.
pub struct ArchiveCursor {
    dir: PathBuf,
    /// The file being read (its index) and the record batches of it already given.
    file: Option<u64>,
    batches_done: usize,
    from_t_s: f64,
    /// Damage met (a file's readable part was given): said once per file.
    pub damaged: Vec<String>,
}

impl ArchiveCursor {
    /// Starts at the file holding `from_t_s` (the newest starting at or before it).
    pub fn new(dir: &Path, from_t_s: f64) -> Self {
        Self {
            dir: dir.to_owned(),
            file: None,
            batches_done: 0,
            from_t_s,
            damaged: Vec::new(),
        }
    }

    /// Gives `take` every batch written since the last call; the samples given, in all.
    pub fn read_new(
        &mut self,
        mut take: impl FnMut(&[RawSample]) -> Result<(), RunError>,
    ) -> Result<u64, RunError> {
        let files = archive_files(&self.dir)?;
        let start = match self.file {
            Some(index) => files.iter().position(|f| f.0 >= index),
            // The newest file starting at or before the time (its first row's time;
            // rows are in arrival order, close to time order).
            None => Some(
                files
                    .iter()
                    .rposition(|f| f.1 <= self.from_t_s)
                    .unwrap_or(0),
            ),
        };
        let Some(start) = start else {
            return Ok(0);
        };
        let mut given = 0;
        let mut batch = Vec::with_capacity(4096);
        for (index, _, path) in &files[start..] {
            if self.file != Some(*index) {
                self.file = Some(*index);
                self.batches_done = 0;
            }
            let mut reader = match ArchiveReader::open(path) {
                Ok(r) => r,
                // A file just created, its schema not yet written: nothing in it yet.
                Err(ArchiveError::Damaged { .. }) => break,
                // Renamed (closed) between the listing and now: read it next time.
                Err(ArchiveError::Read { source, .. })
                    if source.kind() == std::io::ErrorKind::NotFound =>
                {
                    break;
                }
                Err(e) => return Err(e.into()),
            };
            let mut k = 0;
            loop {
                // Batches given before are read again (the file has no index while it is
                // written) but not turned into samples.
                let record_batch = match reader.next_record_batch() {
                    Ok(Some(b)) => b,
                    Ok(None) => break,
                    // A `.partial` ends where the recorder is writing: the rest next time.
                    // A closed file damaged in the middle: its sound part is given.
                    Err(ArchiveError::Damaged { damage, .. }) => {
                        if !path.to_string_lossy().ends_with(".partial") {
                            let said = format!("{}: {damage}", path.display());
                            if !self.damaged.contains(&said) {
                                self.damaged.push(said);
                            }
                        }
                        break;
                    }
                    Err(e) => return Err(e.into()),
                };
                if k >= self.batches_done {
                    batch.clear();
                    reader.append_samples(&record_batch, &mut batch);
                    take(&batch)?;
                    given += batch.len() as u64;
                    self.batches_done = k + 1;
                }
                k += 1;
            }
        }
        Ok(given)
    }
}

/// What stages learned, by (stage index, slot): (stage type, text, its line in the file).
type LearnedBySlot = BTreeMap<(usize, u32), (String, String, usize)>;

/// What the pipeline's workers share of the checkpoint: what it gave on start (the
/// marks, what stages learned) and what the next one will keep.
pub(super) struct Progress {
    /// The checkpoint's positions by slot; `None` without one (a first start).
    pub marks: Option<Positions>,
    learned: Mutex<LearnedBySlot>,
    /// Each slot's newest published position.
    positions: Mutex<Positions>,
}

impl Progress {
    /// No checkpoint.
    pub fn none(slots: usize) -> Self {
        Self {
            marks: None,
            learned: Mutex::new(BTreeMap::new()),
            positions: Mutex::new(vec![None; slots]),
        }
    }

    /// The checkpoint at `path` for the site's channels `ids` (the channels it has that
    /// the site no longer has are left out, said once).
    pub fn load(path: &Path, site: &str, ids: &[u32], quiet: bool) -> Result<Self, RunError> {
        let Some(checkpoint) = Checkpoint::load(path, site)? else {
            if !quiet {
                eprintln!(
                    "[inclino] no checkpoint at {} yet: starting from the live stream",
                    path.display()
                );
            }
            return Ok(Self::none(ids.len()));
        };
        let slot_of = |channel: u32| ids.iter().position(|id| *id == channel);
        let mut marks = vec![None; ids.len()];
        let mut unknown = 0;
        for (channel, seq, t_s) in checkpoint.positions {
            match slot_of(channel) {
                Some(slot) => marks[slot] = Some((seq, t_s)),
                None => unknown += 1,
            }
        }
        let mut learned = BTreeMap::new();
        for l in checkpoint.learned {
            match slot_of(l.channel) {
                Some(slot) => {
                    learned.insert((l.stage, slot as u32), (l.type_name, l.text, l.line));
                }
                None => unknown += 1,
            }
        }
        if unknown > 0 && !quiet {
            eprintln!(
                "[inclino] {}: {unknown} row(s) of channels the site no longer has are left out",
                path.display()
            );
        }
        Ok(Self {
            positions: Mutex::new(marks.clone()),
            marks: Some(marks),
            learned: Mutex::new(learned),
        })
    }

    /// Gives the worker's stages back what they learned before (its channels').
    pub(crate) fn restore_learned(
        &self,
        worker: &mut Worker,
        path: &Path,
        quiet: bool,
    ) -> Result<(), RunError> {
        let learned = self.learned.lock().unwrap_or_else(|e| e.into_inner());
        let mut other_stage = BTreeSet::new();
        for ((stage, slot), (type_name, text, line)) in learned.iter() {
            if !worker.partition.takes(*slot) {
                continue;
            }
            match worker.pipeline.restore(*stage, type_name, *slot, text) {
                Ok(true) => {}
                Ok(false) => {
                    other_stage.insert((*stage, type_name.clone()));
                }
                Err(reason) => {
                    return Err(CheckpointError::Parse {
                        path: path.to_owned(),
                        line: *line,
                        reason: format!("stage {stage} `{type_name}`: {reason}"),
                    }
                    .into());
                }
            }
        }
        if worker.partition.index == 0 && !quiet {
            for (stage, type_name) in other_stage {
                eprintln!(
                    "[inclino] {}: stage {stage} is `{type_name}` there, not in this site: what it learned is not restored (the site's stage {stage} learns afresh)",
                    path.display()
                );
            }
        }
        Ok(())
    }

    /// Notes the worker's positions (every result before them published) and what its
    /// stages learned.
    pub fn note(&self, worker: &Worker) {
        {
            let mut positions = self.positions.lock().unwrap_or_else(|e| e.into_inner());
            for (slot, p) in positions.iter_mut().enumerate() {
                if worker.partition.takes(slot as u32)
                    && let Some(now) = worker.intake.position(slot)
                {
                    *p = Some(now);
                }
            }
        }
        let now = worker.pipeline.learned();
        let mut learned = self.learned.lock().unwrap_or_else(|e| e.into_inner());
        for (stage, type_name, slot, text) in now {
            if worker.partition.takes(slot) {
                learned.insert((stage, slot), (type_name.to_string(), text, 0));
            }
        }
    }

    /// Writes the checkpoint: what was noted.
    pub fn save(&self, path: &Path, site: &str, ids: &[u32]) -> Result<(), CheckpointError> {
        let positions = self
            .positions
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone();
        let learned = self
            .learned
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .iter()
            .filter_map(|((stage, slot), (type_name, text, _))| {
                Some(Learned {
                    stage: *stage,
                    type_name: type_name.clone(),
                    channel: *ids.get(*slot as usize)?,
                    text: text.clone(),
                    line: 0,
                })
            })
            .collect();
        Checkpoint {
            site: site.to_string(),
            positions: ids
                .iter()
                .zip(positions)
                .filter_map(|(id, p)| p.map(|(seq, t_s)| (*id, seq, t_s)))
                .collect(),
            learned,
        }
        .save(path)
    }
}

/// Live samples held at most while catching up (about 100 MB). Beyond, they are let go:
/// the recorder archives them too, so the catch-up reads them from the archive instead.
const HOLD_SAMPLES: usize = 1 << 20;

/// Marks older than the newest by more than this are a dead channel's (or one whose clock
/// is off): the catch-up does not read the archive from them, s.
const STALE_MARK_S: f64 = 60.0;

/// How often the catch-up looks at the archive again while waiting for the recorder.
const POLL: Duration = Duration::from_millis(100);

/// What a worker's catch-up did.
#[derive(Debug, Clone, Default)]
pub(crate) struct CatchUp {
    /// Channels whose first live sample the archive did not reach within the wait (what is
    /// between is a counted gap).
    pub not_reached: usize,
    /// Files whose damage ended what could be read of them.
    pub damaged: Vec<String>,
    pub seconds: f64,
}

/// The channels whose first live sample held is neither taken from the archive yet nor at
/// or before their checkpoint.
fn not_reached(worker: &Worker, first_live: &Positions) -> usize {
    let reached = |slot: usize, first: (u64, f64)| {
        let mark = worker.marks.as_ref().and_then(|m| m[slot]);
        let position = worker.intake.position(slot);
        position.is_some_and(|p| already_taken(p, first.0, first.1))
            || mark.is_some_and(|m| already_taken(m, first.0, first.1))
    };
    first_live
        .iter()
        .enumerate()
        .filter(|(slot, f)| f.is_some_and(|f| !reached(*slot, f)))
        .count()
}

/// Brings a worker from its checkpoint to the live stream (the module documentation says
/// how): archived samples after the marks (and the warm-up before them), then the live
/// samples held meanwhile.
pub(super) fn catch_up(
    worker: &mut Worker,
    raw_in: &mut BatchSubscriber<RawSample>,
    out: &mut BatchPublisher<OrientationSample>,
    events: &mut BatchPublisher<EventSample>,
    archive: &Path,
    o: &ResumeOptions,
    stop: &AtomicBool,
) -> Result<CatchUp, RunError> {
    let started = Instant::now();
    let slots = worker.marks.as_ref().map_or(0, |m| m.len());
    let mark_times = || worker.marks.iter().flatten().flatten().map(|m| m.1);
    let oldest = mark_times().fold(f64::INFINITY, f64::min);
    let newest = mark_times().fold(f64::NEG_INFINITY, f64::max);
    // A channel dead for a week has a week-old mark: the archive is not read from there.
    // Its samples after the mark, if any came, are in the part read (they came while no
    // pipeline ran); a channel whose clock is off by more than the lookback shows what
    // the part read does not hold as a counted gap.
    let from_t_s = oldest.max(newest - STALE_MARK_S) - o.warmup_s;
    let mut cursor = ArchiveCursor::new(archive, from_t_s);
    let mut held: Vec<RawSample> = Vec::new();
    // Per slot, its first live sample held: the archive has to reach it.
    let mut first_live: Positions = vec![None; slots];
    let mut dry_since: Option<Instant> = None;
    let mut failed = None;
    let hold = |raw_in: &mut BatchSubscriber<RawSample>,
                held: &mut Vec<RawSample>,
                first_live: &mut Positions,
                worker: &Worker|
     -> Result<(), RunError> {
        raw_in.receive_all(|_, samples| {
            if held.len() + samples.len() > HOLD_SAMPLES {
                held.clear();
                first_live.iter_mut().for_each(|f| *f = None);
            }
            for s in samples {
                if let Some(slot) = worker.slots.get(s.channel)
                    && worker.partition.takes(slot)
                {
                    first_live[slot as usize].get_or_insert((s.seq, s.t_s));
                }
            }
            held.extend_from_slice(samples);
        })?;
        Ok(())
    };
    loop {
        let given = cursor.read_new(|samples| {
            for s in samples {
                worker.take_archived(s, o.warmup_s);
                if worker.full() {
                    worker.flush(out, events)?;
                }
            }
            worker.flush(out, events)?;
            // The live stream keeps coming: held, so its publisher never waits on us.
            if let Err(e) = hold(raw_in, &mut held, &mut first_live, worker) {
                failed = Some(e);
            }
            Ok(())
        })?;
        if let Some(e) = failed.take() {
            return Err(e);
        }
        hold(raw_in, &mut held, &mut first_live, worker)?;
        let missing = not_reached(worker, &first_live);
        if given > 0 {
            dry_since = None;
            continue;
        }
        let dry = dry_since.get_or_insert_with(Instant::now);
        let waited = dry.elapsed().as_secs_f64() >= o.wait_s;
        if missing == 0 || waited || stop.load(Ordering::SeqCst) {
            break;
        }
        std::thread::sleep(POLL);
        hold(raw_in, &mut held, &mut first_live, worker)?;
    }
    let not_reached = not_reached(worker, &first_live);
    for s in &held {
        worker.take(s);
        if worker.full() {
            worker.flush(out, events)?;
        }
    }
    worker.flush(out, events)?;
    // Channels neither the archive nor the live stream brought: from their marks on.
    if let Some(marks) = worker.marks.take() {
        for (slot, mark) in marks.iter().enumerate() {
            if let Some((seq, t_s)) = mark
                && worker.intake.position(slot).is_none_or(|p| p.1 < *t_s)
            {
                worker.intake.resume_at(slot, *seq, *t_s);
            }
        }
    }
    Ok(CatchUp {
        not_reached,
        damaged: std::mem::take(&mut cursor.damaged),
        seconds: started.elapsed().as_secs_f64(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checkpoint_round_trips_exactly() {
        let c = Checkpoint {
            site: "unit-1".into(),
            positions: vec![
                (1, 0, 1.0e9 + 0.1),
                (7, u64::MAX - 1, -3.25),
                (4_000_000_000, 12, 1_765_000_000.123_456_7),
            ],
            learned: vec![Learned {
                stage: 5,
                type_name: "anomaly".into(),
                channel: 7,
                text: "50123.25 1.1573 2.5, with a comma".into(),
                line: 8,
            }],
        };
        let back = Checkpoint::parse(Path::new("c"), &c.to_text()).unwrap();
        assert_eq!(back, c);
        for ((_, _, a), (_, _, b)) in back.positions.iter().zip(&c.positions) {
            assert_eq!(a.to_bits(), b.to_bits());
        }
    }

    #[test]
    fn bad_checkpoints_name_the_line() {
        let p = Path::new("ck");
        let head = format!("{HEADER}\n# site = s\n{COLUMNS}\n");
        let cases = [
            (format!("{head}1,2\n"), "ck line 4: 2 cells"),
            (format!("{head}x,2,3.0\n"), "ck line 4: channel `x`"),
            (format!("{head}1,-2,3.0\n"), "ck line 4: seq `-2`"),
            (format!("{head}1,2,NaN\n"), "ck line 4: t_s `NaN`"),
            (
                format!("{head}1,2,3\n1,3,4\n"),
                "ck line 5: channel 1 is given twice",
            ),
            (
                "# site = s\nchan,seq\n".to_string(),
                "ck line 2: expected the header",
            ),
            (String::new(), "not an inclino checkpoint"),
            (
                format!("{COLUMNS}\n1,2,3\n"),
                "ck line 1: no `# site = NAME`",
            ),
            (
                format!("{head}1,2,3\n{LEARNED_COLUMNS}\n5,anomaly\n"),
                "ck line 6: 2 cells; expected 4",
            ),
            (
                format!("{head}{LEARNED_COLUMNS}\nfive,anomaly,1,2 3\n"),
                "ck line 5: stage `five`",
            ),
        ];
        for (text, wanted) in cases {
            let e = Checkpoint::parse(p, &text).unwrap_err().to_string();
            assert!(e.contains(wanted), "{e:?} should contain {wanted:?}");
        }
    }

    #[test]
    fn a_checkpoint_of_another_site_is_refused_and_none_is_a_first_start() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("ck");
        assert_eq!(Checkpoint::load(&path, "a").unwrap(), None);
        let c = Checkpoint {
            site: "a".into(),
            positions: vec![(1, 5, 2.0)],
            learned: Vec::new(),
        };
        c.save(&path).unwrap();
        assert_eq!(Checkpoint::load(&path, "a").unwrap(), Some(c));
        let e = Checkpoint::load(&path, "b").unwrap_err().to_string();
        assert!(e.contains("of site `a`, not `b`"), "{e}");
    }
}
