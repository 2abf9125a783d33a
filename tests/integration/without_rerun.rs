//! The build without Rerun (`cargo test --no-default-features -p inclino --test
//! integration without_rerun`; this module exists only in that build): the pipeline runs,
//! the recording commands and options say clearly that Rerun is not built in, and nothing
//! is recorded.

use crate::common::{assert_refused, inclino, read_results, repo, scratch};
use crate::live::{example_site, serial, unique_site};

#[test]
fn without_rerun_the_pipeline_runs_and_the_recording_options_are_refused_by_name() {
    let _serial = serial();
    let dir = scratch();
    let d = dir.path();
    // process: the example site's results.
    let run = inclino(
        &repo(),
        &[
            "process",
            "--config",
            "config/example/site.toml",
            "--input",
            "config/example/raw.csv",
            "--output",
            d.join("results.csv").to_str().unwrap(),
        ],
    );
    assert!(run.ok(), "{}", run.stderr);
    assert_eq!(read_results(&d.join("results.csv")).1.len(), 2400);
    // run, live, from a site file with a [rerun] table: it runs, and says the table is
    // ignored.
    let site = example_site(d, &unique_site("norerun"), "\"max\"");
    let text = std::fs::read_to_string(&site).unwrap() + "\n[rerun]\ndisplay_rate_hz = 2.0\n";
    std::fs::write(&site, text).unwrap();
    let site = site.to_str().unwrap();
    let run = inclino(d, &["run", "--quiet", "--duration", "3", "--config", site]);
    assert!(run.ok(), "{}", run.stderr);
    assert!(
        run.stderr
            .contains("the [rerun] table is ignored: this inclino was built without rerun"),
        "{}",
        run.stderr
    );
    assert!(run.stdout.contains("results published"), "{}", run.stdout);
    // Each recording option: refused by name, before anything runs.
    for args in [
        vec!["--rrd", "x.rrd"],
        vec!["--viewer"],
        vec!["--connect", "rerun+http://127.0.0.1:9876/proxy"],
    ] {
        let mut all = vec!["run", "--quiet", "--duration", "1", "--config", site];
        all.extend_from_slice(&args);
        let run = inclino(d, &all);
        assert_refused(
            &run,
            &[args[0], "this inclino was built without rerun"],
            Some(&d.join("x.rrd")),
        );
    }
    let run = inclino(d, &["view", "--config", site, "--duration", "1"]);
    assert_refused(
        &run,
        &["inclino view: this inclino was built without rerun"],
        None,
    );
    // The embedded site, which otherwise leaves a recording: runs, records nothing.
    let run = inclino(d, &["run", "--duration", "2"]);
    assert!(run.ok(), "{}", run.stderr);
    assert!(run.stderr.contains("rerun: not built in"), "{}", run.stderr);
    let rrd: Vec<_> = std::fs::read_dir(d)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".rrd"))
        .collect();
    assert!(rrd.is_empty(), "{rrd:?}");
}
