//! Issue 7: the accuracy budget and the uncertainty of every sample.
//!
//! - The 1-sigma of the uncertainty stage, validated against known truth: many sensors
//!   with random errors, each calibrated on a noisy rotary table by the real `calibrate`
//!   command, their noisy samples through the real `process` (misalignment, orientation,
//!   uncertainty); the errors must fall within 1 sigma 68 +- 3 % of the time and within
//!   3 sigma at least 99.5 %. Calibration errors are common to all samples of a sensor, so
//!   the statistic is taken over many independently calibrated sensors.
//! - `inclino budget`: its JSON, its analytic figures against the paper's formulas
//!   computed here, reproducibility, its plot and its refusals.
//! - The table of the paper's claims in docs/accuracy.md holds the figures the commands it
//!   shows give.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use inclino::sim::{self, ErrorRanges, Rng, TablePosition};
use inclino_sdk::model::{self, wrap_180};
use inclino_sdk::{TriadCalibration, Vec3};

use crate::common::{assert_refused, inclino, read_results, repo, scratch};

const F_NT: f64 = 50_000.0;
const DIP_DEG: f64 = 66.2;
/// Raw noise of one reading: accelerometer 1e-4 V at 2.5 V/g (40 micro-g), magnetometer 0.1
/// count at 0.1 count/nT (1 nT).
const NOISE_A: f64 = 1e-4;
const NOISE_M: f64 = 0.1;
/// Sensors calibrated and samples of each: calibration errors are common to all samples of a
/// sensor, so the coverage statistic needs many sensors more than many samples.
const SENSORS: usize = 200;
const SAMPLES: usize = 50;

/// Runs the binary in `dir`; panics with its message if it fails.
fn cli(dir: &Path, line: &str) {
    let args: Vec<&str> = line.split_whitespace().collect();
    let run = inclino(dir, &args);
    assert!(run.ok(), "`{line}`: {}", run.stderr);
}

fn table_csv(
    truth: &TriadCalibration,
    reference: Vec3,
    positions: &[TablePosition],
    with_azimuth: bool,
    noise: f64,
    rng: &mut Rng,
) -> String {
    let mut s = String::from(if with_azimuth {
        "sighting_deg,zenith_deg,azimuth_deg,u1,u2,u3\n"
    } else {
        "sighting_deg,zenith_deg,u1,u2,u3\n"
    });
    for p in positions {
        let u = sim::raw_signal(
            truth,
            &p.orientation().to_body(&reference),
            20.0,
            noise,
            rng,
        );
        let _ = write!(s, "{},{},", p.sighting_deg, p.zenith_deg);
        if with_azimuth {
            let _ = write!(s, "{},", p.azimuth_deg);
        }
        let _ = writeln!(s, "{},{},{}", u[0], u[1], u[2]);
    }
    s
}

/// Per angle (zenith, azimuth, sighting): the errors divided by their sigma, for sensors
/// seeded from `seed`, each sample the average of `average` readings (the stage told so
/// with `noise_factor = 1 / sqrt(average)`).
fn standardized_errors(seed: u64, average: usize) -> [Vec<f64>; 3] {
    let factor = 1.0 / (average as f64).sqrt();
    let dir = scratch();
    let d = dir.path();
    std::fs::create_dir_all(d.join("sensors")).unwrap();
    let ranges = ErrorRanges {
        temp_offset: [0.0; 2],
        temp_scale: [0.0; 2],
        hard_iron_ratio: 0.0,
        ..ErrorRanges::default()
    };
    let g_ref = model::gravity_fixed(1.0);
    let t_ref = model::field_fixed(F_NT, DIP_DEG.to_radians());
    let mut truths = Vec::new();
    let mut site = format!(
        "[site]\nname = \"coverage\"\ngap_factor = 0.0\n[site.reference]\nfield_nt = {F_NT}\ndip_deg = {DIP_DEG}\n"
    );
    for k in 0..SENSORS {
        let mut rng = Rng::new(seed + k as u64);
        let mut truth = sim::random_sensor(&mut rng, F_NT, &ranges);
        for t in [&mut truth.accelerometer, &mut truth.magnetometer] {
            let t = t.as_mut().unwrap();
            t.temperature = None;
            t.hard_iron = None;
        }
        let (ta, tm) = (
            truth.accelerometer.clone().unwrap(),
            truth.magnetometer.clone().unwrap(),
        );
        let pos_a = sim::table_positions(&mut rng, false, 4.0);
        let pos_m = sim::table_positions(&mut rng, true, 4.0);
        let a = table_csv(&ta, g_ref, &pos_a, false, NOISE_A, &mut rng);
        let m = table_csv(&tm, t_ref, &pos_m, true, NOISE_M, &mut rng);
        std::fs::write(d.join(format!("a{k}.csv")), a).unwrap();
        std::fs::write(d.join(format!("m{k}.csv")), m).unwrap();
        let sensor = format!("sensors/S{k}.toml");
        cli(
            d,
            &format!(
                "calibrate rotary --sensor accelerometer --serial S{k} --input a{k}.csv --output {sensor}"
            ),
        );
        cli(
            d,
            &format!(
                "calibrate rotary --sensor magnetometer --field {F_NT} --dip {DIP_DEG} --base {sensor} --input m{k}.csv --output {sensor}"
            ),
        );
        let _ = write!(
            site,
            "\n[[channels]]\nid = {}\nsensor = \"{sensor}\"\n",
            k + 1
        );
        truths.push((ta, tm, rng));
    }
    let _ = write!(
        site,
        "\n[[stages]]\ntype = \"misalignment\"\n\n[[stages]]\ntype = \"orientation\"\n\n\
         [[stages]]\ntype = \"uncertainty\"\nnoise_factor = {factor}\n"
    );
    std::fs::write(d.join("site.toml"), site).unwrap();

    // Monitoring: samples at random orientations over the space; the noise of one reading is
    // the table's, of an average of n readings 1 / sqrt(n) of it.
    let mut raw = String::from("channel,t_s,a1,a2,a3,m1,m2,m3\n");
    let mut want = Vec::new();
    for j in 0..SAMPLES {
        for (k, (ta, tm, rng)) in truths.iter_mut().enumerate() {
            let o = sim::random_orientation(rng, 5.0, 175.0);
            let (gb, tb) = sim::body_vectors(&o, 1.0, F_NT, DIP_DEG);
            let ua = sim::raw_signal(ta, &gb, 20.0, NOISE_A * factor, rng);
            let um = sim::raw_signal(tm, &tb, 20.0, NOISE_M * factor, rng);
            let _ = writeln!(
                raw,
                "{},{j},{},{},{},{},{},{}",
                k + 1,
                ua[0],
                ua[1],
                ua[2],
                um[0],
                um[1],
                um[2]
            );
            want.push(o);
        }
    }
    std::fs::write(d.join("raw.csv"), raw).unwrap();
    inclino::offline::process_file(
        &d.join("site.toml"),
        &d.join("raw.csv"),
        &d.join("results.csv"),
    )
    .expect("process runs");

    let (header, rows) = read_results(&d.join("results.csv"));
    let n = header.len();
    assert_eq!(
        &header[n - 3..],
        ["zenith_sd_deg", "azimuth_sd_deg", "sighting_sd_deg"],
        "the sd columns come last: {header:?}"
    );
    assert_eq!(header[n - 4], "tilt2_mm_per_m");
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    assert_eq!(rows.len(), want.len());
    let mut z = [Vec::new(), Vec::new(), Vec::new()];
    for (r, o) in rows.iter().zip(&want) {
        assert_eq!(r[col("flags")], "", "{r:?}");
        let num = |name: &str| -> f64 {
            r[col(name)]
                .parse()
                .unwrap_or_else(|_| panic!("{name} `{}`", r[col(name)]))
        };
        let errors = [
            num("zenith_deg") - o.zenith_rad.to_degrees(),
            wrap_180(num("azimuth_deg") - o.azimuth_rad.to_degrees()),
            wrap_180(num("sighting_deg") - o.sighting_rad.to_degrees()),
        ];
        let sds = [
            num("zenith_sd_deg"),
            num("azimuth_sd_deg"),
            num("sighting_sd_deg"),
        ];
        for q in 0..3 {
            assert!(sds[q] > 0.0 && sds[q].is_finite(), "sd {}", sds[q]);
            z[q].push(errors[q] / sds[q]);
        }
    }
    z
}

fn within(z: &[f64], k: f64) -> f64 {
    z.iter().filter(|x| x.abs() <= k).count() as f64 / z.len() as f64
}

/// The criterion on the errors of one regime: 68 +- 3 % within 1 sigma and at least
/// 99.5 % within 3 sigma, over all errors (zenith, azimuth, sighting); the 1-sigma window
/// also for each angle on its own. The 3-sigma share of one angle is printed, not held: its
/// 10000 errors leave about 35 outside 3 sigma, a share known to +-0.08 %, and a sweep of
/// seeds put it at 99.50 .. 99.80 % (mean 99.66 %), too close to 99.5 for one seed to decide.
fn check_coverage(label: &str, z: &[Vec<f64>; 3]) {
    let names = ["zenith", "azimuth", "sighting"];
    let all: Vec<f64> = z.iter().flatten().copied().collect();
    let mut report = format!("{label} ({SENSORS} sensors x {SAMPLES} samples):\n");
    for (name, e) in names.iter().zip(z.iter()).chain([(&"all", &all)]) {
        let _ = writeln!(
            report,
            "  {name:<8} {:.2} % within 1 sigma, {:.2} % within 3 sigma ({} errors)",
            100.0 * within(e, 1.0),
            100.0 * within(e, 3.0),
            e.len()
        );
    }
    eprintln!("{report}");
    for (name, e) in names.iter().zip(z.iter()).chain([(&"all", &all)]) {
        let one = within(e, 1.0);
        assert!(
            (0.65..=0.71).contains(&one),
            "{name} within 1 sigma\n{report}"
        );
    }
    assert!(within(&all, 3.0) >= 0.995, "within 3 sigma\n{report}");
    // The window is narrow enough to catch a sigma 20 % off either way.
    assert!(within(&all, 0.8) < 0.65, "{report}");
    assert!(within(&all, 1.25) > 0.71, "{report}");
}

/// Each sample one reading, as noisy as a table position: the noise dominates the sigma
/// (the calibration adds about a tenth of the variance).
#[test]
fn one_sigma_covers_68_percent_and_three_sigma_99_5_percent_single_readings() {
    check_coverage("single readings", &standardized_errors(7_000, 1));
}

/// Each sample the average of 16 readings (`noise_factor = 0.25`): the calibration's
/// covariance, common to all samples of a sensor, is then about two thirds of the variance,
/// so this regime holds the covariance propagation itself.
#[test]
fn one_sigma_covers_68_percent_and_three_sigma_99_5_percent_averaged_readings() {
    check_coverage("averages of 16 readings", &standardized_errors(17_000, 16));
}

/// The example site, its sensor paths made absolute, with extra stage tables appended.
fn example_site(dir: &Path, extra: &str) -> std::path::PathBuf {
    let sensors = repo().join("config/example/sensors");
    let text = std::fs::read_to_string(repo().join("config/example/site.toml"))
        .unwrap()
        .replace("\"sensors/", &format!("\"{}/", sensors.display()));
    let p = dir.join("site.toml");
    std::fs::write(&p, format!("{text}\n{extra}")).unwrap();
    p
}

#[test]
fn the_example_site_gets_sigma_columns_only_with_the_stage() {
    let dir = scratch();
    let d = dir.path();
    let raw = repo().join("config/example/raw.csv");
    let raw = raw.to_str().unwrap();
    let plain = example_site(d, "");
    let r = inclino(
        d,
        &[
            "process",
            "--config",
            plain.to_str().unwrap(),
            "--input",
            raw,
            "--output",
            "a.csv",
        ],
    );
    assert!(r.ok(), "{}", r.stderr);
    let (without, _) = read_results(&d.join("a.csv"));
    assert!(
        without.iter().all(|h| !h.ends_with("_sd_deg")),
        "{without:?}"
    );

    let site = example_site(d, "[[stages]]\ntype = \"uncertainty\"\n");
    let r = inclino(
        d,
        &[
            "process",
            "--config",
            site.to_str().unwrap(),
            "--input",
            raw,
            "--output",
            "b.csv",
        ],
    );
    assert!(r.ok(), "{}", r.stderr);
    let (header, rows) = read_results(&d.join("b.csv"));
    let mut want = without.clone();
    want.extend(["zenith_sd_deg", "azimuth_sd_deg", "sighting_sd_deg"].map(String::from));
    assert_eq!(header, want, "the existing columns keep their order");
    let col = |n: &str| header.iter().position(|h| h == n).unwrap();
    let mut seen = 0;
    for r in &rows {
        let cells = [
            col("zenith_sd_deg"),
            col("azimuth_sd_deg"),
            col("sighting_sd_deg"),
        ]
        .map(|i| r[i].clone());
        if r[0] == "1" {
            // INC-0001 was calibrated with the covariance recorded: a sigma for each angle,
            // small against the 0.02 deg the example test holds the azimuth to.
            for c in &cells {
                let sd: f64 = c.parse().unwrap_or_else(|_| panic!("{r:?}"));
                assert!(sd > 0.0 && sd < 0.02, "{r:?}");
            }
            seen += 1;
        } else {
            // The ideal sensors record no fit: their sigma cannot be given.
            assert!(cells.iter().all(String::is_empty), "{r:?}");
        }
    }
    assert!(seen > 0);
}

#[test]
fn a_malformed_covariance_is_refused_with_the_file_and_table() {
    let dir = scratch();
    let d = dir.path();
    let committed =
        std::fs::read_to_string(repo().join("config/example/sensors/INC-0001.toml")).unwrap();
    let accel = committed.find("[fit.rotary.accelerometer]").unwrap();
    let at = accel + committed[accel..].find("covariance = ").unwrap();
    let end = at + committed[at..].find('\n').unwrap();
    let broken = format!(
        "{}covariance = [1.0, 2.0]{}",
        &committed[..at],
        &committed[end..]
    );
    std::fs::write(d.join("S.toml"), broken).unwrap();
    std::fs::write(
        d.join("site.toml"),
        "[site]\nname = \"x\"\n[[channels]]\nid = 1\nsensor = \"S.toml\"\n[[stages]]\ntype = \"misalignment\"\n",
    )
    .unwrap();
    std::fs::write(d.join("raw.csv"), "channel,t_s,a1,a2,a3\n1,0,0,0,2.5\n").unwrap();
    let out = d.join("out.csv");
    let r = inclino(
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
        &r,
        &["S.toml", "[fit.rotary.accelerometer]", "channel 1"],
        Some(&out),
    );
}

// ---------------------------------------------------------------- inclino budget

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn figure(v: &serde_json::Value, angle: &str, key: &str) -> f64 {
    v[angle][key]
        .as_f64()
        .unwrap_or_else(|| panic!("{angle}.{key} in {v}"))
}

// Long: one scenario with real processes and files, run once, each check beside the step it
// checks (split, the steps would pass their state through arguments).
#[test]
fn budget_json_is_the_documented_shape_and_reproducible() {
    let dir = scratch();
    let d = dir.path();
    let site = ["--lat", "48.46", "--lon", "35.04", "--date", "2020-11-15"];
    let go = |extra: &[&str], out: &str| {
        let mut args = vec!["budget", "--misalignment-arcmin", "3"];
        args.extend_from_slice(&site);
        args.extend_from_slice(extra);
        args.extend_from_slice(&["--json", out]);
        let r = inclino(d, &args);
        assert!(r.ok(), "{}", r.stderr);
        r
    };
    let r = go(
        &["--samples", "4000", "--seed", "3", "--plot", "a.svg"],
        "a.json",
    );
    assert!(r.stdout.contains("paper's bound") && r.stdout.contains("wrote a.json"));
    let v = json(&d.join("a.json"));
    let obj = v.as_object().unwrap();
    let keys: Vec<&str> = obj.keys().map(String::as_str).collect();
    assert_eq!(keys, ["azimuth", "dip_deg", "sighting", "zenith"]);
    for angle in ["zenith", "azimuth", "sighting"] {
        let inner: Vec<&str> = v[angle]
            .as_object()
            .unwrap()
            .keys()
            .map(String::as_str)
            .collect();
        assert_eq!(
            inner,
            [
                "analytic_bound_deg",
                "monte_carlo_max_deg",
                "monte_carlo_p95_deg"
            ]
        );
        let (max, p95) = (
            figure(&v, angle, "monte_carlo_max_deg"),
            figure(&v, angle, "monte_carlo_p95_deg"),
        );
        assert!(0.0 < p95 && p95 <= max, "{angle}: {p95} {max}");
    }

    // The dip is WMM's for the place and date, as `inclino field` gives it.
    let f = inclino(
        d,
        &[
            "field",
            "--lat",
            "48.46",
            "--lon",
            "35.04",
            "--date",
            "2020-11-15",
        ],
    );
    let dip: f64 = f
        .stdout
        .lines()
        .find_map(|l| l.strip_prefix("I_deg "))
        .unwrap()
        .parse()
        .unwrap();
    assert_eq!(v["dip_deg"].as_f64().unwrap(), dip);

    // The analytic figures are the paper's formulas (module docs), computed here anew:
    // zenith 2 eps; sighting 2 eps (1 + ctg 5 deg); azimuth
    // 2 sqrt3 {[(3 + 2b) + (2 + b) ctg 5 deg] eps + (2 + b) eps} with b = tan I.
    let eps = (3.0f64 / 60.0).to_radians();
    let cot = 1.0 / 5f64.to_radians().tan();
    let b = dip.to_radians().tan();
    let want = [
        ("zenith", 2.0 * eps),
        ("sighting", 2.0 * eps * (1.0 + cot)),
        (
            "azimuth",
            2.0 * 3f64.sqrt() * (((3.0 + 2.0 * b) + (2.0 + b) * cot) * eps + (2.0 + b) * eps),
        ),
    ];
    for (angle, rad) in want {
        let got = figure(&v, angle, "analytic_bound_deg");
        assert!(
            (got - rad.to_degrees()).abs() < 1e-9,
            "{angle}: {got} vs {}",
            rad.to_degrees()
        );
    }

    // Same seed, same bytes; another seed, other Monte Carlo figures.
    go(&["--samples", "4000", "--seed", "3"], "b.json");
    assert_eq!(
        std::fs::read(d.join("a.json")).unwrap(),
        std::fs::read(d.join("b.json")).unwrap()
    );
    go(&["--samples", "4000", "--seed", "4"], "c.json");
    let c = json(&d.join("c.json"));
    assert_ne!(
        figure(&v, "azimuth", "monte_carlo_max_deg"),
        figure(&c, "azimuth", "monte_carlo_max_deg")
    );
    assert_eq!(
        figure(&v, "azimuth", "analytic_bound_deg"),
        figure(&c, "azimuth", "analytic_bound_deg")
    );

    // The plot: an SVG with one dot per sample in each panel.
    let svg = std::fs::read_to_string(d.join("a.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
    assert_eq!(svg.matches("<circle").count(), 2 * 4000);
    assert!(svg.contains("true azimuth") && svg.contains("true zenith"));

    // An unbounded analytic figure is null (zenith range down to the vertical).
    go(
        &[
            "--samples",
            "500",
            "--zenith-min-deg",
            "0",
            "--zenith-max-deg",
            "90",
        ],
        "d.json",
    );
    let e = json(&d.join("d.json"));
    assert!(e["sighting"]["analytic_bound_deg"].is_null(), "{e}");
    assert!(e["zenith"]["analytic_bound_deg"].is_number());
}

#[test]
fn budget_refuses_bad_flags_with_one_message() {
    let dir = scratch();
    let d = dir.path();
    let out = d.join("x.json");
    let out_s = out.to_str().unwrap();
    for (args, needles) in [
        (
            vec!["budget", "--misalignment-arcmin", "3", "--json", out_s],
            vec!["--dip-deg", "--lat"],
        ),
        (
            vec![
                "budget",
                "--dip-deg",
                "60",
                "--samples",
                "0",
                "--json",
                out_s,
            ],
            vec!["--samples"],
        ),
        (
            vec![
                "budget",
                "--dip-deg",
                "60",
                "--zero-ratio",
                "-1",
                "--json",
                out_s,
            ],
            vec!["--zero-ratio", "-1"],
        ),
        (
            vec!["budget", "--dip-deg", "60", "--lat", "48", "--json", out_s],
            vec!["not both"],
        ),
        (
            vec![
                "budget",
                "--lat",
                "48",
                "--lon",
                "35",
                "--date",
                "2020-02-30",
                "--json",
                out_s,
            ],
            vec!["2020-02-30"],
        ),
        (
            vec![
                "budget",
                "--dip-deg",
                "60",
                "--plot",
                "x.png",
                "--json",
                out_s,
            ],
            vec!["--plot", ".svg"],
        ),
    ] {
        let r = inclino(d, &args);
        assert_refused(&r, &needles, Some(&out));
    }
}

// ---------------------------------------------------------------- the documented claims

/// The rows of the claims table of docs/accuracy.md: (angle, paper's bound, Monte Carlo max, p95,
/// command).
fn documented_claims() -> Vec<(String, f64, f64, f64, String)> {
    let doc = std::fs::read_to_string(repo().join("docs/accuracy.md")).unwrap();
    let section = doc
        .split("## Accuracy budget: the paper's claims checked")
        .nth(1)
        .and_then(|s| s.split("\n## ").next())
        .expect("docs/accuracy.md has the claims section");
    let mut header: Option<Vec<String>> = None;
    let mut rows = Vec::new();
    for line in section.lines() {
        let line = line.trim();
        if !line.starts_with('|') {
            continue;
        }
        let cells: Vec<String> = line
            .trim_matches('|')
            .split('|')
            .map(|c| c.trim().to_string())
            .collect();
        if cells.iter().any(|c| c == "command") {
            header = Some(cells);
            continue;
        }
        let Some(h) = &header else { continue };
        let at = |name: &str| {
            let i = h
                .iter()
                .position(|c| c == name)
                .unwrap_or_else(|| panic!("column `{name}` in {h:?}"));
            cells[i].clone()
        };
        let command = at("command");
        if !command.contains("inclino budget") {
            continue;
        }
        let num = |name: &str| -> f64 {
            at(name)
                .trim_matches('*')
                .parse()
                .unwrap_or_else(|_| panic!("`{}` in column {name} of {line}", at(name)))
        };
        rows.push((
            at("angle"),
            num("paper's bound (deg)"),
            num("Monte Carlo max (deg)"),
            num("Monte Carlo p95 (deg)"),
            command.trim_matches('`').to_string(),
        ));
    }
    rows
}

#[test]
fn documented_claims_table_holds_what_the_commands_give() {
    let rows = documented_claims();
    assert!(rows.len() >= 9, "only {} rows", rows.len());
    let dir = scratch();
    let d = dir.path().to_owned();
    // Each distinct command once, in parallel (the Monte Carlo of the debug binary is slow).
    let commands: BTreeMap<String, usize> = rows
        .iter()
        .map(|r| r.4.clone())
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .enumerate()
        .map(|(i, c)| (c, i))
        .collect();
    let results: BTreeMap<String, serde_json::Value> = std::thread::scope(|s| {
        let handles: Vec<_> = commands
            .iter()
            .map(|(c, i)| {
                let d = &d;
                s.spawn(move || {
                    let out = format!("claim{i}.json");
                    let mut args: Vec<&str> = c.split_whitespace().skip(1).collect();
                    args.extend_from_slice(&["--json", &out]);
                    let r = inclino(d, &args);
                    assert!(r.ok(), "`{c}`: {}", r.stderr);
                    (c.clone(), json(&d.join(&out)))
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for (angle, bound, max, p95, command) in &rows {
        let v = &results[command];
        for (key, shown) in [
            ("analytic_bound_deg", bound),
            ("monte_carlo_max_deg", max),
            ("monte_carlo_p95_deg", p95),
        ] {
            let got = figure(v, angle, key);
            assert!(
                (got - shown).abs() <= 0.0005 + 1e-9,
                "docs/accuracy.md shows {shown} for {angle} {key} of `{command}`; the command gives {got}"
            );
        }
    }
}
