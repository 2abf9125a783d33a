//! `inclino reprocess`: a raw archive through the site's pipeline at full speed into a
//! results archive (docs/results-archive.md). The samples are taken as a live pipeline
//! of one worker takes them from the raw service (the same intake, stages and batches),
//! so the results equal, bit for bit, those the live pipeline published for the same
//! samples; the difference is that nothing waits for shared memory or subscribers.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use inclino_sdk::{Batch, ChannelShare, InputColumns};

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

fn stages(site: &Site, registry: &Registry) -> Result<Stages, String> {
    // As the live pipeline: any triad may come.
    let inputs = InputColumns {
        magnetometer: true,
        gyro: true,
        temperature: true,
    };
    let pipeline =
        Pipeline::build_for_share(site, inputs, ChannelShare { index: 0, of: 1 }, registry)
            .map_err(|e| format!("site file {}: {e}", site.path.display()))?;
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

/// The raw archive's complete files, in name order (their order); `.partial` files are
/// said and left out (a recorder writes them, or seals them when it next starts).
pub fn raw_files(dir: &Path) -> Result<Vec<PathBuf>, String> {
    let mut files = Vec::new();
    let entries =
        std::fs::read_dir(dir).map_err(|e| format!("{}: cannot list: {e}", dir.display()))?;
    for e in entries {
        let p = e
            .map_err(|e| format!("{}: cannot list: {e}", dir.display()))?
            .path();
        let name = p
            .file_name()
            .unwrap_or_default()
            .to_string_lossy()
            .into_owned();
        if !name.starts_with("raw-") {
            continue;
        }
        if name.ends_with(".arrow") {
            files.push(p);
        } else if name.ends_with(".arrow.partial") {
            eprintln!(
                "inclino reprocess: warning: {} is not closed (a recorder writes it, or stopped without closing it): left out",
                p.display()
            );
        }
    }
    files.sort();
    if files.is_empty() {
        return Err(format!(
            "{}: no raw archive files (raw-*.arrow)",
            dir.display()
        ));
    }
    Ok(files)
}

/// The first `t_s` in a raw archive file's name (`raw-<index>-<t_s>.arrow`).
fn name_t_s(path: &Path) -> Option<f64> {
    let name = path.file_name()?.to_string_lossy().into_owned();
    let rest = name.strip_prefix("raw-")?.strip_suffix(".arrow")?;
    rest.split_once('-')?.1.parse().ok()
}

pub fn reprocess(o: &ReprocessOptions) -> Result<String, String> {
    let site = Site::load(&o.config).map_err(|e| e.to_string())?;
    for w in site.warnings(&Registry::builtin().declarations()) {
        eprintln!("inclino: warning: {w}");
    }
    if let (Some(a), Some(b)) = (o.from_s, o.to_s)
        && a >= b
    {
        return Err(format!("--from {a} is not before --to {b}"));
    }
    let rotation = crate::commands::record::rotation(o.rotate_mb, None)?;
    let files = raw_files(&o.archive)?;
    let total_bytes: u64 = files
        .iter()
        .map(|f| std::fs::metadata(f).map_or(0, |m| m.len()))
        .sum();
    let registry = Registry::builtin();
    let mut current = stages(&site, &registry)?;
    // Later site files, loaded (and checked) before anything is read.
    let mut switches: Vec<(f64, Site)> = Vec::new();
    for (t, path) in &o.site_from {
        let s = Site::load(path).map_err(|e| e.to_string())?;
        stages(&s, &registry)?;
        switches.push((*t, s));
    }
    // Latest first: the next one is popped off the end.
    switches.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut archive =
        ResultsArchiveWriter::create(&o.output, rotation.max_bytes).map_err(|e| e.to_string())?;
    for said in archive.recovered() {
        eprintln!("inclino reprocess: {said}");
    }
    let mut batch = Batch::with_capacity(BATCH_SAMPLES);
    let started = Instant::now();
    let mut last_progress = Instant::now();
    let tty = std::io::stderr().is_terminal();
    let progress_every = if tty {
        Duration::from_millis(500)
    } else {
        Duration::from_secs(5)
    };
    let (mut samples, mut taken, mut duplicates, mut unknown, mut outside) =
        (0u64, 0u64, 0u64, 0u64, 0u64);
    let mut done_bytes = 0u64;
    let mut since_flush = 0usize;
    let process = |pipeline: &mut Pipeline,
                   batch: &mut Batch,
                   archive: &mut ResultsArchiveWriter,
                   since_flush: &mut usize|
     -> Result<(), String> {
        if batch.is_empty() {
            return Ok(());
        }
        pipeline.process(batch).map_err(|e| e.to_string())?;
        for i in 0..batch.len() {
            archive.push_result(&convert::orientation_sample(batch, i));
        }
        for e in &batch.events {
            archive.push_event(&convert::event_sample(e));
        }
        *since_flush += batch.len();
        batch.clear();
        if *since_flush >= 1 << 16 {
            *since_flush = 0;
            archive.flush().map_err(|e| e.to_string())?;
        }
        Ok(())
    };
    for (k, f) in files.iter().enumerate() {
        let bytes = std::fs::metadata(f).map_or(0, |m| m.len());
        if let (Some(to), Some(first)) = (o.to_s, name_t_s(f))
            && first >= to
        {
            done_bytes += bytes;
            continue;
        }
        let raw = inclino::archive::read_all(f).map_err(|e| e.to_string())?;
        for (i, s) in raw.iter().enumerate() {
            samples += 1;
            if !o.quiet && i % 65_536 == 0 && last_progress.elapsed() >= progress_every {
                last_progress = Instant::now();
                let part = bytes as f64 * i as f64 / raw.len() as f64;
                say_progress(
                    started,
                    done_bytes as f64 + part,
                    total_bytes,
                    k,
                    files.len(),
                    samples,
                    tty,
                );
            }
            if !inside(s.t_s, o.from_s, o.to_s) {
                outside += 1;
                continue;
            }
            if switches.last().is_some_and(|(t, _)| s.t_s >= *t) {
                // From here on the next site file: what came before goes through the
                // stages it was read for, then the new ones start fresh.
                process(
                    &mut current.pipeline,
                    &mut batch,
                    &mut archive,
                    &mut since_flush,
                )?;
                if let Some((_, next)) = switches.pop() {
                    current = stages(&next, &registry)?;
                }
            }
            let Some(&slot) = current.slot_of.get(&s.channel) else {
                unknown += 1;
                continue;
            };
            let mut input = convert::raw_input(s, slot);
            match current.intake.admit(&mut input, &mut batch) {
                Admission::Duplicate => {
                    duplicates += 1;
                    continue;
                }
                Admission::Take { .. } => {}
            }
            batch.push(&input);
            taken += 1;
            if batch.len() >= BATCH_SAMPLES || batch.events_half_full() {
                process(
                    &mut current.pipeline,
                    &mut batch,
                    &mut archive,
                    &mut since_flush,
                )?;
            }
        }
        // As the live pipeline at the end of what it has received.
        process(
            &mut current.pipeline,
            &mut batch,
            &mut archive,
            &mut since_flush,
        )?;
        done_bytes += bytes;
        if !o.quiet && (last_progress.elapsed() >= progress_every || k + 1 == files.len()) {
            last_progress = Instant::now();
            say_progress(
                started,
                done_bytes as f64,
                total_bytes,
                k,
                files.len(),
                samples,
                tty,
            );
        }
    }
    if tty && !o.quiet {
        eprintln!();
    }
    let (summary, error) = archive.finish();
    if let Some(e) = error {
        return Err(e.to_string());
    }
    let s = started.elapsed().as_secs_f64();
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
