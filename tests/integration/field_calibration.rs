//! `inclino calibrate field` through the binary (issue 14, part 3; docs/calibration.md,
//! "Calibration without a table"): a simulated sensor with every error of the forward
//! model is held still in 24 poses with a tumble between them; the written sensor file
//! is processed by `inclino process` (misalignment, orientation, uncertainty), and the
//! angles of fresh orientations must fall within the uncertainty stage's sigmas built from
//! the field fit's covariance. Bad logs are refused naming the file and the line.

use std::fmt::Write as _;

use inclino_misalignment::field_sim::{self, SimConfig};
use inclino_sdk::model;
use inclino_sdk::rng::Rng;

use crate::common::{assert_refused, inclino, put, read_results, scratch};

fn log_csv(samples: &[inclino_misalignment::field::LogSample]) -> String {
    let mut s = String::from("time_s,a1,a2,a3,m1,m2,m3\n");
    for (k, x) in samples.iter().enumerate() {
        let m = x.m.unwrap();
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{}",
            k as f64 * 0.02,
            x.a[0],
            x.a[1],
            x.a[2],
            m[0],
            m[1],
            m[2]
        );
    }
    s
}

fn angle_diff(a: f64, b: f64) -> f64 {
    (a - b + 540.0).rem_euclid(360.0) - 180.0
}

// Long: one scenario with real processes and files, run once, each check beside the step it
// checks (split, the steps would pass their state through arguments).
#[test]
fn field_calibration_is_used_by_process_with_its_uncertainty() {
    let dir = scratch();
    let d = dir.path();
    let mut rng = Rng::new(31);
    let sensor = field_sim::random_sensor(&mut rng);
    let c = SimConfig::default();
    let log = field_sim::simulate(&sensor, &c, &mut rng);
    put(d, "poses.csv", &log_csv(&log.samples));
    put(
        d,
        "base.toml",
        "serial = \"SIM-FIELD\"\n\n[accelerometer]\n\n[magnetometer]\nhard_iron = [1.0, 2.0, 3.0]\n",
    );
    let run = inclino(
        d,
        &[
            "calibrate",
            "field",
            "--input",
            "poses.csv",
            "--base",
            "base.toml",
            "--output",
            "S.toml",
            "--field",
            "50000",
            "--dip",
            "66",
        ],
    );
    assert!(run.ok(), "calibrate field: {}", run.stderr);
    println!("{}", run.stdout);
    assert!(run.stdout.contains("24 still poses"), "{}", run.stdout);
    assert!(run.stdout.contains("dip given 66 deg"), "{}", run.stdout);
    let written = std::fs::read_to_string(d.join("S.toml")).unwrap();
    assert!(written.contains("[fit.field.accelerometer]"), "{written}");
    assert!(written.contains("[fit.field.magnetometer]"), "{written}");
    assert!(
        !written.contains("hard_iron = "),
        "the hard iron is in the offset now: {written}"
    );
    assert!(written.contains("SIM-FIELD"));

    // Fresh orientations, noise-free readings of the true sensor; the truth is the
    // accelerometer's own frame (its mounting in the housing is not observable).
    let (_, q) = field_sim::lq(&sensor.accel.sensitivity());
    let g_fixed = model::gravity_fixed(1.0);
    let t_fixed = model::field_fixed(c.field_nt, c.dip_deg.to_radians());
    let mut raw = String::from("channel,t_s,a1,a2,a3,m1,m2,m3\n");
    let mut truth = Vec::new();
    let mut k = 0;
    while truth.len() < 40 {
        let r = field_sim::random_pose(&mut rng);
        let (g, t) = (r * g_fixed, r * t_fixed);
        let zen = model::zenith_rad(&(q * g)).to_degrees();
        if !(15.0..165.0).contains(&zen) {
            continue;
        }
        let a = model::angles(&(q * g), Some(&(q * t)));
        truth.push((
            a.zenith_rad.to_degrees(),
            a.azimuth_rad.unwrap().to_degrees(),
        ));
        let (ua, um) = (sensor.accel.forward(&g), sensor.mag.forward(&t));
        let _ = writeln!(
            raw,
            "1,{},{},{},{},{},{},{}",
            k as f64 * 0.1,
            ua[0],
            ua[1],
            ua[2],
            um[0],
            um[1],
            um[2]
        );
        k += 1;
    }
    put(d, "raw.csv", &raw);
    std::fs::create_dir_all(d.join("sensors")).unwrap();
    std::fs::copy(d.join("S.toml"), d.join("sensors/S.toml")).unwrap();
    put(
        d,
        "site.toml",
        "[site]\nname = \"field-calibration-test\"\n\n[[channels]]\nid = 1\nsensor = \"sensors/S.toml\"\n\n\
         [[stages]]\ntype = \"misalignment\"\n\n[[stages]]\ntype = \"orientation\"\n\n\
         [[stages]]\ntype = \"uncertainty\"\nnoise_factor = 0\n",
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
            "results.csv",
        ],
    );
    assert!(run.ok(), "process: {}", run.stderr);
    let (header, rows) = read_results(&d.join("results.csv"));
    let col = |n: &str| {
        header
            .iter()
            .position(|h| h == n)
            .unwrap_or_else(|| panic!("no {n}"))
    };
    let num = |r: &Vec<String>, n: &str| -> f64 { r[col(n)].parse().unwrap() };
    assert_eq!(rows.len(), truth.len());
    let (mut within, mut worst) = (0, 0.0f64);
    for (r, (zen, az)) in rows.iter().zip(&truth) {
        for (err, sd) in [
            (num(r, "zenith_deg") - zen, num(r, "zenith_sd_deg")),
            (
                angle_diff(num(r, "azimuth_deg"), *az),
                num(r, "azimuth_sd_deg"),
            ),
        ] {
            assert!(sd.is_finite() && sd > 0.0, "sigma {sd}");
            worst = worst.max(err.abs() / sd);
            if err.abs() < sd {
                within += 1;
            }
        }
    }
    let share = within as f64 / (2 * truth.len()) as f64;
    println!(
        "field calibration through process: {share:.2} of the angle errors within 1 sigma, worst {worst:.2} sigma"
    );
    // One calibration: the errors of the 80 angles are correlated (one parameter error
    // shows in all), so the bounds are loose; the library test checks the distribution.
    assert!(worst < 5.0, "worst {worst} sigma");
    assert!(share > 0.3, "{share} within 1 sigma");
}

#[test]
fn bad_logs_are_refused_naming_file_and_line() {
    let dir = scratch();
    let d = dir.path();
    let mut rng = Rng::new(32);
    let sensor = field_sim::random_sensor(&mut rng);
    let log = field_sim::simulate(&sensor, &SimConfig::default(), &mut rng);
    let mut text = log_csv(&log.samples);
    // Line 5 of the file (the header is line 1): a word for a number.
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    lines[4] = "0.08,0.01,abc,0.99,100,200,300".into();
    put(d, "bad.csv", &(lines.join("\n") + "\n"));
    let out = d.join("S.toml");
    let args = |input: &str| -> Vec<String> {
        [
            "calibrate",
            "field",
            "--input",
            input,
            "--output",
            "S.toml",
            "--field",
            "50000",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect()
    };
    let run_with = |input: &str| {
        let a = args(input);
        let a: Vec<&str> = a.iter().map(|s| s.as_str()).collect();
        inclino(d, &a)
    };
    assert_refused(
        &run_with("bad.csv"),
        &["bad.csv:5:", "a2", "abc"],
        Some(&out),
    );
    // Time going back on line 8.
    let mut lines: Vec<String> = log_csv(&log.samples).lines().map(String::from).collect();
    lines[7] = lines[7].replacen("0.12,", "0.1,", 1);
    assert!(lines[7].starts_with("0.1,"), "{}", lines[7]);
    put(d, "back.csv", &(lines.join("\n") + "\n"));
    assert_refused(
        &run_with("back.csv"),
        &["back.csv:8:", "time_s", "not after the previous row's time"],
        Some(&out),
    );
    // Only two magnetometer columns.
    put(d, "two.csv", "a1,a2,a3,m1,m2\n0,0,1,1,2\n");
    assert_refused(&run_with("two.csv"), &["two.csv", "m1, m2, m3"], Some(&out));
    // Five poses: refused naming the count and what is needed.
    let five = field_sim::simulate(
        &sensor,
        &SimConfig {
            poses: 5,
            ..Default::default()
        },
        &mut rng,
    );
    text = log_csv(&five.samples);
    put(d, "five.csv", &text);
    assert_refused(
        &run_with("five.csv"),
        &["five.csv", "only 5 still pose(s)", "at least 6"],
        Some(&out),
    );
    // No --field with magnetometer columns.
    put(d, "log.csv", &log_csv(&log.samples));
    let run = inclino(
        d,
        &[
            "calibrate",
            "field",
            "--input",
            "log.csv",
            "--output",
            "S.toml",
        ],
    );
    assert_refused(&run, &["log.csv", "total field"], Some(&out));
    // The log as the output: refused before anything is written.
    let run = inclino(
        d,
        &[
            "calibrate",
            "field",
            "--input",
            "log.csv",
            "--output",
            "log.csv",
            "--field",
            "50000",
        ],
    );
    assert_refused(
        &run,
        &["--output log.csv is the same file as --input"],
        None,
    );
    assert_eq!(
        std::fs::read_to_string(d.join("log.csv")).unwrap(),
        log_csv(&log.samples)
    );
}

/// A magnetometer whose tumble is not an ellipsoid (here on the hyperboloid
/// `x^2 + y^2 - z^2 = F^2`, every direction the coverage rule asks for reached): refused
/// naming the file, the triad and what it means, nothing written.
#[test]
fn a_tumble_not_on_an_ellipsoid_is_refused() {
    let dir = scratch();
    let d = dir.path();
    let mut rng = Rng::new(33);
    let sensor = field_sim::random_sensor(&mut rng);
    let c = SimConfig::default();
    let mut log = field_sim::simulate(&sensor, &c, &mut rng);
    let t_fixed = model::field_fixed(c.field_nt, c.dip_deg.to_radians());
    let period = c.hold + c.moves;
    for (i, s) in log.samples.iter_mut().enumerate() {
        let t = (log.poses[(i / period).min(log.poses.len() - 1)] * t_fixed).normalize();
        let (u, v) = (t[1].atan2(t[0]), 1.5 * t[2]);
        let m = [v.cosh() * u.cos(), v.cosh() * u.sin(), v.sinh()];
        s.m = Some(m.map(|x| c.field_nt * x + c.mag_noise * rng.normal()));
    }
    put(d, "hyper.csv", &log_csv(&log.samples));
    let out = d.join("S.toml");
    let run = inclino(
        d,
        &[
            "calibrate",
            "field",
            "--input",
            "hyper.csv",
            "--output",
            "S.toml",
            "--field",
            "50000",
        ],
    );
    assert_refused(
        &run,
        &[
            "hyper.csv",
            "the magnetometer readings do not lie on an ellipsoid",
            "constant field",
        ],
        Some(&out),
    );
}
