//! Tilt-only sensors (sensor file `kind = "tilt"`, docs/interfaces.md; docs/math.md,
//! "Tilt-only sensors"): a mixed site through `inclino process`. The tilt channel's tilts
//! come out as they went in (to 1e-12 deg), with an ideal |g| = 1 and no anomaly or
//! gravity flag; the triad channels' results are those of the same raw rows on the site
//! without the tilt channel, byte for byte.

use crate::common::{assert_refused, inclino, put, read_results, repo, scratch};

/// The example site with absolute sensor paths, and optionally a tilt channel 5.
fn example_site(with_tilt: Option<&str>) -> String {
    let sensors = repo().join("config/example/sensors");
    let text = std::fs::read_to_string(repo().join("config/example/site.toml"))
        .unwrap()
        .replace(
            "sensor = \"sensors/",
            &format!("sensor = \"{}/", sensors.display()),
        );
    match with_tilt {
        None => text,
        Some(sensor) => text.replacen(
            "# The stages run",
            &format!("[[channels]]\nid = 5\nsensor = \"{sensor}\"\n\n# The stages run"),
            1,
        ),
    }
}

fn column(header: &[String], name: &str) -> usize {
    header.iter().position(|h| h == name).unwrap()
}

#[test]
fn a_mixed_site_processes_tilt_only_channels_beside_triads() {
    let dir = scratch();
    let d = dir.path();
    let tilt_sensor = put(
        d,
        "TILT-0005.toml",
        "kind = \"tilt\"\nserial = \"TILT-0005\"\n",
    );
    put(
        d,
        "mixed.toml",
        &example_site(Some(tilt_sensor.to_str().unwrap())),
    );
    put(d, "triads.toml", &example_site(None));
    let raw = std::fs::read_to_string(repo().join("config/example/raw.csv")).unwrap();
    let mut lines = raw.lines();
    let header = lines.next().unwrap();
    assert_eq!(header, "channel,t_s,a1,a2,a3,m1,m2,m3,temp_c");
    let mut mixed = format!("{header},tilt1_deg,tilt2_deg\n");
    let mut tilts = Vec::new();
    let mut last_t = None;
    for line in lines {
        mixed.push_str(&format!("{line},,\n"));
        let t = line.split(',').nth(1).unwrap().to_string();
        if last_t.as_ref() != Some(&t) {
            // One tilt row per time step: a grid over +-30 deg, both signs, odd values.
            let k = tilts.len() as f64;
            let (t1, t2) = (
                -30.0 + (k * 0.37) % 60.0,
                25.0 - (k * 0.61) % 50.0 + 1e-7 * k,
            );
            mixed.push_str(&format!("5,{t},,,,,,,13.5,{t1:?},{t2:?}\n"));
            tilts.push((t1, t2));
            last_t = Some(t);
        }
    }
    put(d, "mixed.csv", &mixed);
    let run = inclino(
        d,
        &[
            "process",
            "--config",
            "mixed.toml",
            "--input",
            "mixed.csv",
            "--output",
            "mixed_results.csv",
        ],
    );
    assert!(run.ok(), "{}", run.stderr);
    let run = inclino(
        d,
        &[
            "process",
            "--config",
            "triads.toml",
            "--input",
            repo().join("config/example/raw.csv").to_str().unwrap(),
            "--output",
            "triad_results.csv",
        ],
    );
    assert!(run.ok(), "{}", run.stderr);

    let (h, rows) = read_results(&d.join("mixed_results.csv"));
    let (h2, triad_rows) = read_results(&d.join("triad_results.csv"));
    assert_eq!(h, h2);
    let ch = column(&h, "channel");
    let mixed_triads: Vec<&Vec<String>> = rows.iter().filter(|r| r[ch] != "5").collect();
    assert_eq!(mixed_triads.len(), triad_rows.len());
    for (a, b) in mixed_triads.iter().zip(&triad_rows) {
        assert_eq!(
            *a, b,
            "a triad channel's result changed beside a tilt channel"
        );
    }
    let tilt_rows: Vec<&Vec<String>> = rows.iter().filter(|r| r[ch] == "5").collect();
    assert_eq!(tilt_rows.len(), tilts.len());
    assert!(tilts.len() >= 100, "{}", tilts.len());
    let (c1, c2, cg, cf) = (
        column(&h, "tilt1_deg"),
        column(&h, "tilt2_deg"),
        column(&h, "gravity"),
        column(&h, "flags"),
    );
    let mut worst: f64 = 0.0;
    for (r, (t1, t2)) in tilt_rows.iter().zip(&tilts) {
        let (o1, o2): (f64, f64) = (r[c1].parse().unwrap(), r[c2].parse().unwrap());
        worst = worst.max((o1 - t1).abs()).max((o2 - t2).abs());
        let g: f64 = r[cg].parse().unwrap();
        assert!((g - 1.0).abs() < 1e-15, "|g| = {g}");
        for flag in ["anomaly", "gravity", "invalid_input", "saturated"] {
            assert!(!r[cf].contains(flag), "flags {}", r[cf]);
        }
    }
    assert!(worst <= 1e-12, "tilts back within {worst} deg");
    eprintln!(
        "tilt-only round trip: {} rows, worst {worst:e} deg",
        tilts.len()
    );
}

#[test]
fn a_tilt_sensor_file_with_a_triad_section_is_refused() {
    let dir = scratch();
    let d = dir.path();
    let bad = put(
        d,
        "TILT.toml",
        "kind = \"tilt\"\n[accelerometer]\nmatrix = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]\noffset = [0.0, 0.0, 0.0]\n",
    );
    put(d, "site.toml", &example_site(Some(bad.to_str().unwrap())));
    put(
        d,
        "raw.csv",
        "channel,t_s,tilt1_deg,tilt2_deg,temp_c\n5,0,1.0,2.0,12\n",
    );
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
        &["TILT.toml", "kind = \"tilt\"", "[accelerometer]"],
        Some(&d.join("out.csv")),
    );
    // Tilts that imply no gravity vector: the cell named.
    put(d, "TILT.toml", "kind = \"tilt\"\n");
    put(
        d,
        "raw.csv",
        "channel,t_s,tilt1_deg,tilt2_deg,temp_c\n5,0,60.0,60.0,12\n",
    );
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
        &["raw.csv", "tilt1_deg", "imply no gravity vector"],
        Some(&d.join("out.csv")),
    );
}

/// The mixed site with a movement stage and alarm levels on channel 5 (a tilt-only
/// sensor, written to `d`) as `site.toml`, and its raw samples as `raw.csv`: the example's
/// triad rows and one tilt row a time step, a little noise (a constant reading would be,
/// rightly, `stuck`) and a 0.2 deg step of tilt1 at t = 400 s (3.49 mm/m, past the action
/// level). `extra` is appended to the site file.
fn monitoring_site_and_raw(d: &std::path::Path, extra: &str) {
    let tilt_sensor = put(
        d,
        "TILT-0005.toml",
        "kind = \"tilt\"\nserial = \"TILT-0005\"\n",
    );
    let site = example_site(Some(tilt_sensor.to_str().unwrap())).replacen(
        "date = \"2026-12-13\"",
        "date = \"2026-12-13\"\nbaseline = \"baseline.toml\"",
        1,
    ) + "\n[[stages]]\ntype = \"movement\"\nsmoothing_samples = 1\n\n[[alarms]]\nchannels = [5]\nquantity = \"tilt\"\nunit = \"mm_per_m\"\nlevels = { alert = 0.5, alarm = 1.0, action = 2.0 }\npersistence_s = 5\nhysteresis = 0.1\n"
        + extra;
    put(d, "site.toml", &site);
    let raw = std::fs::read_to_string(repo().join("config/example/raw.csv")).unwrap();
    let mut lines = raw.lines();
    let header = lines.next().unwrap();
    let mut mixed = format!("{header},tilt1_deg,tilt2_deg\n");
    let mut last_t = None;
    for line in lines {
        mixed.push_str(&format!("{line},,\n"));
        let t = line.split(',').nth(1).unwrap().to_string();
        if last_t.as_ref() != Some(&t) {
            let k: u64 = t.parse::<f64>().unwrap() as u64;
            // Uniform in +-4e-4 deg, from a multiplicative hash of the step (a sawtooth
            // would have identical differences, and any departure from them a spike).
            let noise = |m: u64| {
                let h = ((k + 1) * m).wrapping_mul(2_654_435_761) % (1 << 32);
                h as f64 / 2f64.powi(32) * 8e-4 - 4e-4
            };
            let step = if k >= 400 { 0.2 } else { 0.0 };
            let (t1, t2) = (1.25 + step + noise(37), -2.5 + noise(23));
            mixed.push_str(&format!("5,{t},,,,,,,13.5,{t1:?},{t2:?}\n"));
            last_t = Some(t);
        }
    }
    put(d, "raw.csv", &mixed);
}

/// `inclino baseline` of the monitoring site over its first 300 s.
fn monitoring_baseline(d: &std::path::Path) {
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
            "300",
            "--output",
            "baseline.toml",
        ],
    );
    assert!(run.ok(), "{}", run.stderr);
    let baseline = std::fs::read_to_string(d.join("baseline.toml")).unwrap();
    assert!(baseline.contains("id = 5"), "{baseline}");
}

/// The monitoring site through `inclino process`: the change before the step is the noise
/// it was given (health watches the channel too), the step raises the channel's alarm.
#[test]
fn a_tilt_only_channel_gets_a_baseline_and_raises_its_alarm() {
    let dir = scratch();
    let d = dir.path();
    monitoring_site_and_raw(d, "");
    monitoring_baseline(d);
    let run = inclino(
        d,
        &[
            "process",
            "--config",
            "site.toml",
            "--input",
            "raw.csv",
            "--output",
            "results.csv",
            "--events",
            "events.csv",
        ],
    );
    assert!(run.ok(), "{}", run.stderr);
    let (h, rows) = read_results(&d.join("results.csv"));
    let (ch, level, change) = (
        column(&h, "channel"),
        column(&h, "alarm_level"),
        column(&h, "tilt1_change_deg"),
    );
    let t = column(&h, "t_s");
    let mut before = 0;
    let mut after = 0;
    for r in rows.iter().filter(|r| r[ch] == "5") {
        let t_s: f64 = r[t].parse().unwrap();
        let dt1: f64 = r[change].parse().unwrap();
        if t_s < 400.0 {
            assert!(dt1.abs() < 1e-3, "t {t_s}: change {dt1}");
            assert_eq!(r[level], "normal", "t {t_s}");
            before += 1;
        } else {
            assert!((dt1 - 0.2).abs() < 1e-3, "t {t_s}: change {dt1}");
            // The level rises once the change has lasted `persistence_s`.
            if t_s >= 420.0 {
                assert_eq!(r[level], "action", "t {t_s}: {r:?} {h:?}");
                after += 1;
            }
        }
    }
    assert!(before >= 390 && after >= 170, "{before} {after}");
    let events = std::fs::read_to_string(d.join("events.csv")).unwrap();
    assert!(
        events.lines().any(|l| l.contains(",5,alarm_raised,")),
        "{events}"
    );
}

#[cfg(feature = "rerun")]
/// The colour of a state on the structure, as Rerun stores it (0xRRGGBBAA,
/// docs/rerun-monitoring.md): action is [214, 32, 32].
const ACTION_RGBA: u64 = (214 << 24) | (32 << 16) | (32 << 8) | 0xff;

/// The monitoring site live: `inclino run` (csv source, 20 x real time, the Rerun sink
/// writing a recording) with a subscriber. The tilt channel's results arrive, equal to
/// `inclino process`'s on the same file (bit for bit, the movement columns and alarm level
/// too); health leaves it unflagged; its alarm is raised (event, the run's alarm board);
/// and the recording, accepted by `rerun rrd verify` and read back with rerun-sdk, holds
/// the channel's tilts and change since baseline as the subscriber got them, its alarm
/// log and its colour on the structure.
///
/// Long: one scenario with real processes and files, run once, each check beside the step it
/// checks (split, the steps would pass their state through arguments).
#[cfg(feature = "rerun")] // the recording
#[test]
fn a_live_run_with_a_tilt_only_channel_publishes_alarms_and_records_it_in_rerun() {
    use crate::live::{Proc, SIGTERM, bin, serial, unique_site, wait_for};
    use crate::rerun::{read_rrd, scalars, text_logs, verify};
    use std::time::Duration;

    let _serial = serial();
    let dir = scratch();
    let d = dir.path();
    let name = unique_site("tilt-live");
    monitoring_site_and_raw(
        d,
        "\n[source]\ntype = \"csv\"\npath = \"raw.csv\"\nspeed = 20\n\n[rerun]\ndisplay_rate_hz = 0.0\ndetail_channels = [5]\n",
    );
    let site = std::fs::read_to_string(d.join("site.toml"))
        .unwrap()
        .replace(
            "name = \"example-foundation\"",
            &format!("name = \"{name}\""),
        );
    put(d, "site.toml", &site);
    monitoring_baseline(d);
    let run = inclino(
        d,
        &[
            "process",
            "--config",
            "site.toml",
            "--input",
            "raw.csv",
            "--output",
            "process.csv",
        ],
    );
    assert!(run.ok(), "{}", run.stderr);

    let sub = Proc::spawn(
        "subscriber",
        bin()
            .args([
                "subscribe",
                "--site",
                &name,
                "--duration",
                "120",
                "--output",
            ])
            .arg(d.join("sub.csv"))
            .arg("--events")
            .arg(d.join("events.csv"))
            .arg("--ready-file")
            .arg(d.join("sub.ready")),
    );
    wait_for(&d.join("sub.ready"), Duration::from_secs(30));
    let run = Proc::spawn(
        "run",
        bin().current_dir(d).args([
            "run",
            "--quiet",
            "--config",
            "site.toml",
            "--rrd",
            "tilt.rrd",
        ]),
    );
    let (code, out, err) = run.finish(Duration::from_secs(120));
    assert_eq!(code, Some(0), "run: {err}");
    std::thread::sleep(Duration::from_secs(1));
    sub.signal(SIGTERM);
    let (code, _, err) = sub.finish(Duration::from_secs(30));
    assert_eq!(code, Some(0), "subscriber: {err}");

    // Every result of channel 5 arrived, equal to process's.
    let (h, live) = read_results(&d.join("sub.csv"));
    let (ph, processed) = read_results(&d.join("process.csv"));
    let ch = column(&h, "channel");
    let live5: Vec<&Vec<String>> = live.iter().filter(|r| r[ch] == "5").collect();
    let proc5: Vec<&Vec<String>> = processed
        .iter()
        .filter(|r| r[column(&ph, "channel")] == "5")
        .collect();
    // Nothing lost on the way (a pipeline starved for over 64 ticks, 3.2 s at this speed,
    // would miss raw batches, and count them).
    assert_eq!(
        crate::live::summary_number(&out, "raw batches missed"),
        0,
        "{out}"
    );
    assert_eq!(live5.len(), 600, "{out}");
    assert_eq!(live5.len(), proc5.len());
    let compared = [
        "t_s",
        "zenith_deg",
        "tilt1_deg",
        "tilt2_deg",
        "gravity",
        "flags",
        "tilt1_change_deg",
        "tilt2_change_deg",
        "tilt_change_mm_per_m",
        "alarm_level",
    ];
    for (a, b) in live5.iter().zip(&proc5) {
        for c in compared {
            assert_eq!(a[column(&h, c)], b[column(&ph, c)], "{c}: {a:?} vs {b:?}");
        }
        // Health: no fault on a noisy, healthy tilt reading (the step's first samples
        // jump past the spike detector's median: a spike there is its rule).
        let flags = &a[column(&h, "flags")];
        let t: f64 = a[column(&h, "t_s")].parse().unwrap();
        for f in ["stuck", "spike", "saturated", "invalid_input", "gravity"] {
            if f == "spike" && (400.0..410.0).contains(&t) {
                continue;
            }
            assert!(!flags.contains(f), "{flags}: {a:?}");
        }
    }
    let level = column(&h, "alarm_level");
    let t_col = column(&h, "t_s");
    // As through process: normal before the step, action once it has lasted.
    for r in &live5 {
        let t: f64 = r[t_col].parse().unwrap();
        if t < 400.0 {
            assert_eq!(r[level], "normal", "t {t}");
        } else if t >= 420.0 {
            assert_eq!(r[level], "action", "t {t}");
        }
    }
    assert_eq!(live5.last().unwrap()[level], "action");
    let events = std::fs::read_to_string(d.join("events.csv")).unwrap();
    assert!(
        events.lines().any(|l| l.contains(",5,alarm_raised,")),
        "{events}"
    );
    assert!(
        out.lines()
            .any(|l| l.starts_with("  raised or without data") && l.contains("5 action")),
        "the run's alarm board: {out}"
    );

    // The recording.
    verify(&d.join("tilt.rrd"));
    let rows = read_rrd(&d.join("tilt.rrd"), &[]);
    let slot = 4;
    for (entity, csv) in [
        ("tilt1_deg", "tilt1_deg"),
        ("tilt2_deg", "tilt2_deg"),
        ("tilt_change_mm_per_m", "tilt_change_mm_per_m"),
    ] {
        let series = scalars(&rows, &format!("/series/{entity}"));
        let mut n = 0;
        for r in &live5 {
            let t: f64 = r[t_col].parse().unwrap();
            let got = series
                .get(&((1e9 * t).round() as i64))
                .unwrap_or_else(|| panic!("{entity}: no row at t = {t}"))[slot];
            let want: f64 = r[column(&h, csv)].parse().unwrap();
            assert_eq!(
                got.map(f64::to_bits),
                Some(want.to_bits()),
                "{entity} t {t}"
            );
            n += 1;
        }
        assert_eq!(n, 600, "{entity}");
    }
    let logs = text_logs(&rows, "/alarms/ch5");
    assert!(
        logs.iter()
            .any(|(_, _, t, _)| t.contains("): action, tilt ")),
        "{logs:?}"
    );
    let sensors = rows
        .iter()
        .rfind(|r| r.entity == "/structure/sensors" && r.time_ns.is_some())
        .expect("structure updates");
    let colors = sensors.components["Points3D:colors"].as_array().unwrap();
    assert_eq!(colors[slot].as_u64(), Some(ACTION_RGBA), "{colors:?}");
}

/// The raw archive keeps a tilt-only channel like any other: the mixed example site
/// imported into an archive and reprocessed into a results archive gives the results of
/// `inclino process` on the raw file, bit for bit, tilt channel included.
#[test]
fn a_tilt_site_through_the_archive_and_reprocess_equals_process() {
    let dir = scratch();
    let d = dir.path();
    let site = repo().join("config/example/tilt.toml");
    let raw = repo().join("config/example/raw-tilt.csv");
    let (site, raw) = (site.to_str().unwrap(), raw.to_str().unwrap());
    let run = inclino(d, &["import", "--input", raw, "--output", "archive"]);
    assert!(run.ok(), "{}", run.stderr);
    let run = inclino(
        d,
        &[
            "reprocess",
            "--config",
            site,
            "--archive",
            "archive",
            "--output",
            "results",
            "--quiet",
        ],
    );
    assert!(run.ok(), "{}", run.stderr);
    let run = inclino(
        d,
        &[
            "process",
            "--config",
            site,
            "--input",
            raw,
            "--output",
            "process.csv",
        ],
    );
    assert!(run.ok(), "{}", run.stderr);
    let files = inclino::results_archive::list_files(&d.join("results"), None, None).unwrap();
    let archived: Vec<_> = files
        .results
        .iter()
        .flat_map(|f| inclino::results_archive::read_results(f).unwrap())
        .collect();
    let (header, rows) = read_results(&d.join("process.csv"));
    assert_eq!(archived.len(), rows.len());
    let (ch, t) = (column(&header, "channel"), column(&header, "t_s"));
    let by_key: std::collections::HashMap<(u32, u64), &Vec<String>> = rows
        .iter()
        .map(|r| {
            let t_s: f64 = r[t].parse().unwrap();
            ((r[ch].parse().unwrap(), t_s.to_bits()), r)
        })
        .collect();
    let mut tilt_rows = 0;
    for a in &archived {
        let r = by_key[&(a.channel, a.t_s.to_bits())];
        for (name, value) in [
            ("tilt1_deg", a.tilt1_deg),
            ("tilt2_deg", a.tilt2_deg),
            ("zenith_deg", a.zenith_deg),
            ("azimuth_deg", a.azimuth_deg),
        ] {
            let cell = &r[column(&header, name)];
            let csv: f64 = if cell.is_empty() {
                f64::NAN
            } else {
                cell.parse().unwrap()
            };
            assert!(
                csv.to_bits() == value.to_bits() || csv.is_nan() && value.is_nan(),
                "channel {} t {}: {name} {value} archived, {csv} processed",
                a.channel,
                a.t_s
            );
        }
        tilt_rows += usize::from(a.channel == 5);
    }
    assert_eq!(tilt_rows, 600, "the tilt channel's rows");
}
