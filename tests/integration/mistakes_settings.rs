//! What operators do by mistake, the settings that run but are probably wrong and the
//! small ones (docs/operating-mistakes.md), through the real binary.

use std::time::Duration;

use crate::common::{inclino, put, read_results, repo, scratch};
use crate::live::{Proc, SIGTERM, bin, serial, simulator_site, unique_site, wait_for};
use crate::mistakes::STOP_BOUND;

/// A mistyped site name: `subscribe` says that nobody publishes it and which sites run.
#[test]
fn a_mistyped_site_name_is_said_with_the_sites_that_run() {
    let _serial = serial();
    let dir = scratch();
    let name = unique_site("named");
    let site = simulator_site(dir.path(), &name, 1.0);
    let ready = dir.path().join("run.ready");
    let run = Proc::spawn(
        "run",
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
    let typo = format!("{name}x");
    let out = dir.path().join("typo.csv");
    let r = inclino(
        dir.path(),
        &[
            "subscribe",
            "--site",
            &typo,
            "--output",
            out.to_str().unwrap(),
            "--duration",
            "1",
        ],
    );
    assert!(
        r.stderr.contains(&format!(
            "no process publishes the results of site `{typo}`"
        )),
        "{}",
        r.stderr
    );
    assert!(r.stderr.contains(&format!("`{name}`")), "{}", r.stderr);
    // The right name: no such warning.
    let r = inclino(
        dir.path(),
        &[
            "subscribe",
            "--site",
            &name,
            "--output",
            out.to_str().unwrap(),
            "--duration",
            "1",
        ],
    );
    assert!(!r.stderr.contains("no process publishes"), "{}", r.stderr);
    run.signal(SIGTERM);
    let _ = run.finish(STOP_BOUND);
}

/// A site without the `misalignment` stage, whose sensor files hold calibrations: said
/// at the start, with the channels.
#[test]
fn a_site_without_misalignment_says_that_its_calibrations_are_not_applied() {
    let dir = scratch();
    let example = repo().join("config/example");
    let text = std::fs::read_to_string(example.join("site.toml")).unwrap();
    let without = text
        .replace(
            "[[stages]]\ntype = \"misalignment\"",
            "[[unused]]\ntype = \"misalignment\"",
        )
        .replace(
            "sensor = \"sensors/",
            &format!("sensor = \"{}/sensors/", example.display()),
        );
    assert_ne!(without, text);
    // TOML: an array of tables nobody reads would be refused; drop it whole.
    let without: String = {
        let mut out = String::new();
        let mut skipping = false;
        for line in without.lines() {
            if line.starts_with('[') {
                skipping = line == "[[unused]]";
            }
            if !skipping {
                out.push_str(line);
                out.push('\n');
            }
        }
        out
    };
    let site = put(dir.path(), "site.toml", &without);
    let r = inclino(
        dir.path(),
        &[
            "process",
            "--config",
            site.to_str().unwrap(),
            "--input",
            example.join("raw.csv").to_str().unwrap(),
            "--output",
            "out.csv",
        ],
    );
    assert!(r.ok(), "{}", r.stderr);
    assert!(
        r.stderr.contains("there is no `misalignment` stage")
            && r.stderr.contains("channel(s) 1 (offset, matrix)"),
        "{}",
        r.stderr
    );
    let r = inclino(
        dir.path(),
        &[
            "process",
            "--config",
            example.join("site.toml").to_str().unwrap(),
            "--input",
            example.join("raw.csv").to_str().unwrap(),
            "--output",
            "out2.csv",
        ],
    );
    assert!(r.ok() && !r.stderr.contains("misalignment"), "{}", r.stderr);
}

/// Rotary fits that look wrong are written but said, with the thresholds: the
/// magnetometer's run fitted as the accelerometer's (the residual, the K spread), and a
/// run of 7 positions (the condition number). A good run says nothing.
#[test]
fn a_rotary_fit_of_the_wrong_file_or_too_few_positions_is_warned_about() {
    let dir = scratch();
    let d = dir.path();
    let cal = repo().join("config/example/calibration/INC-0001");
    let rotary = |input: &std::path::Path, out: &str| {
        inclino(
            d,
            &[
                "calibrate",
                "rotary",
                "--sensor",
                "accelerometer",
                "--input",
                input.to_str().unwrap(),
                "--output",
                out,
            ],
        )
    };
    let good = rotary(&cal.join("rotary-accelerometer.csv"), "good.toml");
    assert!(good.ok(), "{}", good.stderr);
    assert!(!good.stderr.contains("warning"), "{}", good.stderr);
    let wrong = rotary(&cal.join("rotary-magnetometer.csv"), "wrong.toml");
    assert!(
        wrong.stderr.contains("of the signal") && wrong.stderr.contains("more than 1 %"),
        "{}\n{}",
        wrong.stdout,
        wrong.stderr
    );
    let text = std::fs::read_to_string(cal.join("rotary-accelerometer.csv")).unwrap();
    let few: Vec<&str> = text.lines().take(8).collect();
    let few = put(d, "seven.csv", &(few.join("\n") + "\n"));
    let seven = rotary(&few, "seven.toml");
    assert!(
        seven.stderr.contains("condition number") && seven.stderr.contains("over 100"),
        "{}\n{}",
        seven.stdout,
        seven.stderr
    );
}

/// The small ones: the subcommand's own help is named on a bad argument; calibrate's
/// options have help; hints for a `;`-separated file, a decimal comma, a calendar time in
/// `t_s`, a TOA5 file; a header-only input is refused.
#[test]
fn small_mistakes_get_a_pointed_message() {
    let dir = scratch();
    let d = dir.path();
    let r = inclino(d, &["process", "--bogus"]);
    assert!(
        r.stderr.contains("see `inclino process --help`"),
        "{}",
        r.stderr
    );
    let r = inclino(d, &["calibrate", "rotary", "--bogus"]);
    assert!(
        r.stderr.contains("see `inclino calibrate rotary --help`"),
        "{}",
        r.stderr
    );
    let help = inclino(d, &["calibrate", "rotary", "--help"]);
    for option in ["--sensor", "--output", "--base"] {
        let line = help
            .stdout
            .lines()
            .find(|l| l.trim_start().starts_with(option))
            .unwrap_or_else(|| panic!("{option} not in {}", help.stdout));
        let described = line.split_once('>').map_or(line, |(_, rest)| rest).trim();
        assert!(!described.is_empty(), "{option} has no help: {line}");
    }
    let site = repo().join("config/example/site.toml");
    let site = site.to_str().unwrap();
    let cases = [
        (
            "semicolon.csv",
            "channel;t_s;a1;a2;a3\n1;0;0;0;1\n",
            "separated by `;`",
        ),
        (
            "comma.csv",
            "channel,t_s,a1,a2,a3,m1,m2,m3,temp_c\n1,0,0,0,1,0,0,0,20,5\n",
            "a decimal comma?",
        ),
        (
            "iso.csv",
            "channel,t_s,a1,a2,a3,m1,m2,m3,temp_c\n1,2026-12-13 10:00:00,0,0,1,0,0,0,20\n",
            "t_s is seconds",
        ),
        (
            "toa5.csv",
            "\"TOA5\",\"CR1000\",\"x\"\n\"TIMESTAMP\",\"RECORD\"\n",
            "--format toa5",
        ),
        (
            "empty.csv",
            "channel,t_s,a1,a2,a3,m1,m2,m3,temp_c\n",
            "no rows after the header",
        ),
    ];
    for (file, text, hint) in cases {
        put(d, file, text);
        let r = inclino(
            d,
            &[
                "process", "--config", site, "--input", file, "--output", "o.csv",
            ],
        );
        crate::common::assert_refused(&r, &[file, hint], Some(&d.join("o.csv")));
    }
}

/// A tilt-only site (no anomaly stage, so no |g| check against a reference) whose sensor
/// file gives |g| = 0.4 g: its samples are flagged `gravity` by the orientation stage's
/// coarse check; the other channels are not.
#[test]
fn a_tilt_only_site_flags_a_gravity_far_from_one_g() {
    let dir = scratch();
    let d = dir.path();
    let example = repo().join("config/example");
    let text = std::fs::read_to_string(example.join("site.toml")).unwrap();
    let mut kept = String::new();
    let mut skipping = false;
    for line in text.lines() {
        if line.starts_with('[') {
            skipping = false;
        }
        if line.starts_with("type = \"deviation\"") || line.starts_with("type = \"anomaly\"") {
            // Drop the `[[stages]]` line just written and the table's options.
            kept.truncate(kept.trim_end().rfind('\n').map_or(0, |i| i + 1));
            skipping = true;
        }
        if !skipping {
            kept.push_str(line);
            kept.push('\n');
        }
    }
    assert!(!kept.contains("\"anomaly\""), "{kept}");
    std::fs::create_dir(d.join("sensors")).unwrap();
    for n in 1..=4 {
        let name = format!("INC-000{n}.toml");
        let mut doc: toml::Table =
            toml::from_str(&std::fs::read_to_string(example.join("sensors").join(&name)).unwrap())
                .unwrap();
        if n == 1 {
            // The wrong scale: 2.5 times the raw units per g the sensor has.
            let acc = doc["accelerometer"].as_table_mut().unwrap();
            let rows = acc["matrix"].as_array_mut().unwrap();
            for row in rows {
                for v in row.as_array_mut().unwrap() {
                    *v = toml::Value::Float(v.as_float().unwrap() * 2.5);
                }
            }
        }
        std::fs::write(
            d.join("sensors").join(&name),
            toml::to_string(&doc).unwrap(),
        )
        .unwrap();
    }
    let site = put(d, "site.toml", &kept);
    let r = inclino(
        d,
        &[
            "process",
            "--config",
            site.to_str().unwrap(),
            "--input",
            example.join("raw.csv").to_str().unwrap(),
            "--output",
            "out.csv",
        ],
    );
    assert!(r.ok(), "{}", r.stderr);
    let (h, rows) = read_results(&d.join("out.csv"));
    let flags = h.iter().position(|c| c == "flags").unwrap();
    let gravity = h.iter().position(|c| c == "gravity").unwrap();
    let mut flagged = [0usize; 5];
    for row in &rows {
        let ch: usize = row[0].parse().unwrap();
        let g: f64 = row[gravity].parse().unwrap();
        if ch == 1 {
            assert!((g - 0.4).abs() < 0.01, "channel 1 |g| {g}");
        }
        if row[flags].split('|').any(|w| w == "gravity") {
            flagged[ch] += 1;
        }
    }
    assert_eq!(flagged, [0, 600, 0, 0, 0], "{}", r.stdout);
}
