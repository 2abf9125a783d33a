//! The Rust orientation model against golden data from an independent implementation.
//!
//! `tests/data/golden_orientation.csv` is written by `scripts/golden_orientation.py`,
//! which builds the body vectors with scipy's `Rotation` (intrinsic 'ZYZ', applied
//! inversely) and recovers the angles by attitude reconstruction (TRIAD + `as_euler`),
//! not by the matrices or atan2 formulas of docs/math.md or atan2 formulas. Regenerate with
//! `python3 scripts/golden_orientation.py` (deterministic) and commit the CSV.

use inclino_sdk::model::{self, Orientation, Vec3};

/// Fewer rows than this means a truncated or empty file, not a pass.
const MIN_ROWS: usize = 2000;
/// Forward model: |v_rust - v_golden| <= REL_TOL * |v_golden|.
const REL_TOL: f64 = 1e-12;
/// Recovered angles, degrees (modulo 360).
const ANGLE_TOL_DEG: f64 = 1e-9;

struct Golden {
    columns: Vec<String>,
    rows: Vec<Vec<f64>>,
}

impl Golden {
    fn load() -> Self {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/data/golden_orientation.csv"
        );
        let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"));
        let mut lines = text.lines().filter(|l| !l.trim().is_empty());
        let header = lines.next().expect("golden CSV has no header");
        let columns: Vec<String> = header.split(',').map(|c| c.trim().to_string()).collect();
        let rows: Vec<Vec<f64>> = lines
            .enumerate()
            .map(|(i, line)| {
                let row: Vec<f64> = line
                    .split(',')
                    .map(|f| {
                        f.trim()
                            .parse()
                            .unwrap_or_else(|e| panic!("row {}: {f:?}: {e}", i + 1))
                    })
                    .collect();
                assert_eq!(
                    row.len(),
                    columns.len(),
                    "row {} has the wrong width",
                    i + 1
                );
                row
            })
            .collect();
        Golden { columns, rows }
    }

    fn col(&self, name: &str) -> usize {
        self.columns
            .iter()
            .position(|c| c == name)
            .unwrap_or_else(|| panic!("golden CSV has no column {name}"))
    }

    fn vec3(&self, row: &[f64], names: [&str; 3]) -> Vec3 {
        Vec3::new(
            row[self.col(names[0])],
            row[self.col(names[1])],
            row[self.col(names[2])],
        )
    }
}

/// |a - b| in degrees, modulo 360.
fn angle_diff_deg(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(360.0);
    d.min(360.0 - d)
}

/// Largest difference seen and how many rows broke the tolerance.
struct Check {
    name: &'static str,
    tol: f64,
    max: f64,
    worst_row: usize,
    failures: Vec<String>,
}

impl Check {
    fn new(name: &'static str, tol: f64) -> Self {
        Check {
            name,
            tol,
            max: 0.0,
            worst_row: 0,
            failures: Vec::new(),
        }
    }

    fn record(&mut self, row: usize, diff: f64, detail: impl FnOnce() -> String) {
        if diff > self.max || diff.is_nan() {
            self.max = diff;
            self.worst_row = row;
        }
        if diff.is_nan() || diff > self.tol {
            self.failures
                .push(format!("row {row}: {} ({diff:e})", detail()));
        }
    }
}

fn finish(checks: &[Check]) {
    let mut failed = Vec::new();
    for c in checks {
        println!(
            "{:<14} max diff {:.3e} (data row {}), tolerance {:e}",
            c.name, c.max, c.worst_row, c.tol
        );
        if !c.failures.is_empty() {
            let shown: Vec<&str> = c.failures.iter().take(5).map(String::as_str).collect();
            failed.push(format!(
                "{}: {} rows out of tolerance, e.g. {}",
                c.name,
                c.failures.len(),
                shown.join("; ")
            ));
        }
    }
    assert!(failed.is_empty(), "golden mismatch:\n{}", failed.join("\n"));
}

#[test]
fn golden_forward_model_reproduces_body_vectors() {
    let golden = Golden::load();
    assert!(
        golden.rows.len() >= MIN_ROWS,
        "only {} golden rows",
        golden.rows.len()
    );
    let c = |n: &str| golden.col(n);
    let (az, zen, sig) = (c("azimuth_deg"), c("zenith_deg"), c("sighting_deg"));
    let (f, dip, lat, dec, grav) = (
        c("field_nt"),
        c("dip_deg"),
        c("latitude_deg"),
        c("declination_deg"),
        c("gravity_g"),
    );
    let mut checks = [
        Check::new("g (rel)", REL_TOL),
        Check::new("t (rel)", REL_TOL),
        Check::new("w (rel)", REL_TOL),
    ];
    for (i, row) in golden.rows.iter().enumerate() {
        let mag = Orientation::from_deg(row[az], row[zen], row[sig]);
        // The Earth rate is seen through the true azimuth, magnetic + declination.
        let geo = Orientation::from_deg(row[az] + row[dec], row[zen], row[sig]);
        let expected = [
            golden.vec3(row, ["g1", "g2", "g3"]),
            golden.vec3(row, ["t1", "t2", "t3"]),
            golden.vec3(row, ["w1", "w2", "w3"]),
        ];
        let got = [
            mag.to_body(&model::gravity_fixed(row[grav])),
            mag.to_body(&model::field_fixed(row[f], row[dip].to_radians())),
            geo.to_body(&model::earth_rate_fixed(row[lat].to_radians())),
        ];
        for ((check, e), g) in checks.iter_mut().zip(&expected).zip(&got) {
            let diff = (g - e).norm() / e.norm();
            check.record(i + 1, diff, || format!("rust {g:?} golden {e:?}"));
        }
    }
    finish(&checks);
}

#[test]
fn golden_angles_are_recovered() {
    let golden = Golden::load();
    assert!(
        golden.rows.len() >= MIN_ROWS,
        "only {} golden rows",
        golden.rows.len()
    );
    let c = |n: &str| golden.col(n);
    let mut checks = [
        Check::new("zenith", ANGLE_TOL_DEG),
        Check::new("sighting", ANGLE_TOL_DEG),
        Check::new("azimuth", ANGLE_TOL_DEG),
        Check::new("heading", ANGLE_TOL_DEG),
        Check::new("tilt1", ANGLE_TOL_DEG),
        Check::new("tilt2", ANGLE_TOL_DEG),
        Check::new("dip", ANGLE_TOL_DEG),
        Check::new("geo azimuth", ANGLE_TOL_DEG),
        Check::new("|g| (rel)", REL_TOL),
        Check::new("|t| (rel)", REL_TOL),
    ];
    let expected_cols = [
        c("exp_zenith_deg"),
        c("exp_sighting_deg"),
        c("exp_azimuth_deg"),
        c("exp_heading_deg"),
        c("exp_tilt1_deg"),
        c("exp_tilt2_deg"),
        c("exp_dip_deg"),
        c("exp_geo_azimuth_deg"),
    ];
    let (exp_g, exp_t) = (c("exp_gravity"), c("exp_field_nt"));
    for (i, row) in golden.rows.iter().enumerate() {
        let g = golden.vec3(row, ["g1", "g2", "g3"]);
        let t = golden.vec3(row, ["t1", "t2", "t3"]);
        let w = golden.vec3(row, ["w1", "w2", "w3"]);
        let a = model::angles(&g, Some(&t));
        let geo = model::azimuth_rad(&w, a.zenith_rad, a.sighting_rad);
        let got_deg = [
            a.zenith_rad,
            a.sighting_rad,
            a.azimuth_rad.expect("azimuth with a field"),
            a.heading_rad.expect("heading with a field"),
            a.tilt1_rad,
            a.tilt2_rad,
            a.dip_rad.expect("dip with a field"),
            geo,
        ]
        .map(f64::to_degrees);
        for ((check, &col), got) in checks.iter_mut().zip(&expected_cols).zip(got_deg) {
            let want = row[col];
            check.record(i + 1, angle_diff_deg(got, want), || {
                format!("rust {got} deg golden {want} deg")
            });
        }
        let field = a.field.expect("|t| with a field");
        let rel = [(a.gravity, row[exp_g]), (field, row[exp_t])];
        for (check, (got, want)) in checks[8..].iter_mut().zip(rel) {
            check.record(i + 1, (got - want).abs() / want.abs(), || {
                format!("rust {got} golden {want}")
            });
        }
    }
    finish(&checks);
}
