//! `inclino report` (docs/results-archive.md, "Reports") on the synthetic structure of the
//! monitoring tests (tests/integration/monitoring_structure.py, 1.75 days at 0.1 Hz),
//! imported and reprocessed into a results archive: every interval's numbers in the page
//! equal `inclino query`'s CSV of the same range (which DuckDB checks in turn,
//! tests/integration/results_archive.py), the episodes are where the structure's physics
//! puts them with the journal's acknowledgement, the page holds no external reference,
//! and bad inputs are refused naming what.

use std::collections::BTreeMap;
use std::path::Path;

use crate::common::{inclino, repo, scratch};
use crate::results_archive::check;

/// The value of attribute `name` in the tag text `tag`.
fn attr<'a>(tag: &'a str, name: &str) -> Option<&'a str> {
    let key = format!(" {name}=\"");
    let i = tag.find(&key)? + key.len();
    Some(&tag[i..i + tag[i..].find('"')?])
}

/// The opening `<tr ...>` tags holding attribute `name`.
fn rows_with<'a>(html: &'a str, name: &str) -> Vec<&'a str> {
    html.match_indices("<tr ")
        .map(|(i, _)| &html[i..i + html[i..].find('>').unwrap()])
        .filter(|t| attr(t, name).is_some())
        .collect()
}

fn make_archive(d: &Path) -> std::path::PathBuf {
    let data = repo().join("tests/data/monitoring");
    std::fs::create_dir_all(d.join("sensors")).unwrap();
    for e in std::fs::read_dir(data.join("sensors")).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, d.join("sensors").join(p.file_name().unwrap())).unwrap();
    }
    // The site with positions (a 12 m x 20 m foundation).
    let mut site = std::fs::read_to_string(data.join("site.toml")).unwrap();
    for (id, p) in [
        (1, "[0.0, 0.0, 0.0]"),
        (2, "[0.0, 12.0, 0.0]"),
        (3, "[-20.0, 0.0, 0.0]"),
        (4, "[-20.0, 12.0, 0.0]"),
    ] {
        let key = format!("id = {id}\nsensor = \"sensors/MON-{id}.toml\"\n");
        assert!(site.contains(&key), "{key}");
        site = site.replace(&key, &format!("{key}position_m = {p}\n"));
    }
    std::fs::write(d.join("site.toml"), site).unwrap();
    let out = std::process::Command::new("python3")
        .arg(repo().join("tests/integration/monitoring_structure.py"))
        .args([d.join("raw.csv").to_str().unwrap(), "--days", "1.75"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for args in [
        &[
            "baseline",
            "--config",
            "site.toml",
            "--input",
            "raw.csv",
            "--start",
            "0",
            "--duration",
            "21600",
            "--output",
            "baseline.toml",
        ][..],
        &["import", "--input", "raw.csv", "--output", "raw"],
        &[
            "reprocess",
            "--config",
            "site.toml",
            "--archive",
            "raw",
            "--output",
            "results",
            "--quiet",
        ],
    ] {
        let run = inclino(d, args);
        assert!(run.ok(), "{args:?}: {}", run.stderr);
    }
    // The notifier's journal: channel 2's alarm acknowledged at day 1.52.
    std::fs::write(
        d.join("acks.jsonl"),
        "{\"number\":1,\"site\":\"monitoring-test\",\"channel\":2,\"level\":\"alarm\",\"by\":\"A. Engineer\",\"note\":\"step seen <on site>\",\"at\":\"1970-01-02T12:28:48Z\",\"at_unix_s\":131328.0}\n",
    )
    .unwrap();
    d.join("results")
}

// Long: one scenario with real processes and files, run once, each check beside the step it
// checks (split, the steps would pass their state through arguments).
#[test]
fn a_reports_numbers_equal_querys_and_duckdbs() {
    let dir = scratch();
    let d = dir.path();
    let results = make_archive(d);
    let (from, to) = ("3600", "1970-01-02T18:00");
    let run = inclino(
        d,
        &[
            "report",
            "--archive",
            "results",
            "--config",
            "site.toml",
            "--from",
            from,
            "--to",
            to,
            "--every",
            "1h",
            "--acks",
            "acks.jsonl",
            "--output",
            "report.html",
        ],
    );
    assert!(run.ok(), "{}", run.stderr);
    assert!(
        run.stdout.contains("report of 4 channels (4 plotted)"),
        "{}",
        run.stdout
    );
    let html = std::fs::read_to_string(d.join("report.html")).unwrap();

    let run = inclino(
        d,
        &[
            "query",
            "--archive",
            "results",
            "--from",
            from,
            "--to",
            to,
            "--every",
            "1h",
            "--columns",
            "tilt_change_deg,temp_c",
            "--stat",
            "mean,min,max,p95",
            "--output",
            "q.csv",
        ],
    );
    assert!(run.ok(), "{}", run.stderr);
    // DuckDB's own aggregates over every file equal the query's.
    let said = check(&[
        "query".as_ref(),
        results.as_os_str(),
        d.join("q.csv").as_os_str(),
        "3600".as_ref(),
        "tilt_change_deg,temp_c".as_ref(),
        "1,2,3,4".as_ref(),
        "3600".as_ref(),
        "151200".as_ref(),
    ]);
    assert!(said.starts_with("aggregates "), "{said}");

    // Every interval of the page is a row of the query, to the last digit, and back.
    let csv = std::fs::read_to_string(d.join("q.csv")).unwrap();
    let mut want: BTreeMap<(String, String, String), Vec<String>> = BTreeMap::new();
    for line in csv.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        want.insert(
            (f[0].into(), f[1].into(), f[3].into()),
            vec![f[4].into(), f[5].into(), f[6].into(), f[7].into()],
        );
    }
    let mut got: BTreeMap<(String, String, String), Vec<String>> = BTreeMap::new();
    for table in html.split("<table class=\"intervals\"").skip(1) {
        let channel = attr(table, "data-channel").unwrap().to_string();
        let table = &table[..table.find("</table>").unwrap()];
        for t in rows_with(table, "data-start-s") {
            let key = (
                channel.clone(),
                attr(t, "data-start-s").unwrap().into(),
                attr(t, "data-column").unwrap().into(),
            );
            let v = ["data-count", "data-mean", "data-min", "data-max"]
                .map(|a| attr(t, a).unwrap().to_string())
                .to_vec();
            assert!(got.insert(key, v).is_none());
        }
    }
    // 4 channels x 41 hours x 2 columns.
    assert_eq!(want.len(), 4 * 41 * 2, "{csv}");
    assert_eq!(got, want);

    // The summary: each channel's results, its highest level, its largest hourly mean.
    let summary = rows_with(&html, "data-rows");
    assert_eq!(summary.len(), 4);
    for t in &summary {
        let ch = attr(t, "data-channel").unwrap();
        let n: u64 = want
            .iter()
            .filter(|((c, _, col), _)| c == ch && col == "tilt_change_deg")
            .map(|(_, v)| v[0].parse::<u64>().unwrap())
            .sum();
        // Every result of the range has a change (the baseline covers every channel).
        assert_eq!(
            attr(t, "data-rows").unwrap().parse::<u64>().unwrap(),
            n,
            "{t}"
        );
        let max = want
            .iter()
            .filter(|((c, _, col), _)| c == ch && col == "tilt_change_deg")
            .map(|(_, v)| v[1].parse::<f64>().unwrap())
            .fold(f64::NAN, f64::max);
        assert_eq!(
            attr(t, "data-max-change-deg").unwrap(),
            format!("{max}"),
            "{t}"
        );
        // The structure: 1 ramps past alert (0.5 mm/m) at day 1.625, 2 steps 1.5 mm/m
        // (beyond alarm) at day 1.5, 3's wall leans with the sun by +-0.4 mm/m, which
        // without a thermal fit in the baseline (none here) reaches alert
        // (docs/monitoring.md, "How it is verified"), 4 stays normal.
        let level = attr(t, "data-level").unwrap();
        let expected = ["alert", "alarm", "alert", "normal"][ch.parse::<usize>().unwrap() - 1];
        assert_eq!(level, expected, "{t}");
        assert_eq!(attr(t, "data-availability").unwrap(), "1", "{t}");
    }

    // Channel 2's episode: raised within the median's lag and the persistence of the step
    // at day 1.5 (129 600 s), acknowledged from the journal (its note escaped).
    let episodes = rows_with(&html, "data-peak-level");
    let tilt_episodes = |ch: &str| -> Vec<&str> {
        episodes
            .iter()
            .copied()
            .filter(|t| {
                attr(t, "data-channel") == Some(ch) && attr(t, "data-quantity") == Some("tilt")
            })
            .collect()
    };
    let ch2 = tilt_episodes("2");
    assert_eq!(ch2.len(), 1, "{episodes:?}");
    let start: f64 = attr(ch2[0], "data-start-s").unwrap().parse().unwrap();
    // (a median of 61 at 10 s: 300 s after the crossing, then 300 s of persistence)
    assert!(
        (129_600.0 + 600.0..=129_600.0 + 700.0).contains(&start),
        "{start}"
    );
    assert_eq!(attr(ch2[0], "data-peak-level"), Some("2"));
    assert!(
        html.contains("#1 alarm at 1970-01-02T12:28:48Z by A. Engineer: step seen &lt;on site&gt;")
    );
    // Channel 1's ramp crosses 0.5 mm/m at day 1.625 (140 400 s).
    let ch1 = tilt_episodes("1");
    assert_eq!(ch1.len(), 1, "{episodes:?}");
    let start: f64 = attr(ch1[0], "data-start-s").unwrap().parse().unwrap();
    assert!(
        (140_400.0 + 600.0..=140_400.0 + 700.0).contains(&start),
        "{start}"
    );
    assert_eq!(attr(ch1[0], "data-peak-level"), Some("1"));
    assert_eq!(attr(ch1[0], "data-end-s"), Some(""));

    // Self-contained: inline SVG (the site map and 3 panels a channel), no script, nothing
    // fetched.
    assert_eq!(html.matches("<svg").count(), 5);
    for bad in [
        "<script",
        "<link",
        "<img",
        "<iframe",
        " src=",
        "url(",
        "@import",
        "href=\"http",
        "xlink:href",
    ] {
        assert!(!html.contains(bad), "{bad}");
    }
    let external: Vec<&str> = html
        .match_indices("http")
        .map(|(i, _)| &html[i..(i + 30).min(html.len())])
        .filter(|s| !s.starts_with("http://www.w3.org/2000/svg"))
        .collect();
    assert!(external.is_empty(), "{external:?}");
    assert!(html.contains("@media print"));
}

#[test]
fn bad_report_inputs_are_refused_naming_what() {
    let dir = scratch();
    let d = dir.path();
    let results = make_dummy(d);
    let cases: [(&[&str], &str); 6] = [
        (
            &[
                "--archive",
                "results",
                "--from",
                "2026-01-01",
                "--output",
                "r.html",
            ],
            "no results from 2026-01-01T00:00:00Z: nothing to report",
        ),
        (
            &["--archive", "missing", "--output", "r.html"],
            "missing: cannot read the archive",
        ),
        (
            &[
                "--archive",
                "results",
                "--from",
                "yesterday",
                "--output",
                "r.html",
            ],
            "--from",
        ),
        (
            &[
                "--archive",
                "results",
                "--from",
                "100",
                "--to",
                "50",
                "--output",
                "r.html",
            ],
            "--from 100 is not before --to 50",
        ),
        (
            &[
                "--archive",
                "results",
                "--every",
                "1w",
                "--output",
                "r.html",
            ],
            "--every `1w`",
        ),
        (
            &["--archive", "results", "--unit", "mm", "--output", "r.html"],
            "--unit `mm`: give deg, arcsec or mm_per_m",
        ),
    ];
    for (args, said) in cases {
        let mut all = vec!["report"];
        all.extend_from_slice(args);
        let run = inclino(d, &all);
        assert!(!run.ok(), "{args:?}");
        assert!(run.stderr.contains(said), "{args:?}: {}", run.stderr);
        assert!(!d.join("r.html").exists());
    }
    // A PDF: printed by headless Chromium where there is one, else a message saying what
    // to install.
    let run = inclino(
        d,
        &[
            "report",
            "--archive",
            "results",
            "--output",
            "r.html",
            "--pdf",
            "r.pdf",
        ],
    );
    let browser = [
        "chromium",
        "chromium-browser",
        "google-chrome",
        "google-chrome-stable",
    ]
    .iter()
    .any(|b| {
        std::env::split_paths(&std::env::var_os("PATH").unwrap()).any(|p| p.join(b).is_file())
    });
    if browser {
        assert!(run.ok(), "{}", run.stderr);
        let pdf = std::fs::read(d.join("r.pdf")).unwrap();
        assert!(pdf.starts_with(b"%PDF-"), "{}", pdf.len());
    } else {
        assert!(!run.ok());
        assert!(run.stderr.contains("install Chromium"), "{}", run.stderr);
        crate::common::skipped(
            "report::bad_report_inputs_are_refused_naming_what (the PDF)",
            "no chromium on the PATH (scripts/test installs it as root); only the message checked",
        );
    }
    drop(results);
}

/// A small archive: the example's raw samples reprocessed (no monitoring).
fn make_dummy(d: &Path) -> std::path::PathBuf {
    let raw = d.join("raw");
    let run = inclino(
        d,
        &[
            "import",
            "--input",
            repo().join("config/example/raw.csv").to_str().unwrap(),
            "--output",
            raw.to_str().unwrap(),
        ],
    );
    assert!(run.ok(), "{}", run.stderr);
    let site = crate::live::example_site(d, &crate::live::unique_site("report"), "1.0");
    let run = inclino(
        d,
        &[
            "reprocess",
            "--config",
            site.to_str().unwrap(),
            "--archive",
            "raw",
            "--output",
            "results",
            "--quiet",
        ],
    );
    assert!(run.ok(), "{}", run.stderr);
    d.join("results")
}
