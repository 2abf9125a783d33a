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
