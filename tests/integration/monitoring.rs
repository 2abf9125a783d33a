//! Structural monitoring (docs/monitoring.md): baselines, the change since baseline and
//! alarm levels, on a synthetic structure of known movement (tests/integration/
//! monitoring_structure.py: a settlement ramp, a step, a daily thermal cycle, spikes, a
//! crane, a silent channel, quantised noisy ideal sensors). The level changes are checked
//! two ways: against a second implementation of the rule written from the documentation
//! (monitoring_rule.py, exact), and against the physics of the ramp and the step (the
//! sample the threshold is crossed, plus the median's lag and the persistence).

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::common::{assert_refused, inclino, repo, scratch};

const DAY_S: f64 = 86_400.0;
/// The test site's rule and smoothing (tests/data/monitoring/site.toml).
const PERSISTENCE_S: f64 = 300.0;
const SMOOTHING: usize = 61;
const DT_S: f64 = 10.0;

/// Copies the test site into `dir` and writes the structure's raw samples there.
pub(crate) fn structure(dir: &Path, swap: bool) -> PathBuf {
    let data = repo().join("tests/data/monitoring");
    std::fs::create_dir_all(dir.join("sensors")).unwrap();
    for entry in std::fs::read_dir(data.join("sensors")).unwrap() {
        let p = entry.unwrap().path();
        std::fs::copy(&p, dir.join("sensors").join(p.file_name().unwrap())).unwrap();
    }
    std::fs::copy(data.join("site.toml"), dir.join("site.toml")).unwrap();
    let script = repo().join("tests/integration/monitoring_structure.py");
    let mut cmd = Command::new("python3");
    cmd.arg(&script).arg(dir.join("raw.csv"));
    if swap {
        cmd.arg("--swap").arg(dir.join("after.csv"));
    }
    let out = cmd.output().expect("python3 runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    dir.join("site.toml")
}

pub(crate) fn baseline(
    dir: &Path,
    site: &str,
    input: &str,
    start: f64,
    duration: f64,
    extra: &[&str],
) {
    let (start, duration) = (start.to_string(), duration.to_string());
    let mut args = vec![
        "baseline",
        "--config",
        site,
        "--input",
        input,
        "--start",
        &start,
        "--duration",
        &duration,
        "--output",
    ];
    let output = if site.contains("new") {
        "baseline-new.toml"
    } else {
        "baseline.toml"
    };
    args.push(output);
    args.extend_from_slice(extra);
    let run = inclino(dir, &args);
    assert!(run.ok(), "baseline: {}", run.stderr);
}

fn process(dir: &Path, site: &str, input: &str, tag: &str) -> (PathBuf, Vec<Event>) {
    let results = format!("results-{tag}.csv");
    let events = format!("events-{tag}.csv");
    let run = inclino(
        dir,
        &[
            "process", "--config", site, "--input", input, "--output", &results, "--events",
            &events,
        ],
    );
    assert!(run.ok(), "process: {}", run.stderr);
    (dir.join(&results), read_events(&dir.join(&events)))
}

#[derive(Debug, Clone, PartialEq)]
struct Event {
    t_s: f64,
    channel: u32,
    kind: String,
    values: Vec<f64>,
}

fn read_events(path: &Path) -> Vec<Event> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .skip(1)
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            Event {
                t_s: c[0].parse().unwrap(),
                channel: c[2].parse().unwrap(),
                kind: c[3].to_string(),
                values: c[5..]
                    .iter()
                    .map(|v| v.parse().unwrap_or(f64::NAN))
                    .collect(),
            }
        })
        .collect()
}

fn is_alarm(e: &Event) -> bool {
    matches!(
        e.kind.as_str(),
        "alarm_raised" | "alarm_level_changed" | "alarm_cleared"
    )
}

/// (t_s, channel, kind, to, from) of the `tilt` rule's level changes.
fn tilt_changes(events: &[Event]) -> Vec<(f64, u32, String, u32, u32)> {
    events
        .iter()
        .filter(|e| is_alarm(e) && e.values[4] == 1.0)
        .map(|e| {
            (
                e.t_s,
                e.channel,
                e.kind.clone(),
                e.values[0] as u32,
                e.values[1] as u32,
            )
        })
        .collect()
}

fn python_rule(results: &Path) -> Vec<(f64, u32, String, u32, u32)> {
    let out = Command::new("python3")
        .arg(repo().join("tests/integration/monitoring_rule.py"))
        .arg(results)
        .args([
            &SMOOTHING.to_string(),
            "0.5",
            "1.0",
            "2.0",
            &PERSISTENCE_S.to_string(),
            "0.1",
        ])
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .filter(|l| !l.is_empty())
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            (
                c[0].parse().unwrap(),
                c[1].parse().unwrap(),
                c[2].to_string(),
                c[3].parse().unwrap(),
                c[4].parse().unwrap(),
            )
        })
        .collect()
}

/// When a threshold crossed at `t_cross` is acted on: after the moving median's lag (half
/// its window) and the persistence.
fn predicted(t_cross: f64) -> f64 {
    t_cross + (SMOOTHING as f64 - 1.0) / 2.0 * DT_S + PERSISTENCE_S
}

fn assert_near(what: &str, got: f64, want: f64) {
    assert!(
        (got - want).abs() <= PERSISTENCE_S,
        "{what}: at t_s {got}, the rule predicts {want} (+- the persistence {PERSISTENCE_S} s)"
    );
}

// Long: one scenario with real processes and files, run once, each check beside the step it
// checks (split, the steps would pass their state through arguments).
#[test]
fn levels_are_raised_and_cleared_where_the_rule_and_the_physics_say() {
    let dir = scratch();
    let d = dir.path();
    structure(d, false);
    // Baseline: the first 6 hours; the structure's thermal tilt over the first day (all
    // still but the sun).
    baseline(
        d,
        "site.toml",
        "raw.csv",
        0.0,
        21_600.0,
        &["--thermal-start", "0", "--thermal-duration", "86400"],
    );
    let (results, events) = process(d, "site.toml", "raw.csv", "all");

    // 1. Exactly what the rule, implemented a second time, says on the same samples.
    let got = tilt_changes(&events);
    assert_eq!(
        got,
        python_rule(&results),
        "the movement stage against monitoring_rule.py"
    );

    // 2. Where the physics puts them. Channel 1: 0.8 mm/m a day from day 1: alert (0.5)
    // at day 1.625, alarm (1.0) at day 2.25; it stays at 1.2 mm/m, so nothing clears.
    let ch = |c: u32| got.iter().filter(move |e| e.1 == c).collect::<Vec<_>>();
    let c1 = ch(1);
    assert_eq!(c1.len(), 2, "channel 1: {c1:?}");
    assert_eq!((c1[0].2.as_str(), c1[0].3), ("alarm_raised", 1));
    assert_near(
        "channel 1 alert",
        c1[0].0,
        predicted(DAY_S * (1.0 + 0.5 / 0.8)),
    );
    assert_eq!(
        (c1[1].2.as_str(), c1[1].3, c1[1].4),
        ("alarm_level_changed", 2, 1)
    );
    assert_near(
        "channel 1 alarm",
        c1[1].0,
        predicted(DAY_S * (1.0 + 1.0 / 0.8)),
    );
    // Channel 2: a 1.5 mm/m step at day 1.5 takes alert and alarm at once (the median
    // crosses both at its middle sample); back to 0 at day 2.5, cleared.
    let c2 = ch(2);
    assert_eq!(c2.len(), 2, "channel 2: {c2:?}");
    assert_eq!((c2[0].2.as_str(), c2[0].3), ("alarm_raised", 2));
    assert_near("channel 2 raised", c2[0].0, predicted(1.5 * DAY_S));
    assert_eq!((c2[1].2.as_str(), c2[1].3), ("alarm_cleared", 0));
    assert_near("channel 2 cleared", c2[1].0, predicted(2.5 * DAY_S));
    // Channel 3 (the sun cycle, 0.4 mm/m, removed by the thermal fit) and channel 4
    // (spikes of 10 mg, a crane for 20 minutes) never leave normal.
    assert!(ch(3).is_empty() && ch(4).is_empty(), "{got:?}");
    assert!(
        events
            .iter()
            .any(|e| e.channel == 4 && e.kind == "anomaly_onset"),
        "the crane is seen (and left out): {:?}",
        events
            .iter()
            .filter(|e| e.channel == 4)
            .take(5)
            .collect::<Vec<_>>()
    );

    // 3. The rate rule on channel 1 (alert at 0.5 mm/m a day): raised while it settles,
    // cleared after it stops at day 2.5.
    let rate: Vec<&Event> = events
        .iter()
        .filter(|e| is_alarm(e) && e.values[4] == 5.0)
        .collect();
    assert_eq!(rate.len(), 2, "{rate:?}");
    assert!(
        rate[0].kind == "alarm_raised" && rate[0].t_s > DAY_S && rate[0].t_s < 1.5 * DAY_S,
        "{rate:?}"
    );
    assert!(
        rate[1].kind == "alarm_cleared" && rate[1].t_s > 2.5 * DAY_S,
        "{rate:?}"
    );

    // 4. Channel 4 sends nothing for 2 h from day 3.2: no data after 1800 s, then back.
    let silent = 3.2 * DAY_S;
    let nd: Vec<&Event> = events
        .iter()
        .filter(|e| e.channel == 4 && (e.kind == "no_data" || e.kind == "data_resumed"))
        .collect();
    assert_eq!(nd.len(), 2, "{nd:?}");
    assert_eq!(nd[0].kind, "no_data");
    assert!(
        (nd[0].t_s - (silent - DT_S + 1800.0)).abs() <= DT_S,
        "{nd:?}"
    );
    assert_eq!(nd[1].kind, "data_resumed");
    assert!((nd[1].t_s - (silent + 7200.0)).abs() <= DT_S, "{nd:?}");

    // 5. The change is the structure's: channel 1 at day 3 reads 1.2 mm/m within the noise.
    let text = std::fs::read_to_string(&results).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (c_ch, c_t, c_mm, c_level) = (
        col("channel"),
        col("t_s"),
        col("tilt_change_mm_per_m"),
        col("alarm_level"),
    );
    let day3: Vec<Vec<&str>> = lines
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|c| c[c_ch] == "1" && (c[c_t].parse::<f64>().unwrap() - 3.0 * DAY_S).abs() < 600.0)
        .collect();
    let mean: f64 = day3
        .iter()
        .map(|c| c[c_mm].parse::<f64>().unwrap())
        .sum::<f64>()
        / day3.len() as f64;
    assert!(
        (mean - 1.2).abs() < 0.01,
        "channel 1 at day 3: {mean} mm/m, the structure 1.2"
    );
    assert!(
        day3.iter().all(|c| c[c_level] == "alarm"),
        "the level column"
    );
}

#[test]
fn without_the_thermal_fit_the_sun_raises_an_alert() {
    // The same structure, the thermal correction off: channel 3's daily 0.4 mm/m cycle
    // plus its offset at the baseline's warm hours crosses 0.5 mm/m. This is what the
    // thermal fit above prevents (so that test's silence on channel 3 means something).
    let dir = scratch();
    let d = dir.path();
    let site = structure(d, false);
    let text = std::fs::read_to_string(&site).unwrap();
    std::fs::write(
        &site,
        text.replace("no_data_s = 1800", "no_data_s = 1800\nthermal = false"),
    )
    .unwrap();
    baseline(
        d,
        "site.toml",
        "raw.csv",
        0.0,
        21_600.0,
        &["--thermal-start", "0", "--thermal-duration", "86400"],
    );
    let (_, events) = process(d, "site.toml", "raw.csv", "nothermal");
    let c3: Vec<(f64, u32, String, u32, u32)> = tilt_changes(&events)
        .into_iter()
        .filter(|e| e.1 == 3)
        .collect();
    assert!(
        !c3.is_empty() && c3[0].2 == "alarm_raised",
        "channel 3: {c3:?}"
    );
}

#[test]
fn a_rebase_keeps_the_change_continuous_across_a_sensor_swap() {
    let dir = scratch();
    let d = dir.path();
    let site = structure(d, true);
    baseline(d, "site.toml", "raw.csv", 0.0, 21_600.0, &[]);
    // The new sensor on channel 1 (serial MON-1B) reads 0.3 deg more than the old one.
    let text = std::fs::read_to_string(&site).unwrap();
    let new_site = text
        .replace("sensors/MON-1.toml", "sensors/MON-1B.toml")
        .replace(
            "baseline = \"baseline.toml\"",
            "baseline = \"baseline-new.toml\"",
        );
    std::fs::write(d.join("site-new.toml"), &new_site).unwrap();
    // The old baseline no longer fits the new sensor: refused, naming the rebase.
    std::fs::copy(d.join("baseline.toml"), d.join("baseline-new.toml")).unwrap();
    let run = inclino(
        d,
        &[
            "process",
            "--config",
            "site-new.toml",
            "--input",
            "after.csv",
            "--output",
            "x.csv",
        ],
    );
    assert_refused(
        &run,
        &[
            "baseline-new.toml",
            "line ",
            "sensor_serial",
            "MON-1B",
            "--rebase 1",
        ],
        Some(&d.join("x.csv")),
    );
    std::fs::remove_file(d.join("baseline-new.toml")).unwrap();

    let swap = 3.0 * DAY_S;
    baseline(
        d,
        "site-new.toml",
        "after.csv",
        swap,
        3600.0,
        &[
            "--rebase",
            "1",
            "--previous-config",
            "site.toml",
            "--previous-input",
            "raw.csv",
        ],
    );
    let (old, _) = process(d, "site.toml", "raw.csv", "old");
    let (new, _) = process(d, "site-new.toml", "after.csv", "new");
    let change = |path: &Path, from: f64, to: f64| {
        let text = std::fs::read_to_string(path).unwrap();
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
        let (c_ch, c_t, c_mm) = (col("channel"), col("t_s"), col("tilt_change_mm_per_m"));
        let v: Vec<f64> = lines
            .map(|l| l.split(',').collect::<Vec<_>>())
            .filter(|c| c[c_ch] == "1")
            .filter(|c| (from..to).contains(&c[c_t].parse::<f64>().unwrap()))
            .map(|c| c[c_mm].parse::<f64>().unwrap())
            .collect();
        assert!(v.len() > 30, "{} samples", v.len());
        v.iter().sum::<f64>() / v.len() as f64
    };
    let before = change(&old, swap - 3600.0, swap);
    let after = change(&new, swap, swap + 3600.0);
    // The structure did not move across the swap (1.2 mm/m); the 0.3 deg (5.2 mm/m)
    // between the sensors is gone. Noise of an hour's mean: about 0.002 mm/m.
    assert!((before - 1.2).abs() < 0.01, "before the swap {before}");
    assert!(
        (after - before).abs() < 0.01,
        "across the swap {before} -> {after} mm/m"
    );
}

// Long: one scenario with real processes and files, run once, each check beside the step it
// checks (split, the steps would pass their state through arguments).
#[test]
fn bad_monitoring_configuration_is_refused_naming_file_line_and_key() {
    let dir = scratch();
    let d = dir.path();
    let site = structure(d, false);
    baseline(d, "site.toml", "raw.csv", 0.0, 21_600.0, &[]);
    let good = std::fs::read_to_string(&site).unwrap();
    let cases: &[(&str, &str, &[&str])] = &[
        (
            "quantity = \"tilt\"",
            "quantity = \"lean\"",
            &["line 53", "quantity", "`lean`", "tilt1"],
        ),
        (
            "unit = \"mm_per_m\"",
            "unit = \"furlong\"",
            &["line 54", "unit", "`furlong`", "arcsec"],
        ),
        (
            "alarm = 1.0, action = 2.0",
            "alarm = 0.4, action = 2.0",
            &["line 55", "levels", "must increase"],
        ),
        (
            "persistence_s = 300",
            "persistence_s = -5",
            &["line 56", "persistence_s", "-5"],
        ),
        (
            "hysteresis = 0.1",
            "hysteresis = 1.5",
            &["line 57", "hysteresis"],
        ),
        (
            "channels = [1]",
            "channels = [1, 9]",
            &["line 60", "channels", "no channel 9"],
        ),
        (
            "levels = { alert = 0.5 }",
            "levels = { alert = 0.5, danger = 3 }",
            &["line 63", "danger"],
        ),
        (
            "persistence_s = 600",
            "persistence_s = 600\nseverity = 2",
            &["line 65", "severity"],
        ),
        (
            "gauge_length_m = 2.0",
            "gauge_length_m = -2.0",
            &["line 15", "gauge_length_m"],
        ),
    ];
    for (from, to, needles) in cases {
        assert!(good.contains(from), "{from}");
        std::fs::write(d.join("bad.toml"), good.replacen(from, to, 1)).unwrap();
        let run = inclino(
            d,
            &[
                "process", "--config", "bad.toml", "--input", "raw.csv", "--output", "out.csv",
            ],
        );
        let mut all = vec!["bad.toml"];
        all.extend_from_slice(needles);
        assert_refused(&run, &all, Some(&d.join("out.csv")));
    }
    // The baseline file names a channel the site lacks.
    let b = std::fs::read_to_string(d.join("baseline.toml")).unwrap();
    std::fs::write(d.join("baseline.toml"), b.replacen("id = 4", "id = 9", 1)).unwrap();
    let run = inclino(
        d,
        &[
            "process",
            "--config",
            "site.toml",
            "--input",
            "raw.csv",
            "--output",
            "out.csv",
        ],
    );
    assert_refused(
        &run,
        &["baseline.toml", "line ", "no channel 9"],
        Some(&d.join("out.csv")),
    );
    // A window without data.
    let run = inclino(
        d,
        &[
            "baseline",
            "--config",
            "site.toml",
            "--input",
            "raw.csv",
            "--start",
            "1e9",
            "--duration",
            "60",
            "--output",
            "b2.toml",
        ],
    );
    assert_refused(
        &run,
        &["raw.csv", "channel 1", "0 valid samples"],
        Some(&d.join("b2.toml")),
    );
    // A movement stage without a baseline.
    std::fs::write(
        d.join("nobase.toml"),
        good.replace("baseline = \"baseline.toml\"\n", ""),
    )
    .unwrap();
    let run = inclino(
        d,
        &[
            "process",
            "--config",
            "nobase.toml",
            "--input",
            "raw.csv",
            "--output",
            "out.csv",
        ],
    );
    assert_refused(
        &run,
        &["nobase.toml", "movement", "baseline"],
        Some(&d.join("out.csv")),
    );
}

#[test]
fn a_baseline_from_the_archive_equals_the_one_from_the_csv() {
    // The same samples imported into an archive (inclino import), the window given as an
    // ISO 8601 time (the archive's t_s are Unix seconds; the structure's start at 0).
    let dir = scratch();
    let d = dir.path();
    structure(d, false);
    let run = inclino(d, &["import", "--input", "raw.csv", "--output", "archive"]);
    assert!(run.ok(), "import: {}", run.stderr);
    baseline(d, "site.toml", "raw.csv", 0.0, 21_600.0, &[]);
    let from_csv = std::fs::read_to_string(d.join("baseline.toml")).unwrap();
    let run = inclino(
        d,
        &[
            "baseline",
            "--config",
            "site.toml",
            "--archive",
            "archive",
            "--start",
            "1970-01-01T00:00:00Z",
            "--duration",
            "21600",
            "--output",
            "baseline.toml",
        ],
    );
    assert!(run.ok(), "baseline --archive: {}", run.stderr);
    let from_archive = std::fs::read_to_string(d.join("baseline.toml")).unwrap();
    let numbers = |t: &str| -> Vec<String> {
        t.lines()
            .filter(|l| !l.starts_with("input") && !l.starts_with('#'))
            .map(String::from)
            .collect()
    };
    assert_eq!(numbers(&from_archive), numbers(&from_csv));
    assert!(from_csv.contains("samples = 2133"), "{from_csv}");
}
