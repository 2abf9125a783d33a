//! Archive faults with real processes and real files: a truncated and a corrupt archive
//! file (refused by default, the sound part replayed with `--allow-damaged`), a recorder
//! killed with SIGKILL (its `.partial` replays up to its last batch and is sealed when a
//! recorder restarts), and the recorder's disk full for real (a small tmpfs, as root):
//! a clear error, files that stay valid, lost samples counted, writing resumed into a new
//! file once space is freed.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use crate::common::{assert_refused, inclino, repo, scratch};
use crate::live::{Proc, SIGTERM, bin, serial, unique_site, wait_for};

const SIGKILL: i32 = 9;

fn raw_csv() -> PathBuf {
    repo().join("config/example/raw.csv")
}

/// `raw.csv` (2400 samples) imported into one file of 4 record batches (630, 630, 630
/// and 510 rows); its path.
fn imported(dir: &Path) -> PathBuf {
    let archive = dir.join("imported");
    let run = inclino(
        dir,
        &[
            "import",
            "--input",
            raw_csv().to_str().unwrap(),
            "--output",
            archive.to_str().unwrap(),
            "--rotate-mb",
            "0.5",
        ],
    );
    assert!(run.ok(), "{}", run.stderr);
    let files = files_in(&archive);
    assert_eq!(files.len(), 1, "{files:?}");
    files[0].clone()
}

/// The files in a folder, sorted, but the recorder's reserve (`.inclino-reserve`, the
/// space it frees to seal a file when the disk fills).
fn files_in(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| name(p) != inclino::archive::RESERVE_NAME)
        .filter(|p| name(p) != inclino::archive::IMPORTED_LIST)
        .collect();
    files.sort();
    files
}

fn name(p: &Path) -> String {
    p.file_name().unwrap().to_string_lossy().into_owned()
}

/// Runs Python with pyarrow on `files`; its stdout.
fn python(files: &[PathBuf], code: &str) -> String {
    let list: Vec<String> = files
        .iter()
        .map(|f| format!("{:?}", f.display().to_string()))
        .collect();
    let script = format!(
        "import pyarrow as pa, pyarrow.ipc as ipc, math, csv\nfiles = [{}]\nRAW = {:?}\n{code}",
        list.join(", "),
        raw_csv().display().to_string()
    );
    let out = Command::new("python3")
        .args(["-c", &script])
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "python: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Checks that the files, read by pyarrow, are rows of raw.csv, each at most once, with
/// every value exact; prints the row count.
const ROWS_OF_RAW_CSV: &str = r#"
rows = list(csv.DictReader(open(RAW)))
by = {}
seen = {}
for r in rows:
    ch = int(r["channel"])
    by[(ch, seen.get(ch, 0))] = r
    seen[ch] = seen.get(ch, 0) + 1
n = 0
got = set()
for f in files:
    t = ipc.open_file(f).read_all()
    assert t.schema.metadata[b"inclino.archive"] == b"raw/1"
    d = t.to_pydict()
    for i in range(t.num_rows):
        key = (d["channel"][i], d["seq"][i])
        assert key not in got, ("twice", key)
        got.add(key)
        r = by[key]
        assert d["t_s"][i] == float(r["t_s"]), key
        for c in ["a1", "a2", "a3", "m1", "m2", "m3", "temp_c"]:
            x = float(r[c]) if r[c] != "" else math.nan
            assert (math.isnan(x) and math.isnan(d[c][i])) or d[c][i] == x, (key, c)
    n += t.num_rows
print(n)
"#;

/// Records the site's raw service into `out` until `count` samples; returns the recorder.
fn recorder(d: &Path, site: &str, out: &Path, count: u64, tag: &str) -> Proc {
    let ready = d.join(format!("{tag}.ready"));
    let p = Proc::spawn(
        "recorder",
        bin()
            .args(["record", "--site", site, "--output"])
            .arg(out)
            .args(["--count", &count.to_string(), "--duration", "60"])
            .arg("--ready-file")
            .arg(&ready),
    );
    wait_for(&ready, Duration::from_secs(20));
    p
}

#[test]
fn a_truncated_or_corrupt_file_is_refused_and_its_sound_part_replays_when_asked() {
    let _serial = serial();
    let dir = scratch();
    let d = dir.path();
    let file = imported(d);
    let bytes = std::fs::read(&file).unwrap();
    // Where the batches end, found with pyarrow (the batch messages' own framing).
    let said = python(
        std::slice::from_ref(&file),
        "r = ipc.open_file(files[0]); print([r.get_batch(i).num_rows for i in range(r.num_record_batches)])",
    );
    assert_eq!(said.trim(), "[630, 630, 630, 510]");

    // Cut in the middle: the two first batches are whole, the third is cut.
    let cut = d.join("cut.arrow");
    std::fs::write(&cut, &bytes[..bytes.len() * 3 / 5]).unwrap();
    // Corrupt: the marker that opens the second batch's message overwritten, the file's
    // length unchanged. The markers (0xFFFFFFFF) open the schema, the four batches and
    // the end of the stream. (A change inside a batch's values cannot be seen: Arrow IPC
    // carries no checksum.)
    let markers: Vec<usize> = (0..bytes.len() - 4)
        .filter(|&i| bytes[i..i + 4] == [0xff; 4] && (i == 0 || bytes[i - 1] != 0xff))
        .collect();
    assert_eq!(markers.len(), 6, "{markers:?}");
    let corrupt = d.join("corrupt.arrow");
    let mut junk = bytes.clone();
    junk[markers[2]..markers[2] + 4].copy_from_slice(b"junk");
    std::fs::write(&corrupt, &junk).unwrap();

    for (f, kind) in [
        (&cut, "ends early at byte "),
        (&corrupt, "damaged at byte "),
    ] {
        let run = inclino(
            d,
            &[
                "replay",
                "--site",
                &unique_site("damaged"),
                "--recording",
                f.to_str().unwrap(),
            ],
        );
        assert_refused(
            &run,
            &[
                &name(f),
                kind,
                "(record batch ",
                "are sound",
                "--allow-damaged",
                "nothing was replayed",
            ],
            None,
        );
    }

    // Asked for: the sound part replays, with a warning and a count in the summary.
    for (f, want) in [(&cut, 1260), (&corrupt, 630)] {
        let site = unique_site("allow-damaged");
        let out = d.join(format!("recorded-{}", name(f)));
        let rec = recorder(d, &site, &out, want, &name(f));
        let replay = Proc::spawn(
            "replay",
            bin()
                .args([
                    "replay",
                    "--site",
                    &site,
                    "--speed",
                    "max",
                    "--allow-damaged",
                    "--recording",
                ])
                .arg(f),
        );
        let (code, stdout, stderr) = replay.finish(Duration::from_secs(60));
        assert_eq!(code, Some(0), "replay: {stderr}");
        assert!(
            stdout.contains(&format!("replayed {want} samples")),
            "{stdout}"
        );
        assert!(
            stdout.contains(&format!(
                "damaged: 1 file(s), replayed up to the damage ({want} samples)"
            )),
            "{stdout}"
        );
        assert!(stderr.contains("inclino replay: warning: "), "{stderr}");
        assert!(stderr.contains(&name(f)), "{stderr}");
        let (code, stdout, stderr) = rec.finish(Duration::from_secs(30));
        assert_eq!(code, Some(0), "recorder: {stderr}");
        assert!(
            stdout.contains(&format!("recorded {want} samples")),
            "{stdout}"
        );
        let said = python(&files_in(&out), ROWS_OF_RAW_CSV);
        assert_eq!(said.trim(), want.to_string());
    }
}

// Long: one scenario with real processes and files, run once, each check beside the step it
// checks (split, the steps would pass their state through arguments).
#[test]
fn a_recorder_killed_with_sigkill_leaves_a_partial_that_replays_and_is_sealed_on_restart() {
    let _serial = serial();
    let dir = scratch();
    let d = dir.path();
    let file = imported(d);
    let site = unique_site("sigkill");
    let out = d.join("archive");
    let ready = d.join("rec.ready");
    let rec = Proc::spawn(
        "recorder",
        bin()
            .args(["record", "--site", &site, "--output"])
            .arg(&out)
            .args(["--flush-s", "0.2", "--ready-file"])
            .arg(&ready),
    );
    wait_for(&ready, Duration::from_secs(20));
    // 600 s of samples at 100 x: 6 s; the recorder is killed half way.
    let replay = Proc::spawn(
        "replay",
        bin()
            .args([
                "replay",
                "--site",
                &site,
                "--speed",
                "100",
                "--quiet",
                "--recording",
            ])
            .arg(&file),
    );
    let start = Instant::now();
    let partial = loop {
        let files = files_in(&out);
        if let Some(p) = files.iter().find(|f| name(f).ends_with(".partial"))
            && std::fs::metadata(p).unwrap().len() > 40_000
        {
            break p.clone();
        }
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "no partial file grew: {files:?}"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    rec.signal(SIGKILL);
    let (code, _, _) = rec.finish(Duration::from_secs(10));
    assert_eq!(code, None, "killed by a signal");
    // The dead subscriber's full buffer costs the publisher one grace (0.5 s), then the
    // batches for it are dropped at once and counted: the replay goes on to its end (a
    // grace a batch would take hours here).
    let (code, replayed, err) = replay.finish(Duration::from_secs(120));
    assert_eq!(code, Some(0), "replay: {err}");
    assert!(replayed.contains("replayed 2400 samples"), "{replayed}");
    assert!(
        err.contains("were dropped for subscribers that did not keep up"),
        "{err}"
    );
    assert_eq!(files_in(&out), std::slice::from_ref(&partial));

    // Refused as it is, naming what is missing; replayed up to its last batch when asked.
    let run = inclino(
        d,
        &[
            "replay",
            "--site",
            &unique_site("partial"),
            "--recording",
            partial.to_str().unwrap(),
        ],
    );
    assert_refused(
        &run,
        &[&name(&partial), "ends early at byte ", "not closed"],
        None,
    );
    let site2 = unique_site("partial-replay");
    let out2 = d.join("replayed");
    let ready2 = d.join("rec2.ready");
    let rec2 = Proc::spawn(
        "recorder",
        bin()
            .args(["record", "--site", &site2, "--duration", "60", "--output"])
            .arg(&out2)
            .arg("--ready-file")
            .arg(&ready2),
    );
    wait_for(&ready2, Duration::from_secs(20));
    let replay = Proc::spawn(
        "replay",
        bin()
            .args([
                "replay",
                "--site",
                &site2,
                "--speed",
                "max",
                "--allow-damaged",
                "--recording",
            ])
            .arg(&partial),
    );
    let (code, replayed, err) = replay.finish(Duration::from_secs(60));
    assert_eq!(code, Some(0), "replay: {err}");
    let n: u64 = replayed
        .strip_prefix("replayed ")
        .and_then(|r| r.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{replayed}"));
    assert!(n > 0 && n < 2400, "{replayed}");
    rec2.signal(SIGTERM);
    let (code, stdout, err) = rec2.finish(Duration::from_secs(20));
    assert_eq!(code, Some(0), "recorder: {err}");
    assert!(
        stdout.contains(&format!("recorded {n} samples")),
        "{stdout}"
    );

    // A recorder restarted on the folder seals the partial in place, and names it.
    let run = inclino(
        d,
        &[
            "record",
            "--site",
            &unique_site("restart"),
            "--duration",
            "0.5",
            "--output",
            out.to_str().unwrap(),
        ],
    );
    assert!(run.ok(), "{}", run.stderr);
    let sealed = partial.with_file_name(name(&partial).trim_end_matches(".partial"));
    assert!(
        run.stderr.contains(&format!(
            "{} was left by a recorder that stopped without closing it: sealed as {} with ",
            partial.display(),
            sealed.display()
        )),
        "{}",
        run.stderr
    );
    assert!(
        run.stderr.contains(&format!(", {n} samples")),
        "{}",
        run.stderr
    );
    assert_eq!(files_in(&out), std::slice::from_ref(&sealed));
    // pyarrow reads it as a complete file: the n rows that replayed, each a CSV row.
    let said = python(std::slice::from_ref(&sealed), ROWS_OF_RAW_CSV);
    assert_eq!(said.trim(), n.to_string());
}

/// A tmpfs of `size`, mounted at `dir/disk` and unmounted on drop.
pub(crate) struct Tmpfs {
    pub(crate) path: PathBuf,
}

impl Tmpfs {
    /// `None`, with the reason reported as a skip of `test`, when it cannot be mounted
    /// (not root, no mount).
    pub(crate) fn mount(test: &str, dir: &Path, size: &str) -> Option<Tmpfs> {
        let path = dir.join("disk");
        std::fs::create_dir_all(&path).unwrap();
        let out = Command::new("mount")
            .args([
                "-t",
                "tmpfs",
                "-o",
                &format!("size={size},mode=0700"),
                "tmpfs",
            ])
            .arg(&path)
            .output();
        match out {
            Ok(o) if o.status.success() => Some(Tmpfs { path }),
            Ok(o) => {
                crate::common::skipped(
                    test,
                    &format!(
                        "cannot mount a tmpfs (the disk-full check needs root): {}",
                        String::from_utf8_lossy(&o.stderr).trim()
                    ),
                );
                None
            }
            Err(e) => {
                crate::common::skipped(test, &format!("cannot run mount: {e}"));
                None
            }
        }
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.path).status();
    }
}

/// What a recorder said and wrote through a disk-full outage of about a second.
struct Outage {
    code: Option<i32>,
    stdout: String,
    stderr: String,
    archived: u64,
    lost: u64,
    /// Rows pyarrow reads from the archive files (checked against raw.csv).
    rows_read: u64,
}

/// Records 2400 samples into a tmpfs that fills up after about two files, stays full
/// about a second, then has space again; `None` when no tmpfs can be mounted.
fn through_a_full_disk(test: &str, backlog_mb: &str) -> Option<Outage> {
    let dir = scratch();
    let d = dir.path();
    let file = imported(d);
    // Declared first, dropped (unmounted) last, after the processes are gone.
    let disk = Tmpfs::mount(test, d, "2m")?;
    let out = disk.path.join("archive");
    let site = unique_site("disk-full");
    let ready = d.join("rec.ready");
    let rec = Proc::spawn_stderr_to(
        "recorder",
        bin()
            .args(["record", "--site", &site, "--output"])
            .arg(&out)
            .args([
                "--rotate-mb",
                "0.0625",
                "--flush-s",
                "0.2",
                "--backlog-mb",
                backlog_mb,
                "--count",
                "2400",
                "--duration",
                "60",
                "--ready-file",
            ])
            .arg(&ready),
        d.join("rec.stderr"),
    );
    wait_for(&ready, Duration::from_secs(20));
    assert!(out.join(inclino::archive::RESERVE_NAME).exists());
    // Fill the disk (the recorder has taken its reserve), then free 160 kB: room for
    // about two files of 64 kB.
    let filler = disk.path.join("filler");
    {
        use std::io::Write;
        let mut f = std::fs::File::create(&filler).unwrap();
        let chunk = vec![0u8; 16 * 1024];
        while f.write_all(&chunk).is_ok() {}
        let len = f.metadata().unwrap().len();
        f.set_len(len - 160 * 1024).unwrap();
    }
    // 600 s of samples at 50 x: 12 s.
    let replay = Proc::spawn(
        "replay",
        bin()
            .args([
                "replay",
                "--site",
                &site,
                "--speed",
                "50",
                "--quiet",
                "--recording",
            ])
            .arg(&file),
    );
    rec.wait_for_log("No space left on device", Duration::from_secs(30));
    let err = rec.log();
    let first = err.lines().next().unwrap();
    assert!(first.starts_with("inclino record: error: "), "{err}");
    assert!(first.contains(".arrow.partial: cannot write"), "{first}");
    assert!(first.contains("[ENOSPC: the disk is full]"), "{first}");
    assert!(first.contains(": sealed as "), "{first}");
    assert!(first.contains("recording goes on"), "{first}");
    // The disk stays full for a second (samples are lost), then space is freed.
    std::thread::sleep(Duration::from_secs(1));
    // The file open when the disk filled is complete under its final name already; a
    // `.partial` beside it can only be a retry's new file (a later index).
    let sealed = first
        .split(": sealed as ")
        .nth(1)
        .and_then(|r| r.split(" with ").next())
        .map(PathBuf::from)
        .unwrap();
    let during = files_in(&out);
    assert!(during.contains(&sealed), "{sealed:?} not in {during:?}");
    for f in during.iter().filter(|f| name(f).ends_with(".partial")) {
        assert!(name(f) > name(&sealed), "{during:?}");
    }
    std::fs::remove_file(&filler).unwrap();
    rec.wait_for_log("inclino record: writing again", Duration::from_secs(20));
    let (code, _, err) = replay.finish(Duration::from_secs(60));
    assert_eq!(code, Some(0), "replay: {err}");
    let (code, stdout, stderr) = rec.finish(Duration::from_secs(30));
    let number_after = |what: &str| -> u64 {
        stdout
            .split(what)
            .nth(1)
            .and_then(|r| r.split([' ', ',', '\n']).next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no `{what}`: {stdout}"))
    };
    let (archived, lost) = (number_after("; archived "), number_after(", not archived "));
    assert!(stdout.starts_with("recorded 2400 samples"), "{stdout}");
    assert_eq!(archived + lost, 2400, "{stdout}");
    // Every file complete; the ones after the outage are new files (new indices).
    let files = files_in(&out);
    assert!(
        files.iter().all(|f| name(f).ends_with(".arrow")),
        "{files:?}"
    );
    assert!(files.len() >= 3, "{files:?}");
    let rows_read = python(&files, ROWS_OF_RAW_CSV).trim().parse().unwrap();
    Some(Outage {
        code,
        stdout,
        stderr,
        archived,
        lost,
        rows_read,
    })
}

#[test]
fn the_recorders_disk_full_is_reported_and_the_samples_it_could_not_hold_are_counted() {
    let _serial = serial();
    // No backlog: every sample received while the disk is full is lost, and counted.
    let Some(o) = through_a_full_disk(
        "the_recorders_disk_full_is_reported_and_the_samples_it_could_not_hold_are_counted",
        "0",
    ) else {
        return;
    };
    // Samples were lost: the recorder ends with an error that says so.
    assert_eq!(o.code, Some(1), "{}\n{}", o.stdout, o.stderr);
    let last = o.stderr.trim_end().lines().last().unwrap();
    assert!(last.starts_with("inclino: error: "), "{}", o.stderr);
    assert!(
        last.contains(&format!("{} samples were not archived", o.lost)),
        "{last}"
    );
    assert!(o.lost > 0, "{}", o.stdout);
    assert_eq!(
        o.rows_read, o.archived,
        "pyarrow reads exactly what was archived"
    );
}

#[test]
fn a_short_disk_full_loses_nothing_when_the_backlog_holds_it() {
    let _serial = serial();
    // The default backlog (64 MB) holds the second of samples until space is back.
    let Some(o) = through_a_full_disk(
        "a_short_disk_full_loses_nothing_when_the_backlog_holds_it",
        "64",
    ) else {
        return;
    };
    assert_eq!(o.code, Some(0), "{}\n{}", o.stdout, o.stderr);
    assert_eq!((o.archived, o.lost), (2400, 0), "{}", o.stdout);
    assert_eq!(o.rows_read, 2400);
}
