//! `inclino bench`: in one run on this machine, samples per second of
//! - `inclino`: `inclino replay` -> iceoryx2 -> `inclino run --role pipeline` (every stage,
//!   one worker per core) -> iceoryx2 -> a subscriber, three processes on both cores;
//! - `numpy`: the same mathematics vectorised (`scripts/bench_numpy.py`, embedded here);
//! - `json_socket`: the same stages behind JSON over Unix sockets (`json_socket.rs`);
//! - `ipc_ceiling`: the same processes and batches with no stage;
//! - `ipc_floor`: the transport alone, two threads publishing and taking the same raw
//!   slices (`ipc_floor.rs`): what `ipc_ceiling` costs beyond it is inclino's plumbing;
//! - `memcpy`: copying the raw samples' bytes (the memory ceiling);
//!
//! and `--year`: a year of a 500-channel site at 1 Hz projected from a measured run, with
//! the pipeline's resident memory over it; `--soak`: a site run for minutes with sensor
//! and process faults injected at random, every archived sample checked in the results
//! (`soak.rs`).

pub mod coverage;
pub mod end_to_end;
pub mod ipc_floor;
pub mod json_socket;
pub mod soak;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use inclino_ipc::RawSample;

use end_to_end::{EndToEnd, EndToEndSpec};
use inclino::archive::{ArchiveError, ArchiveWriter, Rotation};
use inclino::workload::{self, StageSet, Workload, WorkloadError};

/// The numpy twin, shipped inside the binary so that `inclino bench` runs anywhere.
const NUMPY_SCRIPT: &str = include_str!("../../../../scripts/bench_numpy.py");

#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    #[error("{path}: {reason}")]
    Io { path: PathBuf, reason: String },
    #[error(transparent)]
    Workload(#[from] WorkloadError),
    #[error(transparent)]
    Archive(#[from] ArchiveError),
    #[error(transparent)]
    Open(#[from] inclino_ipc::OpenError),
    #[error(transparent)]
    Receive(#[from] inclino_ipc::ReceiveError),
    #[error(transparent)]
    Publish(#[from] inclino_ipc::PublishError),
    #[error("cannot start {what}: {reason}")]
    Spawn { what: &'static str, reason: String },
    #[error("{what} {reason}; its output:\n{log}")]
    Child {
        what: &'static str,
        reason: String,
        log: String,
    },
    #[error("{path}: the stages: {reason}")]
    Stages { path: PathBuf, reason: String },
    #[error("the {0} thread stopped unexpectedly")]
    Thread(&'static str),
    #[error("{what}: {got} of {expected} samples arrived")]
    Lost {
        what: &'static str,
        expected: u64,
        got: u64,
    },
    #[error("{what}: {missing} samples missing and {repeated} repeated in the results{losses}")]
    Incomplete {
        what: &'static str,
        missing: u64,
        repeated: u64,
        /// What the replay and the pipeline counted lost, to say where.
        losses: String,
    },
    #[error("numpy: {0}")]
    Numpy(String),
}

/// How `inclino bench` runs.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// About 60 s in all instead of several minutes.
    pub quick: bool,
    pub json: Option<PathBuf>,
    /// Channels of the benchmark site.
    pub channels: u32,
    /// Pipeline worker threads.
    pub workers: usize,
    /// Instead of the comparison: a year of a site, from a run this many minutes long.
    pub year_minutes: Option<f64>,
    /// The `inclino` binary the processes run.
    pub exe: PathBuf,
}

/// A folder removed when dropped.
struct TempDir(PathBuf);

impl TempDir {
    fn new() -> Result<TempDir, BenchError> {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.subsec_nanos());
        let path =
            std::env::temp_dir().join(format!("inclino-bench-{}-{nanos}", std::process::id()));
        std::fs::create_dir_all(&path).map_err(|e| BenchError::Io {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        Ok(TempDir(path))
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn say(line: &str) {
    eprintln!("bench: {line}");
}

/// Writes the samples as one archive file for `inclino replay`.
fn write_recording(dir: &Path, samples: &[RawSample]) -> Result<PathBuf, BenchError> {
    let mut w = ArchiveWriter::create(dir, Rotation::default())?;
    for s in samples {
        w.push(s)?;
    }
    let summary = w.finish()?;
    summary
        .files
        .into_iter()
        .next()
        .ok_or_else(|| BenchError::Io {
            path: dir.to_owned(),
            reason: "the recording was not written".into(),
        })
}

/// `memcpy`: copying the raw samples' bytes from one buffer to another for `seconds`.
fn memcpy(samples: &[RawSample], seconds: f64) -> f64 {
    let mut dst = samples.to_vec();
    let start = Instant::now();
    let mut copied = 0u64;
    while start.elapsed().as_secs_f64() < seconds {
        dst.copy_from_slice(samples);
        std::hint::black_box(&mut dst);
        copied += samples.len() as u64;
    }
    copied as f64 / start.elapsed().as_secs_f64()
}

/// What numpy measured, or why it did not run.
enum NumpyResult {
    Measured { samples_per_s: f64, version: String },
    Skipped(String),
}

fn numpy(dir: &Path, workload: &Workload, repeats: usize) -> Result<NumpyResult, BenchError> {
    // Not `numpy/`: Python puts the script's folder first on its path, so a folder named
    // like the package beside the script is imported in its place when numpy is missing,
    // and fails with "module 'numpy' has no attribute ..." instead of saying what to install.
    let exchange = dir.join("numpy-exchange");
    std::fs::create_dir_all(&exchange).map_err(|e| BenchError::Io {
        path: exchange.clone(),
        reason: e.to_string(),
    })?;
    workload.write_numpy_exchange(&exchange)?;
    run_numpy_script(Command::new("python3"), dir, &exchange, repeats)
}

/// Runs the embedded numpy twin with `python` (a `python3` command, with any options
/// before the script) from `dir` on the exchange files in `exchange`.
fn run_numpy_script(
    mut python: Command,
    dir: &Path,
    exchange: &Path,
    repeats: usize,
) -> Result<NumpyResult, BenchError> {
    let script = dir.join("bench_numpy.py");
    std::fs::write(&script, NUMPY_SCRIPT).map_err(|e| BenchError::Io {
        path: script.clone(),
        reason: e.to_string(),
    })?;
    let output = match python
        .arg(&script)
        .arg(exchange)
        .args(["--repeats", &repeats.to_string()])
        .output()
    {
        Ok(o) => o,
        Err(e) => {
            return Ok(NumpyResult::Skipped(format!(
                "cannot run python3 ({e}); install Python 3.11 or later with numpy (python3 -m pip install 'numpy>=2.4,<3')"
            )));
        }
    };
    let stderr = String::from_utf8_lossy(&output.stderr);
    if output.status.code() == Some(3) {
        return Ok(NumpyResult::Skipped(stderr.trim().to_string()));
    }
    if !output.status.success() {
        return Err(BenchError::Numpy(format!(
            "the script failed ({}): {}",
            output.status,
            stderr.trim()
        )));
    }
    let stdout = String::from_utf8_lossy(&output.stdout);
    let line = stdout
        .lines()
        .rev()
        .find(|l| l.contains("\"numpy_samples_per_s\""))
        .ok_or_else(|| BenchError::Numpy(format!("no numpy_samples_per_s line in: {stdout}")))?;
    let v: serde_json::Value =
        serde_json::from_str(line).map_err(|e| BenchError::Numpy(format!("{e}: {line}")))?;
    let samples_per_s = v["numpy_samples_per_s"]
        .as_f64()
        .ok_or_else(|| BenchError::Numpy(format!("numpy_samples_per_s is not a number: {line}")))?;
    Ok(NumpyResult::Measured {
        samples_per_s,
        version: v["numpy"].as_str().unwrap_or("?").to_string(),
    })
}

fn check_complete(what: &'static str, e: &EndToEnd) -> Result<(), BenchError> {
    if e.missing > 0 || e.repeated > 0 {
        // The pipeline's and the replay's own counts say on which hop samples were lost.
        let counted: Vec<&str> = e
            .pipeline_summary
            .lines()
            .chain(e.replay_summary.lines())
            .map(str::trim)
            .filter(|l| {
                [
                    "gaps (samples missing)",
                    "raw batches missed",
                    "dropped for slow",
                    "replayed ",
                    "inclino replay: warning",
                ]
                .iter()
                .any(|k| l.starts_with(k))
            })
            .collect();
        return Err(BenchError::Incomplete {
            what,
            missing: e.missing,
            repeated: e.repeated,
            losses: if counted.is_empty() {
                String::new()
            } else {
                format!("; counted on the way: {}", counted.join("; "))
            },
        });
    }
    Ok(())
}

fn mega(v: f64) -> String {
    if v >= 1e6 {
        format!("{:.2} M", v / 1e6)
    } else {
        format!("{:.0} k", v / 1e3)
    }
}

/// Runs the benchmark; returns the report printed on stdout.
pub fn run(o: &BenchOptions) -> Result<String, BenchError> {
    if let Some(minutes) = o.year_minutes {
        return year(o, minutes);
    }
    let tmp = TempDir::new()?;
    let dir = &tmp.0;
    let scans = if o.quick { 100 } else { 400 };
    let measure = Duration::from_secs(if o.quick { 8 } else { 30 });
    let channels = o.channels as usize;
    let name = format!("inclino-bench-{}", std::process::id());
    let steps = 5;

    say(&format!(
        "[1/{steps}] making {} samples of {channels} synthetic sensors",
        channels * scans
    ));
    let full = Workload::create(
        dir,
        &name,
        channels,
        workload::SENSORS,
        StageSet::Full,
        channels * scans,
        0.01,
        7,
    )?;
    let checked_dir = dir.join("checked");
    let checked = Workload::create(
        &checked_dir,
        &name,
        channels,
        workload::SENSORS,
        StageSet::Checked,
        channels * scans,
        0.01,
        7,
    )?;
    let none_path = dir.join("site-none.toml");
    std::fs::write(
        &none_path,
        workload::site_toml(&name, channels, workload::SENSORS, StageSet::None),
    )
    .map_err(|e| BenchError::Io {
        path: none_path.clone(),
        reason: e.to_string(),
    })?;
    let samples = full.raw.to_samples();
    let recording = write_recording(&dir.join("recording"), &samples)?;

    let memcpy_per_s = memcpy(&samples, if o.quick { 1.0 } else { 3.0 });
    say(&format!("memcpy: {} samples/s", mega(memcpy_per_s)));
    let floor = ipc_floor::run(
        &samples,
        crate::commands::replay::BATCH,
        if o.quick { 2.0 } else { 5.0 },
    )?;
    say(&format!(
        "ipc_floor: {} samples/s (iceoryx2 alone, two threads)",
        mega(floor.samples_per_s)
    ));

    let end_to_end = |what: &'static str, site_path: &Path| -> Result<EndToEnd, BenchError> {
        let spec = EndToEndSpec {
            exe: &o.exe,
            site_path,
            site_name: &name,
            recording: &recording,
            channels: o.channels,
            loops: 1_000_000,
            expected: u64::MAX,
            max_duration: measure,
            workers: o.workers,
            dir,
        };
        let e = end_to_end::run(&spec, &mut |received, _| {
            say(&format!(
                "  {what}: {} samples so far",
                mega(received as f64)
            ));
        })?;
        check_complete(what, &e)?;
        Ok(e)
    };
    say(&format!(
        "[2/{steps}] ipc_ceiling: replay -> iceoryx2 -> pipeline without stages -> iceoryx2 -> subscriber, {} s",
        measure.as_secs()
    ));
    let ceiling = end_to_end("ipc_ceiling", &none_path)?;
    say(&format!(
        "[3/{steps}] inclino: replay -> iceoryx2 -> {} -> iceoryx2 -> subscriber, {} worker(s), {} s",
        full.site
            .stages
            .iter()
            .map(|s| s.type_name.as_str())
            .collect::<Vec<_>>()
            .join(" -> "),
        o.workers,
        measure.as_secs()
    ));
    let inclino = end_to_end("inclino", &full.site_path)?;
    say(&format!("[4/{steps}] numpy on the same samples"));
    let numpy = numpy(dir, &checked, if o.quick { 3 } else { 5 })?;
    let json_total = if o.quick { 300_000 } else { 1_000_000 };
    say(&format!(
        "[5/{steps}] json_socket: {} samples through JSON over Unix sockets",
        mega(json_total as f64)
    ));
    let json = json_socket::run(&full.site, &samples, json_total, dir)?;

    let mut rows: Vec<(&str, Option<f64>, String)> = vec![
        (
            "inclino",
            Some(inclino.samples_per_s),
            format!(
                "{} results in {:.1} s; CPU s: pipeline {:.1}, replay {:.1}, subscriber {:.1}",
                inclino.received,
                inclino.seconds,
                inclino.pipeline_cpu_s,
                inclino.replay_cpu_s,
                inclino.subscriber_cpu_s
            ),
        ),
        match &numpy {
            NumpyResult::Measured {
                samples_per_s,
                version,
            } => (
                "numpy",
                Some(*samples_per_s),
                format!("numpy {version}, one core, the mathematics alone (no transport)"),
            ),
            NumpyResult::Skipped(why) => ("numpy", None, format!("skipped: {why}")),
        },
        (
            "json_socket",
            Some(json.samples_per_s),
            format!(
                "{} samples in {:.1} s, one JSON object a sample",
                json.samples, json.seconds
            ),
        ),
        (
            "ipc_ceiling",
            Some(ceiling.samples_per_s),
            format!(
                "{} results in {:.1} s; CPU s: pipeline {:.1}, replay {:.1}",
                ceiling.received, ceiling.seconds, ceiling.pipeline_cpu_s, ceiling.replay_cpu_s
            ),
        ),
        (
            "ipc_floor",
            Some(floor.samples_per_s),
            format!(
                "{} samples in {:.1} s, slices of {}, two threads, none lost",
                floor.samples,
                floor.seconds,
                crate::commands::replay::BATCH
            ),
        ),
        (
            "memcpy",
            Some(memcpy_per_s),
            format!("{} B a sample, one core", std::mem::size_of::<RawSample>()),
        ),
    ];
    let mut report = String::new();
    let _ = writeln!(
        report,
        "inclino bench{}: {} channels, {} worker(s), {} cores",
        if o.quick { " --quick" } else { "" },
        channels,
        o.workers,
        std::thread::available_parallelism().map_or(0, |n| n.get())
    );
    let _ = writeln!(
        report,
        "{:<12} {:>14} {:>16}  notes",
        "benchmark", "samples/s", "inclino / this"
    );
    for (what, rate, note) in &mut rows {
        let (rate_text, ratio) = match rate {
            Some(r) => (
                format!("{:.0}", r),
                format!("{:.2}x", inclino.samples_per_s / *r),
            ),
            None => ("-".into(), "-".into()),
        };
        let _ = writeln!(report, "{what:<12} {rate_text:>14} {ratio:>16}  {note}");
    }
    if let Some(path) = &o.json {
        let rate = |name: &str| {
            rows.iter()
                .find(|r| r.0 == name)
                .and_then(|r| r.1)
                .map_or(serde_json::Value::Null, serde_json::Value::from)
        };
        let ratio = |name: &str| {
            rows.iter()
                .find(|r| r.0 == name)
                .and_then(|r| r.1)
                .map_or(serde_json::Value::Null, |r| {
                    serde_json::Value::from(inclino.samples_per_s / r)
                })
        };
        let doc = serde_json::json!({
            "inclino_samples_per_s": rate("inclino"),
            "numpy_samples_per_s": rate("numpy"),
            "json_socket_samples_per_s": rate("json_socket"),
            "ipc_ceiling_samples_per_s": rate("ipc_ceiling"),
            "ipc_floor_samples_per_s": rate("ipc_floor"),
            "memcpy_samples_per_s": rate("memcpy"),
            "ipc_ceiling_over_ipc_floor": match (rate("ipc_ceiling").as_f64(), rate("ipc_floor").as_f64()) {
                (Some(c), Some(f)) if f > 0.0 => serde_json::Value::from(c / f),
                _ => serde_json::Value::Null,
            },
            "inclino_over_numpy": ratio("numpy"),
            "inclino_over_json_socket": ratio("json_socket"),
            "inclino_over_ipc_ceiling": ratio("ipc_ceiling"),
            "quick": o.quick,
            "channels": channels,
            "workers": o.workers,
            "cores": std::thread::available_parallelism().map_or(0, |n| n.get()),
            "stages": full.site.stages.iter().map(|s| s.type_name.clone()).collect::<Vec<_>>(),
            "inclino": {
                "results": inclino.received,
                "seconds": inclino.seconds,
                "pipeline_cpu_s": inclino.pipeline_cpu_s,
                "replay_cpu_s": inclino.replay_cpu_s,
                "subscriber_cpu_s": inclino.subscriber_cpu_s,
                "missing": inclino.missing,
                "repeated": inclino.repeated,
            },
            "ipc_ceiling": {
                "results": ceiling.received,
                "seconds": ceiling.seconds,
                "pipeline_cpu_s": ceiling.pipeline_cpu_s,
            },
            "ipc_floor": { "samples": floor.samples, "seconds": floor.seconds },
            "json_socket": { "samples": json.samples, "seconds": json.seconds },
            "numpy": match &numpy {
                NumpyResult::Measured { version, .. } => serde_json::json!({ "version": version }),
                NumpyResult::Skipped(why) => serde_json::json!({ "skipped": why }),
            },
        });
        inclino::atomic::write_atomic(path, format!("{doc:#}\n").as_bytes()).map_err(|e| {
            BenchError::Io {
                path: path.clone(),
                reason: e.to_string(),
            }
        })?;
    }
    Ok(report)
}

/// Samples in a year of `channels` channels at 1 Hz.
pub fn year_samples(channels: u64) -> f64 {
    channels as f64 * 365.25 * 86_400.0
}

/// A year of a 500-channel site at 1 Hz: a one-hour recording of 50 channels fanned out
/// to 500 and looped, replayed as fast as the pipeline takes it for `minutes`.
fn year(o: &BenchOptions, minutes: f64) -> Result<String, BenchError> {
    let tmp = TempDir::new()?;
    let dir = &tmp.0;
    let name = format!("inclino-bench-year-{}", std::process::id());
    let (recorded, fanned) = (50usize, 500u32);
    say(&format!(
        "making a recording: {recorded} channels x 3600 s at 1 Hz"
    ));
    let rec = Workload::create(
        &dir.join("recorded"),
        &name,
        recorded,
        recorded,
        StageSet::Full,
        recorded * 3600,
        1.0,
        11,
    )?;
    // Output channel i replays recorded channel (i - 1) mod 50: the same sensor file.
    let site = Workload::create(
        dir,
        &name,
        fanned as usize,
        recorded,
        StageSet::Full,
        0,
        1.0,
        11,
    )?;
    let samples = rec.raw.to_samples();
    let recording = write_recording(&dir.join("recording"), &samples)?;
    let target = year_samples(u64::from(fanned));
    say(&format!(
        "replaying it fanned out to {fanned} channels, looped, for {minutes} min (a year is {:.3e} samples)",
        target
    ));
    let spec = EndToEndSpec {
        exe: &o.exe,
        site_path: &site.site_path,
        site_name: &name,
        recording: &recording,
        channels: fanned,
        loops: 1_000_000,
        expected: u64::MAX,
        max_duration: Duration::from_secs_f64(minutes * 60.0),
        workers: o.workers,
        dir,
    };
    let started = Instant::now();
    let mut printed = 0u64;
    let e = end_to_end::run(&spec, &mut |received, _| {
        let el = started.elapsed().as_secs_f64();
        if el as u64 >= printed + 30 {
            printed = el as u64;
            say(&format!(
                "  {:.0} s: {} samples, {} samples/s",
                el,
                mega(received as f64),
                mega(received as f64 / el.max(1e-9))
            ));
        }
    })?;
    check_complete("year", &e)?;
    let projected_s = target / e.samples_per_s;
    let rss: Vec<u64> = e.pipeline_rss_kib.iter().map(|r| r.1).collect();
    let (first, last) = (
        rss.first().copied().unwrap_or(0),
        rss.last().copied().unwrap_or(0),
    );
    let max = rss.iter().copied().max().unwrap_or(0);
    // Growth after the first minute (warm-up: buffers, page faults of the shared memory).
    let after_warmup: Vec<&(f64, u64)> =
        e.pipeline_rss_kib.iter().filter(|r| r.0 >= 60.0).collect();
    let growth = match (after_warmup.first(), after_warmup.last()) {
        (Some(a), Some(b)) => b.1 as i64 - a.1 as i64,
        _ => 0,
    };
    let mut report = String::new();
    let _ = writeln!(
        report,
        "a year of a {fanned}-channel site at 1 Hz ({target:.4e} samples), from {:.1} min of replay",
        e.seconds / 60.0
    );
    let _ = writeln!(
        report,
        "  measured: {} results, {:.0} samples/s, none missing or repeated",
        e.received, e.samples_per_s
    );
    let _ = writeln!(
        report,
        "  projected replay time of the year: {:.0} s ({:.1} min)",
        projected_s,
        projected_s / 60.0
    );
    let _ = writeln!(
        report,
        "  pipeline resident memory: first {first} KiB, last {last} KiB, max {max} KiB; change after the first minute {growth:+} KiB"
    );
    let _ = writeln!(
        report,
        "  CPU s: pipeline {:.1}, replay {:.1}, subscriber {:.1}",
        e.pipeline_cpu_s, e.replay_cpu_s, e.subscriber_cpu_s
    );
    let _ = writeln!(
        report,
        "  resident memory over the run (s, KiB), every 30 s:"
    );
    for (t, kib) in e.pipeline_rss_kib.iter().step_by(30) {
        let _ = writeln!(report, "    {t:7.0} {kib}");
    }
    if let Some(path) = &o.json {
        let doc = serde_json::json!({
            "year_samples": target,
            "measured_results": e.received,
            "measured_seconds": e.seconds,
            "samples_per_s": e.samples_per_s,
            "projected_year_s": projected_s,
            "pipeline_rss_kib": e.pipeline_rss_kib,
            "rss_growth_after_first_minute_kib": growth,
            "pipeline_cpu_s": e.pipeline_cpu_s,
        });
        inclino::atomic::write_atomic(path, format!("{doc:#}\n").as_bytes()).map_err(|e| {
            BenchError::Io {
                path: path.clone(),
                reason: e.to_string(),
            }
        })?;
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `python3 -S` (no site packages: numpy cannot be imported, as on a host without it)
    /// from a folder laid out as the bench lays it out, and as it once did, with a `numpy/`
    /// data folder beside the script.
    fn without_numpy(layout: &[&str]) -> NumpyResult {
        let dir = tempfile::tempdir().unwrap();
        for folder in layout {
            std::fs::create_dir_all(dir.path().join(folder)).unwrap();
        }
        let mut python = Command::new("python3");
        python.arg("-S").env_remove("PYTHONPATH");
        run_numpy_script(python, dir.path(), &dir.path().join("numpy-exchange"), 1).unwrap()
    }

    #[test]
    fn without_numpy_the_bench_says_what_to_install() {
        for layout in [&["numpy-exchange"][..], &["numpy-exchange", "numpy"][..]] {
            match without_numpy(layout) {
                NumpyResult::Skipped(why) => {
                    assert!(why.contains("numpy is not installed"), "{layout:?}: {why}");
                    assert!(
                        why.contains("pip install 'numpy>=2.4,<3'"),
                        "{layout:?}: {why}"
                    );
                    assert!(!why.contains("has no attribute"), "{layout:?}: {why}");
                }
                NumpyResult::Measured { .. } => {
                    panic!("{layout:?}: numpy was measured without site packages")
                }
            }
        }
    }
}
