//! The Rerun sink through the real binary and the official Rerun tools of the crate's
//! version (rerun-sdk 0.36.3 from scripts/requirements.txt): `inclino run --rrd` (the sink
//! on its own thread) and `inclino view` (its own process) record a live run of the
//! default site; `rerun rrd verify` accepts both files, and the rows read back with the
//! SDK's reader (scripts/rrd_read.py) equal what `inclino subscribe` and `inclino record`
//! received from the same run, bit for bit, with the decimated view's points, envelopes
//! and flags equal to the intervals of the subscriber's rows. Also: `--connect` to a real
//! Rerun gRPC server, `inclino run` with no arguments, and refused bad input.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use serde_json::Value;

use crate::common::{assert_refused, inclino, put, repo, scratch};
use crate::live::{Proc, SIGTERM, bin, column, results, serial, unique_site, wait_for};

/// A child process: stopped with SIGINT, then killed if it is still there.
struct Server(std::process::Child);

impl Server {
    fn stop(&mut self, limit: Duration) {
        let start = std::time::Instant::now();
        // kill(1), not libc: no `unsafe` outside iceoryx2's payloads.
        let _ = std::process::Command::new("kill")
            .args(["-INT", &self.0.id().to_string()])
            .status();
        while start.elapsed() < limit {
            if self.0.try_wait().unwrap().is_some() {
                return;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The rerun CLI binary of the rerun-sdk package (not its Python wrapper, which does not
/// pass signals on).
fn rerun_cli() -> PathBuf {
    let out = Command::new("python3")
        .args([
            "-c",
            "import os, rerun_cli; print(os.path.join(os.path.dirname(rerun_cli.__file__), 'rerun'))",
        ])
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "rerun-sdk is not installed (pip install -r scripts/requirements.txt): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    PathBuf::from(String::from_utf8_lossy(&out.stdout).trim())
}

fn rerun(args: &[&str]) -> Command {
    let mut c = Command::new(rerun_cli());
    c.args(args).env("RERUN_ANALYTICS", "off");
    c
}

/// `rerun rrd verify FILE` passes.
pub(crate) fn verify(path: &Path) {
    let out = rerun(&["rrd", "verify"]).arg(path).output().unwrap();
    assert!(
        out.status.success(),
        "rerun rrd verify {}: {}{}",
        path.display(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// One row of one chunk, as scripts/rrd_read.py prints it.
#[derive(Debug, Clone)]
pub(crate) struct RrdRow {
    pub(crate) entity: String,
    pub(crate) time_ns: Option<i64>,
    pub(crate) components: serde_json::Map<String, Value>,
}

pub(crate) fn read_rrd(path: &Path, extra: &[&str]) -> Vec<RrdRow> {
    let out = Command::new("python3")
        .arg(repo().join("scripts/rrd_read.py"))
        .arg(path)
        .args(extra)
        .env("RERUN_ANALYTICS", "off")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "rrd_read.py {}: {}",
        path.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| {
            let v: Value = serde_json::from_str(l).unwrap();
            RrdRow {
                entity: v["entity"].as_str().unwrap().to_string(),
                time_ns: v["time_ns"].as_i64(),
                components: v["components"].as_object().unwrap().clone(),
            }
        })
        .collect()
}

/// Every timed row of `entity`: time (ns) -> its scalars (None for NaN).
pub(crate) fn scalars(rows: &[RrdRow], entity: &str) -> BTreeMap<i64, Vec<Option<f64>>> {
    let mut out = BTreeMap::new();
    for r in rows.iter().filter(|r| r.entity == entity) {
        let (Some(t), Some(v)) = (r.time_ns, r.components.get("Scalars:scalars")) else {
            continue;
        };
        let values = v.as_array().unwrap().iter().map(Value::as_f64).collect();
        assert!(out.insert(t, values).is_none(), "{entity}: two rows at {t}");
    }
    out
}

/// The static value of a component of an entity.
fn static_component<'a>(rows: &'a [RrdRow], entity: &str, component: &str) -> &'a Value {
    rows.iter()
        .filter(|r| r.entity == entity && r.time_ns.is_none())
        .filter_map(|r| r.components.get(component))
        .next_back()
        .unwrap_or_else(|| panic!("no static {component} at {entity}"))
}

pub(crate) fn text_logs(
    rows: &[RrdRow],
    prefix: &str,
) -> Vec<(String, Option<i64>, String, String)> {
    rows.iter()
        .filter(|r| r.entity.starts_with(prefix))
        .filter_map(|r| {
            let text = r.components.get("TextLog:text")?.as_array()?[0].as_str()?;
            let level = r.components.get("TextLog:level")?.as_array()?[0].as_str()?;
            Some((
                r.entity.clone(),
                r.time_ns,
                text.to_string(),
                level.to_string(),
            ))
        })
        .collect()
}

/// The timeline's time of a sample, as the sink computes it.
fn ns(t_s: f64) -> i64 {
    (1e9 * t_s).round() as i64
}

fn number(cell: &str) -> Option<f64> {
    (!cell.is_empty()).then(|| cell.parse().unwrap())
}

/// The embedded default site under a test's own name, its sensors from config/default,
/// 10 times real time (6400 samples/s: a loaded 2-core machine keeps up), a crane early enough (and a detector that learns quickly enough)
/// for anomaly events within the run, and a `[rerun]` table.
fn default_site(dir: &Path, file: &str, name: &str, rerun_table: &str) -> PathBuf {
    let text = inclino::site::DEFAULT_SITE
        .replace("name = \"default\"", &format!("name = \"{name}\""))
        .replace("speed = 1.0", "speed = 10.0")
        .replace("start_s = 30.0", "start_s = 15.0")
        .replace(
            "sensor = \"default/",
            &format!("sensor = \"{}/config/default/", repo().display()),
        )
        .replace("reference_samples = 200", "reference_samples = 100");
    let text = match text.find("\n[rerun]") {
        // Replace the shipped table with the test's.
        Some(at) => {
            let end = text[at + 1..]
                .find("\n[")
                .map_or(text.len(), |e| at + 1 + e);
            format!("{}\n{rerun_table}\n{}", &text[..at], &text[end..])
        }
        None => format!("{text}\n{rerun_table}\n"),
    };
    put(dir, file, &text)
}

const QUANTITIES: [(&str, &str); 7] = [
    ("zenith_deg", "zenith_deg"),
    ("azimuth_deg", "azimuth_deg"),
    ("tilt1_deg", "tilt1_deg"),
    ("tilt2_deg", "tilt2_deg"),
    ("gravity_g", "gravity"),
    ("field_nt", "field_nt"),
    ("dip_deg", "dip_deg"),
];

/// Channels whose every value is compared (the corners and the middle of the 8 x 8 grid).
const SAMPLED: [u32; 5] = [1, 8, 29, 57, 64];

// Long: one scenario with real processes and files, run once, each check beside the step it
// checks (split, the steps would pass their state through arguments).
#[test]
fn a_recording_holds_what_the_pipeline_published_and_the_rerun_tools_read_it_back() {
    let _serial = serial();
    let dir = scratch();
    let d = dir.path();
    let name = unique_site("rerun");
    // The sink thread keeps every sample; the view process decimates to 2 Hz (5 samples).
    let run_site = default_site(
        d,
        "run.toml",
        &name,
        "[rerun]\ndisplay_rate_hz = 0.0\nsend_interval_s = 0.5",
    );
    let view_site = default_site(
        d,
        "view.toml",
        &name,
        "[rerun]\ndisplay_rate_hz = 2.0\ndetail_channels = [1, 29]",
    );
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
    let rec = Proc::spawn(
        "recorder",
        bin()
            .args(["record", "--site", &name, "--duration", "60", "--output"])
            .arg(d.join("archive"))
            .arg("--ready-file")
            .arg(d.join("rec.ready")),
    );
    let view = Proc::spawn(
        "view",
        bin()
            .args(["view", "--config"])
            .arg(&view_site)
            .arg("--rrd")
            .arg(d.join("view.rrd"))
            .arg("--ready-file")
            .arg(d.join("view.ready")),
    );
    for r in ["sub.ready", "rec.ready", "view.ready"] {
        wait_for(&d.join(r), Duration::from_secs(30));
    }
    let run = Proc::spawn(
        "run",
        bin()
            .args(["run", "--quiet", "--duration", "5", "--config"])
            .arg(&run_site)
            .arg("--rrd")
            .arg(d.join("run.rrd")),
    );
    let (code, out, err) = run.finish(Duration::from_secs(60));
    assert_eq!(code, Some(0), "run: {err}");
    let published: usize = out
        .lines()
        .find_map(|l| l.trim().strip_prefix("results published"))
        .map(|v| v.trim().parse().unwrap())
        .expect("summary");
    assert!(published >= 64 * 200, "{out}");
    assert!(
        out.contains(&format!("rerun: samples received     {published} in")),
        "the sink thread took every result: {out}"
    );
    assert!(
        out.contains("rerun: missed               0 batches, 0 samples; 0 samples without a time"),
        "{out}"
    );
    for p in [&sub, &rec, &view] {
        p.signal(SIGTERM);
    }
    let (code, sub_out, err) = sub.finish(Duration::from_secs(30));
    assert_eq!(code, Some(0), "subscriber: {err}");
    assert!(
        sub_out.contains(&format!("received {published} samples")),
        "{sub_out}"
    );
    let (code, _, err) = rec.finish(Duration::from_secs(30));
    assert_eq!(code, Some(0), "recorder: {err}");
    let (code, view_out, err) = view.finish(Duration::from_secs(60));
    assert_eq!(code, Some(0), "view: {err}");

    // The files are whole, and the official tools accept them.
    for f in ["run.rrd", "view.rrd"] {
        assert!(d.join(f).exists(), "{f}: {view_out}");
        assert!(!d.join(format!("{f}.partial")).exists(), "{f}.partial left");
        verify(&d.join(f));
    }

    // What the subscriber received, per channel: (t_s, row).
    let (h, sub_rows) = results(&d.join("sub.csv"));
    assert_eq!(sub_rows.len(), published);
    let (t_col, ch_col, flags_col) = (
        column(&h, "t_s"),
        column(&h, "channel"),
        column(&h, "flags"),
    );
    let mut by_channel: HashMap<u32, Vec<&Vec<String>>> = HashMap::new();
    for r in &sub_rows {
        by_channel
            .entry(r[ch_col].parse().unwrap())
            .or_default()
            .push(r);
    }

    // The sink thread's recording: every sample, bit for bit.
    let rows = read_rrd(&d.join("run.rrd"), &[]);
    let names = static_component(&rows, "/series/zenith_deg", "SeriesLines:names");
    let names: Vec<&str> = names
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_str().unwrap())
        .collect();
    assert_eq!(names.len(), 64);
    assert_eq!(
        (names[0], names[63]),
        ("ch 1", "ch 64"),
        "instance i is channel i + 1"
    );
    for (entity, csv) in QUANTITIES {
        let series = scalars(&rows, &format!("/series/{entity}"));
        // Every sample of every channel is in it: one row per scan, 64 instances each.
        let present: usize = series
            .values()
            .map(|v| v.iter().filter(|x| x.is_some()).count())
            .sum();
        let empty_in_csv = sub_rows
            .iter()
            .filter(|r| r[column(&h, csv)].is_empty())
            .count();
        assert_eq!(present, published - empty_in_csv, "{entity}");
        for ch in SAMPLED {
            let slot = ch as usize - 1;
            for r in &by_channel[&ch] {
                let t: f64 = r[t_col].parse().unwrap();
                let row = series
                    .get(&ns(t))
                    .unwrap_or_else(|| panic!("{entity}: no row at t = {t}"));
                let got = row[slot];
                let want = number(&r[column(&h, csv)]);
                assert_eq!(
                    got.map(f64::to_bits),
                    want.map(f64::to_bits),
                    "{entity} ch {ch} t {t}: recording {got:?}, subscriber {want:?}"
                );
            }
        }
    }
    // Flags: the words of the results CSV, as bits.
    let flags = scalars(&rows, "/series/flags");
    let mut flagged = 0;
    for r in &sub_rows {
        let ch: usize = r[ch_col].parse().unwrap();
        let t: f64 = r[t_col].parse().unwrap();
        let bits = inclino_sdk::flags::parse_flag_words(&r[flags_col]).unwrap();
        flagged += usize::from(bits != 0);
        assert_eq!(
            flags[&ns(t)][ch - 1],
            Some(f64::from(bits)),
            "flags ch {ch} t {t}"
        );
    }
    assert!(
        flagged > 0,
        "the run should flag something (the crane, near-vertical sensors)"
    );
    // Temperature: the raw service's, as the recorder archived it (the recorder also has
    // the last raw samples, published after the pipeline stopped taking them).
    let temp = scalars(&rows, "/series/temp_c");
    let archive: Vec<PathBuf> = std::fs::read_dir(d.join("archive"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    let mut temps = 0;
    for f in &archive {
        for s in inclino::archive::read_all(f).unwrap() {
            let Some(row) = temp.get(&ns(s.t_s)) else {
                continue;
            };
            let got = row[s.channel as usize - 1];
            assert_eq!(
                got.map(f64::to_bits),
                Some(s.temp_c.to_bits()),
                "temp ch {}",
                s.channel
            );
            temps += 1;
        }
    }
    assert_eq!(temps, published);
    // The structure: every sensor at its configured position, with its id.
    let site = inclino::Site::load(&run_site).unwrap();
    let positions = static_component(&rows, "/structure/sensors", "Points3D:positions");
    let labels = static_component(&rows, "/structure/sensors", "Points3D:labels");
    for (slot, c) in site.context.channels.iter().enumerate() {
        let want = site.positions[slot].unwrap();
        let got: Vec<f64> = positions[slot]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        for k in 0..3 {
            assert!(
                (got[k] - want[k]).abs() < 1e-6,
                "ch {} position {got:?} vs {want:?}",
                c.id
            );
        }
        assert_eq!(labels[slot].as_str().unwrap(), c.id.to_string());
    }
    // The axes drawn at the end: axis 3 (2 m) at the channel's last zenith from the vertical.
    let axes = rows
        .iter()
        .rfind(|r| r.entity == "/structure/axes" && r.time_ns.is_some())
        .unwrap();
    let vectors = axes.components["Arrows3D:vectors"].as_array().unwrap();
    assert_eq!(vectors.len(), 3 * 64);
    for ch in SAMPLED {
        let last = by_channel[&ch].last().unwrap();
        let zenith: f64 = last[column(&h, "zenith_deg")].parse().unwrap();
        let a3: Vec<f64> = vectors[3 * (ch as usize - 1) + 2]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        let len = (a3[0] * a3[0] + a3[1] * a3[1] + a3[2] * a3[2]).sqrt();
        assert!((len - 2.0).abs() < 1e-5, "axis 3 is drawn 2 m long: {len}");
        let drawn = (a3[2] / len).acos().to_degrees();
        assert!(
            (drawn - zenith).abs() < 0.01,
            "ch {ch}: axis 3 at {drawn} deg, zenith {zenith}"
        );
    }
    // Events: every one the subscriber got, as a text line at its channel, time and level.
    let events = std::fs::read_to_string(d.join("events.csv")).unwrap();
    let logs = text_logs(&rows, "/events/");
    let mut onsets = 0;
    for line in events.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let (t, seq, ch, kind, level) = (f[0].parse::<f64>().unwrap(), f[1], f[2], f[3], f[4]);
        onsets += usize::from(kind == "anomaly_onset");
        let level = ["", "INFO", "WARN", "ERROR"][level.parse::<usize>().unwrap()];
        assert!(
            logs.iter()
                .any(|(e, tt, text, lv)| e == &format!("/events/ch{ch}")
                    && *tt == Some(ns(t))
                    && text.starts_with(&format!("ch {ch} {kind} (seq {seq})"))
                    && lv == level),
            "event {line} is not in the recording"
        );
    }
    assert_eq!(logs.len(), events.lines().count() - 1);
    assert!(onsets > 0, "the crane raises anomaly events: {events}");
    // The sink's own account, in the recording.
    let summary = text_logs(&rows, "/sink/log");
    assert!(
        summary.iter().any(
            |(_, _, t, _)| t.contains(&format!("closed: {published} samples"))
                && t.contains("missed 0 batches and 0 samples")
        ),
        "{summary:?}"
    );
    // The blueprint: overview first, then every channel, health, and the detail tab.
    let blueprint = read_rrd(&d.join("run.rrd"), &["--blueprint"]);
    let names: Vec<&str> = blueprint
        .iter()
        .filter_map(|r| r.components.get("ContainerBlueprint:display_name"))
        .filter_map(|v| v.as_array()?.first()?.as_str())
        .collect();
    for want in ["overview", "all channels", "health", "channel 1"] {
        assert!(names.contains(&want), "blueprint containers {names:?}");
    }

    // The view process, decimated to 2 Hz: each point is the last sample of its half
    // second with that interval's min and max and the OR of its flags.
    let vrows = read_rrd(&d.join("view.rrd"), &[]);
    for (entity, csv) in QUANTITIES {
        let series = scalars(&vrows, &format!("/series/{entity}"));
        let lo = scalars(&vrows, &format!("/envelope/{entity}/min"));
        let hi = scalars(&vrows, &format!("/envelope/{entity}/max"));
        for ch in SAMPLED {
            let slot = ch as usize - 1;
            let mut intervals: BTreeMap<i64, Vec<&Vec<String>>> = BTreeMap::new();
            for r in &by_channel[&ch] {
                let t: f64 = r[t_col].parse().unwrap();
                intervals
                    .entry((t * 2.0).floor() as i64)
                    .or_default()
                    .push(r);
            }
            let points: Vec<(i64, Option<f64>)> =
                series.iter().map(|(t, v)| (*t, v[slot])).collect();
            // The view stops a moment after the pipeline: its last interval may be short.
            assert!(
                points.len() + 1 >= intervals.len(),
                "{entity} ch {ch}: {} points",
                points.len()
            );
            for ((t, got), (_, samples)) in points.iter().zip(&intervals).take(intervals.len() - 1)
            {
                let last = samples.last().unwrap();
                assert_eq!(
                    *t,
                    ns(last[t_col].parse().unwrap()),
                    "{entity} ch {ch}: point time"
                );
                let want = number(&last[column(&h, csv)]);
                assert_eq!(
                    got.map(f64::to_bits),
                    want.map(f64::to_bits),
                    "{entity} ch {ch} t {t}"
                );
                let values: Vec<f64> = samples
                    .iter()
                    .filter_map(|r| number(&r[column(&h, csv)]))
                    .collect();
                let min = values.iter().copied().fold(f64::NAN, f64::min);
                let max = values.iter().copied().fold(f64::NAN, f64::max);
                // The envelope is written where some channel's interval held more than one
                // sample (not at a first interval of one sample).
                match (lo.get(t), hi.get(t)) {
                    (Some(lo), Some(hi)) => {
                        assert_eq!(
                            lo[slot].map(f64::to_bits),
                            (!min.is_nan()).then_some(min.to_bits()),
                            "{entity} ch {ch} min"
                        );
                        assert_eq!(
                            hi[slot].map(f64::to_bits),
                            (!max.is_nan()).then_some(max.to_bits()),
                            "{entity} ch {ch} max"
                        );
                    }
                    (None, None) => {
                        assert_eq!(samples.len(), 1, "{entity} ch {ch} t {t}: no envelope")
                    }
                    _ => panic!("{entity} t {t}: min without max"),
                }
                if entity == "zenith_deg" {
                    let bits = samples
                        .iter()
                        .map(|r| inclino_sdk::flags::parse_flag_words(&r[flags_col]).unwrap())
                        .fold(0, |a, b| a | b);
                    let vflags = scalars(&vrows, "/series/flags");
                    assert_eq!(
                        vflags[t][slot],
                        Some(f64::from(bits)),
                        "ch {ch}: OR of the interval's flags"
                    );
                }
            }
        }
    }
    // The view counted the samples it folded, and says so in the recording.
    let decimated: u64 = view_out
        .lines()
        .find_map(|l| {
            l.split("(")
                .nth(1)?
                .strip_suffix(" samples decimated into min/max envelopes)")
        })
        .map(|v| v.parse().unwrap())
        .expect("view summary");
    assert!(
        decimated as usize >= published * 4 / 5 - 64 * 5,
        "{view_out}"
    );
    let vlog = text_logs(&vrows, "/sink/log");
    assert!(
        vlog.iter()
            .any(|(_, _, t, _)| t.contains(&format!("{decimated} samples decimated"))),
        "{vlog:?}"
    );
}

#[test]
fn a_view_process_streams_to_a_rerun_server_over_grpc() {
    let _serial = serial();
    let dir = scratch();
    let d = dir.path();
    let name = unique_site("rerun-grpc");
    let site = default_site(d, "site.toml", &name, "");
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
        .to_string();
    // A headless Rerun that saves what it receives (killed on drop, like a Proc).
    let mut server = Server(
        rerun(&["--port", &port, "--save"])
            .arg(d.join("grpc.rrd"))
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap(),
    );
    std::thread::sleep(Duration::from_secs(2));
    // A view without a site file: channels are drawn as they appear.
    let url = format!("rerun+http://127.0.0.1:{port}/proxy");
    let view = Proc::spawn(
        "view",
        bin()
            .args(["view", "--site", &name, "--connect", &url, "--ready-file"])
            .arg(d.join("view.ready")),
    );
    wait_for(&d.join("view.ready"), Duration::from_secs(30));
    let run = Proc::spawn(
        "run",
        bin()
            .args(["run", "--quiet", "--duration", "2", "--config"])
            .arg(&site),
    );
    let (code, out, err) = run.finish(Duration::from_secs(60));
    assert_eq!(code, Some(0), "run: {err}");
    let published: usize = out
        .lines()
        .find_map(|l| l.trim().strip_prefix("results published"))
        .map(|v| v.trim().parse().unwrap())
        .unwrap();
    assert!(
        !out.contains("rerun:"),
        "a site file records only when asked: {out}"
    );
    view.signal(SIGTERM);
    let (code, vout, err) = view.finish(Duration::from_secs(60));
    assert_eq!(code, Some(0), "view: {err}");
    assert!(
        vout.contains(&format!("recording sent to {url}\n")),
        "flushed: {vout}"
    );
    let field = |prefix: &str| -> usize {
        vout.lines()
            .find_map(|l| l.trim().strip_prefix(prefix))
            .and_then(|v| v.split_whitespace().next())
            .map(|v| v.trim_start_matches('(').parse().unwrap())
            .unwrap_or_else(|| panic!("{prefix}: {vout}"))
    };
    let received = field("rerun: samples received");
    let points = field("rerun: points written");
    // The server saves as it receives. It writes no footer when stopped (and does not
    // always stop at SIGINT), so the file is read as a stream rather than verified.
    std::thread::sleep(Duration::from_secs(1));
    server.stop(Duration::from_secs(10));
    let rows = read_rrd(&d.join("grpc.rrd"), &[]);
    let zenith = scalars(&rows, "/series/zenith_deg");
    let present: usize = zenith
        .values()
        .map(|v| v.iter().filter(|x| x.is_some()).count())
        .sum();
    assert_eq!(present, points, "every point the view sent arrived");
    assert!(received + 64 * 2 >= published, "{received} of {published}");
    let names = static_component(&rows, "/series/zenith_deg", "SeriesLines:names");
    assert_eq!(
        names.as_array().unwrap().len(),
        64,
        "every channel was added as it appeared"
    );
    let log = text_logs(&rows, "/sink/log");
    assert!(
        log.iter().any(|(_, _, t, l)| t
            .contains("channels not in the site file appeared (64 so far)")
            && l == "WARN"),
        "{log:?}"
    );
}

#[test]
fn run_with_no_arguments_leaves_a_recording_to_open() {
    let _serial = serial();
    let dir = scratch();
    let state = scratch();
    // The embedded default site itself (services inclino/default/...), for 2 s. The
    // recording goes to the XDG state folder, not the working folder.
    let out = Command::new(env!("CARGO_BIN_EXE_inclino"))
        .args(["run", "--duration", "2"])
        .current_dir(dir.path())
        .env("XDG_STATE_HOME", state.path())
        .output()
        .unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(out.status.success(), "{stderr}");
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        0,
        "nothing in the working folder"
    );
    let recordings = state.path().join("inclino").join("recordings");
    let files: Vec<String> = std::fs::read_dir(&recordings)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    let f = &files[0];
    assert!(
        f.starts_with("inclino-default-") && f.ends_with("Z.rrd"),
        "{f}"
    );
    let path = recordings.join(f).display().to_string();
    assert!(
        stderr.contains(&format!("recording to {path}")),
        "said where, at the start: {stderr}"
    );
    assert!(
        stderr.contains(&format!("`rerun {path}`")),
        "and how to open it: {stderr}"
    );
    assert!(
        stdout.contains(&format!("recording written to {path}")),
        "{stdout}"
    );
    verify(&recordings.join(f));
    // Without XDG_STATE_HOME: ~/.local/state/inclino/recordings.
    let home = scratch();
    let out = Command::new(env!("CARGO_BIN_EXE_inclino"))
        .args(["run", "--duration", "1", "--quiet"])
        .current_dir(dir.path())
        .env_remove("XDG_STATE_HOME")
        .env("HOME", home.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    let under_home = home.path().join(".local/state/inclino/recordings");
    assert_eq!(
        std::fs::read_dir(&under_home).unwrap().count(),
        1,
        "{under_home:?}"
    );
    // --no-rerun: nothing, anywhere.
    let dir = scratch();
    let state = scratch();
    let out = Command::new(env!("CARGO_BIN_EXE_inclino"))
        .args(["run", "--duration", "1", "--quiet", "--no-rerun"])
        .current_dir(dir.path())
        .env("XDG_STATE_HOME", state.path())
        .output()
        .unwrap();
    assert!(out.status.success());
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    assert_eq!(std::fs::read_dir(state.path()).unwrap().count(), 0);
}

#[test]
fn bad_rerun_options_are_refused_by_name() {
    let dir = scratch();
    let d = dir.path();
    let name = unique_site("rerun-bad");
    let unknown = default_site(d, "unknown.toml", &name, "[rerun]\ndisplay_rate = 5.0");
    let r = inclino(
        d,
        &[
            "run",
            "--config",
            unknown.to_str().unwrap(),
            "--rrd",
            "x.rrd",
        ],
    );
    assert_refused(
        &r,
        &["unknown.toml", "display_rate", "display_rate_hz"],
        Some(&d.join("x.rrd")),
    );
    let bad = default_site(d, "bad.toml", &name, "[rerun]\ndetail_channels = [65]");
    let r = inclino(d, &["view", "--config", bad.to_str().unwrap()]);
    assert_refused(
        &r,
        &["bad.toml", "[rerun] detail_channels", "channel 65"],
        None,
    );
    let ok = default_site(d, "ok.toml", &name, "");
    let ok = ok.to_str().unwrap();
    let r = inclino(d, &["run", "--config", ok, "--rrd", "no/such/folder/x.rrd"]);
    assert_refused(&r, &["no/such/folder/x.rrd", "does not exist"], None);
    let r = inclino(d, &["run", "--config", ok, "--connect", "http://nowhere"]);
    assert_refused(
        &r,
        &["--connect http://nowhere", "rerun+http://HOST:PORT/proxy"],
        None,
    );
    let r = inclino(
        d,
        &[
            "run",
            "--config",
            ok,
            "--role",
            "publisher",
            "--rrd",
            "x.rrd",
        ],
    );
    assert_refused(
        &r,
        &["--role publisher", "inclino view"],
        Some(&d.join("x.rrd")),
    );
    // No viewer on the PATH: a clear message, not a hang or a panic.
    let out = bin()
        .args(["run", "--config", ok, "--viewer"])
        .current_dir(d)
        .env("PATH", "/nonexistent")
        .output()
        .unwrap();
    let r = crate::common::Run {
        code: out.status.code(),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    };
    assert_refused(
        &r,
        &["--viewer", "pip install rerun-sdk==0.36.3", "--rrd"],
        None,
    );
    // Two targets at once is a command-line error.
    let r = inclino(d, &["run", "--config", ok, "--viewer", "--rrd", "x.rrd"]);
    assert_eq!(r.code, Some(2), "{}", r.stderr);
}
