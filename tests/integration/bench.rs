//! `inclino bench --quick` runs every measurement through the real processes and writes
//! the figures it printed; no figure is asserted (the machines are shared and noisy), only
//! that every one was measured, nothing was lost, each rate is within its run's counts, and
//! the printed table and the JSON report the same figures.

use crate::common::{inclino, scratch};

// Long: one scenario with real processes and files, run once, each check beside the step it
// checks (split, the steps would pass their state through arguments).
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
    for row in [
        "inclino",
        "numpy",
        "json_socket",
        "ipc_ceiling",
        "ipc_floor",
        "memcpy",
    ] {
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
        "ipc_floor_samples_per_s",
        "memcpy_samples_per_s",
    ] {
        assert!(rate(k) > 0.0, "{k} = {}", rate(k));
    }
    // The transport alone: its rate is its samples over its seconds, and the plumbing's
    // share is the ceiling over it.
    let floor_samples = doc["ipc_floor"]["samples"].as_f64().unwrap();
    let floor_seconds = doc["ipc_floor"]["seconds"].as_f64().unwrap();
    assert!(
        (rate("ipc_floor_samples_per_s") * floor_seconds - floor_samples).abs()
            <= 1e-6 * floor_samples,
        "ipc_floor: {doc:#}"
    );
    assert!(
        (rate("ipc_ceiling_over_ipc_floor")
            - rate("ipc_ceiling_samples_per_s") / rate("ipc_floor_samples_per_s"))
        .abs()
            <= 1e-9,
        "{doc:#}"
    );
    // Each end-to-end rate against its own run's counts: from the first result to the
    // last, the first arrival excluded (it starts the clock), so rate x seconds is at most
    // the results and more than none; JSON over sockets counts every sample but the first.
    for what in ["inclino", "ipc_ceiling"] {
        let r = rate(&format!("{what}_samples_per_s"));
        let results = doc[what]["results"].as_f64().unwrap();
        let seconds = doc[what]["seconds"].as_f64().unwrap();
        assert!(seconds > 0.0 && results > 0.0, "{what}: {doc:#}");
        assert!(
            r * seconds <= results * (1.0 + 1e-12) && r * seconds > 0.0,
            "{what}: {r} samples/s over {seconds} s is not within its {results} results"
        );
    }
    let json_samples = doc["json_socket"]["samples"].as_f64().unwrap();
    let json_seconds = doc["json_socket"]["seconds"].as_f64().unwrap();
    let json_rate = rate("json_socket_samples_per_s");
    assert!(
        (json_rate * json_seconds - (json_samples - 1.0)).abs() <= 1e-6 * json_samples,
        "json_socket: {json_rate} samples/s over {json_seconds} s, {json_samples} samples"
    );
    // The printed table and the JSON are two reports of one measurement: each row's rate
    // and ratio as printed (rounded) must be the JSON's, and the ratios what the rates say.
    let printed: std::collections::BTreeMap<&str, (f64, Option<f64>)> = run
        .stdout
        .lines()
        .filter_map(|l| {
            let mut cells = l.split_whitespace();
            let name = cells.next()?;
            let rate = cells.next()?.parse::<f64>().ok()?;
            let ratio = cells.next()?.strip_suffix('x').and_then(|r| r.parse().ok());
            Some((name, (rate, ratio)))
        })
        .collect();
    for (row, ratio_key) in [
        ("inclino", None),
        ("numpy", Some("inclino_over_numpy")),
        ("json_socket", Some("inclino_over_json_socket")),
        ("ipc_ceiling", Some("inclino_over_ipc_ceiling")),
        ("ipc_floor", None),
        ("memcpy", None),
    ] {
        let (shown, shown_ratio) = printed
            .get(row)
            .copied()
            .unwrap_or_else(|| panic!("no {row} row with a rate in:\n{}", run.stdout));
        let r = rate(&format!("{row}_samples_per_s"));
        assert!((shown - r).abs() <= 0.5, "{row}: printed {shown}, JSON {r}");
        let shown_ratio = shown_ratio.unwrap_or_else(|| panic!("{row}: no ratio printed"));
        assert!(
            (shown_ratio - inclino_rate / r).abs() <= 0.005 + 1e-9,
            "{row}: printed ratio {shown_ratio}, rates give {}",
            inclino_rate / r
        );
        if let Some(k) = ratio_key {
            assert!(
                (rate(k) - inclino_rate / r).abs() <= 1e-9 * rate(k),
                "{k} = {} in the JSON, the rates give {}",
                rate(k),
                inclino_rate / r
            );
        }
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

/// `bench --soak` at a small scale with a fixed fault schedule: the pipeline is killed
/// first (then the publisher, the recorder, a subscriber), every archived sample must be
/// in the results, and the report's figures must add up.
#[test]
fn bench_soak_kills_and_restarts_and_every_archived_sample_is_in_the_results() {
    let _one = crate::live::serial();
    let dir = scratch();
    let json = dir.path().join("soak.json");
    let run = inclino(
        dir.path(),
        &[
            "bench",
            "--soak",
            "0.5",
            "--channels",
            "50",
            "--rate-hz",
            "50",
            "--fault-every-s",
            "5",
            "--seed",
            "7",
            "--json",
            json.to_str().unwrap(),
        ],
    );
    assert!(run.ok(), "soak failed:\n{}\n{}", run.stdout, run.stderr);
    assert!(run.stdout.contains("PASS"), "{}", run.stdout);
    assert!(run.stderr.contains("seed 7"), "{}", run.stderr);
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let n = |v: &serde_json::Value| {
        v.as_u64()
            .unwrap_or_else(|| panic!("not a count: {v} in {doc:#}"))
    };
    assert_eq!(n(&doc["archived_not_in_results"]), 0, "{doc:#}");
    assert_eq!(doc["failures"].as_array().unwrap().len(), 0);
    // The pipeline was killed and came back with new results, live again.
    let faults = doc["faults"].as_array().unwrap();
    assert_eq!(faults[0]["process"], "pipeline", "{doc:#}");
    assert!(faults[0]["first_result_s"].as_f64().is_some(), "{doc:#}");
    assert!(faults[0]["caught_up_s"].as_f64().is_some(), "{doc:#}");
    assert!(faults.iter().any(|f| f["process"] == "publisher"));
    let pipelines = doc["pipelines"].as_array().unwrap();
    assert!(pipelines.len() >= 2, "{doc:#}");
    assert_eq!(pipelines[0]["killed"], true);
    // Both sides count the samples they share alike.
    let (results, archive) = (&doc["results"], &doc["archive"]);
    let unique = n(&results["unique"]);
    let archived = n(&archive["samples"]);
    assert!(archived > 0 && unique > 0);
    assert_eq!(
        unique - n(&doc["results_not_archived"]),
        archived - n(&doc["archived_not_in_results"]),
        "{doc:#}"
    );
    assert_eq!(
        n(&results["received"]),
        unique + n(&results["duplicates"]),
        "{doc:#}"
    );
    // A publisher restart is a new stream on every channel, in the archive too.
    let starts = n(&doc["publisher_starts"]);
    assert!(starts >= 2);
    assert_eq!(n(&archive["streams"]), starts * 50, "{doc:#}");
    assert_eq!(n(&archive["duplicates"]), 0);
    assert!(doc["archive"]["damaged"].as_array().unwrap().is_empty());
    // Memory sampled for every standing process.
    let usage = doc["usage"].as_array().unwrap();
    for p in [
        "pipeline",
        "publisher",
        "recorder",
        "slow_subscriber",
        "harness",
    ] {
        assert!(
            usage
                .iter()
                .any(|u| u["process"] == p && n(&u["rss_kib"]) > 0),
            "no memory of {p}"
        );
    }
}

/// The comparison catches a loss: a pipeline restarted without --checkpoint and
/// --resume-from misses what was published while it was down, and the soak fails.
#[test]
fn bench_soak_fails_when_a_restarted_pipeline_does_not_resume() {
    let _one = crate::live::serial();
    let dir = scratch();
    let json = dir.path().join("soak.json");
    let run = inclino(
        dir.path(),
        &[
            "bench",
            "--soak",
            "0.2",
            "--channels",
            "20",
            "--rate-hz",
            "50",
            "--fault-every-s",
            "3",
            "--no-resume",
            "--json",
            json.to_str().unwrap(),
        ],
    );
    assert_eq!(run.code, Some(1), "{}\n{}", run.stdout, run.stderr);
    assert!(
        run.stderr
            .contains("archived samples are missing from the results"),
        "{}",
        run.stderr
    );
    assert!(run.stdout.contains("FAIL"), "{}", run.stdout);
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let missing = doc["archived_not_in_results"].as_u64().unwrap();
    // Down at least a second: at least 50 samples of each of the 20 channels, less the
    // injected dropouts.
    assert!(missing > 0, "{doc:#}");
    assert_eq!(doc["faults"][0]["process"], "pipeline");
    assert_eq!(doc["resume"], false);
}

#[test]
fn bench_soak_refuses_bad_options() {
    let dir = scratch();
    let run = inclino(dir.path(), &["bench", "--soak", "0"]);
    assert_eq!(run.code, Some(1), "{}", run.stderr);
    assert!(run.stderr.contains("--soak 0"), "{}", run.stderr);
    let run = inclino(dir.path(), &["bench", "--soak", "1", "--rate-hz", "0"]);
    assert_eq!(run.code, Some(1), "{}", run.stderr);
    assert!(run.stderr.contains("--rate-hz 0"), "{}", run.stderr);
    let run = inclino(dir.path(), &["bench", "--rate-hz", "10"]);
    assert_eq!(run.code, Some(2), "{}", run.stderr);
}
