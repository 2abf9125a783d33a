//! `inclino reprocess`: a raw archive through the site's pipeline at full speed into a
//! results archive (docs/results-archive.md). The samples are taken as a live pipeline
//! of one worker takes them from the raw service (the same intake, stages and batches),
//! so the results equal, bit for bit, those the live pipeline published for the same
//! samples; the difference is that nothing waits for shared memory or subscribers.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use inclino_ipc::RawSample;
use inclino_sdk::{Batch, ChannelShare, InputColumns};

use inclino::archive::FileName;
use inclino::convert;
use inclino::pipeline::BATCH_SAMPLES;
use inclino::pipeline::{Admission, Intake, Pipeline};
use inclino::registry::Registry;
use inclino::results_archive::ResultsArchiveWriter;
use inclino::site::Site;

#[derive(Debug, Clone)]
pub struct ReprocessOptions {
    pub config: PathBuf,
    pub archive: PathBuf,
    pub output: PathBuf,
    /// Samples at or after this time (Unix seconds).
    pub from_s: Option<f64>,
    /// Samples before this time.
    pub to_s: Option<f64>,
    pub rotate_mb: f64,
    pub quiet: bool,
    /// From each time on, another site file (a sensor's new calibration): (time, file).
    pub site_from: Vec<(f64, PathBuf)>,
}

/// Why a reprocessing stopped.
#[derive(Debug, thiserror::Error)]
pub enum ReprocessError {
    /// An option out of range (`--from`, `--to`, `--rotate-mb`).
    #[error("{0}")]
    Usage(String),
    #[error(transparent)]
    Site(#[from] inclino::site::SiteError),
    #[error("site file {path}: {source}")]
    Stages {
        path: PathBuf,
        source: inclino::registry::StageBuildError,
    },
    #[error(transparent)]
    Stage(#[from] inclino_sdk::StageError),
    #[error("{dir}: cannot list: {source}")]
    Listing {
        dir: PathBuf,
        source: std::io::Error,
    },
    #[error("{dir}: no raw archive files (raw-*.arrow)")]
    NoRawFiles { dir: PathBuf },
    #[error(transparent)]
    Raw(#[from] inclino::archive::ArchiveError),
    #[error(transparent)]
    Results(#[from] inclino::results_archive::ResultsArchiveError),
}

/// `T=SITE.toml` of `--site-from`.
pub fn parse_site_from(text: &str) -> Result<(f64, PathBuf), String> {
    let (t, path) = text
        .split_once('=')
        .ok_or_else(|| format!("--site-from `{text}`: give TIME=SITE.toml"))?;
    Ok((parse_time(t)?, PathBuf::from(path)))
}

/// The pipeline of one site file, with its intake and channel slots.
struct Stages {
    pipeline: Pipeline,
    intake: Intake,
    slot_of: std::collections::HashMap<u32, u32>,
}

fn stages(site: &Site, registry: &Registry) -> Result<Stages, ReprocessError> {
    // As the live pipeline: any triad may come.
    let inputs = InputColumns {
        magnetometer: true,
        gyro: true,
        temperature: true,
    };
    let pipeline =
        Pipeline::build_for_share(site, inputs, ChannelShare { index: 0, of: 1 }, registry)
            .map_err(|source| ReprocessError::Stages {
                path: site.path.clone(),
                source,
            })?;
    Ok(Stages {
        pipeline,
        intake: Intake::new(&site.context, site.gap_factor, inputs),
        slot_of: site
            .context
            .channels
            .iter()
            .enumerate()
            .map(|(s, c)| (c.id, s as u32))
            .collect(),
    })
}

/// A time option: Unix seconds, or a UTC date `YYYY-MM-DD` with an optional
/// `THH:MM[:SS]` (and an optional `Z`).
pub fn parse_time(text: &str) -> Result<f64, String> {
    if let Ok(t) = text.parse::<f64>()
        && t.is_finite()
    {
        return Ok(t);
    }
    let bad = || format!("`{text}`: give Unix seconds or a UTC date YYYY-MM-DD[THH:MM[:SS]]");
    let t = text.trim_end_matches('Z');
    let (date, clock) = t.split_once(['T', ' ']).unwrap_or((t, "00:00:00"));
    let d: Vec<&str> = date.split('-').collect();
    let c: Vec<&str> = clock.split(':').collect();
    if d.len() != 3 || !(2..=3).contains(&c.len()) {
        return Err(bad());
    }
    let y: i64 = d[0].parse().map_err(|_| bad())?;
    let m: u32 = d[1].parse().map_err(|_| bad())?;
    let day: u32 = d[2].parse().map_err(|_| bad())?;
    let hh: u32 = c[0].parse().map_err(|_| bad())?;
    let mm: u32 = c[1].parse().map_err(|_| bad())?;
    let ss: f64 = c.get(2).map_or(Ok(0.0), |s| s.parse()).map_err(|_| bad())?;
    if !(1..=12).contains(&m)
        || !(1..=31).contains(&day)
        || hh > 23
        || mm > 59
        || !(0.0..61.0).contains(&ss)
    {
        return Err(bad());
    }
    let days = inclino::results_archive::days_from_civil(y, m, day);
    Ok(days as f64 * 86_400.0 + f64::from(hh * 3600 + mm * 60) + ss)
}

/// The raw archive's complete files, in index order (their order), with what their names
/// say; `.partial` files are said and left out (a recorder writes them, or seals them
/// when it next starts).
pub fn raw_files(dir: &Path) -> Result<Vec<(FileName, PathBuf)>, ReprocessError> {
    // A folder that is not there is a mistake here (a recorder's reader may wait for it).
    if let Err(source) = std::fs::read_dir(dir) {
        return Err(ReprocessError::Listing {
            dir: dir.to_owned(),
            source,
        });
    }
    let mut files =
        inclino::archive::list_files(dir).map_err(|source| ReprocessError::Listing {
            dir: dir.to_owned(),
            source,
        })?;
    files.retain(|(name, path)| {
        if name.partial {
            eprintln!(
                "inclino reprocess: warning: {} is not closed (a recorder writes it, or stopped without closing it): left out",
                path.display()
            );
        }
        !name.partial
    });
    if files.is_empty() {
        return Err(ReprocessError::NoRawFiles {
            dir: dir.to_owned(),
        });
    }
    Ok(files)
}

pub fn reprocess(o: &ReprocessOptions) -> Result<String, ReprocessError> {
    let site = Site::load(&o.config)?;
    for w in site.warnings(&Registry::builtin().declarations()) {
        eprintln!("inclino: warning: {w}");
    }
    if let (Some(a), Some(b)) = (o.from_s, o.to_s)
        && a >= b
    {
        return Err(ReprocessError::Usage(format!(
            "--from {a} is not before --to {b}"
        )));
    }
    let rotation =
        crate::commands::record::rotation(o.rotate_mb, None).map_err(ReprocessError::Usage)?;
    let files = raw_files(&o.archive)?;
    let registry = Registry::builtin();
    let current = stages(&site, &registry)?;
    // Later site files, loaded (and checked) before anything is read.
    let mut switches: Vec<(f64, Site)> = Vec::new();
    for (t, path) in &o.site_from {
        let s = Site::load(path)?;
        stages(&s, &registry)?;
        switches.push((*t, s));
    }
    // Latest first: the next one is popped off the end.
    switches.sort_by(|a, b| b.0.total_cmp(&a.0));
    let archive = ResultsArchiveWriter::create(&o.output, rotation.max_bytes)?;
    for said in archive.recovered() {
        eprintln!("inclino reprocess: {said}");
    }
    let mut run = Run {
        o,
        registry,
        current,
        switches,
        archive,
        batch: Batch::with_capacity(BATCH_SAMPLES),
        since_flush: 0,
        counts: Counts::default(),
        progress: Progress::new(&files, o.quiet),
    };
    for (k, (name, f)) in files.iter().enumerate() {
        run.file(k, name, f)?;
    }
    run.progress.end();
    let counts = run.counts;
    let (summary, error) = run.archive.finish();
    if let Some(e) = error {
        return Err(e.into());
    }
    let s = run.progress.started.elapsed().as_secs_f64();
    let Counts {
        samples,
        taken,
        duplicates,
        unknown,
        outside,
    } = counts;
    let mut text = format!(
        "reprocessed {samples} samples from {} file(s) in {s:.2} s ({:.0} samples/s): {} results and {} events into {} file(s) in {}; duplicates dropped {duplicates}, unknown channel {unknown}, outside --from/--to {outside}\n",
        files.len(),
        samples as f64 / s.max(1e-9),
        summary.results,
        summary.events,
        summary.files.len(),
        o.output.display(),
    );
    debug_assert_eq!(taken, summary.results);
    for f in &summary.files {
        text.push_str(&format!("  {}\n", f.display()));
    }
    Ok(text)
}

/// What a reprocessing counts of the samples it reads.
#[derive(Debug, Clone, Copy, Default)]
struct Counts {
    samples: u64,
    taken: u64,
    duplicates: u64,
    unknown: u64,
    outside: u64,
}

/// A reprocessing under way: the stages of the site file in force, the ones still to
/// come, the batch being filled and the archive it goes into.
struct Run<'a> {
    o: &'a ReprocessOptions,
    registry: Registry,
    current: Stages,
    switches: Vec<(f64, Site)>,
    archive: ResultsArchiveWriter,
    batch: Batch,
    since_flush: usize,
    counts: Counts,
    progress: Progress,
}

impl Run<'_> {
    /// Every sample of raw archive file `k` through the stages.
    fn file(&mut self, k: usize, name: &FileName, f: &Path) -> Result<(), ReprocessError> {
        let bytes = std::fs::metadata(f).map_or(0, |m| m.len());
        if let Some(to) = self.o.to_s
            && name.first_t_s >= to
        {
            self.progress.done_bytes += bytes;
            return Ok(());
        }
        let raw = inclino::archive::read_all(f)?;
        for (i, s) in raw.iter().enumerate() {
            self.counts.samples += 1;
            if i % 65_536 == 0 {
                let part = bytes as f64 * i as f64 / raw.len() as f64;
                self.progress.say(part, k, self.counts.samples, false);
            }
            self.take(s)?;
        }
        // As the live pipeline at the end of what it has received.
        self.process_batch()?;
        self.progress.done_bytes += bytes;
        self.progress.say(0.0, k, self.counts.samples, true);
        Ok(())
    }

    /// One archived sample into the batch (through the stages when the batch is full).
    fn take(&mut self, s: &RawSample) -> Result<(), ReprocessError> {
        if !inside(s.t_s, self.o.from_s, self.o.to_s) {
            self.counts.outside += 1;
            return Ok(());
        }
        if self.switches.last().is_some_and(|(t, _)| s.t_s >= *t) {
            // From here on the next site file: what came before goes through the stages
            // it was read for, then the new ones start fresh.
            self.process_batch()?;
            if let Some((_, next)) = self.switches.pop() {
                self.current = stages(&next, &self.registry)?;
            }
        }
        let Some(&slot) = self.current.slot_of.get(&s.channel) else {
            self.counts.unknown += 1;
            return Ok(());
        };
        let mut input = convert::raw_input(s, slot);
        match self.current.intake.admit(&mut input, &mut self.batch) {
            Admission::Duplicate => {
                self.counts.duplicates += 1;
                return Ok(());
            }
            Admission::Take { .. } => {}
        }
        self.batch.push(&input);
        self.counts.taken += 1;
        if self.batch.len() >= BATCH_SAMPLES || self.batch.events_half_full() {
            self.process_batch()?;
        }
        Ok(())
    }

    /// The batch through the stages and into the archive (flushed every 65 536 results).
    fn process_batch(&mut self) -> Result<(), ReprocessError> {
        let batch = &mut self.batch;
        if batch.is_empty() {
            return Ok(());
        }
        self.current.pipeline.process(batch)?;
        for i in 0..batch.len() {
            self.archive
                .push_result(&convert::orientation_sample(batch, i));
        }
        for e in &batch.events {
            self.archive.push_event(&convert::event_sample(e));
        }
        self.since_flush += batch.len();
        batch.clear();
        if self.since_flush >= 1 << 16 {
            self.since_flush = 0;
            self.archive.flush()?;
        }
        Ok(())
    }
}

/// The progress line: how much of the archive's bytes is done, at what rate.
struct Progress {
    started: Instant,
    last: Instant,
    every: Duration,
    tty: bool,
    quiet: bool,
    total_bytes: u64,
    done_bytes: u64,
    files: usize,
}

impl Progress {
    fn new(files: &[(FileName, PathBuf)], quiet: bool) -> Self {
        let tty = std::io::stderr().is_terminal();
        Progress {
            started: Instant::now(),
            last: Instant::now(),
            every: if tty {
                Duration::from_millis(500)
            } else {
                Duration::from_secs(5)
            },
            tty,
            quiet,
            total_bytes: files
                .iter()
                .map(|(_, f)| std::fs::metadata(f).map_or(0, |m| m.len()))
                .sum(),
            done_bytes: 0,
            files: files.len(),
        }
    }

    /// Says the progress when it is time (or at the end of the last file): `part` bytes
    /// of file `file` done beyond `done_bytes`.
    fn say(&mut self, part: f64, file: usize, samples: u64, file_done: bool) {
        let due = self.last.elapsed() >= self.every || (file_done && file + 1 == self.files);
        if self.quiet || !due {
            return;
        }
        self.last = Instant::now();
        say_progress(
            self.started,
            self.done_bytes as f64 + part,
            self.total_bytes,
            file,
            self.files,
            samples,
            self.tty,
        );
    }

    /// Ends the progress line on a terminal.
    fn end(&self) {
        if self.tty && !self.quiet {
            eprintln!();
        }
    }
}

/// One progress line: a bar, the share of the archive's bytes done, samples, the rate and
/// the time left at that rate.
fn say_progress(
    started: Instant,
    done_bytes: f64,
    total_bytes: u64,
    file: usize,
    files: usize,
    samples: u64,
    tty: bool,
) {
    let elapsed = started.elapsed().as_secs_f64();
    let fraction = (done_bytes / total_bytes.max(1) as f64).clamp(0.0, 1.0);
    let left = if fraction > 0.0 {
        elapsed * (1.0 - fraction) / fraction
    } else {
        f64::NAN
    };
    let bar_width = 30;
    let filled = ((fraction * bar_width as f64) as usize).min(bar_width);
    let line = format!(
        "reprocess [{}{}] {:5.1}% file {}/{} {} samples, {:.0} samples/s, about {:.0} s left",
        "#".repeat(filled),
        " ".repeat(bar_width - filled),
        100.0 * fraction,
        file + 1,
        files,
        samples,
        samples as f64 / elapsed.max(1e-9),
        left
    );
    if tty {
        eprint!("\r{line}");
    } else {
        eprintln!("{line}");
    }
}

/// Whether `t_s` is in `from <= t_s < to` (a NaN time is in no range).
pub(crate) fn inside(t_s: f64, from: Option<f64>, to: Option<f64>) -> bool {
    from.is_none_or(|a| t_s >= a) && to.is_none_or(|b| t_s < b)
}

#[cfg(test)]
mod tests {
    use super::parse_time;

    #[test]
    fn times_are_seconds_or_utc_dates() {
        assert_eq!(parse_time("12.5").unwrap(), 12.5);
        assert_eq!(parse_time("1970-01-02").unwrap(), 86_400.0);
        assert_eq!(
            parse_time("2026-12-16T01:02:03Z").unwrap(),
            1_797_379_200.0 + 3723.0
        );
        assert_eq!(parse_time("2026-12-16 00:01").unwrap(), 1_797_379_260.0);
        for bad in ["", "2026-13-01", "2026-12-16T25:00", "yesterday", "inf"] {
            assert!(parse_time(bad).is_err(), "{bad}");
        }
    }
}
