//! `inclino field` against the World Magnetic Model's published test values (WMM2020
//! test values, NOAA/BGS, December 2019: date, height above the ellipsoid, lat, lon, then
//! D, I, H, X, Y, Z, F as printed there to 0.01 deg and 0.1 nT).

use crate::common::{assert_refused, inclino, repo};

struct Published {
    date: &'static str,
    height_km: f64,
    lat: f64,
    lon: f64,
    d: f64,
    i: f64,
    h: f64,
    x: f64,
    y: f64,
    z: f64,
    f: f64,
}

const PUBLISHED: &[Published] = &[
    Published {
        date: "2020-01-01",
        height_km: 66.0,
        lat: 14.0,
        lon: 143.0,
        d: 0.12,
        i: 13.08,
        h: 34916.9,
        x: 34916.8,
        y: 70.2,
        z: 8114.9,
        f: 35847.5,
    },
    Published {
        date: "2020-01-01",
        height_km: 18.0,
        lat: 0.0,
        lon: 21.0,
        d: 1.05,
        i: -26.46,
        h: 29316.1,
        x: 29311.2,
        y: 536.0,
        z: -14589.0,
        f: 32745.6,
    },
    Published {
        date: "2020-07-02",
        height_km: 6.0,
        lat: -36.0,
        lon: -137.0,
        d: 20.16,
        i: -52.21,
        h: 25511.4,
        x: 23948.6,
        y: 8791.9,
        z: -32897.6,
        f: 41630.3,
    },
    Published {
        date: "2020-07-02",
        height_km: 63.0,
        lat: 26.0,
        lon: 81.0,
        d: 0.43,
        i: 40.84,
        h: 34738.7,
        x: 34737.7,
        y: 259.2,
        z: 30023.4,
        f: 45914.9,
    },
];

fn parse(stdout: &str) -> Vec<(String, f64)> {
    stdout
        .lines()
        .map(|l| {
            let mut it = l.split_whitespace();
            let name = it.next().unwrap().to_string();
            let value = it.next().unwrap().parse().unwrap();
            assert!(it.next().is_none(), "one name and one value a line: {l}");
            (name, value)
        })
        .collect()
}

#[test]
fn field_matches_published_wmm_test_values() {
    for p in PUBLISHED {
        let height = format!("{}", p.height_km * 1000.0);
        let (lat, lon) = (p.lat.to_string(), p.lon.to_string());
        let run = inclino(
            &repo(),
            &[
                "field",
                "--lat",
                &lat,
                "--lon",
                &lon,
                "--height-m",
                &height,
                "--date",
                p.date,
            ],
        );
        assert!(run.ok(), "{}", run.stderr);
        let values = parse(&run.stdout);
        let names: Vec<&str> = values.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(
            names,
            ["X_nT", "Y_nT", "Z_nT", "H_nT", "F_nT", "I_deg", "D_deg"]
        );
        // Half a day's secular variation and the table's rounding: 1 nT, 0.01 deg.
        for ((name, got), want) in values.iter().zip([p.x, p.y, p.z, p.h, p.f, p.i, p.d]) {
            let tol = if name.ends_with("_deg") { 0.011 } else { 1.0 };
            assert!(
                (got - want).abs() <= tol,
                "{} at {}: {name} {got} vs published {want}",
                p.date,
                lat
            );
        }
    }
}

#[test]
fn field_refuses_bad_dates_and_places() {
    let run = inclino(
        &repo(),
        &[
            "field",
            "--lat",
            "48",
            "--lon",
            "35",
            "--date",
            "2026-13-01",
        ],
    );
    assert_refused(&run, &["2026-13-01", "YYYY-MM-DD"], None);
    let run = inclino(
        &repo(),
        &[
            "field",
            "--lat",
            "48",
            "--lon",
            "35",
            "--date",
            "1999-01-01",
        ],
    );
    assert_refused(&run, &["World Magnetic Model", "validity"], None);
    let run = inclino(
        &repo(),
        &[
            "field",
            "--lat",
            "95",
            "--lon",
            "35",
            "--date",
            "2026-01-01",
        ],
    );
    assert_refused(&run, &["latitude"], None);
}
