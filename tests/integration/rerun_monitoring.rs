//! The Rerun sink on a monitoring site (docs/rerun-monitoring.md): the synthetic structure
//! of the monitoring tests (monitoring_structure.py: a settlement ramp on channel 1, a
//! step on channel 2) through `inclino run --rrd` with a baseline and the `movement`
//! stage, read back with rerun-sdk (scripts/rrd_read.py). The recording's state (the
//! structure's colours, the counts per state, the state table) must agree with the
//! pipeline's own alarm board (its summary, built from the alarm events), the plotted
//! change since baseline with the physics of the script's true tilts, and the thresholds
//! and the alarm log with the site's rule.

use std::collections::BTreeMap;
use std::process::Command;
use std::time::Duration;

use crate::common::{inclino, repo, scratch};
use crate::live::{Proc, bin, serial, unique_site};
use crate::rerun::{read_rrd, scalars, text_logs, verify};

/// The colours of docs/rerun-monitoring.md, as Rerun stores them (0xRRGGBBAA).
fn rgba(rgb: [u8; 3]) -> u64 {
    (u64::from(rgb[0]) << 24) | (u64::from(rgb[1]) << 16) | (u64::from(rgb[2]) << 8) | 0xff
}

fn level_rgb(name: &str) -> [u8; 3] {
    match name {
        "normal" => [46, 160, 67],
        "alert" => [242, 201, 0],
        "alarm" => [245, 124, 0],
        "action" => [214, 32, 32],
        "no data" => [128, 128, 128],
        other => panic!("state {other}"),
    }
}

fn mm_per_m(deg: f64) -> f64 {
    1000.0 * deg.to_radians().tan()
}

// Long: one scenario with real processes and files, run once, each check beside the step it
// checks (split, the steps would pass their state through arguments).
#[test]
fn a_monitoring_recording_leads_with_the_state_the_pipeline_reports() {
    let _serial = serial();
    let dir = scratch();
    let d = dir.path();
    let data = repo().join("tests/data/monitoring");
    std::fs::create_dir_all(d.join("sensors")).unwrap();
    for entry in std::fs::read_dir(data.join("sensors")).unwrap() {
        let p = entry.unwrap().path();
        std::fs::copy(&p, d.join("sensors").join(p.file_name().unwrap())).unwrap();
    }
    // 1.75 days: channel 1's ramp reaches 0.6 mm/m (alert), channel 2's step is 1.5 mm/m
    // (alarm) from day 1.5.
    let out = Command::new("python3")
        .arg(repo().join("tests/integration/monitoring_structure.py"))
        .arg(d.join("raw.csv"))
        .args(["--days", "1.75", "--truth"])
        .arg(d.join("truth.csv"))
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let name = unique_site("rerun-mon");
    let site = std::fs::read_to_string(data.join("site.toml"))
        .unwrap()
        .replace("name = \"monitoring-test\"", &format!("name = \"{name}\""));
    // 2000 x real time: the 15 000 scans in 76 s, slow enough for the pipeline on a loaded
    // machine; the structure every 10 minutes of data.
    let site = format!(
        "{site}\n[source]\ntype = \"csv\"\npath = \"raw.csv\"\nspeed = 2000\n\n\
         [rerun]\nstructure_rate_hz = 0.0016666666666666668\ndetail_channels = [1]\n"
    );
    std::fs::write(d.join("site.toml"), &site).unwrap();
    let tilt_rule_line = site
        .lines()
        .position(|l| l.starts_with("[[alarms]]"))
        .unwrap()
        + 1;
    let run = inclino(
        d,
        &[
            "baseline",
            "--config",
            "site.toml",
            "--input",
            "raw.csv",
            "--start",
            "0",
            "--duration",
            "21600",
            "--output",
            "baseline.toml",
        ],
    );
    assert!(run.ok(), "baseline: {}", run.stderr);
    let run = Proc::spawn(
        "run",
        bin().current_dir(d).args([
            "run",
            "--quiet",
            "--config",
            "site.toml",
            "--rrd",
            "mon.rrd",
        ]),
    );
    let (code, out, err) = run.finish(Duration::from_secs(600));
    assert_eq!(code, Some(0), "run: {err}");
    verify(&d.join("mon.rrd"));

    // The pipeline's own account of the states at the end (from the alarm events):
    // `  alarm states now ... : 1 alert ...; 2 alarm 1.50 mm/m`.
    assert!(
        out.lines().any(|l| l.starts_with("  alarm states now")),
        "no alarm states in the summary: {out}"
    );
    let states_line = out
        .lines()
        .find(|l| l.starts_with("  raised or without data"))
        .unwrap_or_default();
    let mut pipeline: BTreeMap<u32, String> = BTreeMap::new();
    if let Some(list) = states_line.strip_prefix("  raised or without data") {
        for item in list.trim().split("; ") {
            let mut w = item.split(' ');
            let id: u32 = w.next().unwrap().parse().unwrap();
            let level = w.next().unwrap();
            pipeline.insert(
                id,
                if level == "no" { "no data" } else { level }.to_string(),
            );
        }
    }
    assert_eq!(
        pipeline.get(&2).map(String::as_str),
        Some("alarm"),
        "{states_line}"
    );
    assert_eq!(
        pipeline.get(&1).map(String::as_str),
        Some("alert"),
        "{states_line}"
    );

    let rows = read_rrd(&d.join("mon.rrd"), &[]);
    // The structure at its last update: every channel in the colour of its state.
    let sensors = rows
        .iter()
        .rfind(|r| r.entity == "/structure/sensors" && r.time_ns.is_some())
        .expect("structure updates");
    let colors = sensors.components["Points3D:colors"].as_array().unwrap();
    for (slot, c) in colors.iter().enumerate() {
        let id = slot as u32 + 1;
        let state = pipeline.get(&id).map_or("normal", String::as_str);
        assert_eq!(
            c.as_u64(),
            Some(rgba(level_rgb(state))),
            "ch {id} is drawn in the colour of {state}"
        );
    }
    // The count per state.
    let last = |entity: &str| -> f64 {
        let s = scalars(&rows, entity);
        s.values().next_back().unwrap()[0].unwrap()
    };
    for level in ["alert", "alarm", "action"] {
        let want = pipeline.values().filter(|l| *l == level).count() as f64;
        assert_eq!(last(&format!("/overview/levels/{level}")), want, "{level}");
    }
    assert_eq!(last("/overview/levels/normal"), 4.0 - pipeline.len() as f64);
    // The state table: the raised channels the pipeline reports, the highest level first,
    // each with the rule's thresholds.
    let table = rows
        .iter()
        .rfind(|r| r.entity == "/overview/state")
        .map(|r| {
            r.components["TextDocument:text"][0]
                .as_str()
                .unwrap()
                .to_string()
        })
        .expect("a state table");
    let listed: Vec<(u32, String)> = table
        .lines()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| #"))
        .map(|l| {
            let cells: Vec<&str> = l.split('|').map(str::trim).collect();
            assert_eq!(cells[6], "0.500 / 1.00 / 2.00 mm/m", "{l}");
            (
                cells[2].parse().unwrap(),
                cells[4].trim_matches('*').to_lowercase(),
            )
        })
        .collect();
    let raised: Vec<&(u32, String)> = listed.iter().filter(|(_, s)| s != "normal").collect();
    let want: BTreeMap<u32, String> = pipeline
        .iter()
        .filter(|(_, s)| *s != "no data")
        .map(|(c, s)| (*c, s.clone()))
        .collect();
    let got: BTreeMap<u32, String> = raised.iter().map(|(c, s)| (*c, s.clone())).collect();
    assert_eq!(got, want, "{table}");
    let order = |s: &str| {
        ["normal", "alert", "alarm", "action"]
            .iter()
            .position(|x| *x == s)
    };
    assert!(
        raised.windows(2).all(|w| order(&w[0].1) >= order(&w[1].1)),
        "worst first: {table}"
    );
    assert_eq!(raised[0].0, 2, "{table}");
    // The tilt rule's thresholds, in its unit (mm/m).
    for (level, t) in [("alert", 0.5), ("alarm", 1.0), ("action", 2.0)] {
        let v = last(&format!("/thresholds/line{tilt_rule_line}/{level}"));
        assert!((v - t).abs() < 1e-12, "{level}: {v}");
    }
    // The change since baseline of channel 1 at its last point against the true tilt:
    // the ramp since day 1.0 (0.8 mm/m a day), 0.6 mm/m at the end.
    let change = scalars(&rows, "/series/tilt_change_mm_per_m");
    let (t_ns, v) = change.iter().rfind(|(_, v)| v[0].is_some()).unwrap();
    let truth = std::fs::read_to_string(d.join("truth.csv")).unwrap();
    let true_t1 = |t_s: f64| -> f64 {
        truth
            .lines()
            .skip(1)
            .map(|l| {
                l.split(',')
                    .map(|c| c.parse::<f64>().unwrap())
                    .collect::<Vec<_>>()
            })
            .find(|r| r[0] == 1.0 && (r[1] - t_s).abs() < 1e-6)
            .map(|r| r[2])
            .unwrap()
    };
    let t_s = *t_ns as f64 / 1e9;
    let want = mm_per_m(true_t1(t_s) - true_t1(0.0));
    let got = v[0].unwrap();
    assert!(
        (got - want).abs() < 0.02,
        "ch 1 at t {t_s}: plotted {got} mm/m, the ramp gives {want}"
    );
    // The alarm log: each change of level in words, its value beyond the threshold of the
    // level it rose to (or under the clear threshold of the level it left), in the rule's
    // unit; channel 2's last entry is its level at the end.
    let thresholds = [("alert", 0.5), ("alarm", 1.0), ("action", 2.0)];
    let logs = text_logs(&rows, "/alarms/");
    let mut changes = 0;
    for (_, _, text, _) in &logs {
        let Some((_, said)) = text.split_once("): ") else {
            panic!("{text}")
        };
        if !(said.contains(", tilt ") || said.contains(", rate ")) {
            continue;
        }
        changes += 1;
        let w: Vec<&str> = said.split(' ').collect();
        // `alarm, tilt 1.50 mm/m >= 1.00 mm/m (was normal)`
        let (to, value, op, threshold) = (
            w[0].trim_end_matches(','),
            w[2].parse::<f64>().unwrap(),
            w[4],
            w[5].parse::<f64>().unwrap(),
        );
        let from = w[8].trim_end_matches(')');
        let rank = |l: &str| {
            ["normal", "alert", "alarm", "action"]
                .iter()
                .position(|x| *x == l)
        };
        if w[1] == "tilt" {
            assert_eq!(w[3], "mm/m", "{text}");
            if rank(to) > rank(from) {
                let t = thresholds.iter().find(|(l, _)| *l == to).unwrap().1;
                assert!(
                    op == ">=" && (threshold - t).abs() < 1e-9 && value >= t,
                    "{text}"
                );
            } else {
                let left = &thresholds[rank(to).unwrap()];
                assert!(
                    op == "<" && (threshold - 0.9 * left.1).abs() < 1e-9 && value < threshold,
                    "{text}"
                );
            }
        }
    }
    assert!(changes >= 2, "{logs:?}");
    let ch2 = text_logs(&rows, "/alarms/ch2");
    let last = &ch2
        .iter()
        .rfind(|(_, _, t, _)| t.contains(", tilt "))
        .unwrap()
        .2;
    assert!(last.contains("): alarm, tilt "), "{last}");
    // The blueprint: the overview, a tab per group, the detail tab.
    let blueprint = read_rrd(&d.join("mon.rrd"), &["--blueprint"]);
    let names: Vec<&str> = blueprint
        .iter()
        .filter_map(|r| r.components.get("ContainerBlueprint:display_name"))
        .filter_map(|v| v.as_array()?.first()?.as_str())
        .collect();
    for want in [
        "overview",
        "group north wall",
        "group south wall",
        "channel 1",
    ] {
        assert!(names.contains(&want), "blueprint containers {names:?}");
    }
}
