//! The worked monitoring example of docs/monitoring.md ("The example site, end to end"),
//! command for command, on a copy of the shipped files (config/example/monitoring.toml,
//! monitoring-baseline.toml, notify.toml) under a site name of its own: the first simulated
//! hour recorded, the baseline made from the archive (equal to the committed one), then four
//! simulated hours of settlement through the pipeline with the notifier on, delivering to a
//! real HTTP receiver (tests/integration/webhook_receiver.py). The alarms must come when
//! the settlement's physics says, each delivered once.

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use crate::common::{inclino, repo, scratch};
use crate::live::{Proc, SIGTERM, bin, serial, unique_site, wait_for};

/// The example's structure (config/example/monitoring.toml): its start, the settlement's
/// rate and the alarm rule.
const START_T_S: f64 = 1_797_120_000.0;
const SETTLEMENT_DEG_PER_H: f64 = 0.01;
const BASELINE_S: f64 = 3600.0;
const ALERT_MM_PER_M: f64 = 0.2;
const ALARM_MM_PER_M: f64 = 0.4;
const PERSISTENCE_S: f64 = 300.0;
/// Half the moving median's 61 samples at 5 s: the smoothing's lag on a ramp.
const MEDIAN_LAG_S: f64 = 150.0;

fn copy_example(d: &Path, site: &str) {
    let example = repo().join("config/example");
    std::fs::create_dir_all(d.join("sensors")).unwrap();
    for entry in std::fs::read_dir(example.join("sensors")).unwrap() {
        let p = entry.unwrap().path();
        std::fs::copy(&p, d.join("sensors").join(p.file_name().unwrap())).unwrap();
    }
    for (name, from, to) in [
        (
            "monitoring.toml",
            "\"example-monitoring\"",
            format!("\"{site}\""),
        ),
        (
            "monitoring-baseline.toml",
            "\"example-monitoring\"",
            format!("\"{site}\""),
        ),
        (
            "notify.toml",
            "/tmp/inclino-example-monitoring",
            d.display().to_string(),
        ),
    ] {
        let text = std::fs::read_to_string(example.join(name)).unwrap();
        assert!(text.contains(from), "{name} names {from}");
        std::fs::write(d.join(name), text.replace(from, &to)).unwrap();
    }
}

/// `[[channels]]` of a baseline file: (id, samples, tilt1_deg, tilt2_deg).
fn baseline_channels(path: &Path) -> Vec<(i64, i64, f64, f64)> {
    let doc: toml::Table = std::fs::read_to_string(path).unwrap().parse().unwrap();
    doc["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            (
                c["id"].as_integer().unwrap(),
                c["samples"].as_integer().unwrap(),
                c["tilt1_deg"].as_float().unwrap(),
                c["tilt2_deg"].as_float().unwrap(),
            )
        })
        .collect()
}

/// When the rule raises `threshold` on a channel settling at `rate` degrees an hour: the
/// change is `rate (t - t_mid)` from the baseline window's middle, seen through the median's
/// lag, and must hold for the persistence.
fn predicted_t_s(rate_deg_per_h: f64, threshold_mm_per_m: f64) -> f64 {
    let change_deg = (threshold_mm_per_m / 1000.0).atan().to_degrees();
    START_T_S
        + BASELINE_S / 2.0
        + change_deg / rate_deg_per_h * 3600.0
        + MEDIAN_LAG_S
        + PERSISTENCE_S
}

// Long: one scenario with real processes and files, run once, each check beside the step it
// checks (split, the steps would pass their state through arguments).
#[test]
fn the_worked_monitoring_example_raises_alert_then_alarm_and_the_webhook_gets_each_once() {
    let _serial = serial();
    let dir = scratch();
    let d = dir.path();
    let site = unique_site("monitoring-example");
    copy_example(d, &site);

    // The webhook receiver, on a free port written into the notifier's file.
    let ready = d.join("receiver.port");
    let _receiver = Proc::spawn(
        "receiver",
        Command::new("python3")
            .arg(repo().join("tests/integration/webhook_receiver.py"))
            .args(["--port", "0", "--record"])
            .arg(d.join("webhook.jsonl"))
            .arg("--ready")
            .arg(&ready),
    );
    wait_for(&ready, Duration::from_secs(30));
    std::thread::sleep(Duration::from_millis(100));
    let port = std::fs::read_to_string(&ready).unwrap().trim().to_string();
    let notify = std::fs::read_to_string(d.join("notify.toml")).unwrap();
    std::fs::write(
        d.join("notify.toml"),
        notify.replace("127.0.0.1:8080", &format!("127.0.0.1:{port}")),
    )
    .unwrap();

    // 1. The first simulated hour (and a little more), recorded.
    let record = Proc::spawn(
        "record",
        bin()
            .current_dir(d)
            .args(["record", "--site", &site, "--output", "archive"])
            .args(["--ready-file", "record.ready", "--duration", "60"]),
    );
    wait_for(&d.join("record.ready"), Duration::from_secs(30));
    let publisher = inclino(
        d,
        &[
            "run",
            "--config",
            "monitoring.toml",
            "--role",
            "publisher",
            "--duration",
            "6",
            "--no-rerun",
        ],
    );
    assert!(publisher.ok(), "{}", publisher.stderr);
    std::thread::sleep(Duration::from_millis(500));
    record.signal(SIGTERM);
    let (code, _, err) = record.finish(Duration::from_secs(30));
    assert_eq!(code, Some(0), "{err}");

    // 2. The baseline from the first hour: the committed file's numbers, again.
    let made = inclino(
        d,
        &[
            "baseline",
            "--config",
            "monitoring.toml",
            "--archive",
            "archive",
            "--start",
            "2026-12-13T00:00:00Z",
            "--duration",
            "3600",
            "--output",
            "monitoring-baseline.toml",
        ],
    );
    assert!(made.ok(), "{}", made.stderr);
    let committed = baseline_channels(&repo().join("config/example/monitoring-baseline.toml"));
    let again = baseline_channels(&d.join("monitoring-baseline.toml"));
    assert_eq!(committed.len(), 4);
    for (c, a) in committed.iter().zip(&again) {
        assert_eq!((c.0, c.1), (a.0, a.1), "channel and sample count");
        // 720 samples an hour at 0.2 Hz, a few left out at most.
        assert!(a.1 >= 700, "channel {} used {} samples", a.0, a.1);
        assert!(
            (c.2 - a.2).abs() < 1e-12 && (c.3 - a.3).abs() < 1e-12,
            "channel {}: committed {c:?}, made again {a:?}",
            a.0
        );
    }

    // 3. Four simulated hours of settlement, the notifier on a thread of the pipeline.
    let run = inclino(
        d,
        &[
            "run",
            "--config",
            "monitoring.toml",
            "--notify",
            "notify.toml",
            "--duration",
            "22",
            "--no-rerun",
        ],
    );
    assert!(run.ok(), "{}", run.stderr);

    // 4. What the receiver took: one body a key, in order per channel.
    let record = std::fs::read_to_string(d.join("webhook.jsonl")).unwrap();
    let mut got: Vec<(u64, String, String, f64)> = Vec::new();
    for line in record.lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        assert_eq!(v["event"], "accepted", "nothing delivered twice: {line}");
        let b = &v["body"];
        got.push((
            b["channel"].as_u64().unwrap(),
            b["kind"].as_str().unwrap().to_string(),
            b["level"].as_str().unwrap_or("").to_string(),
            b["t_s"].as_f64().unwrap(),
        ));
    }
    let of = |ch: u64| -> Vec<(String, String, f64)> {
        got.iter()
            .filter(|g| g.0 == ch)
            .map(|g| (g.1.clone(), g.2.clone(), g.3))
            .collect()
    };
    // Channels 1 and 3 settle at the full rate: alert, then alarm; 2 and 4 at half: alert.
    for (ch, rate, levels) in [
        (
            1,
            SETTLEMENT_DEG_PER_H,
            &[
                ("alarm_raised", "alert", ALERT_MM_PER_M),
                ("alarm_level_changed", "alarm", ALARM_MM_PER_M),
            ][..],
        ),
        (
            3,
            SETTLEMENT_DEG_PER_H,
            &[
                ("alarm_raised", "alert", ALERT_MM_PER_M),
                ("alarm_level_changed", "alarm", ALARM_MM_PER_M),
            ][..],
        ),
        (
            2,
            SETTLEMENT_DEG_PER_H / 2.0,
            &[("alarm_raised", "alert", ALERT_MM_PER_M)][..],
        ),
        (
            4,
            SETTLEMENT_DEG_PER_H / 2.0,
            &[("alarm_raised", "alert", ALERT_MM_PER_M)][..],
        ),
    ] {
        let events = of(ch);
        assert_eq!(
            events.len(),
            levels.len(),
            "channel {ch}: {events:?}\nrun: {}",
            run.stdout
        );
        for ((kind, level, t_s), (want_kind, want_level, threshold)) in events.iter().zip(levels) {
            assert_eq!(
                (kind.as_str(), level.as_str()),
                (*want_kind, *want_level),
                "channel {ch}"
            );
            let predicted = predicted_t_s(rate, *threshold);
            // The smoothed change's noise: 1e-5 g a sample is 0.01 mm/m, the median of 61
            // about 0.0016 mm/m; within 3 of those the crossing can come and go, which at
            // the channel's rate is this long; two sample steps of rounding besides.
            let rate_mm_per_m_per_s = rate.to_radians() * 1000.0 / 3600.0;
            let tolerance_s = 0.005 / rate_mm_per_m_per_s + 10.0;
            assert!(
                (t_s - predicted).abs() < tolerance_s,
                "channel {ch} {level}: at {t_s}, the physics says {predicted} +- {tolerance_s}"
            );
        }
    }
}
