//! `calibrate hard-iron` on the turn of a magnetometer whose axes 1 and 2 differ in gain by
//! 12 % (issue 14, part 2; docs/soft-iron.md), through the real binary: the plain fit warns
//! and names the axis ratio, `--soft-iron` writes the correction, and `inclino process`
//! with the corrected sensor file gives an in-plane field flat to the noise and the
//! azimuth and heading to the noise.
//!
//! The readings come from the forward model `u = S_true (t + h) + noise` with
//! `S_true = diag(1.12, 1, 1)`, while the base sensor file believes the identity. The
//! bounds are the physics of that sensor, not outputs of a previous run.

use std::fmt::Write as _;
use std::path::Path;

use inclino::sim::{self, Rng};
use inclino_sdk::TriadCalibration;
use inclino_sdk::model::{self, Orientation};

use crate::common::{inclino, put, read_results, scratch};

const F_NT: f64 = 50_000.0;
const DIP_DEG: f64 = 66.0;
const GAIN: f64 = 1.12;
/// Noise of one reading: magnetometer nT, accelerometer g.
const NOISE_M: f64 = 2.0;
const NOISE_A: f64 = 1e-4;
/// The attitude of the turn and of the processed data: azimuth and zenith of axis 3.
const AZIMUTH: f64 = 72.0;
const ZENITH: f64 = 35.0;

fn true_magnetometer() -> TriadCalibration {
    TriadCalibration {
        matrix: [[GAIN, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        hard_iron: Some([400.0, -250.0, 150.0]),
        ..Default::default()
    }
}

/// Readings at the sighting angles `sightings` (degrees): `(a, m)` raw.
fn readings(sightings: &[f64], rng: &mut Rng) -> Vec<([f64; 3], [f64; 3])> {
    let mag = true_magnetometer();
    let acc = TriadCalibration::default();
    sightings
        .iter()
        .map(|&phi| {
            let o = Orientation::from_deg(AZIMUTH, ZENITH, phi);
            let (g, t) = sim::body_vectors(&o, 1.0, F_NT, DIP_DEG);
            (
                sim::raw_signal(&acc, &g, 20.0, NOISE_A, rng),
                sim::raw_signal(&mag, &t, 20.0, NOISE_M, rng),
            )
        })
        .collect()
}

/// What processing one sensor file gives: the spread of the in-plane (axes 1-2) field,
/// of `|T|`, and the largest azimuth and heading errors, degrees.
struct Outcome {
    in_plane_sd_nt: f64,
    field_sd_nt: f64,
    azimuth_err_deg: f64,
    heading_err_deg: f64,
}

fn sd(xs: &[f64]) -> f64 {
    let m = xs.iter().sum::<f64>() / xs.len() as f64;
    (xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / xs.len() as f64).sqrt()
}

fn angle_diff(a: f64, b: f64) -> f64 {
    (a - b + 540.0).rem_euclid(360.0) - 180.0
}

fn process(dir: &Path, sensor: &Path, raw: &Path, sightings: &[f64]) -> Outcome {
    std::fs::copy(sensor, dir.join("sensors/S.toml")).unwrap();
    let out = dir.join("results.csv");
    let run = inclino(
        dir,
        &[
            "process",
            "--config",
            "site.toml",
            "--input",
            raw.to_str().unwrap(),
            "--output",
            out.to_str().unwrap(),
        ],
    );
    assert!(run.ok(), "process: {}", run.stderr);
    let (header, rows) = read_results(&out);
    let col = |n: &str| header.iter().position(|h| h == n).unwrap();
    assert_eq!(rows.len(), sightings.len());
    let num = |r: &Vec<String>, n: &str| -> f64 {
        r[col(n)]
            .parse()
            .unwrap_or_else(|e| panic!("{n} = {:?}: {e}", r[col(n)]))
    };
    let (mut in_plane, mut field) = (Vec::new(), Vec::new());
    let (mut az_err, mut hd_err): (f64, f64) = (0.0, 0.0);
    for (r, &phi) in rows.iter().zip(sightings) {
        let (az, zen, sig) = (
            num(r, "azimuth_deg"),
            num(r, "zenith_deg"),
            num(r, "sighting_deg"),
        );
        let (f, dip) = (num(r, "field_nt"), num(r, "dip_deg"));
        // The body field the pipeline saw, rebuilt from its own angles, |T| and dip.
        let t =
            Orientation::from_deg(az, zen, sig).to_body(&model::field_fixed(f, dip.to_radians()));
        in_plane.push(t[0].hypot(t[1]));
        field.push(f);
        az_err = az_err.max(angle_diff(az, AZIMUTH).abs());
        hd_err = hd_err.max(angle_diff(num(r, "heading_deg"), AZIMUTH + phi).abs());
    }
    Outcome {
        in_plane_sd_nt: sd(&in_plane),
        field_sd_nt: sd(&field),
        azimuth_err_deg: az_err,
        heading_err_deg: hd_err,
    }
}

// Long: one scenario with real processes and files, run once, each check beside the step it
// checks (split, the steps would pass their state through arguments).
#[test]
fn soft_iron_of_a_12_percent_gain_mismatch() {
    let dir = scratch();
    let d = dir.path();
    let mut rng = Rng::new(14);

    // The on-site turn: 36 readings at unequal steps about axis 3.
    let mut turn = String::from("turn_deg,m1,m2,m3,a1,a2,a3\n");
    let mut angles = Vec::new();
    let mut psi = 0.0;
    while psi < 360.0 {
        angles.push(psi);
        psi += rng.uniform(6.0, 14.0);
    }
    let turn_sightings: Vec<f64> = angles.iter().map(|p| 10.0 + p).collect();
    for (p, (a, m)) in angles.iter().zip(readings(&turn_sightings, &mut rng)) {
        let _ = writeln!(
            turn,
            "{p},{},{},{},{},{},{}",
            m[0], m[1], m[2], a[0], a[1], a[2]
        );
    }
    put(d, "turn.csv", &turn);
    put(
        d,
        "base.toml",
        "serial = \"SIM-14\"\n\n[accelerometer]\n\n[magnetometer]\n",
    );
    let (field, dip) = (format!("{F_NT}"), format!("{DIP_DEG}"));
    let calibrate_from = |base: &str, extra: &[&str], output: &str| {
        let mut args = vec![
            "calibrate",
            "hard-iron",
            "--field",
            &field,
            "--dip",
            &dip,
            "--base",
            base,
            "--input",
            "turn.csv",
            "--output",
            output,
        ];
        args.extend_from_slice(extra);
        let run = inclino(d, &args);
        assert!(run.ok(), "calibrate {extra:?}: {}", run.stderr);
        println!("{}", run.stdout);
        run.stdout
    };
    let calibrate = |extra: &[&str], output: &str| calibrate_from("base.toml", extra, output);

    // Without --soft-iron: the warning, naming what it means and the axis ratio.
    let plain = calibrate(&[], "hard.toml");
    assert!(plain.contains("warning: the turn is an ellipse"), "{plain}");
    assert!(plain.contains("soft iron"), "{plain}");
    assert!(plain.contains("gain mismatch"), "{plain}");
    assert!(
        !plain.contains("wobbled"),
        "the ellipse explains the residual: {plain}"
    );
    let ratio: f64 = plain
        .split("axis ratio ")
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no axis ratio in {plain}"));
    // The ellipse's axis ratio is the gain ratio; its error from 2 nT of noise on a
    // radius of F sin(zenith) ~ 29 000 nT over 36 readings is ~1e-5.
    assert!((ratio - GAIN).abs() < 1e-3, "axis ratio {ratio}");
    let hard = std::fs::read_to_string(d.join("hard.toml")).unwrap();
    assert!(!hard.contains("soft_iron"), "{hard}");

    // With --soft-iron: W written.
    let fitted = calibrate(&["--soft-iron"], "soft.toml");
    assert!(fitted.contains("soft iron written"), "{fitted}");
    assert!(
        !fitted.contains("warning: the turn is an ellipse"),
        "{fitted}"
    );
    let soft = std::fs::read_to_string(d.join("soft.toml")).unwrap();
    assert!(soft.contains("soft_iron = "), "{soft}");
    assert!(soft.contains("[fit.soft_iron]"), "{soft}");

    // Again without --soft-iron on the corrected file: W and its report go, and it says so.
    let again = calibrate_from("soft.toml", &[], "again.toml");
    assert!(
        again.contains("soft iron in the base calibration was ignored and removed"),
        "{again}"
    );
    let again = std::fs::read_to_string(d.join("again.toml")).unwrap();
    assert!(!again.contains("soft_iron"), "{again}");

    // Fresh data at the same attitude, every 5 deg of sighting, new noise.
    let sightings: Vec<f64> = (0..72).map(|k| 5.0 * k as f64 + 2.5).collect();
    let mut raw = String::from("channel,t_s,a1,a2,a3,m1,m2,m3,temp_c\n");
    for (k, (a, m)) in readings(&sightings, &mut rng).into_iter().enumerate() {
        let _ = writeln!(
            raw,
            "1,{},{},{},{},{},{},{},20",
            k as f64 * 0.1,
            a[0],
            a[1],
            a[2],
            m[0],
            m[1],
            m[2]
        );
    }
    let raw_path = put(d, "raw.csv", &raw);
    put(
        d,
        "site.toml",
        "[site]\nname = \"soft-iron-test\"\n\n[[channels]]\nid = 1\nsensor = \"sensors/S.toml\"\n\n\
         [[stages]]\ntype = \"misalignment\"\n\n[[stages]]\ntype = \"orientation\"\n",
    );
    std::fs::create_dir_all(d.join("sensors")).unwrap();
    let before = process(d, &d.join("hard.toml"), &raw_path, &sightings);
    let after = process(d, &d.join("soft.toml"), &raw_path, &sightings);
    println!(
        "12 % gain mismatch, zenith {ZENITH} deg, noise {NOISE_M} nT / {NOISE_A} g: in-plane \
         field sd {:.1} -> {:.2} nT, |T| sd {:.1} -> {:.2} nT, largest azimuth error {:.3} -> \
         {:.4} deg, largest heading error {:.3} -> {:.4} deg",
        before.in_plane_sd_nt,
        after.in_plane_sd_nt,
        before.field_sd_nt,
        after.field_sd_nt,
        before.azimuth_err_deg,
        after.azimuth_err_deg,
        before.heading_err_deg,
        after.heading_err_deg
    );

    // Physics of the uncorrected ellipse: the in-plane field R (1 + (k - 1) cos^2 psi)
    // about its mean scatters by R (k - 1) / sqrt(8); R = F |sin(the angle between T and
    // axis 3)|, from the truth.
    let (_, t) = sim::body_vectors(
        &Orientation::from_deg(AZIMUTH, ZENITH, 0.0),
        1.0,
        F_NT,
        DIP_DEG,
    );
    let r = t[0].hypot(t[1]);
    let ellipse_sd = r * (GAIN - 1.0) / 8f64.sqrt();
    assert!(
        before.in_plane_sd_nt > 0.8 * ellipse_sd,
        "uncorrected sd {} vs {ellipse_sd}",
        before.in_plane_sd_nt
    );
    // Corrected: the noise of one reading's in-plane magnitude (NOISE_M, a little less
    // through W on axis 1), with room for the fit's own error.
    assert!(
        after.in_plane_sd_nt < 1.5 * NOISE_M,
        "corrected in-plane sd {} nT",
        after.in_plane_sd_nt
    );
    assert!(
        after.field_sd_nt < 1.5 * NOISE_M,
        "corrected |T| sd {}",
        after.field_sd_nt
    );
    // The uncorrected in-plane angle errs by up to asin((k - 1) / (k + 1)) = 3.2 deg; the
    // azimuth takes a large part of it at this attitude.
    let in_plane_err = ((GAIN - 1.0) / (GAIN + 1.0)).asin().to_degrees();
    assert!(
        before.azimuth_err_deg > 0.25 * in_plane_err,
        "uncorrected azimuth error {}",
        before.azimuth_err_deg
    );
    // Corrected: the noise's azimuth error per reading is about NOISE_M over the horizontal
    // field (F cos I) plus the tilt noise NOISE_A times tan I; the largest of 72 readings
    // within 5 of those sigmas.
    let noise_deg = (NOISE_M / (F_NT * DIP_DEG.to_radians().cos())
        + NOISE_A * DIP_DEG.to_radians().tan())
    .to_degrees();
    assert!(
        after.azimuth_err_deg < 5.0 * noise_deg,
        "corrected azimuth error {} deg vs noise {noise_deg}",
        after.azimuth_err_deg
    );
    assert!(
        after.heading_err_deg
            < 5.0 * noise_deg + 5.0 * NOISE_A.to_degrees() / ZENITH.to_radians().sin(),
        "corrected heading error {} deg",
        after.heading_err_deg
    );
    assert!(before.heading_err_deg > 10.0 * after.heading_err_deg);
}

/// A singular `soft_iron`, or one under `[accelerometer]`, is refused naming the file and
/// the key.
#[test]
fn bad_soft_iron_is_refused() {
    let dir = scratch();
    let d = dir.path();
    put(
        d,
        "site.toml",
        "[site]\nname = \"soft-iron-test\"\n\n[[channels]]\nid = 1\nsensor = \"S.toml\"\n\n\
         [[stages]]\ntype = \"misalignment\"\n\n[[stages]]\ntype = \"orientation\"\n",
    );
    put(
        d,
        "raw.csv",
        "channel,t_s,a1,a2,a3,m1,m2,m3\n1,0,0.1,0.2,0.97,20000,1000,45000\n",
    );
    let out = d.join("results.csv");
    let run_with = |sensor: &str| {
        put(d, "S.toml", sensor);
        inclino(
            d,
            &[
                "process",
                "--config",
                "site.toml",
                "--input",
                "raw.csv",
                "--output",
                out.to_str().unwrap(),
            ],
        )
    };
    let run = run_with("[accelerometer]\n\n[magnetometer]\nsoft_iron = [[1.0, 2.0], [2.0, 4.0]]\n");
    crate::common::assert_refused(&run, &["S.toml", "soft_iron", "singular"], Some(&out));
    let run = run_with("[accelerometer]\nsoft_iron = [[1.0, 0.0], [0.0, 1.0]]\n\n[magnetometer]\n");
    crate::common::assert_refused(
        &run,
        &["S.toml", "soft_iron", "magnetometer only"],
        Some(&out),
    );
    let run = run_with("[accelerometer]\n\n[magnetometer]\nsoft_iron = [1.0, 0.0, 0.0, 1.0]\n");
    // A flat list: the line and the shape it should have.
    crate::common::assert_refused(&run, &["S.toml", "line 4", "array of length 2"], Some(&out));
}
