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

/// How the killed pipeline restarts.
#[derive(Clone, Copy)]
struct Case {
    workers: u32,
    /// `--warmup-s` (the default when `None`).
    warmup_s: Option<f64>,
    /// The anomaly stage's `reference_samples` (the default site's when `None`).
    reference_samples: Option<u32>,
    /// `--resume-from` the archive (else the checkpoint alone).
    from_archive: bool,
    /// The publisher killed and started again 1.3 s (13 s of data) before the pipeline's
    /// kill: the warm-up holds the end of one source stream and the start of the next.
    publisher_restart: bool,
}

fn pipeline(site: &Path, d: &Path, tag: &str, resume: bool, case: Case) -> Proc {
    let workers = case.workers;
    let mut cmd = bin();
    cmd.args(["run", "--role", "pipeline", "--config"])
        .arg(site)
        .args(["--workers", &workers.to_string()])
        .arg("--ready-file")
        .arg(d.join(format!("{tag}.ready")));
    if resume {
        cmd.arg("--checkpoint").arg(d.join("pipeline.checkpoint"));
        if case.from_archive {
            cmd.arg("--resume-from").arg(d.join("archive"));
            if let Some(w) = case.warmup_s {
                cmd.args(["--warmup-s", &w.to_string()]);
            }
        }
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
    // The anomaly detector has learned each channel's reference (100 samples, 10 s) well
    // before the kill (at about 25 s of sample time), and the warm-up (5 s) is shorter
    // than its learning: the results equal the uninterrupted ones only because the
    // checkpoint kept what it learned.
    killed_and_resumed(Case {
        workers: 1,
        warmup_s: Some(5.0),
        reference_samples: Some(100),
        from_archive: true,
        publisher_restart: false,
    });
}

/// Two workers: each catches up on its own channels; the checkpoint holds both. The
/// publisher restarted shortly before: the warm-up holds two streams of each channel,
/// the older with the higher sequence numbers (the soak found them taken for new).
#[test]
fn two_workers_killed_and_restarted_resume_every_sample_once() {
    killed_and_resumed(Case {
        workers: 2,
        warmup_s: None,
        reference_samples: None,
        from_archive: true,
        publisher_restart: true,
    });
}

/// The checkpoint alone (no archive to resume from): nothing is published twice, and
/// what came while no pipeline ran is a gap, counted and flagged on each channel.
#[test]
fn a_pipeline_restarted_from_its_checkpoint_alone_counts_what_it_missed() {
    killed_and_resumed(Case {
        workers: 1,
        warmup_s: None,
        reference_samples: None,
        from_archive: false,
        publisher_restart: false,
    });
}

/// The default site, with the anomaly stage's `reference_samples` set.
fn site_for(dir: &Path, name: &str, case: Case) -> std::path::PathBuf {
    // Real time when the publisher restarts: a simulator sped up would start its new
    // stream at the wall clock, inside the old stream's (sped-up) time, which no real
    // source does.
    let speed = if case.publisher_restart { 1.0 } else { 10.0 };
    let site = simulator_site(dir, name, speed);
    if let Some(n) = case.reference_samples {
        let text = std::fs::read_to_string(&site).unwrap();
        let shipped = "reference_samples = 200";
        assert!(text.contains(shipped));
        let text = text.replace(shipped, &format!("reference_samples = {n}"));
        std::fs::write(&site, text).unwrap();
    }
    site
}

// Long: one scenario with real processes and files, run once, each check beside the step it
// checks (split, the steps would pass their state through arguments).
fn killed_and_resumed(case: Case) {
    let _serial = serial();
    let dir = crate::common::scratch();
    let d = dir.path();
    let name = unique_site("resume");
    // The default site (64 channels at 10 Hz, every stage) at 10 times real time.
    let site = site_for(d, &name, case);
    let recorder = Proc::spawn(
        "recorder",
        bin()
            .args(["record", "--site", &name, "--flush-s", "0.2", "--output"])
            .arg(d.join("archive"))
            .arg("--ready-file")
            .arg(d.join("record.ready")),
    );
    wait_for(&d.join("record.ready"), Duration::from_secs(20));
    // The results archive, recorded beside the subscriber across the restart.
    let results_recorder = Proc::spawn(
        "results recorder",
        bin()
            .args(["record", "--results", "--site", &name, "--flush-s", "0.2"])
            .arg("--output")
            .arg(d.join("results-archive"))
            .arg("--ready-file")
            .arg(d.join("record-results.ready")),
    );
    wait_for(&d.join("record-results.ready"), Duration::from_secs(20));
    let sub = subscriber(&name, d, "results");
    let first = pipeline(&site, d, "first", true, case);
    // Every pipeline worker and the recorder: a subscriber not connected yet misses a new
    // publisher's first batches (the raw service keeps no history).
    let subscribers = (case.workers + 1).to_string();
    let publish = |duration: &str| {
        Proc::spawn(
            "publisher",
            bin()
                .args(["run", "--role", "publisher", "--quiet"])
                .args(["--wait-for-subscribers", &subscribers])
                .args(["--duration", duration, "--config"])
                .arg(&site),
        )
    };
    let mut publisher = publish("7");
    if case.publisher_restart {
        std::thread::sleep(Duration::from_millis(1200));
        publisher.signal(SIGKILL);
        let _ = publisher.finish(Duration::from_secs(10));
        publisher = publish("6");
        std::thread::sleep(Duration::from_millis(1300));
    } else {
        std::thread::sleep(Duration::from_millis(2500));
    }
    first.signal(SIGKILL);
    let _ = first.finish(Duration::from_secs(10));
    let checkpoint = std::fs::read_to_string(d.join("pipeline.checkpoint")).unwrap();
    {
        use std::os::unix::fs::PermissionsExt;
        let meta = std::fs::metadata(d.join("pipeline.checkpoint")).unwrap();
        assert_eq!(meta.permissions().mode() & 0o777, 0o600, "owner-only");
    }
    if case.reference_samples.is_some() {
        // Every channel's learned reference is kept: 64 rows of the anomaly stage (5).
        assert_eq!(
            checkpoint.matches("\n5,anomaly,").count(),
            64,
            "{checkpoint}"
        );
        if std::env::var_os("INCLINO_TEST_FORGET_LEARNED").is_some() {
            // To see the test fail as it should when nothing learned is restored.
            let (positions, _) = checkpoint.split_once("stage,type,channel").unwrap();
            std::fs::write(d.join("pipeline.checkpoint"), positions).unwrap();
        }
    }
    // Samples go on into the archive only, then a new pipeline takes over.
    std::thread::sleep(Duration::from_millis(1500));
    let second = pipeline(&site, d, "second", true, case);
    let (code, published, err) = publisher.finish(Duration::from_secs(60));
    assert_eq!(code, Some(0), "publisher: {err}");
    let published = summary_number(&published, "raw samples published");
    std::thread::sleep(Duration::from_millis(1000));
    second.signal(SIGTERM);
    let (code, summary, resumed_log) = second.finish(Duration::from_secs(30));
    assert_eq!(code, Some(0), "second pipeline: {resumed_log}");
    let sub_summary = stop(sub, "subscriber");
    let _ = stop(recorder, "recorder");
    let recorded = stop(results_recorder, "results recorder");
    assert!(recorded.contains("missed 0 result batches"), "{recorded}");
    // The results archive, read by pyarrow and DuckDB, holds what the subscriber wrote:
    // every row once, each value to the bit, and the same events.
    let said = crate::results_archive::check(&[
        "csv".as_ref(),
        d.join("results-archive").as_os_str(),
        d.join("results.csv").as_os_str(),
        d.join("results-events.csv").as_os_str(),
        crate::common::repo()
            .join("plugins/python/results_schema.json")
            .as_os_str(),
    ]);
    eprintln!("results archive: {said}; recorder: {recorded}");

    // The reference: the archive replayed, as fast as it goes, into a site whose pipeline
    // never stopped.
    let reference = d.join("reference");
    std::fs::create_dir(&reference).unwrap();
    let ref_name = unique_site("resume-ref");
    let ref_site = site_for(&reference, &ref_name, case);
    let ref_sub = subscriber(&ref_name, &reference, "results");
    let ref_pipeline = pipeline(
        &ref_site,
        &reference,
        "pipeline",
        false,
        Case { workers: 1, ..case },
    );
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
    if !case.publisher_restart {
        // (A killed publisher says nothing of what it published.)
        assert_eq!(archived, published, "the recorder archived every sample");
    }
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
    if !case.from_archive {
        assert_eq!(extra, 0, "nothing but the archived samples");
        assert!(lost > 0, "a pause without the archive loses results");
        assert_eq!(
            summary_number(&summary, "gaps (samples missing)"),
            64,
            "one gap a channel: {summary}"
        );
        let missing: u64 = summary
            .lines()
            .find_map(|l| l.trim().strip_prefix("gaps (samples missing)"))
            .and_then(|rest| rest.split(['(', ')']).nth(1))
            .and_then(|n| n.trim().parse().ok())
            .unwrap_or_else(|| panic!("{summary}"));
        // Counted from the checkpoint, which is up to a second behind what the killed
        // pipeline published: at least every result lost, never fewer.
        assert!(missing >= lost as u64, "missing {missing}, lost {lost}");
        let flags = column(&h, "flags");
        let gaps = |rows: &RowsBySample| {
            rows.values()
                .filter(|r| r[flags].split('|').any(|w| w == "gap"))
                .count()
        };
        assert!(
            gaps(&got) >= gaps(&want) + 64,
            "the pause is flagged on every channel"
        );
        return;
    }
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
    let number_after = |label: &str| -> u64 {
        sub_summary
            .split(label)
            .nth(1)
            .map(|rest| {
                rest.chars()
                    .take_while(char::is_ascii_digit)
                    .collect::<String>()
            })
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no `{label}` in {sub_summary}"))
    };
    let repeats = number_after("; repeats dropped ");
    eprintln!(
        "results repeated {repeats}, events repeated {}",
        number_after("events repeated dropped ")
    );
    let received: u64 = sub_summary
        .split_whitespace()
        .nth(1)
        .and_then(|n| n.parse().ok())
        .unwrap();
    assert_eq!(received - repeats, archived, "{sub_summary}");

    // Events: the same as the reference's, each once: those raised again for the samples
    // published again are repeats the subscriber dropped.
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
    let mut got_sorted = got_events.clone();
    let mut want_sorted = want_events.clone();
    got_sorted.sort();
    want_sorted.sort();
    if case.publisher_restart {
        // A worker of the live pipeline that connected late to the restarted publisher
        // met its stream a few samples in: its own `source_restart` (and the `gap` that
        // counts those it missed, which the archive gave the resumed pipeline). The
        // replayed reference met the stream from its start. Nothing else differs.
        let extra: Vec<&String> = got_sorted
            .iter()
            .filter(|e| !want_sorted.contains(e))
            .collect();
        assert!(
            extra
                .iter()
                .all(|e| e.contains(",source_restart,") || e.contains(",gap,")),
            "{extra:?}"
        );
        assert!(want_sorted.iter().all(|e| got_sorted.contains(e)));
        let mut unique = got_sorted.clone();
        unique.dedup();
        assert_eq!(unique.len(), got_sorted.len(), "each event once");
    } else {
        assert_eq!(got_sorted, want_sorted, "the same events, each once");
    }
}

/// A checkpoint that cannot be read, or options that cannot work, stop the pipeline
/// before it starts, in one line naming the file and line or the option.
///
/// Long: one scenario with real processes and files, run once, each check beside the step it
/// checks (split, the steps would pass their state through arguments).
#[test]
fn bad_checkpoints_and_resume_options_are_refused_in_one_line() {
    use crate::common::{assert_refused, inclino, put};
    let dir = crate::common::scratch();
    let d = dir.path();
    let name = unique_site("resume-bad");
    simulator_site(d, &name, 1.0);
    let archive = d.join("archive");
    std::fs::create_dir(&archive).unwrap();
    let pipeline_with = |checkpoint: &str| {
        inclino(
            d,
            &[
                "run",
                "--role",
                "pipeline",
                "--quiet",
                "--config",
                "site.toml",
                "--checkpoint",
                checkpoint,
                "--resume-from",
                "archive",
            ],
        )
    };
    let head = format!(
        "# inclino checkpoint: per channel, the newest sample whose result was published\n# site = {name}\nchannel,seq,t_s\n"
    );
    put(d, "short.ckpt", &format!("{head}1,5\n"));
    assert_refused(
        &pipeline_with("short.ckpt"),
        &["short.ckpt line 4", "2 cells"],
        None,
    );
    put(d, "time.ckpt", &format!("{head}1,5,inf\n"));
    assert_refused(
        &pipeline_with("time.ckpt"),
        &["time.ckpt line 4", "t_s `inf`"],
        None,
    );
    put(
        d,
        "other.ckpt",
        &head.replace(&format!("site = {name}"), "site = elsewhere"),
    );
    assert_refused(
        &pipeline_with("other.ckpt"),
        &["other.ckpt", "of site `elsewhere`"],
        None,
    );
    put(
        d,
        "learned.ckpt",
        &format!("{head}1,5,2.5\nstage,type,channel,learned\n5,anomaly,1,50000 1.1 2.0\n"),
    );
    assert_refused(
        &pipeline_with("learned.ckpt"),
        &["learned.ckpt line 6", "stage 5 `anomaly`", "3 numbers"],
        None,
    );
    let good = format!("{head}1,5,2.5\n");
    put(d, "shared.ckpt", &good);
    let chmod = |mode: &str, file: &str| {
        let ok = std::process::Command::new("chmod")
            .args([mode, &d.join(file).display().to_string()])
            .status()
            .unwrap()
            .success();
        assert!(ok);
    };
    chmod("666", "shared.ckpt");
    assert_refused(
        &pipeline_with("shared.ckpt"),
        &["shared.ckpt", "writable by others (mode 666)"],
        None,
    );
    put(d, "foreign.ckpt", &good);
    // Another user's checkpoint (chown needs root; without it, said and skipped).
    let chowned = std::process::Command::new("chown")
        .args(["65534", &d.join("foreign.ckpt").display().to_string()])
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if chowned {
        assert_refused(
            &pipeline_with("foreign.ckpt"),
            &["foreign.ckpt", "belongs to user id 65534"],
            None,
        );
    } else {
        crate::common::skipped(
            "bad_checkpoints_and_resume_options_are_refused_in_one_line",
            "chown failed (not root): the checkpoint owned by another user is not checked",
        );
    }
    let publisher = inclino(
        d,
        &[
            "run",
            "--role",
            "publisher",
            "--config",
            "site.toml",
            "--checkpoint",
            "p.ckpt",
        ],
    );
    assert_refused(&publisher, &["--checkpoint", "publisher role"], None);
    let warmup = inclino(
        d,
        &[
            "run",
            "--role",
            "pipeline",
            "--config",
            "site.toml",
            "--checkpoint",
            "w.ckpt",
            "--resume-from",
            "archive",
            "--warmup-s=-1",
        ],
    );
    assert_refused(&warmup, &["--warmup-s -1"], None);
    // --resume-from needs a checkpoint to know where the results stopped.
    let alone = inclino(
        d,
        &["run", "--role", "pipeline", "--resume-from", "archive"],
    );
    assert!(!alone.ok());
    assert!(alone.stderr.contains("--checkpoint"), "{}", alone.stderr);
}
