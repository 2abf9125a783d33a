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
/// sensor): `inclino baseline` over the first 300 s, then `inclino process`: a 0.2 deg step
/// of tilt1 at t = 400 s (3.49 mm/m, past the action level) raises the channel's alarm; the
/// change before it is the noise it was given (health watches the channel too: a constant
/// reading would be flagged `stuck`).
#[test]
fn a_tilt_only_channel_gets_a_baseline_and_raises_its_alarm() {
    let dir = scratch();
    let d = dir.path();
    let tilt_sensor = put(
        d,
        "TILT-0005.toml",
        "kind = \"tilt\"\nserial = \"TILT-0005\"\n",
    );
    let site = example_site(Some(tilt_sensor.to_str().unwrap())).replacen(
        "date = \"2026-12-13\"",
        "date = \"2026-12-13\"\nbaseline = \"baseline.toml\"",
        1,
    ) + "\n[[stages]]\ntype = \"movement\"\nsmoothing_samples = 1\n\n[[alarms]]\nchannels = [5]\nquantity = \"tilt\"\nunit = \"mm_per_m\"\nlevels = { alert = 0.5, alarm = 1.0, action = 2.0 }\npersistence_s = 5\nhysteresis = 0.1\n";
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
            // A little noise (a constant reading would be, rightly, `stuck`).
            let k: u64 = t.parse::<f64>().unwrap() as u64;
            let noise = |m: u64| ((k * m) % 17) as f64 * 5e-5 - 4e-4;
            let step = if k >= 400 { 0.2 } else { 0.0 };
            let (t1, t2) = (1.25 + step + noise(37), -2.5 + noise(23));
            mixed.push_str(&format!("5,{t},,,,,,,13.5,{t1:?},{t2:?}\n"));
            last_t = Some(t);
        }
    }
    put(d, "raw.csv", &mixed);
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
