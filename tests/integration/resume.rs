//! The pipeline killed (SIGKILL) and started again with `--checkpoint` and
//! `--resume-from`: the results a subscriber writes hold every archived sample exactly
//! once, and each equals, to the bit, the result of the same samples through a pipeline
//! that never stopped (the archive replayed into a fresh site).

use std::collections::{HashMap, HashSet};
use std::path::Path;
use std::time::Duration;

use crate::live::{
    Proc, SIGKILL, SIGTERM, bin, column, results, serial, simulator_site, summary_number,
    unique_site, wait_for,
};

/// A results CSV's rows by (channel, t_s).
type RowsBySample = HashMap<(String, String), Vec<String>>;

/// (channel, t_s) -> the whole row, asserting no key is there twice.
fn rows_by_sample(path: &Path) -> (Vec<String>, RowsBySample) {
    let (h, rows) = results(path);
    let (c, t) = (column(&h, "channel"), column(&h, "t_s"));
    let mut by = HashMap::new();
    for r in rows {
        let key = (r[c].clone(), r[t].clone());
        assert!(
            by.insert(key.clone(), r).is_none(),
            "{}: channel {} t_s {} is there twice",
            path.display(),
            key.0,
            key.1
        );
    }
    (h, by)
}

fn pipeline(site: &Path, d: &Path, tag: &str, resume: bool, workers: u32) -> Proc {
    let mut cmd = bin();
    cmd.args(["run", "--role", "pipeline", "--config"])
        .arg(site)
        .args(["--workers", &workers.to_string()])
        .arg("--ready-file")
        .arg(d.join(format!("{tag}.ready")));
    if resume {
        cmd.arg("--checkpoint")
            .arg(d.join("pipeline.checkpoint"))
            .arg("--resume-from")
            .arg(d.join("archive"));
    }
    let p = Proc::spawn("pipeline", &mut cmd);
    wait_for(&d.join(format!("{tag}.ready")), Duration::from_secs(20));
    p
}

fn subscriber(site_name: &str, d: &Path, tag: &str) -> Proc {
    let p = Proc::spawn(
        "subscriber",
        bin()
            .args(["subscribe", "--site", site_name, "--duration", "120"])
            .arg("--output")
            .arg(d.join(format!("{tag}.csv")))
            .arg("--events")
            .arg(d.join(format!("{tag}-events.csv")))
            .arg("--ready-file")
            .arg(d.join(format!("{tag}.ready"))),
    );
    wait_for(&d.join(format!("{tag}.ready")), Duration::from_secs(20));
    p
}

fn stop(p: Proc, what: &str) -> String {
    p.signal(SIGTERM);
    let (code, out, err) = p.finish(Duration::from_secs(30));
    assert_eq!(code, Some(0), "{what}: {err}");
    out
}

#[test]
fn a_pipeline_killed_and_restarted_resumes_from_the_archive_every_sample_once() {
    killed_and_resumed(1);
}

/// Two workers: each catches up on its own channels; the checkpoint holds both.
#[test]
fn two_workers_killed_and_restarted_resume_every_sample_once() {
    killed_and_resumed(2);
}

fn killed_and_resumed(workers: u32) {
    let _serial = serial();
    let dir = crate::common::scratch();
    let d = dir.path();
    let name = unique_site("resume");
    // The default site (64 channels at 10 Hz, every stage) at 10 times real time.
    let site = simulator_site(d, &name, 10.0);
    let recorder = Proc::spawn(
        "recorder",
        bin()
            .args(["record", "--site", &name, "--flush-s", "0.2", "--output"])
            .arg(d.join("archive"))
            .arg("--ready-file")
            .arg(d.join("record.ready")),
    );
    wait_for(&d.join("record.ready"), Duration::from_secs(20));
    let sub = subscriber(&name, d, "results");
    let first = pipeline(&site, d, "first", true, workers);
    let publisher = Proc::spawn(
        "publisher",
        bin()
            .args(["run", "--role", "publisher", "--quiet"])
            .args(["--wait-for-subscribers", "2", "--duration", "7", "--config"])
            .arg(&site),
    );
    std::thread::sleep(Duration::from_millis(2500));
    first.signal(SIGKILL);
    let _ = first.finish(Duration::from_secs(10));
    assert!(
        d.join("pipeline.checkpoint").exists(),
        "written while running"
    );
    // Samples go on into the archive only, then a new pipeline takes over.
    std::thread::sleep(Duration::from_millis(1500));
    let second = pipeline(&site, d, "second", true, workers);
    let (code, published, err) = publisher.finish(Duration::from_secs(60));
    assert_eq!(code, Some(0), "publisher: {err}");
    let published = summary_number(&published, "raw samples published");
    std::thread::sleep(Duration::from_millis(1000));
    second.signal(SIGTERM);
    let (code, summary, resumed_log) = second.finish(Duration::from_secs(30));
    assert_eq!(code, Some(0), "second pipeline: {resumed_log}");
    let sub_summary = stop(sub, "subscriber");
    let _ = stop(recorder, "recorder");

    // The reference: the archive replayed, as fast as it goes, into a site whose pipeline
    // never stopped.
    let reference = d.join("reference");
    std::fs::create_dir(&reference).unwrap();
    let ref_name = unique_site("resume-ref");
    let ref_site = simulator_site(&reference, &ref_name, 10.0);
    let ref_sub = subscriber(&ref_name, &reference, "results");
    let ref_pipeline = pipeline(&ref_site, &reference, "pipeline", false, 1);
    let mut files: Vec<_> = std::fs::read_dir(d.join("archive"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "arrow"))
        .collect();
    files.sort();
    assert!(!files.is_empty());
    let (code, _, err) = Proc::spawn(
        "replay",
        bin()
            .args(["replay", "--site", &ref_name, "--speed", "max", "--quiet"])
            .arg("--recording")
            .args(&files),
    )
    .finish(Duration::from_secs(60));
    assert_eq!(code, Some(0), "replay: {err}");
    std::thread::sleep(Duration::from_millis(500));
    let _ = stop(ref_pipeline, "reference pipeline");
    let _ = stop(ref_sub, "reference subscriber");

    let archived: u64 = files
        .iter()
        .map(|f| inclino::archive::read_all(f).unwrap().len() as u64)
        .sum();
    assert_eq!(archived, published, "the recorder archived every sample");
    let (h, got) = rows_by_sample(&d.join("results.csv"));
    let (ref_h, want) = rows_by_sample(&reference.join("results.csv"));
    assert_eq!(h, ref_h);
    assert_eq!(
        want.len() as u64,
        archived,
        "the reference has every sample"
    );
    let got_keys: HashSet<_> = got.keys().collect();
    let want_keys: HashSet<_> = want.keys().collect();
    let lost = want_keys.difference(&got_keys).count();
    let extra = got_keys.difference(&want_keys).count();
    assert_eq!(
        (lost, extra),
        (0, 0),
        "every archived sample's result once, nothing else"
    );
    for (key, row) in &want {
        assert_eq!(&got[key], row, "channel {} t_s {}", key.0, key.1);
    }
    // The kill was mid-stream: the second pipeline took the archive from the
    // checkpoint, after a warm-up, and the live stream after it.
    assert!(
        resumed_log.contains("resumed from"),
        "second pipeline: {resumed_log}"
    );
    let from_archive = summary_number(&summary, "resumed from the archive");
    assert!(from_archive > 0, "{summary}");
    assert_eq!(
        summary_number(&summary, "duplicates dropped"),
        0,
        "{summary}"
    );
    assert_eq!(
        summary_number(&summary, "gaps (samples missing)"),
        0,
        "{summary}"
    );
    let second_published = summary_number(&summary, "results published");
    assert!(
        second_published < published,
        "the first pipeline published some: {summary}"
    );
    // What the first pipeline published after its last checkpoint came again; the
    // subscriber dropped those repeats.
    let repeats: u64 = sub_summary
        .trim()
        .rsplit("repeats dropped ")
        .next()
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{sub_summary}"));
    let received: u64 = sub_summary
        .split_whitespace()
        .nth(1)
        .and_then(|n| n.parse().ok())
        .unwrap();
    assert_eq!(received - repeats, archived, "{sub_summary}");

    // Events: the same as the reference's; those between the last checkpoint and the
    // kill may come twice (a subscriber of events sees them again), no other.
    let events = |p: &Path| -> Vec<String> {
        std::fs::read_to_string(p)
            .unwrap()
            .lines()
            .skip(1)
            .map(str::to_string)
            .collect()
    };
    let got_events = events(&d.join("results-events.csv"));
    let want_events = events(&reference.join("results-events.csv"));
    let got_set: HashSet<&String> = got_events.iter().collect();
    let want_set: HashSet<&String> = want_events.iter().collect();
    assert_eq!(got_set, want_set, "the same events");
}
