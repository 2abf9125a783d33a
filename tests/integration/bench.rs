//! `inclino bench --quick` runs every measurement through the real processes and writes
//! the figures it printed; no figure is asserted (the machines are shared and noisy), only
//! that every one was measured, nothing was lost and the ratios are what the rates say.

use crate::common::{inclino, scratch};

#[test]
fn bench_quick_measures_everything_and_loses_nothing() {
    let _one = crate::live::serial();
    let dir = scratch();
    let json = dir.path().join("bench.json");
    let run = inclino(
        dir.path(),
        &[
            "bench",
            "--quick",
            "--channels",
            "64",
            "--json",
            json.to_str().unwrap(),
        ],
    );
    assert!(run.ok(), "bench failed:\n{}\n{}", run.stdout, run.stderr);
    // Progress while it runs, and the table.
    assert!(run.stderr.contains("bench: [5/5]"), "{}", run.stderr);
    for row in ["inclino", "numpy", "json_socket", "ipc_ceiling", "memcpy"] {
        assert!(
            run.stdout.lines().any(|l| l.starts_with(row)),
            "no {row} row in:\n{}",
            run.stdout
        );
    }
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let rate = |k: &str| {
        doc[k]
            .as_f64()
            .unwrap_or_else(|| panic!("{k} is not a number in {doc:#}"))
    };
    let inclino_rate = rate("inclino_samples_per_s");
    for k in [
        "inclino_samples_per_s",
        "numpy_samples_per_s",
        "json_socket_samples_per_s",
        "ipc_ceiling_samples_per_s",
        "memcpy_samples_per_s",
    ] {
        assert!(rate(k) > 0.0, "{k} = {}", rate(k));
    }
    for (ratio, of) in [
        ("inclino_over_numpy", "numpy_samples_per_s"),
        ("inclino_over_json_socket", "json_socket_samples_per_s"),
        ("inclino_over_ipc_ceiling", "ipc_ceiling_samples_per_s"),
    ] {
        let expected = inclino_rate / rate(of);
        assert!((rate(ratio) - expected).abs() <= 1e-9 * expected, "{ratio}");
    }
    assert_eq!(doc["inclino"]["missing"], 0);
    assert_eq!(doc["inclino"]["repeated"], 0);
    assert!(doc["inclino"]["results"].as_u64().unwrap() > 0);
    assert_eq!(doc["channels"], 64);
}

#[test]
fn bench_refuses_a_bad_year() {
    let dir = scratch();
    let run = inclino(dir.path(), &["bench", "--year", "0"]);
    assert_eq!(run.code, Some(1), "{}", run.stderr);
    assert!(run.stderr.contains("--year 0"), "{}", run.stderr);
}

#[test]
fn bench_year_projects_from_a_measured_run_and_samples_memory() {
    let _one = crate::live::serial();
    let dir = scratch();
    let json = dir.path().join("year.json");
    let run = inclino(
        dir.path(),
        &["bench", "--year", "0.25", "--json", json.to_str().unwrap()],
    );
    assert!(
        run.ok(),
        "bench --year failed:\n{}\n{}",
        run.stdout,
        run.stderr
    );
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    // 500 channels x 365.25 days x 86400 s.
    assert_eq!(doc["year_samples"].as_f64().unwrap(), 15_778_800_000.0);
    let rate = doc["samples_per_s"].as_f64().unwrap();
    let projected = doc["projected_year_s"].as_f64().unwrap();
    assert!(rate > 0.0);
    assert!((projected * rate / 15_778_800_000.0 - 1.0).abs() < 1e-9);
    // Resident memory sampled about once a second over the 15 s.
    let rss = doc["pipeline_rss_kib"].as_array().unwrap();
    assert!(rss.len() >= 8, "{rss:?}");
    assert!(rss.iter().all(|r| r[1].as_u64().unwrap() > 0));
    assert!(
        run.stdout.contains("projected replay time of the year"),
        "{}",
        run.stdout
    );
}
