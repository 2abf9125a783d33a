//! The live pipeline with real processes on real iceoryx2 shared memory: a publisher
//! process, a pipeline process, subscribers in Rust and Python; slow and dying
//! subscribers; a killed pipeline's stale resources. Each test has its own site name, so
//! its services are its own.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use crate::common::{inclino, read_results, repo, scratch};

pub(crate) use crate::process::{Proc, SIGKILL, SIGTERM};

/// The live tests start several processes each; run one at a time so they do not starve
/// each other on a 2-core machine (their timing assertions are about the pipeline, not the
/// test runner's parallelism).
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

pub(crate) fn serial() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner())
}

pub(crate) fn wait_for(path: &Path, limit: Duration) {
    let start = Instant::now();
    while !path.exists() {
        assert!(
            start.elapsed() < limit,
            "{} did not appear within {limit:?}",
            path.display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

pub(crate) fn unique_site(tag: &str) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .subsec_nanos();
    format!("test-{tag}-{}-{nanos}", std::process::id())
}

pub(crate) fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_inclino"))
}

/// The example site (its sensors, stages and raw data), renamed, with a csv source.
pub(crate) fn example_site(dir: &Path, name: &str, speed: &str) -> PathBuf {
    let text = std::fs::read_to_string(repo().join("config/example/site.toml")).unwrap();
    let text = text.replace(
        "name = \"example-foundation\"",
        &format!("name = \"{name}\""),
    );
    let example = repo().join("config/example");
    let text = text.replace(
        "sensor = \"sensors/",
        &format!("sensor = \"{}/sensors/", example.display()),
    );
    let text = format!(
        "{text}\n[source]\ntype = \"csv\"\npath = \"{}\"\nspeed = {speed}\n",
        example.join("raw.csv").display()
    );
    let path = dir.join("site.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// Parses a results CSV into (header, rows).
pub(crate) fn results(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    read_results(path)
}

pub(crate) fn column(header: &[String], name: &str) -> usize {
    header
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name}"))
}

/// The same f64 (bit for bit), or both empty.
pub(crate) fn same_number(a: &str, b: &str) -> bool {
    match (a.is_empty(), b.is_empty()) {
        (true, true) => true,
        (false, false) => {
            a.parse::<f64>().unwrap().to_bits() == b.parse::<f64>().unwrap().to_bits()
        }
        _ => false,
    }
}

// Long: one scenario with real processes and files, run once, each check beside the step it
// checks (split, the steps would pass their state through arguments).
#[test]
fn publisher_pipeline_and_two_subscribers_in_separate_processes_match_process_bit_for_bit() {
    let _serial = serial();
    let dir = scratch();
    let d = dir.path();
    let site_name = unique_site("chain");
    let site = example_site(d, &site_name, "400.0");
    let expected = 2400u64;

    let rust_sub = Proc::spawn(
        "rust subscriber",
        bin()
            .args(["subscribe", "--site", &site_name, "--output"])
            .arg(d.join("rust.csv"))
            .args([
                "--count",
                &expected.to_string(),
                "--duration",
                "60",
                "--ready-file",
            ])
            .arg(d.join("rust.ready")),
    );
    let py_sub = Proc::spawn(
        "python subscriber",
        Command::new("python3")
            .arg(repo().join("plugins/python/subscribe.py"))
            .args(["--site", &site_name, "--output"])
            .arg(d.join("python.csv"))
            .args([
                "--count",
                &expected.to_string(),
                "--duration",
                "60",
                "--ready-file",
            ])
            .arg(d.join("python.ready")),
    );
    // Subscribers first: the results service has no history.
    wait_for(&d.join("rust.ready"), Duration::from_secs(20));
    wait_for(&d.join("python.ready"), Duration::from_secs(20));
    let pipeline = Proc::spawn(
        "pipeline",
        bin()
            .args(["run", "--role", "pipeline", "--quiet", "--config"])
            .arg(&site)
            .arg("--ready-file")
            .arg(d.join("pipeline.ready")),
    );
    wait_for(&d.join("pipeline.ready"), Duration::from_secs(20));
    let publisher = Proc::spawn(
        "publisher",
        bin()
            .args([
                "run",
                "--role",
                "publisher",
                "--quiet",
                "--wait-for-subscribers",
                "1",
                "--config",
            ])
            .arg(&site),
    );
    let (code, out, err) = publisher.finish(Duration::from_secs(60));
    assert_eq!(code, Some(0), "publisher: {err}");
    assert!(
        out.contains(&format!("raw samples published      {expected}")),
        "{out}"
    );
    let (code, out, err) = rust_sub.finish(Duration::from_secs(60));
    assert_eq!(code, Some(0), "rust subscriber: {err}");
    assert!(
        out.contains(&format!("received {expected} samples")),
        "{out}"
    );
    assert!(out.contains("missed 0 batches"), "{out}");
    let (code, out, err) = py_sub.finish(Duration::from_secs(60));
    assert_eq!(code, Some(0), "python subscriber: {err}");
    assert!(
        out.contains(&format!("received {expected} samples; missed 0 batches")),
        "{out}"
    );
    // SIGTERM: the pipeline stops cleanly and reports what it did.
    pipeline.signal(SIGTERM);
    let (code, out, err) = pipeline.finish(Duration::from_secs(20));
    assert_eq!(code, Some(0), "pipeline: {err}");
    assert!(
        out.contains(&format!("results published          {expected}")),
        "{out}"
    );
    assert!(
        out.contains("dropped for slow subscribers 0 batches, 0 samples"),
        "{out}"
    );

    // The same input through `inclino process`.
    let run = inclino(
        d,
        &[
            "process",
            "--config",
            site.to_str().unwrap(),
            "--input",
            repo().join("config/example/raw.csv").to_str().unwrap(),
            "--output",
            "process.csv",
        ],
    );
    assert!(run.ok(), "{}", run.stderr);
    let (ph, prows) = results(&d.join("process.csv"));
    for sub in ["rust.csv", "python.csv"] {
        let (sh, srows) = results(&d.join(sub));
        assert_eq!(srows.len(), prows.len(), "{sub}: every sample");
        let names = [
            "channel",
            "t_s",
            "zenith_deg",
            "azimuth_deg",
            "sighting_deg",
            "heading_deg",
            "tilt1_deg",
            "tilt2_deg",
            "gravity",
            "field_nt",
            "dip_deg",
        ];
        for (i, (s, p)) in srows.iter().zip(&prows).enumerate() {
            for n in names {
                let (a, b) = (&s[column(&sh, n)], &p[column(&ph, n)]);
                assert!(same_number(a, b), "{sub} row {i} {n}: {a} vs process {b}");
            }
            assert_eq!(
                s[column(&sh, "flags")],
                p[column(&ph, "flags")],
                "{sub} row {i} flags"
            );
        }
    }
}

/// The simulator as the source, a fast, a slow and a dying subscriber.
pub(crate) fn simulator_site(dir: &Path, name: &str, speed: f64) -> PathBuf {
    let text = inclino::site::DEFAULT_SITE
        .replace("name = \"default\"", &format!("name = \"{name}\""))
        .replace("speed = 1.0", &format!("speed = {speed}"))
        .replace(
            "sensor = \"default/",
            &format!("sensor = \"{}/config/default/", repo().display()),
        );
    let path = dir.join("site.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// `inclino bench` once reported "4096 samples missing": its subscriber was descheduled
/// while the pipeline filled its buffer, and the pipeline dropped results for it at once.
/// A subscriber paused (SIGSTOP) for less than the results grace now loses nothing.
#[test]
fn a_subscriber_paused_briefly_loses_no_result() {
    const SIGSTOP: i32 = 19;
    const SIGCONT: i32 = 18;
    let _serial = serial();
    let dir = scratch();
    let d = dir.path();
    let site_name = unique_site("paused");
    // 64 channels at 10 Hz, 20 times real time: a batch about every 5 ms.
    let site = simulator_site(d, &site_name, 20.0);
    let sub = Proc::spawn(
        "paused subscriber",
        bin()
            .args(["subscribe", "--site", &site_name, "--duration", "30"])
            .args(["--buffer", "2", "--output"])
            .arg(d.join("paused.csv"))
            .arg("--ready-file")
            .arg(d.join("paused.ready")),
    );
    wait_for(&d.join("paused.ready"), Duration::from_secs(20));
    let pipeline = Proc::spawn(
        "pipeline",
        bin()
            .args([
                "run",
                "--quiet",
                "--duration",
                "4",
                "--no-rerun",
                "--config",
            ])
            .arg(&site)
            .arg("--status-json")
            .arg(d.join("status.json")),
    );
    // Three pauses of 60 ms (about 12 batches each, against a buffer of 2).
    std::thread::sleep(Duration::from_millis(1000));
    for _ in 0..3 {
        sub.signal(SIGSTOP);
        std::thread::sleep(Duration::from_millis(60));
        sub.signal(SIGCONT);
        std::thread::sleep(Duration::from_millis(500));
    }
    let (code, out, err) = pipeline.finish(Duration::from_secs(30));
    assert_eq!(code, Some(0), "pipeline: {err}");
    let published: u64 = out
        .lines()
        .find_map(|l| l.trim().strip_prefix("results published"))
        .map(|v| v.trim().parse().unwrap())
        .expect("summary");
    assert!(published > 10_000, "{out}");
    // The status file holds the summary's counters by name (what the soak reads).
    let status: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.join("status.json")).unwrap()).unwrap();
    assert_eq!(status["format"], 1, "{status}");
    assert_eq!(status["counters"]["processed"], published, "{status}");
    assert_eq!(
        status["counters"]["subscriber_batches_dropped"], 0,
        "{status}"
    );
    let gaps: u64 = out
        .lines()
        .find_map(|l| l.trim().strip_prefix("gaps (samples missing)"))
        .and_then(|v| v.split_whitespace().next()?.parse().ok())
        .expect("gaps line");
    assert_eq!(status["counters"]["gaps"], gaps, "{status}");
    assert!(status["health_flagged"]["gap"].is_u64(), "{status}");
    sub.signal(SIGTERM);
    let (code, sub_out, err) = sub.finish(Duration::from_secs(20));
    assert_eq!(code, Some(0), "{err}");
    assert!(sub_out.contains("missed 0 batches"), "{sub_out}");
    assert!(
        sub_out.contains(&format!("received {published} samples")),
        "{sub_out} vs {published}"
    );
}

#[test]
fn a_slow_or_dying_subscriber_disturbs_nobody_and_every_drop_is_counted() {
    let _serial = serial();
    let dir = scratch();
    let d = dir.path();
    let site_name = unique_site("slow");
    // 64 channels at 10 Hz, 20 times real time: 12 800 samples/s for 4 s.
    let site = simulator_site(d, &site_name, 20.0);
    let spawn_sub = |tag: &str, extra: &[&str]| {
        let mut cmd = bin();
        cmd.args([
            "subscribe",
            "--site",
            &site_name,
            "--duration",
            "30",
            "--output",
        ])
        .arg(d.join(format!("{tag}.csv")))
        .arg("--ready-file")
        .arg(d.join(format!("{tag}.ready")))
        .args(extra);
        cmd
    };
    let fast = Proc::spawn(
        "fast subscriber",
        &mut spawn_sub(
            "fast",
            &["--events", d.join("fast-events.csv").to_str().unwrap()],
        ),
    );
    let slow = Proc::spawn(
        "slow subscriber",
        &mut spawn_sub("slow", &["--slow-ms", "1500", "--buffer", "1"]),
    );
    let doomed = Proc::spawn("doomed subscriber", &mut spawn_sub("doomed", &[]));
    for tag in ["fast", "slow", "doomed"] {
        wait_for(&d.join(format!("{tag}.ready")), Duration::from_secs(20));
    }
    let pipeline = Proc::spawn(
        "pipeline",
        bin()
            .args(["run", "--quiet", "--duration", "4", "--config"])
            .arg(&site),
    );
    std::thread::sleep(Duration::from_millis(1500));
    doomed.signal(SIGKILL);
    let _ = doomed.finish(Duration::from_secs(5));
    let (code, out, err) = pipeline.finish(Duration::from_secs(30));
    assert_eq!(code, Some(0), "pipeline: {err}");
    let published: u64 = out
        .lines()
        .find_map(|l| l.trim().strip_prefix("results published"))
        .map(|v| v.trim().parse().unwrap())
        .expect("summary");
    assert!(published > 10_000, "{out}");
    // The slow one could not keep up: the pipeline counted what it dropped for it.
    let dropped: u64 = out
        .lines()
        .find_map(|l| l.trim().strip_prefix("dropped for slow subscribers"))
        .and_then(|v| v.split_whitespace().nth(2).map(|n| n.parse().unwrap()))
        .expect("drop line");
    assert!(dropped > 0, "{out}");
    fast.signal(SIGTERM);
    slow.signal(SIGTERM);
    let (code, fast_out, err) = fast.finish(Duration::from_secs(20));
    assert_eq!(code, Some(0), "{err}");
    // The fast one got every sample, none missed, whatever the others did.
    assert!(
        fast_out.contains(&format!("received {published} samples")),
        "{fast_out} vs {published}"
    );
    assert!(fast_out.contains("missed 0 batches"), "{fast_out}");
    // ... and was told, on the events service, that someone else lost data.
    let events = std::fs::read_to_string(d.join("fast-events.csv")).unwrap();
    assert!(events.contains("subscriber_overflow"), "{events}");
    let (rows_header, rows) = results(&d.join("fast.csv"));
    assert_eq!(rows.len() as u64, published);
    // Said once when it began and again every 10 s of data time, not at every batch (a
    // flood of those once crowded the other events out): nothing else was dropped.
    let t_col = column(&rows_header, "t_s");
    let times: Vec<f64> = rows.iter().map(|r| r[t_col].parse().unwrap()).collect();
    let span_s = times.iter().copied().fold(f64::NEG_INFINITY, f64::max)
        - times.iter().copied().fold(f64::INFINITY, f64::min);
    let overflow_events = events.matches("subscriber_overflow").count();
    assert!(
        (overflow_events as f64) <= span_s / 10.0 + 1.0,
        "{overflow_events} overflow events over {span_s} s of data"
    );
    assert!(out.contains("(dropped 0)"), "no event dropped: {out}");
    // In order: per channel the sequence numbers rise by one (t_s rises with them).
    let t = column(&rows_header, "t_s");
    let mut last: std::collections::HashMap<&str, f64> = Default::default();
    for r in &rows {
        let ts: f64 = r[t].parse().unwrap();
        if let Some(prev) = last.insert(r[0].as_str(), ts) {
            assert!(ts > prev, "channel {} out of order", r[0]);
        }
    }
    let (code, slow_out, err) = slow.finish(Duration::from_secs(20));
    assert_eq!(code, Some(0), "{err}");
    let missed: u64 = slow_out
        .split("missed ")
        .nth(1)
        .and_then(|v| v.split_whitespace().next())
        .map(|n| n.parse().unwrap())
        .unwrap();
    assert!(
        missed > 0,
        "the slow subscriber must see its own losses: {slow_out}"
    );
}

#[test]
fn a_killed_pipeline_leaves_nothing_that_blocks_the_next_one() {
    let _serial = serial();
    let dir = scratch();
    let d = dir.path();
    let site_name = unique_site("stale");
    let site = simulator_site(d, &site_name, 1.0);
    let first = Proc::spawn(
        "first pipeline",
        bin()
            .args(["run", "--quiet", "--config"])
            .arg(&site)
            .arg("--ready-file")
            .arg(d.join("first.ready")),
    );
    wait_for(&d.join("first.ready"), Duration::from_secs(20));
    std::thread::sleep(Duration::from_millis(300));
    let first_node = format!("inclino-pipeline-{}", first.pid());
    first.signal(SIGKILL);
    let _ = first.finish(Duration::from_secs(5));
    // The next one starts, cleans up after the dead one (or finds that another process on
    // this machine already did: every start cleans up), and works on the same services.
    let second = Proc::spawn(
        "second pipeline",
        bin()
            .args(["run", "--quiet", "--duration", "2", "--config"])
            .arg(&site),
    );
    let (code, out, err) = second.finish(Duration::from_secs(30));
    assert_eq!(code, Some(0), "{err}");
    let config = inclino_ipc::iceoryx2::prelude::Config::default();
    let dead = inclino_ipc::dead_node_names(&config);
    assert!(
        !dead.contains(&first_node),
        "the killed pipeline's node is still there: {dead:?}"
    );
    let published: u64 = out
        .lines()
        .find_map(|l| l.trim().strip_prefix("results published"))
        .map(|v| v.trim().parse().unwrap())
        .unwrap();
    assert!(published >= 64 * 10, "{out}");
}

/// The example site with an out-of-process stage after `orientation`, and a raw file with
/// one spike (channel 2, t = 100 s, a3 off by 0.01 g: half a degree of zenith).
fn external_site(dir: &Path, name: &str) -> (PathBuf, PathBuf) {
    let raw = std::fs::read_to_string(repo().join("config/example/raw.csv")).unwrap();
    let mut lines: Vec<String> = raw.lines().map(String::from).collect();
    let spike = lines.iter().position(|l| l.starts_with("2,100,")).unwrap();
    let mut cells: Vec<String> = lines[spike].split(',').map(String::from).collect();
    cells[4] = (cells[4].parse::<f64>().unwrap() + 0.01).to_string();
    lines[spike] = cells.join(",");
    let raw_path = dir.join("raw.csv");
    std::fs::write(&raw_path, lines.join("\n") + "\n").unwrap();
    let site = example_site(dir, name, "400.0");
    let text = std::fs::read_to_string(&site).unwrap();
    let text = text
        .replace(&repo().join("config/example/raw.csv").display().to_string(), &raw_path.display().to_string())
        .replace(
            "[[stages]]\ntype = \"deviation\"",
            "[[stages]]\ntype = \"external\"\nname = \"despike\"\ntimeout_ms = 2000\n\n[[stages]]\ntype = \"deviation\"",
        );
    std::fs::write(&site, text).unwrap();
    (site, raw_path)
}

#[test]
fn an_out_of_process_python_stage_changes_results_and_its_absence_is_flagged() {
    let _serial = serial();
    let dir = scratch();
    let d = dir.path();
    let site_name = unique_site("external");
    let (site, raw) = external_site(d, &site_name);
    let expected = 2400u64;
    let sub = Proc::spawn(
        "subscriber",
        bin()
            .args(["subscribe", "--site", &site_name, "--output"])
            .arg(d.join("live.csv"))
            .args([
                "--count",
                &expected.to_string(),
                "--duration",
                "90",
                "--ready-file",
            ])
            .arg(d.join("sub.ready")),
    );
    wait_for(&d.join("sub.ready"), Duration::from_secs(20));
    let pipeline = Proc::spawn(
        "pipeline",
        bin()
            .args(["run", "--role", "pipeline", "--quiet", "--config"])
            .arg(&site)
            .arg("--ready-file")
            .arg(d.join("pipeline.ready")),
    );
    wait_for(&d.join("pipeline.ready"), Duration::from_secs(20));
    let stage = Proc::spawn(
        "python stage",
        Command::new("python3")
            .arg(repo().join("plugins/python/despike_stage.py"))
            .args(["--site", &site_name, "--ready-file"])
            .arg(d.join("stage.ready")),
    );
    wait_for(&d.join("stage.ready"), Duration::from_secs(20));
    let publisher = Proc::spawn(
        "publisher",
        bin()
            .args([
                "run",
                "--role",
                "publisher",
                "--quiet",
                "--wait-for-subscribers",
                "1",
                "--config",
            ])
            .arg(&site),
    );
    let (code, _, err) = publisher.finish(Duration::from_secs(60));
    assert_eq!(code, Some(0), "publisher: {err}");
    let (code, out, err) = sub.finish(Duration::from_secs(90));
    assert_eq!(code, Some(0), "subscriber: {err}");
    assert!(
        out.contains(&format!("received {expected} samples")),
        "{out}"
    );
    pipeline.signal(SIGTERM);
    let (code, _, err) = pipeline.finish(Duration::from_secs(20));
    assert_eq!(code, Some(0), "pipeline: {err}");
    drop(stage);

    let run = inclino(
        d,
        &[
            "process",
            "--config",
            site.to_str().unwrap(),
            "--input",
            raw.to_str().unwrap(),
            "--output",
            "process.csv",
        ],
    );
    assert!(run.ok(), "{}", run.stderr);
    let (lh, lrows) = results(&d.join("live.csv"));
    let (ph, prows) = results(&d.join("process.csv"));
    assert_eq!(lrows.len(), prows.len());
    let (lf, pf, lz) = (
        column(&lh, "flags"),
        column(&ph, "flags"),
        column(&lh, "zenith_deg"),
    );
    let mut spikes = 0;
    for (l, p) in lrows.iter().zip(&prows) {
        // Live, the stage answered every batch.
        assert!(!l[lf].contains("external_missed"), "{l:?}");
        // `process` here has no Python stage attached: every sample says so.
        assert!(p[pf].contains("external_missed"), "{p:?}");
        if l[lf].contains("invalid_input") && !p[pf].contains("invalid_input") {
            spikes += 1;
            assert_eq!(
                (l[0].as_str(), l[1].parse::<f64>().unwrap()),
                ("2", 100.0),
                "only the injected spike"
            );
            assert_eq!(l[lz], "");
        } else {
            assert!(
                same_number(&l[lz], &p[column(&ph, "zenith_deg")]),
                "{l:?} vs {p:?}"
            );
        }
    }
    assert_eq!(spikes, 1);
}

/// Two pipeline workers (each on its half of the channels) give every sample exactly
/// once, each channel in order, equal bit for bit to `inclino process`.
#[test]
fn two_pipeline_workers_match_process_bit_for_bit_channel_by_channel() {
    let _serial = serial();
    let dir = scratch();
    let d = dir.path();
    let site_name = unique_site("workers");
    // Gentler than the other tests' 400: two workers and the source share the cores, and a
    // worker stalled beyond the raw grace (0.5 s, under load) would miss a batch.
    let site = example_site(d, &site_name, "100.0");
    let expected = 2400u64;
    let sub = Proc::spawn(
        "subscriber",
        bin()
            .args(["subscribe", "--site", &site_name, "--output"])
            .arg(d.join("sub.csv"))
            .args(["--count", &expected.to_string(), "--duration", "60"])
            .arg("--ready-file")
            .arg(d.join("sub.ready")),
    );
    wait_for(&d.join("sub.ready"), Duration::from_secs(20));
    let run = Proc::spawn(
        "run",
        bin()
            .args(["run", "--quiet", "--workers", "2", "--config"])
            .arg(&site),
    );
    let (code, out, err) = run.finish(Duration::from_secs(60));
    assert_eq!(code, Some(0), "run: {err}");
    assert!(
        out.contains(&format!("results published          {expected}")),
        "{out}"
    );
    let (code, out, err) = sub.finish(Duration::from_secs(60));
    assert_eq!(code, Some(0), "subscriber: {err}");
    assert!(out.contains("missed 0 batches"), "{out}");
    let processed = inclino(
        d,
        &[
            "process",
            "--config",
            site.to_str().unwrap(),
            "--input",
            repo().join("config/example/raw.csv").to_str().unwrap(),
            "--output",
            "process.csv",
        ],
    );
    assert!(processed.ok(), "{}", processed.stderr);
    let (ph, prows) = results(&d.join("process.csv"));
    let (sh, srows) = results(&d.join("sub.csv"));
    assert_eq!(srows.len(), prows.len(), "every sample once");
    // Per channel, in the order each arrived: the workers interleave channels freely.
    let by_channel = |h: &[String], rows: &[Vec<String>]| {
        let mut m: std::collections::BTreeMap<String, Vec<Vec<String>>> = Default::default();
        let c = column(h, "channel");
        for r in rows {
            m.entry(r[c].clone()).or_default().push(r.clone());
        }
        m
    };
    let (p, s) = (by_channel(&ph, &prows), by_channel(&sh, &srows));
    assert_eq!(p.keys().collect::<Vec<_>>(), s.keys().collect::<Vec<_>>());
    for (channel, prow) in &p {
        let srow = &s[channel];
        assert_eq!(srow.len(), prow.len(), "channel {channel}");
        for (i, (a, b)) in srow.iter().zip(prow).enumerate() {
            for n in ["t_s", "zenith_deg", "azimuth_deg", "tilt1_deg", "dip_deg"] {
                let (x, y) = (&a[column(&sh, n)], &b[column(&ph, n)]);
                assert!(
                    same_number(x, y),
                    "channel {channel} row {i} {n}: {x} vs {y}"
                );
            }
            assert_eq!(a[column(&sh, "flags")], b[column(&ph, "flags")]);
        }
    }
}

/// The number after `label` in a run's summary.
pub(crate) fn summary_number(summary: &str, label: &str) -> u64 {
    summary
        .lines()
        .find_map(|l| l.trim().strip_prefix(label))
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no `{label}` in:\n{summary}"))
}

/// The raw publisher killed with SIGKILL mid-stream and started again: its sequence
/// numbers begin again while time goes on, so the pipeline takes the new stream (one
/// `source_restart` event a channel, the first sample after the pause flagged `gap`)
/// instead of dropping it as duplicates; every sample it received reaches the subscriber
/// once, each channel's time increasing.
#[test]
fn a_publisher_killed_and_restarted_mid_stream_is_a_new_stream_not_duplicates() {
    let _serial = serial();
    let dir = scratch();
    let d = dir.path();
    let name = unique_site("restart");
    let site = simulator_site(d, &name, 1.0);
    let sub = Proc::spawn(
        "subscriber",
        bin()
            .args(["subscribe", "--site", &name, "--duration", "60", "--output"])
            .arg(d.join("sub.csv"))
            .arg("--events")
            .arg(d.join("events.csv"))
            .arg("--ready-file")
            .arg(d.join("sub.ready")),
    );
    wait_for(&d.join("sub.ready"), Duration::from_secs(20));
    let pipeline = Proc::spawn(
        "pipeline",
        bin()
            .args(["run", "--role", "pipeline", "--quiet", "--config"])
            .arg(&site)
            .arg("--ready-file")
            .arg(d.join("pipeline.ready")),
    );
    wait_for(&d.join("pipeline.ready"), Duration::from_secs(20));
    let publish = || {
        let mut c = bin();
        c.args([
            "run",
            "--role",
            "publisher",
            "--quiet",
            "--wait-for-subscribers",
            "1",
        ])
        .args(["--duration", "3", "--config"])
        .arg(&site);
        c
    };
    let first = Proc::spawn("first publisher", &mut publish());
    std::thread::sleep(Duration::from_millis(2500));
    first.signal(SIGKILL);
    let _ = first.finish(Duration::from_secs(10));
    // Longer than the health stage's horizon (20 steps of 0.1 s): the whole site is
    // silent that long, which is not every channel vanishing.
    std::thread::sleep(Duration::from_millis(3000));
    let second = Proc::spawn("second publisher", &mut publish());
    let (code, out, err) = second.finish(Duration::from_secs(30));
    assert_eq!(code, Some(0), "second publisher: {err}");
    let second_published = summary_number(&out, "raw samples published");
    std::thread::sleep(Duration::from_millis(500));
    pipeline.signal(SIGTERM);
    let (code, summary, err) = pipeline.finish(Duration::from_secs(20));
    assert_eq!(code, Some(0), "pipeline: {err}");
    sub.signal(SIGTERM);
    let (code, _, err) = sub.finish(Duration::from_secs(20));
    assert_eq!(code, Some(0), "subscriber: {err}");

    let received = summary_number(&summary, "raw samples received");
    let published = summary_number(&summary, "results published");
    assert_eq!(
        summary_number(&summary, "duplicates dropped"),
        0,
        "{summary}"
    );
    assert_eq!(
        summary_number(&summary, "source restarts (channels)"),
        64,
        "{summary}"
    );
    assert_eq!(received, published, "{summary}");
    assert!(received > second_published, "{summary}");
    let (h, rows) = results(&d.join("sub.csv"));
    assert_eq!(
        rows.len() as u64,
        published,
        "the subscriber got every result"
    );
    let (c, t, f) = (
        column(&h, "channel"),
        column(&h, "t_s"),
        column(&h, "flags"),
    );
    let mut last: std::collections::HashMap<&str, f64> = Default::default();
    let mut gaps = 0;
    for r in &rows {
        let t_s: f64 = r[t].parse().unwrap();
        if let Some(prev) = last.insert(&r[c], t_s) {
            assert!(t_s > prev, "channel {}: time {t_s} after {prev}", r[c]);
        }
        gaps += usize::from(r[f].split('|').any(|w| w == "gap"));
    }
    assert_eq!(last.len(), 64);
    assert!(gaps >= 64, "the pause is flagged once a channel: {gaps}");
    let events = std::fs::read_to_string(d.join("events.csv")).unwrap();
    assert_eq!(events.matches("source_restart").count(), 64, "{events}");
    assert_eq!(events.matches("channel_vanished").count(), 0, "{events}");
    assert!(
        summary.contains("unhealthy channels now     0"),
        "{summary}"
    );
}
