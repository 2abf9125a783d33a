//! The shipped examples work as the documentation says: every example config loads, the
//! calibration walk-through of docs/calibration.md reproduces the committed sensor file,
//! and `process` runs on the example site.

use std::path::Path;

use crate::common::{inclino, read_results, repo, scratch};

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), &target).unwrap();
        }
    }
}

#[test]
fn every_example_config_loads() {
    let mut sites = 0;
    let mut sensors = 0;
    let mut stack = vec![repo().join("config")];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let p = entry.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|e| e == "toml") {
                let text = std::fs::read_to_string(&p).unwrap();
                if text.contains("[site]") {
                    let site = inclino::Site::load(&p).unwrap_or_else(|e| panic!("{e}"));
                    // Every stage it names must build.
                    let inputs = inclino_sdk::InputColumns {
                        magnetometer: true,
                        gyro: false,
                        temperature: true,
                    };
                    inclino::Pipeline::build(&site, inputs, &inclino::Registry::builtin())
                        .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
                    sites += 1;
                } else if p.parent().unwrap().ends_with("sensors") {
                    inclino::sensor_file::load(&p).unwrap_or_else(|e| panic!("{e}"));
                    sensors += 1;
                }
            }
        }
    }
    assert!(
        sites >= 1 && sensors >= 4,
        "found {sites} sites, {sensors} sensors"
    );
}

/// The five calibration steps of docs/calibration.md, verbatim, in a copy of config/example.
#[test]
fn walk_through_reproduces_the_committed_sensor_file() {
    let dir = scratch();
    let work = dir.path();
    copy_dir(&repo().join("config/example"), &work.join("config/example"));
    let sensor = "config/example/sensors/INC-0001.toml";
    std::fs::remove_file(work.join(sensor)).unwrap();
    let doc = std::fs::read_to_string(repo().join("docs/calibration.md")).unwrap();
    let section = doc
        .split("## A calibration walk-through")
        .nth(1)
        .and_then(|s| s.split("\n## ").next())
        .expect("docs/calibration.md has the walk-through");
    // Each fenced `inclino calibrate ...` command, continuation lines joined.
    let mut commands = Vec::new();
    for block in section.split("```sh").skip(1) {
        let body = block.split("```").next().unwrap();
        let joined = body.replace("\\\n", " ");
        for line in joined.lines() {
            let line = line.trim();
            if line.starts_with("inclino calibrate") {
                commands.push(line.to_string());
            }
        }
    }
    assert_eq!(
        commands.len(),
        6,
        "the walk-through's calibrate commands: {commands:?}"
    );
    for c in &commands {
        let args: Vec<&str> = c.split_whitespace().skip(1).collect();
        let run = inclino(work, &args);
        assert!(run.ok(), "`{c}` failed: {}", run.stderr);
        assert!(run.stdout.contains("wrote"), "{}", run.stdout);
    }
    let made = std::fs::read_to_string(work.join(sensor)).unwrap();
    let committed = std::fs::read_to_string(repo().join(sensor)).unwrap();
    assert_eq!(
        made, committed,
        "the walk-through no longer gives the committed {sensor}"
    );
}

#[test]
fn process_runs_on_the_example_site() {
    let dir = scratch();
    let out = dir.path().join("results.csv");
    let out_s = out.to_str().unwrap();
    let run = inclino(
        &repo(),
        &[
            "process",
            "--config",
            "config/example/site.toml",
            "--input",
            "config/example/raw.csv",
            "--output",
            out_s,
        ],
    );
    assert!(run.ok(), "{}", run.stderr);
    let (header, rows) = read_results(&out);
    assert_eq!(
        &header[..12],
        [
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
            "flags"
        ]
    );
    assert_eq!(header[12], "true_azimuth_deg");
    assert_eq!(rows.len(), 2400);
    let col = |n: &str| header.iter().position(|h| h == n).unwrap();
    // Channel 1 is the calibrated INC-0001 at zenith 92 deg, azimuth 40 deg (plus a slow
    // settlement of 1e-4 deg): the corrections must bring it back to within the noise.
    let mut worst_zenith: f64 = 0.0;
    let mut worst_azimuth: f64 = 0.0;
    for r in rows.iter().filter(|r| r[0] == "1") {
        let t: f64 = r[col("t_s")].parse().unwrap();
        let z: f64 = r[col("zenith_deg")].parse().unwrap();
        let a: f64 = r[col("azimuth_deg")].parse().unwrap();
        worst_zenith = worst_zenith.max((z - (92.0 + 1e-4 * t / 600.0)).abs());
        worst_azimuth = worst_azimuth.max((a - 40.0).abs());
        assert_eq!(r[col("flags")], "", "row {r:?}");
    }
    assert!(worst_zenith < 0.005, "zenith off by {worst_zenith} deg");
    assert!(worst_azimuth < 0.02, "azimuth off by {worst_azimuth} deg");
    // Channel 4 stands within 0.5 deg of the vertical: flagged, azimuth empty, heading given.
    for r in rows.iter().filter(|r| r[0] == "4") {
        assert!(r[col("flags")].contains("near_vertical"));
        assert_eq!(r[col("azimuth_deg")], "");
        assert!(r[col("heading_deg")].parse::<f64>().is_ok());
    }
    // The failed reading of channel 2 at t = 300 s is flagged and kept.
    let bad: Vec<_> = rows
        .iter()
        .filter(|r| r[0] == "2" && r[1].parse::<f64>() == Ok(300.0))
        .collect();
    assert_eq!(bad.len(), 1);
    assert_eq!(bad[0][col("flags")], "invalid_input");
}

/// The mixed example (config/example/tilt.toml: the live example site and the tilt-only
/// channel 5, raw-tilt.csv) through `process`: channel 5's tilts are the file's angles
/// (within 1e-12 deg), unflagged, |g| = 1; the triad channels' results are those of the
/// site without it (live.toml on raw.csv), byte for byte. Its commented Modbus `[source]`,
/// uncommented (the address made a local port nothing listens on), is accepted by
/// `inclino run`.
#[test]
fn the_tilt_example_processes_and_its_modbus_source_is_accepted() {
    let dir = scratch();
    let d = dir.path();
    let out = |name: &str| d.join(name).to_str().unwrap().to_string();
    let process = |config: &str, input: &str, output: &str| {
        let run = inclino(
            &repo(),
            &[
                "process", "--config", config, "--input", input, "--output", output,
            ],
        );
        assert!(run.ok(), "{}", run.stderr);
    };
    process(
        "config/example/tilt.toml",
        "config/example/raw-tilt.csv",
        &out("tilt.csv"),
    );
    process(
        "config/example/live.toml",
        "config/example/raw.csv",
        &out("triads.csv"),
    );
    let (h, rows) = read_results(&d.join("tilt.csv"));
    let (h2, triads) = read_results(&d.join("triads.csv"));
    assert_eq!(h, h2);
    let col = |n: &str| h.iter().position(|c| c == n).unwrap();
    let mixed: Vec<&Vec<String>> = rows.iter().filter(|r| r[0] != "5").collect();
    assert_eq!(mixed.len(), triads.len());
    for (a, b) in mixed.iter().zip(&triads) {
        assert_eq!(*a, b);
    }
    let raw = std::fs::read_to_string(repo().join("config/example/raw-tilt.csv")).unwrap();
    let given: Vec<(f64, f64)> = raw
        .lines()
        .filter(|l| l.starts_with("5,"))
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            (c[9].parse().unwrap(), c[10].parse().unwrap())
        })
        .collect();
    let five: Vec<&Vec<String>> = rows.iter().filter(|r| r[0] == "5").collect();
    assert_eq!(five.len(), 600);
    assert_eq!(five.len(), given.len());
    for (r, (t1, t2)) in five.iter().zip(&given) {
        let (o1, o2): (f64, f64) = (
            r[col("tilt1_deg")].parse().unwrap(),
            r[col("tilt2_deg")].parse().unwrap(),
        );
        assert!(
            (o1 - t1).abs() <= 1e-12 && (o2 - t2).abs() <= 1e-12,
            "{r:?}"
        );
        assert_eq!(r[col("flags")], "", "{r:?}");
        let g: f64 = r[col("gravity")].parse().unwrap();
        assert!((g - 1.0).abs() < 1e-15, "{g}");
    }

    // The Modbus alternative, uncommented in place of the csv source.
    let text = std::fs::read_to_string(repo().join("config/example/tilt.toml")).unwrap();
    let csv_at = text.find("\n[source]\n").unwrap();
    let modbus_at = text.find("# [source]\n# type = \"modbus\"").unwrap();
    let csv_end = text[csv_at + 1..].find("\n\n").unwrap() + csv_at + 1;
    let block_end = text[modbus_at..].find("\n\n").unwrap() + modbus_at;
    let block: String = text[modbus_at..block_end]
        .lines()
        .map(|l| l.strip_prefix("# ").unwrap_or(l.trim_start_matches('#')))
        .map(|l| format!("{l}\n"))
        .collect();
    let block = block.replace("192.168.1.50:502", "127.0.0.1:1");
    let sensors = repo().join("config/example/sensors");
    let site = format!(
        "{}\n{}\n{block}",
        &text[..csv_at],
        &text[csv_end..block_end.min(modbus_at)]
    )
    .replace(
        "sensor = \"sensors/",
        &format!("sensor = \"{}/", sensors.display()),
    )
    .replace(
        "name = \"example-foundation-tilt\"",
        &format!("name = \"test-tilt-example-{}\"", std::process::id()),
    );
    assert!(site.contains("registers.tilt1_deg"), "{site}");
    std::fs::write(d.join("modbus.toml"), &site).unwrap();
    let run = inclino(
        d,
        &[
            "run",
            "--quiet",
            "--no-rerun",
            "--duration",
            "1",
            "--config",
            "modbus.toml",
        ],
    );
    assert!(run.ok(), "{}\n{site}", run.stderr);
    assert!(run.stdout.contains("modbus unit 5 "), "{}", run.stdout);
}
