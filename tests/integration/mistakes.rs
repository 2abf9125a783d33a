//! What operators do by mistake (docs/operating-mistakes.md): each test is one mistake,
//! made through the real binary, and what inclino must do about it.

#[cfg(feature = "rerun")]
use std::net::TcpListener;
use std::time::Duration;

use crate::common::{inclino, put, read_results, repo, scratch};
#[cfg(feature = "rerun")]
use crate::live::SIGTERM;
use crate::live::{Proc, bin, serial, simulator_site, unique_site, wait_for};

/// A generous bound for "ends within a few seconds of its stop" on a loaded machine;
/// before the fix these processes did not end at all.
pub(crate) const STOP_BOUND: Duration = Duration::from_secs(90);

/// `run --connect` to an address nobody answers on (refused), and to a listener that
/// accepts and never speaks: the run ends after its duration, says while it runs that the
/// viewer does not answer, and says at the end what it could not deliver.
#[cfg(feature = "rerun")] // a Rerun viewer's address
#[test]
fn run_with_connect_to_a_dead_viewer_stops_at_its_duration_and_says_what_it_did_not_deliver() {
    let _serial = serial();
    let dir = scratch();
    // Nothing listens on a port we bound and released; a silent listener keeps its port.
    let silent = TcpListener::bind("127.0.0.1:0").unwrap();
    let refused = {
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap().port()
    };
    for (what, port, said) in [
        ("refused", refused, "has not answered"),
        (
            "silent",
            silent.local_addr().unwrap().port(),
            "accepted the connection but has not taken data",
        ),
    ] {
        let site = simulator_site(dir.path(), &unique_site("deadview"), 1.0);
        let url = format!("rerun+http://127.0.0.1:{port}/proxy");
        let p = Proc::spawn(
            "run --connect",
            bin().args([
                "run",
                "--config",
                site.to_str().unwrap(),
                "--duration",
                "8",
                "--quiet",
                "--connect",
                &url,
            ]),
        );
        let (code, stdout, stderr) = p.finish(STOP_BOUND);
        assert_eq!(code, Some(0), "{what}: {stderr}");
        assert!(
            stderr.contains(&format!("{url} {said}")),
            "{what}: nothing said about the connection while running: {stderr}"
        );
        let undelivered = stdout
            .lines()
            .find(|l| l.contains("NOT DELIVERED"))
            .unwrap_or_else(|| panic!("{what}: no NOT DELIVERED line: {stdout}"));
        assert!(undelivered.contains(&url), "{what}: {undelivered}");
        // The pipeline itself ran: its results went to the shared memory.
        assert!(stdout.contains("received"), "{what}: {stdout}");
    }
    drop(silent);
}

/// The same with SIGTERM instead of a duration (systemd's stop), for `run` and `view`.
#[cfg(feature = "rerun")] // a Rerun viewer's address
#[test]
fn sigterm_stops_run_and_view_connected_to_a_dead_viewer() {
    let _serial = serial();
    let dir = scratch();
    let port = {
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap().port()
    };
    let url = format!("rerun+http://127.0.0.1:{port}/proxy");
    let name = unique_site("deadterm");
    let site = simulator_site(dir.path(), &name, 1.0);
    let ready = dir.path().join("run.ready");
    let run = Proc::spawn(
        "run --connect (SIGTERM)",
        bin().args([
            "run",
            "--config",
            site.to_str().unwrap(),
            "--quiet",
            "--ready-file",
            ready.to_str().unwrap(),
            "--connect",
            &url,
        ]),
    );
    wait_for(&ready, Duration::from_secs(60));
    let view_ready = dir.path().join("view.ready");
    let view = Proc::spawn(
        "view --connect (SIGTERM)",
        bin().args([
            "view",
            "--site",
            &name,
            "--ready-file",
            view_ready.to_str().unwrap(),
            "--connect",
            &url,
        ]),
    );
    wait_for(&view_ready, Duration::from_secs(60));
    // Long enough for the SDK's queue to fill, which is what blocked the stop.
    std::thread::sleep(Duration::from_secs(4));
    view.signal(SIGTERM);
    let (code, stdout, stderr) = view.finish(STOP_BOUND);
    assert_eq!(code, Some(0), "view: {stderr}");
    assert!(stdout.contains("NOT DELIVERED"), "view: {stdout}\n{stderr}");
    run.signal(SIGTERM);
    let (code, stdout, stderr) = run.finish(STOP_BOUND);
    assert_eq!(code, Some(0), "run: {stderr}");
    assert!(stdout.contains("NOT DELIVERED"), "run: {stdout}\n{stderr}");
}

/// A second `inclino run` on a running site is refused by name, with the first one's pid;
/// the first is undisturbed; once it ends (even by SIGKILL) the site is free again.
#[test]
fn a_second_run_on_a_running_site_is_refused() {
    let _serial = serial();
    let dir = scratch();
    let name = unique_site("twice");
    let site = simulator_site(dir.path(), &name, 1.0);
    let ready = dir.path().join("first.ready");
    let first = Proc::spawn(
        "first run",
        bin().args([
            "run",
            "--config",
            site.to_str().unwrap(),
            "--quiet",
            "--no-rerun",
            "--ready-file",
            ready.to_str().unwrap(),
        ]),
    );
    wait_for(&ready, Duration::from_secs(60));
    let second = inclino(
        dir.path(),
        &[
            "run",
            "--config",
            site.to_str().unwrap(),
            "--duration",
            "4",
            "--quiet",
            "--no-rerun",
        ],
    );
    crate::common::assert_refused(
        &second,
        &[
            &format!("site `{name}` is already running"),
            &format!("pid {}", first.pid()),
        ],
        None,
    );
    // A second publisher alone, and a second pipeline alone, are refused too.
    for role in ["publisher", "pipeline"] {
        let r = inclino(
            dir.path(),
            &[
                "run",
                "--config",
                site.to_str().unwrap(),
                "--role",
                role,
                "--duration",
                "2",
                "--quiet",
            ],
        );
        crate::common::assert_refused(&r, &["is already running"], None);
    }
    first.signal(crate::live::SIGKILL);
    let _ = first.finish(STOP_BOUND);
    let again = inclino(
        dir.path(),
        &[
            "run",
            "--config",
            site.to_str().unwrap(),
            "--duration",
            "2",
            "--quiet",
            "--no-rerun",
        ],
    );
    assert!(again.ok(), "after the first died: {}", again.stderr);
    // The run that had the site alone saw one stream: no source restarts.
    assert!(
        again.stdout.contains("received"),
        "{}\n{}",
        again.stdout,
        again.stderr
    );
}

/// Results rows by (channel, t_s).
type ByKey = std::collections::BTreeMap<(u32, String), Vec<String>>;

/// Runs `process` on the example site; returns the run and the results by (channel, t_s).
fn process_example(
    dir: &std::path::Path,
    input: &std::path::Path,
    tag: &str,
) -> (crate::common::Run, Vec<String>, ByKey) {
    let out = dir.join(format!("{tag}-results.csv"));
    let events = dir.join(format!("{tag}-events.csv"));
    let run = inclino(
        dir,
        &[
            "process",
            "--config",
            repo().join("config/example/site.toml").to_str().unwrap(),
            "--input",
            input.to_str().unwrap(),
            "--output",
            out.to_str().unwrap(),
            "--events",
            events.to_str().unwrap(),
        ],
    );
    assert!(run.ok(), "{tag}: {}", run.stderr);
    let (header, rows) = read_results(&out);
    let by_key = rows
        .into_iter()
        .map(|r| ((r[0].parse().unwrap(), r[1].clone()), r))
        .collect();
    (run, header, by_key)
}

/// The example's raw CSV sorted by channel (all of channel 1, then 2, ...: what
/// concatenated per-logger exports look like) gives the same results as the file in time
/// order, but for one `channel_appeared` on the first sample of each later channel (its
/// silence before it could not be known to end until it did), not a flood.
#[test]
fn a_raw_csv_sorted_by_channel_gives_the_results_of_the_time_ordered_file() {
    let dir = scratch();
    let original = repo().join("config/example/raw.csv");
    let text = std::fs::read_to_string(&original).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    let mut rows: Vec<&str> = lines.collect();
    // Stable: each channel's rows keep their order.
    rows.sort_by_key(|l| l.split(',').next().unwrap().parse::<u32>().unwrap());
    let blocks = put(
        dir.path(),
        "blocks.csv",
        &format!("{header}\n{}\n", rows.join("\n")),
    );
    let (_, h, ordered) = process_example(dir.path(), &original, "ordered");
    let (run, _, sorted) = process_example(dir.path(), &blocks, "blocks");
    let channels = ordered
        .keys()
        .map(|k| k.0)
        .collect::<std::collections::BTreeSet<_>>();
    let flags = h.iter().position(|c| c == "flags").unwrap();
    let mut appeared = 0;
    assert_eq!(ordered.len(), sorted.len());
    for (key, a) in &ordered {
        let b = &sorted[key];
        for (k, (x, y)) in a.iter().zip(b).enumerate() {
            if k == flags && x != y {
                let without: Vec<&str> = y
                    .split(|c: char| !(c.is_alphanumeric() || c == '_'))
                    .filter(|w| !w.is_empty() && *w != "channel_appeared")
                    .collect();
                let before: Vec<&str> = x
                    .split(|c: char| !(c.is_alphanumeric() || c == '_'))
                    .filter(|w| !w.is_empty())
                    .collect();
                assert_eq!(before, without, "{key:?}: flags {x} vs {y}");
                appeared += 1;
            } else {
                assert_eq!(x, y, "{key:?}: column {}", h[k]);
            }
        }
    }
    assert!(
        appeared < channels.len(),
        "{appeared} samples flagged channel_appeared for {} channels:\n{}",
        channels.len(),
        run.stdout
    );
    let vanished = crate::live::summary_number(
        &run.stdout.replace(", ", "\n").replace("events: ", "\n"),
        "channel_vanished",
    );
    assert!(
        (vanished as usize) < channels.len(),
        "{vanished} channel_vanished events:\n{}",
        run.stdout
    );
}

/// Outputs that would destroy an input, or each other, are refused by option name before
/// anything is written; the input is untouched.
#[test]
fn an_output_that_is_an_input_or_another_output_is_refused() {
    let dir = scratch();
    let d = dir.path();
    let raw = d.join("raw.csv");
    std::fs::copy(repo().join("config/example/raw.csv"), &raw).unwrap();
    let before = std::fs::read(&raw).unwrap();
    let site = repo().join("config/example/site.toml");
    let site = site.to_str().unwrap();
    // The same path, another spelling of it, and a hard link to it.
    std::fs::create_dir(d.join("sub")).unwrap();
    std::fs::hard_link(&raw, d.join("link.csv")).unwrap();
    for output in ["raw.csv", "sub/../raw.csv", "link.csv"] {
        let r = inclino(
            d,
            &[
                "process", "--config", site, "--input", "raw.csv", "--output", output,
            ],
        );
        crate::common::assert_refused(&r, &["--output", "is the same file as --input"], None);
        assert_eq!(
            std::fs::read(&raw).unwrap(),
            before,
            "{output}: input changed"
        );
    }
    // baseline: its file is not written over the raw data.
    let r = inclino(
        d,
        &[
            "baseline",
            "--config",
            site,
            "--input",
            "raw.csv",
            "--start",
            "0",
            "--duration",
            "10",
            "--output",
            "raw.csv",
        ],
    );
    crate::common::assert_refused(&r, &["--output raw.csv is the same file as --input"], None);
    assert_eq!(
        std::fs::read(&raw).unwrap(),
        before,
        "baseline: input changed"
    );
    // --output X --events X: one message, no X.
    let r = inclino(
        d,
        &[
            "process", "--config", site, "--input", "raw.csv", "--output", "x.csv", "--events",
            "x.csv",
        ],
    );
    crate::common::assert_refused(
        &r,
        &["--events x.csv and --output x.csv are the same file"],
        Some(&d.join("x.csv")),
    );
    // calibrate: the measurement CSV is not overwritten with TOML.
    let positions = put(
        d,
        "sw.csv",
        "position,a1,a2,a3\n1,1,0,0\n2,-1,0,0\n3,0,1,0\n4,0,-1,0\n5,0,0,1\n6,0,0,-1\n",
    );
    let kept = std::fs::read(&positions).unwrap();
    let r = inclino(
        d,
        &[
            "calibrate",
            "rotary",
            "--sensor",
            "accelerometer",
            "--input",
            "sw.csv",
            "--output",
            "sw.csv",
        ],
    );
    crate::common::assert_refused(
        &r,
        &["--output sw.csv is the same file as --input sw.csv"],
        None,
    );
    assert_eq!(std::fs::read(&positions).unwrap(), kept);
}

/// `import`: a bad row leaves no folder; the same file twice into one archive is refused;
/// times out of order within a channel are refused as `process` refuses them.
#[test]
fn import_leaves_nothing_after_a_bad_row_refuses_a_second_import_and_times_out_of_order() {
    let dir = scratch();
    let d = dir.path();
    let bad = put(
        d,
        "bad.csv",
        "channel,t_s,a1,a2,a3\n1,0,0,0,1\n1,1,0,zero,1\n",
    );
    let r = inclino(d, &["import", "--input", "bad.csv", "--output", "arch-bad"]);
    crate::common::assert_refused(&r, &["bad.csv", "3"], None);
    assert!(!d.join("arch-bad").exists(), "an empty folder was left");
    drop(bad);

    let unordered = put(
        d,
        "unordered.csv",
        "channel,t_s,a1,a2,a3\n1,0,0,0,1\n2,0,0,0,1\n1,2,0,0,1\n1,1,0,0,1\n",
    );
    let p = inclino(
        d,
        &[
            "process",
            "--config",
            repo().join("config/example/site.toml").to_str().unwrap(),
            "--input",
            "unordered.csv",
            "--output",
            "u.csv",
        ],
    );
    assert!(!p.ok(), "process takes times out of order: {}", p.stdout);
    let r = inclino(
        d,
        &["import", "--input", "unordered.csv", "--output", "arch-u"],
    );
    crate::common::assert_refused(
        &r,
        &[
            "unordered.csv:5",
            "channel 1",
            "time must increase within a channel",
        ],
        None,
    );
    assert!(!d.join("arch-u").exists());
    drop(unordered);

    let good = d.join("good.csv");
    std::fs::copy(repo().join("config/example/raw.csv"), &good).unwrap();
    let first = inclino(d, &["import", "--input", "good.csv", "--output", "arch"]);
    assert!(first.ok(), "{}", first.stderr);
    let files = || {
        std::fs::read_dir(d.join("arch"))
            .unwrap()
            .filter_map(|e| {
                let n = e.unwrap().file_name().to_string_lossy().into_owned();
                n.ends_with(".arrow").then_some(n)
            })
            .count()
    };
    let n = files();
    // The same content under another name is the same file.
    std::fs::copy(&good, d.join("again.csv")).unwrap();
    for input in ["good.csv", "again.csv"] {
        let r = inclino(d, &["import", "--input", input, "--output", "arch"]);
        crate::common::assert_refused(&r, &["already imported into arch"], None);
    }
    assert_eq!(files(), n, "a refused import wrote files");
}

/// The Python subscriber, started before anything runs, waits politely; then on a run with
/// every fault injected it writes the results CSV and the events CSV of `inclino
/// subscribe`, byte for byte: every column, every flag (those past bit 7 included), every
/// event.
#[test]
fn the_python_subscriber_writes_what_inclino_subscribe_writes_on_a_faulted_run() {
    let _serial = serial();
    let dir = scratch();
    let d = dir.path();
    let name = unique_site("pysub");
    let faults = "\n[source.faults]\nseed = 3\ninvalid_per_h = 60.0\nspike_per_h = 60.0\nsaturation_per_h = 60.0\nstuck_per_h = 60.0\ndropout_per_h = 60.0\nvanish_per_h = 30.0\nvanish_s = 3.0\ntime_backwards_per_h = 60.0\n";
    let site = simulator_site(d, &name, 1.0);
    let text = std::fs::read_to_string(&site).unwrap();
    std::fs::write(&site, format!("{text}{faults}")).unwrap();
    let python = Proc::spawn(
        "python subscriber",
        std::process::Command::new("python3")
            .arg(repo().join("plugins/python/subscribe.py"))
            .args(["--site", &name, "--output"])
            .arg(d.join("python.csv"))
            .arg("--events")
            .arg(d.join("python-events.csv"))
            .args(["--duration", "50", "--ready-file"])
            .arg(d.join("python.ready")),
    );
    // Nothing runs yet: it waits (and says so) instead of dying.
    std::thread::sleep(Duration::from_secs(3));
    assert!(!d.join("python.ready").exists());
    let rust = Proc::spawn(
        "inclino subscribe",
        bin()
            .args(["subscribe", "--site", &name, "--output"])
            .arg(d.join("rust.csv"))
            .arg("--events")
            .arg(d.join("rust-events.csv"))
            .args(["--duration", "50", "--ready-file"])
            .arg(d.join("rust.ready")),
    );
    wait_for(&d.join("rust.ready"), Duration::from_secs(60));
    wait_for(&d.join("python.ready"), Duration::from_secs(60));
    let run = inclino(
        d,
        &[
            "run",
            "--config",
            site.to_str().unwrap(),
            "--duration",
            "15",
            "--no-rerun",
            "--quiet",
        ],
    );
    assert!(run.ok(), "{}", run.stderr);
    let (code, py_out, py_err) = python.finish(STOP_BOUND);
    assert_eq!(code, Some(0), "python: {py_err}");
    assert!(
        py_err.contains("waiting for it") && !py_err.contains("Traceback"),
        "{py_err}"
    );
    let (code, rust_out, rust_err) = rust.finish(STOP_BOUND);
    assert_eq!(code, Some(0), "rust: {rust_err}");
    assert!(
        py_out.contains("missed 0 batches"),
        "python lost batches: {py_out}"
    );
    assert!(
        rust_out.contains("missed 0 batches"),
        "rust lost batches: {rust_out}"
    );
    let published = crate::live::summary_number(&run.stdout, "results published");
    let rust_csv = std::fs::read_to_string(d.join("rust.csv")).unwrap();
    let py_csv = std::fs::read_to_string(d.join("python.csv")).unwrap();
    assert_eq!(
        rust_csv.lines().count() as u64 - 1,
        published,
        "the Rust subscriber did not get the whole run"
    );
    let (header, _) = read_results(&d.join("rust.csv"));
    assert_eq!(header.len(), inclino::schema::SUBSCRIBE_COLUMNS.len());
    for (k, (r, p)) in rust_csv.lines().zip(py_csv.lines()).enumerate() {
        assert_eq!(r, p, "line {}", k + 1);
    }
    assert_eq!(rust_csv.lines().count(), py_csv.lines().count());
    // The run had the faults whose flags the old Python list dropped.
    for word in [
        "saturated",
        "stuck",
        "spike",
        "time_backwards",
        "channel_appeared",
    ] {
        assert!(
            rust_csv.lines().skip(1).any(|l| l.contains(word)),
            "no `{word}` in the run; faults injected:\n{}",
            run.stdout
        );
    }
    let rust_events = std::fs::read_to_string(d.join("rust-events.csv")).unwrap();
    let py_events = std::fs::read_to_string(d.join("python-events.csv")).unwrap();
    assert!(rust_events.lines().count() > 10, "{rust_events}");
    assert_eq!(rust_events, py_events);
}
