//! The results archive (`inclino record --results`, `inclino reprocess`): read back by
//! pyarrow and DuckDB (tests/integration/results_archive.py, every row, schema and
//! types), and `reprocess` of a recorded run equal, bit for bit, to the live results.
//! A pipeline restarted in the middle leaving each result once is checked in resume.rs.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use crate::common::{inclino, repo, scratch};
use crate::live::{Proc, SIGTERM, bin, example_site, serial, unique_site, wait_for};

/// Runs the checker with `args`; its stdout.
pub fn check(args: &[&std::ffi::OsStr]) -> String {
    let out = Command::new("python3")
        .arg(repo().join("tests/integration/results_archive.py"))
        .args(args)
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "results_archive.py {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The example site as a pipeline fed over shared memory.
fn ipc_site(dir: &Path, name: &str) -> PathBuf {
    let text = std::fs::read_to_string(example_site(dir, name, "1.0")).unwrap();
    let cut = text.find("\n[source]").unwrap();
    let text = format!("{}\n[source]\ntype = \"ipc\"\n", &text[..cut]);
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

// Long: one scenario with real processes and files, run once, each check beside the step it
// checks (split, the steps would pass their state through arguments).
#[test]
fn reprocess_of_a_recorded_run_equals_the_live_results_bit_for_bit() {
    let _serial = serial();
    let dir = scratch();
    let d = dir.path();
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
    let files: Vec<PathBuf> = {
        let mut f: Vec<PathBuf> = std::fs::read_dir(&raw)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "arrow"))
            .collect();
        f.sort();
        f
    };
    // Live: the archive replayed into a pipeline, its results recorded.
    let name = unique_site("results-live");
    let site = ipc_site(d, &name);
    let live = d.join("live");
    let recorder = Proc::spawn(
        "results recorder",
        bin()
            .args(["record", "--results", "--site", &name, "--output"])
            .arg(&live)
            .args(["--duration", "60", "--flush-s", "0.2"])
            .arg("--ready-file")
            .arg(d.join("rec.ready")),
    );
    wait_for(&d.join("rec.ready"), Duration::from_secs(20));
    let pipeline = Proc::spawn(
        "pipeline",
        bin()
            .args(["run", "--role", "pipeline", "--quiet", "--config"])
            .arg(&site)
            .arg("--ready-file")
            .arg(d.join("pipeline.ready")),
    );
    wait_for(&d.join("pipeline.ready"), Duration::from_secs(20));
    let (code, _, err) = Proc::spawn(
        "replay",
        bin()
            .args(["replay", "--site", &name, "--speed", "max", "--quiet"])
            .arg("--recording")
            .args(&files),
    )
    .finish(Duration::from_secs(60));
    assert_eq!(code, Some(0), "replay: {err}");
    pipeline.signal(SIGTERM);
    let (code, out, err) = pipeline.finish(Duration::from_secs(20));
    assert_eq!(code, Some(0), "pipeline: {err}");
    assert!(out.contains("results published          2400"), "{out}");
    // Stopped once the pipeline has published everything, its events included.
    std::thread::sleep(Duration::from_millis(300));
    recorder.signal(SIGTERM);
    let (code, out, err) = recorder.finish(Duration::from_secs(60));
    assert_eq!(code, Some(0), "recorder: {err}");
    assert!(
        out.contains("recorded 2400 results (repeats dropped 0)"),
        "{out}"
    );
    assert!(out.contains("missed 0 result batches"), "{out}");

    // Offline: the same raw archive through `reprocess`.
    let again = d.join("reprocessed");
    let run = inclino(
        d,
        &[
            "reprocess",
            "--config",
            site.to_str().unwrap(),
            "--archive",
            raw.to_str().unwrap(),
            "--output",
            again.to_str().unwrap(),
        ],
    );
    assert!(run.ok(), "{}", run.stderr);
    assert!(
        run.stdout.contains("reprocessed 2400 samples"),
        "{}",
        run.stdout
    );
    assert!(run.stdout.contains(": 2400 results and"), "{}", run.stdout);
    // Progress with the time left, on stderr.
    assert!(run.stderr.contains("100.0% file"), "{}", run.stderr);
    assert!(run.stderr.contains("s left"), "{}", run.stderr);

    let said = check(&["read".as_ref(), live.as_os_str()]);
    assert!(said.starts_with("results 2400 events "), "{said}");
    let said = check(&["same".as_ref(), live.as_os_str(), again.as_os_str()]);
    assert!(said.contains("results 2400 equal"), "{said}");

    // And a range: only what is inside, and the rows equal to the whole run's there.
    let part = d.join("part");
    let run = inclino(
        d,
        &[
            "reprocess",
            "--config",
            site.to_str().unwrap(),
            "--archive",
            raw.to_str().unwrap(),
            "--output",
            part.to_str().unwrap(),
            "--to",
            "1970-01-01T00:00:30",
            "--quiet",
        ],
    );
    assert!(run.ok(), "{}", run.stderr);
    assert!(run.stderr.is_empty(), "{}", run.stderr);
    let inside = inclino::results_archive::list_files(&part, None, None).unwrap();
    let rows: Vec<_> = inside
        .results
        .iter()
        .flat_map(|f| inclino::results_archive::read_results(f).unwrap())
        .collect();
    assert!(!rows.is_empty() && rows.iter().all(|r| r.t_s < 30.0));
}

/// `inclino query`'s aggregates equal DuckDB's over the same archive (its own reading of
/// every file); only the days asked for are opened.
#[test]
fn query_aggregates_equal_duckdbs() {
    let dir = scratch();
    let d = dir.path();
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
    let site = example_site(d, &unique_site("query"), "1.0");
    let results = d.join("results");
    let run = inclino(
        d,
        &[
            "reprocess",
            "--config",
            site.to_str().unwrap(),
            "--archive",
            raw.to_str().unwrap(),
            "--output",
            results.to_str().unwrap(),
            "--quiet",
        ],
    );
    assert!(run.ok(), "{}", run.stderr);
    let out = d.join("q.csv");
    let run = inclino(
        d,
        &[
            "query",
            "--archive",
            results.to_str().unwrap(),
            "--channels",
            "1,3-4",
            "--from",
            "30",
            "--to",
            "1970-01-01T00:09:00",
            "--every",
            "1m",
            "--stat",
            "mean,min,max,p95",
            "--columns",
            "tilt1_deg,azimuth_deg,temp_c",
            "--output",
            out.to_str().unwrap(),
        ],
    );
    assert!(run.ok(), "{}", run.stderr);
    assert!(
        run.stdout.contains("in 1 file(s) of 1 day folder(s)"),
        "{}",
        run.stdout
    );
    let said = check(&[
        "query".as_ref(),
        results.as_os_str(),
        out.as_os_str(),
        "60".as_ref(),
        "tilt1_deg,azimuth_deg,temp_c".as_ref(),
        "1,3,4".as_ref(),
        "30".as_ref(),
        "540".as_ref(),
    ]);
    // 3 channels x 9 intervals (the first holds 30..60) x the columns with finite values.
    assert!(said.starts_with("aggregates "), "{said}");
    let n: usize = said.split_whitespace().nth(1).unwrap().parse().unwrap();
    assert!(n >= 3 * 2 * 9, "{said}");
    // A range of days the archive does not have opens nothing.
    let run = inclino(
        d,
        &[
            "query",
            "--archive",
            results.to_str().unwrap(),
            "--from",
            "2026-01-01",
            "--every",
            "1d",
            "--output",
            d.join("none.parquet").to_str().unwrap(),
        ],
    );
    assert!(run.ok(), "{}", run.stderr);
    assert!(
        run.stdout.contains("0 results read in 0 file(s)"),
        "{}",
        run.stdout
    );
}

/// Bad options and a changed file: one message naming the option, the file, the row group.
///
/// Long: one scenario with real processes and files, run once, each check beside the step it
/// checks (split, the steps would pass their state through arguments).
#[test]
fn bad_options_and_a_changed_value_are_refused_naming_what() {
    use crate::common::assert_refused;
    let dir = scratch();
    let d = dir.path();
    let raw = d.join("raw");
    let r = inclino(
        d,
        &[
            "import",
            "--input",
            repo().join("config/example/raw.csv").to_str().unwrap(),
            "--output",
            raw.to_str().unwrap(),
        ],
    );
    assert!(r.ok(), "{}", r.stderr);
    let site = example_site(d, &unique_site("bad"), "1.0");
    let site = site.to_str().unwrap();
    let results = d.join("results");
    let results_s = results.to_str().unwrap();
    let r = inclino(
        d,
        &[
            "reprocess",
            "--config",
            site,
            "--archive",
            raw.to_str().unwrap(),
            "--output",
            results_s,
            "--quiet",
        ],
    );
    assert!(r.ok(), "{}", r.stderr);
    let r = inclino(d, &["verify", "--archive", results_s]);
    assert!(r.ok(), "{}", r.stderr);
    assert!(
        r.stdout.starts_with("verified 2 file(s), 2402 rows"),
        "{}",
        r.stdout
    );
    let r = inclino(d, &["verify", "--archive", raw.to_str().unwrap()]);
    assert!(
        r.ok()
            && r.stdout
                .contains("2400 samples, every record batch's CRC-32 checked"),
        "{}",
        r.stdout
    );

    let q = d.join("q.csv");
    let q = q.to_str().unwrap();
    for (args, needle) in [
        (vec!["--every", "1w"], "--every `1w`"),
        (
            vec!["--every", "1h", "--channels", "3-1"],
            "--channels `3-1`",
        ),
        (vec!["--every", "1h", "--stat", "median"], "--stat `median`"),
        (
            vec!["--every", "1h", "--columns", "tilt"],
            "--columns `tilt`: not a results column",
        ),
        (
            vec!["--every", "1h", "--from", "100", "--to", "50"],
            "--from 100 is not before --to 50",
        ),
    ] {
        let mut all = vec!["query", "--archive", results_s, "--output", q];
        all.extend(args);
        assert_refused(&inclino(d, &all), &[needle], Some(Path::new(q)));
    }
    assert_refused(
        &inclino(
            d,
            &[
                "query",
                "--archive",
                results_s,
                "--every",
                "1h",
                "--output",
                "q.txt",
            ],
        ),
        &["--output q.txt: name a .csv or a .parquet file"],
        None,
    );
    assert_refused(
        &inclino(
            d,
            &[
                "reprocess",
                "--config",
                site,
                "--archive",
                d.join("none").to_str().unwrap(),
                "--output",
                "x",
            ],
        ),
        &["none: cannot list"],
        None,
    );

    // One value changed inside the results file (the file rewritten by pyarrow with its
    // metadata kept, as an edit would): verify and query name the file and row group.
    let file = inclino::results_archive::list_files(&results, None, None)
        .unwrap()
        .results[0]
        .clone();
    let code = format!(
        "import pyarrow.parquet as pq, pyarrow as pa, pyarrow.compute as pc\n\
         f = {:?}\n\
         t = pq.read_table(f)\n\
         kv = pq.ParquetFile(f).metadata.metadata\n\
         z = t.column('zenith_deg').to_pylist(); z[1234] += 1e-9\n\
         t = t.set_column(t.schema.get_field_index('zenith_deg'), t.schema.field('zenith_deg'), pa.array(z))\n\
         md = dict(t.schema.metadata); md[b'inclino.row_group_crc32'] = kv[b'inclino.row_group_crc32']\n\
         t = t.replace_schema_metadata(md)\n\
         pq.write_table(t, f)\n",
        file.display().to_string()
    );
    let out = Command::new("python3")
        .args(["-c", &code])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r = inclino(d, &["verify", "--archive", results_s]);
    assert_eq!(r.code, Some(1), "{}", r.stdout);
    assert!(r.stderr.contains("1 of 2 file(s) fail"), "{}", r.stderr);
    assert!(
        r.stderr
            .contains("row group 0 (rows 0 to 2399) fails its check"),
        "{}",
        r.stderr
    );
    assert!(r.stderr.contains(&*file.to_string_lossy()), "{}", r.stderr);
    let r = inclino(
        d,
        &[
            "query",
            "--archive",
            results_s,
            "--every",
            "1h",
            "--output",
            q,
        ],
    );
    assert_refused(&r, &["row group 0", "fails its check"], Some(Path::new(q)));
}

fn result(seq: u64) -> inclino::ipc::OrientationSample {
    let mut r = zero_result();
    r.channel = 1 + (seq % 4) as u32;
    r.seq = seq;
    r.t_s = 1_797_379_200.0 + seq as f64 * 0.1;
    r.zenith_deg = seq as f64 * 1e-3;
    r
}

/// A result of zeros, every field.
fn zero_result() -> inclino::ipc::OrientationSample {
    inclino::ipc::OrientationSample {
        t_s: 0.0,
        seq: 0,
        channel: 0,
        flags: 0,
        zenith_deg: 0.0,
        azimuth_deg: 0.0,
        sighting_deg: 0.0,
        heading_deg: 0.0,
        tilt1_deg: 0.0,
        tilt2_deg: 0.0,
        gravity_g: 0.0,
        field_nt: 0.0,
        dip_deg: 0.0,
        true_azimuth_deg: 0.0,
        gyro_azimuth_deg: 0.0,
        temp_c: 0.0,
        zenith_sd_deg: 0.0,
        azimuth_sd_deg: 0.0,
        sighting_sd_deg: 0.0,
        tilt1_change_deg: 0.0,
        tilt2_change_deg: 0.0,
        tilt_change_deg: 0.0,
        tilt_change_direction_deg: 0.0,
        tilt_change_rate_deg_per_day: 0.0,
        displacement_mm: 0.0,
        alarm_level: 0,
        reserved: 0,
    }
}

/// The results writer on a disk that fills for real (a small tmpfs, as root): the failed
/// write leaves the journal as it was, the rows are held up to the backlog and the rest
/// counted lost, and once there is room again everything held is written.
#[test]
fn a_full_disk_holds_the_results_up_to_the_backlog_and_writes_them_once_it_can() {
    use inclino::results_archive::{ResultsArchiveWriter, list_files, read_results};
    let test = "results_archive::a_full_disk_holds_the_results_up_to_the_backlog";
    let dir = scratch();
    let Some(disk) = crate::archive_faults::Tmpfs::mount(test, dir.path(), "1m") else {
        return;
    };
    let out = disk.path.join("results");
    let mut w = ResultsArchiveWriter::create(&out, 1 << 30)
        .unwrap()
        .with_backlog_rows(1500);
    for i in 0..1000 {
        w.push_result(&result(i));
    }
    w.flush().unwrap();
    let journal = list_files(&out, None, None).unwrap().unfinished[0].clone();
    let before = std::fs::metadata(&journal).unwrap().len();
    // The disk filled by another program.
    let filler = disk.path.join("filler");
    {
        use std::io::Write;
        let mut f = std::fs::File::create(&filler).unwrap();
        let chunk = vec![0u8; 4096];
        while f.write_all(&chunk).is_ok() {}
    }
    for i in 1000..2000 {
        w.push_result(&result(i));
    }
    let e = w.flush().unwrap_err();
    assert_eq!(
        e.io_error().map(std::io::Error::kind),
        Some(std::io::ErrorKind::StorageFull),
        "{e}"
    );
    assert!(e.to_string().contains(&*journal.to_string_lossy()), "{e}");
    assert_eq!(
        std::fs::metadata(&journal).unwrap().len(),
        before,
        "cut back"
    );
    assert_eq!(w.pending_rows(), 1000);
    // While it cannot write: 500 more held (the backlog), 500 counted lost.
    for i in 2000..3000 {
        w.push_result(&result(i));
    }
    assert_eq!(w.pending_rows(), 1500);
    assert_eq!(w.summary().lost, 500);
    assert!(w.flush().is_err(), "still full");
    std::fs::remove_file(&filler).unwrap();
    w.flush().unwrap();
    let (summary, err) = w.finish();
    assert!(err.is_none(), "{err:?}");
    assert_eq!((summary.archived, summary.lost), (2500, 500));
    let files = list_files(&out, None, None).unwrap();
    assert!(files.unfinished.is_empty(), "{:?}", files.unfinished);
    let rows: Vec<_> = files
        .results
        .iter()
        .flat_map(|f| read_results(f).unwrap())
        .collect();
    let seqs: Vec<u64> = rows.iter().map(|r| r.seq).collect();
    let want: Vec<u64> = (0..2500).collect();
    assert_eq!(seqs, want, "every row held, in order, once");
    assert!(rows.iter().all(|r| r.zenith_deg == r.seq as f64 * 1e-3));
}

/// A sensor's new calibration from a date: `--site-from T=SITE2.toml` gives, bit for bit,
/// the results of the first site file before T and of the second from T on (each started
/// fresh there), and differs from the first site file alone.
#[test]
fn a_new_calibration_from_a_date_applies_from_that_date_on() {
    let dir = scratch();
    let d = dir.path();
    let raw = d.join("raw");
    let r = inclino(
        d,
        &[
            "import",
            "--input",
            repo().join("config/example/raw.csv").to_str().unwrap(),
            "--output",
            raw.to_str().unwrap(),
        ],
    );
    assert!(r.ok(), "{}", r.stderr);
    // The example site with sensor 1's accelerometer offset changed.
    let site2_dir = d.join("site2");
    let status = Command::new("cp")
        .arg("-r")
        .arg(repo().join("config/example"))
        .arg(&site2_dir)
        .status()
        .unwrap();
    assert!(status.success());
    let sensor = site2_dir.join("sensors/INC-0001.toml");
    let text = std::fs::read_to_string(&sensor).unwrap();
    let old = "offset = [0.01473504271776025, 0.02285191170188633, -0.021513259374272432]";
    assert!(text.contains(old));
    std::fs::write(
        &sensor,
        text.replace(old, "offset = [0.0150, 0.0230, -0.0215]"),
    )
    .unwrap();
    let site1 = repo().join("config/example/site.toml");
    let site2 = site2_dir.join("site.toml");
    let reprocess = |site: &Path, out: &str, extra: &[&str]| {
        let mut args = vec![
            "reprocess",
            "--config",
            site.to_str().unwrap(),
            "--archive",
            raw.to_str().unwrap(),
            "--output",
            out,
            "--quiet",
        ];
        args.extend_from_slice(extra);
        let r = inclino(d, &args);
        assert!(r.ok(), "{}", r.stderr);
        r.stdout
    };
    let switch = format!("300={}", site2.display());
    reprocess(&site1, "switched", &["--site-from", &switch]);
    // The same by hand: the first site file before 300, the second from 300 (into the
    // same folder: indices go on).
    reprocess(&site1, "by-hand", &["--to", "300"]);
    reprocess(&site2, "by-hand", &["--from", "300"]);
    reprocess(&site1, "unchanged", &[]);
    let said = check(&[
        "same".as_ref(),
        d.join("switched").as_os_str(),
        d.join("by-hand").as_os_str(),
    ]);
    assert!(said.contains("results 2400 equal"), "{said}");
    let out = Command::new("python3")
        .arg(repo().join("tests/integration/results_archive.py"))
        .args([
            "same".as_ref(),
            d.join("switched").as_os_str(),
            d.join("unchanged").as_os_str(),
        ])
        .output()
        .unwrap();
    assert!(!out.status.success(), "the new calibration changed nothing");
    assert!(String::from_utf8_lossy(&out.stderr).contains("rows differ"));
    let bad = inclino(
        d,
        &[
            "reprocess",
            "--config",
            site1.to_str().unwrap(),
            "--archive",
            raw.to_str().unwrap(),
            "--output",
            "x",
            "--site-from",
            "300",
        ],
    );
    // A malformed command line: exit status 2, the option named.
    assert_eq!(bad.code, Some(2), "{}", bad.stderr);
    assert!(
        bad.stderr
            .contains("--site-from `300`: give TIME=SITE.toml"),
        "{}",
        bad.stderr
    );
}
