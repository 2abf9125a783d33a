//! Record, import and replay with real processes on real shared memory: the archive read
//! back by pyarrow, import -> replay -> pipeline equal to `inclino process` bit for bit
//! (twice), fan-out and loops, a TOA5 file, and a truncated archive. Each test has its own
//! site name; they take the live tests' lock, as they start several processes each.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use crate::common::{assert_refused, inclino, repo, scratch};
use crate::live::{
    Proc, bin, column, example_site, results, same_number, serial, unique_site, wait_for,
};

/// The archive files in a folder, sorted by name (which is their order); fails on any
/// `.partial` file, which would be a file presented before it was complete.
fn archive_files(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        // `import` notes what it imported beside the archive files.
        .filter(|p| !p.ends_with(inclino::archive::IMPORTED_LIST))
        .collect();
    files.sort();
    for f in &files {
        let name = f.file_name().unwrap().to_string_lossy();
        assert!(name.ends_with(".arrow"), "unexpected file {name}");
        assert!(name.starts_with("raw-"), "unexpected file {name}");
    }
    files
}

/// Runs a Python snippet with the archive files as `files` (a list of paths).
fn python(files: &[PathBuf], code: &str) -> String {
    let list: Vec<String> = files
        .iter()
        .map(|f| format!("{:?}", f.display().to_string()))
        .collect();
    let script = format!(
        "import pyarrow as pa, pyarrow.ipc as ipc, math, csv\nfiles = [{}]\n{code}",
        list.join(", ")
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

/// Checks in pyarrow that the concatenated files hold `raw.csv`, row for row, exactly.
const SAME_AS_RAW_CSV: &str = r#"

tables = [ipc.open_file(f).read_all() for f in files]
t = pa.concat_tables(tables)
assert t.schema.metadata[b"inclino.archive"] == b"raw/1", t.schema.metadata
assert [f.name for f in t.schema] == ["channel", "seq", "t_s", "flags", "a1", "a2", "a3", "m1", "m2", "m3", "w1", "w2", "w3", "temp_c"]
assert str(t.schema.field("channel").type) == "uint32" and str(t.schema.field("seq").type) == "uint64"
rows = list(csv.DictReader(open(RAW)))
assert t.num_rows == len(rows), (t.num_rows, len(rows))
d = t.to_pydict()
seen = {}
for i, r in enumerate(rows):
    ch = int(r["channel"])
    assert d["channel"][i] == ch, (i, d["channel"][i], ch)
    assert d["seq"][i] == seen.get(ch, 0), (i, d["seq"][i])
    seen[ch] = seen.get(ch, 0) + 1
    assert d["t_s"][i] == float(r["t_s"]), i
    failed = False
    for c in ["a1", "a2", "a3", "m1", "m2", "m3", "temp_c"]:
        x = float(r[c]) if r[c] != "" else math.nan
        if math.isfinite(x):
            assert d[c][i] == x, (i, c, d[c][i], r[c])
        else:
            # A failed reading: NaN, and the sample flagged invalid_input (bit 5).
            assert math.isnan(d[c][i]), (i, c, d[c][i], r[c])
            failed = True
    for c in ["w1", "w2", "w3"]:
        assert math.isnan(d[c][i]), (i, c)
    assert d["flags"][i] == (32 if failed else 0), (i, d["flags"][i])
print("rows", t.num_rows, "files", len(tables))
"#;

fn raw_csv() -> PathBuf {
    repo().join("config/example/raw.csv")
}

fn with_raw(code: &str) -> String {
    format!("RAW = {:?}\n{code}", raw_csv().display().to_string())
}

#[test]
fn record_writes_rotating_arrow_files_that_pyarrow_reads_back_exactly() {
    let _serial = serial();
    let dir = scratch();
    let d = dir.path();
    let site_name = unique_site("record");
    let site = example_site(d, &site_name, "400.0");
    let archive = d.join("archive");
    // 2400 rows of about 104 bytes in files of 64 kB: several files.
    let recorder = Proc::spawn(
        "recorder",
        bin()
            .args(["record", "--site", &site_name, "--output"])
            .arg(&archive)
            .args([
                "--rotate-mb",
                "0.0625",
                "--count",
                "2400",
                "--duration",
                "60",
            ])
            .arg("--ready-file")
            .arg(d.join("record.ready")),
    );
    wait_for(&d.join("record.ready"), Duration::from_secs(20));
    let publisher = Proc::spawn(
        "publisher",
        bin()
            .args([
                "run",
                "--role",
                "publisher",
                "--quiet",
                "--wait-for-subscribers",
                "1",
                "--config",
            ])
            .arg(&site),
    );
    let (code, _, err) = publisher.finish(Duration::from_secs(60));
    assert_eq!(code, Some(0), "publisher: {err}");
    let (code, out, err) = recorder.finish(Duration::from_secs(60));
    assert_eq!(code, Some(0), "recorder: {err}");
    assert!(out.contains("recorded 2400 samples"), "{out}");
    assert!(out.contains("missed 0 batches"), "{out}");
    let files = archive_files(&archive);
    assert!(files.len() >= 3, "rotation by size: {files:?}");
    // Owner-only: a plant's raw data is not for every user of the host.
    for f in &files {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(f).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o600, "{}: mode {mode:o}", f.display());
    }
    let said = python(&files, &with_raw(SAME_AS_RAW_CSV));
    assert_eq!(said.trim(), format!("rows 2400 files {}", files.len()));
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

/// import -> replay (max) -> pipeline -> subscriber; returns the results CSV.
fn replay_through_pipeline(d: &Path, tag: &str, files: &[PathBuf]) -> PathBuf {
    let site_name = unique_site(tag);
    let site = ipc_site(d, &site_name);
    let output = d.join(format!("{tag}.csv"));
    let ready = d.join(format!("{tag}.sub.ready"));
    let sub = Proc::spawn(
        "subscriber",
        bin()
            .args(["subscribe", "--site", &site_name, "--output"])
            .arg(&output)
            .args(["--count", "2400", "--duration", "60", "--ready-file"])
            .arg(&ready),
    );
    wait_for(&ready, Duration::from_secs(20));
    let pipeline_ready = d.join(format!("{tag}.pipeline.ready"));
    let pipeline = Proc::spawn(
        "pipeline",
        bin()
            .args(["run", "--role", "pipeline", "--quiet", "--config"])
            .arg(&site)
            .arg("--ready-file")
            .arg(&pipeline_ready),
    );
    wait_for(&pipeline_ready, Duration::from_secs(20));
    let replay = Proc::spawn(
        "replay",
        bin()
            .args([
                "replay",
                "--site",
                &site_name,
                "--speed",
                "max",
                "--recording",
            ])
            .args(files),
    );
    let (code, out, err) = replay.finish(Duration::from_secs(60));
    assert_eq!(code, Some(0), "replay: {err}");
    assert!(out.contains("replayed 2400 samples"), "{out}");
    assert!(
        out.contains("dropped for slow subscribers: 0 batches"),
        "{out}"
    );
    let (code, out, err) = sub.finish(Duration::from_secs(60));
    assert_eq!(code, Some(0), "subscriber: {err}");
    assert!(out.contains("received 2400 samples"), "{out}");
    assert!(out.contains("missed 0 batches"), "{out}");
    pipeline.signal(crate::live::SIGTERM);
    let (code, out, err) = pipeline.finish(Duration::from_secs(20));
    assert_eq!(code, Some(0), "pipeline: {err}");
    assert!(out.contains("results published          2400"), "{out}");
    output
}

#[test]
fn an_imported_csv_replayed_through_the_pipeline_equals_process_bit_for_bit_every_time() {
    let _serial = serial();
    let dir = scratch();
    let d = dir.path();
    let archive = d.join("archive");
    let run = inclino(
        d,
        &[
            "import",
            "--input",
            raw_csv().to_str().unwrap(),
            "--output",
            archive.to_str().unwrap(),
            "--rotate-mb",
            "0.1",
        ],
    );
    assert!(run.ok(), "{}", run.stderr);
    assert!(
        run.stdout.contains("imported 2400 samples"),
        "{}",
        run.stdout
    );
    let files = archive_files(&archive);
    assert!(files.len() >= 2, "{files:?}");
    // The import is the CSV, exactly.
    let said = python(&files, &with_raw(SAME_AS_RAW_CSV));
    assert!(said.starts_with("rows 2400"), "{said}");

    let first = replay_through_pipeline(d, "replay-a", &files);
    let second = replay_through_pipeline(d, "replay-b", &files);
    let site = ipc_site(d, "process-site");
    let run = inclino(
        d,
        &[
            "process",
            "--config",
            site.to_str().unwrap(),
            "--input",
            raw_csv().to_str().unwrap(),
            "--output",
            "process.csv",
        ],
    );
    assert!(run.ok(), "{}", run.stderr);
    let (ph, prows) = results(&d.join("process.csv"));
    assert_eq!(prows.len(), 2400);
    let names = [
        "channel",
        "t_s",
        "zenith_deg",
        "azimuth_deg",
        "sighting_deg",
        "heading_deg",
        "tilt1_deg",
        "tilt2_deg",
        "gravity",
        "field_nt",
        "dip_deg",
    ];
    let (ah, arows) = results(&first);
    let (bh, brows) = results(&second);
    assert_eq!(ah, bh);
    // Two replays: the same results, every cell.
    assert_eq!(arows, brows, "the two replays differ");
    assert_eq!(arows.len(), prows.len());
    for (i, (s, p)) in arows.iter().zip(&prows).enumerate() {
        for n in names {
            let (a, b) = (&s[column(&ah, n)], &p[column(&ph, n)]);
            assert!(same_number(a, b), "row {i} {n}: {a} vs process {b}");
        }
        assert_eq!(
            s[column(&ah, "flags")],
            p[column(&ph, "flags")],
            "row {i} flags"
        );
    }
}

#[test]
fn replay_fans_out_and_loops_with_time_and_sequence_going_on_at_the_paced_speed() {
    let _serial = serial();
    let dir = scratch();
    let d = dir.path();
    let archive = d.join("archive");
    let run = inclino(
        d,
        &[
            "import",
            "--input",
            raw_csv().to_str().unwrap(),
            "--output",
            archive.to_str().unwrap(),
        ],
    );
    assert!(run.ok(), "{}", run.stderr);
    let files = archive_files(&archive);
    let site_name = unique_site("fanout");
    let recorded = d.join("recorded");
    // 4 channels x 600 samples, fanned out to 8 channels, twice: 9600 samples.
    let recorder = Proc::spawn(
        "recorder",
        bin()
            .args(["record", "--site", &site_name, "--output"])
            .arg(&recorded)
            .args(["--count", "9600", "--duration", "60", "--ready-file"])
            .arg(d.join("record.ready")),
    );
    wait_for(&d.join("record.ready"), Duration::from_secs(20));
    let started = Instant::now();
    // 600 s of recording at 200 x: 3 s a pass.
    let replay = Proc::spawn(
        "replay",
        bin()
            .args([
                "replay",
                "--site",
                &site_name,
                "--speed",
                "200",
                "--channels",
                "8",
                "--loop",
                "2",
                "--recording",
            ])
            .args(&files),
    );
    let (code, out, err) = replay.finish(Duration::from_secs(60));
    let wall = started.elapsed().as_secs_f64();
    assert_eq!(code, Some(0), "replay: {err}");
    assert!(out.contains("replayed 9600 samples"), "{out}");
    assert!(wall >= 5.4, "2 x 600 s at 200 x is 6 s; took {wall} s");
    assert!(wall < 30.0, "took {wall} s");
    let (code, out, err) = recorder.finish(Duration::from_secs(60));
    assert_eq!(code, Some(0), "recorder: {err}");
    assert!(out.contains("recorded 9600 samples"), "{out}");
    assert!(out.contains("missed 0 batches"), "{out}");
    let said = python(
        &archive_files(&recorded),
        &with_raw(
            r#"
t = pa.concat_tables([ipc.open_file(f).read_all() for f in files]).to_pydict()
rows = list(csv.DictReader(open(RAW)))
order = []
for r in rows:
    if int(r["channel"]) not in order:
        order.append(int(r["channel"]))
by = {}
for i in range(len(t["channel"])):
    by.setdefault(t["channel"][i], []).append(i)
assert sorted(by) == list(range(1, 9)), sorted(by)
for ch, idx in by.items():
    src = order[(ch - 1) % len(order)]
    mine = [r for r in rows if int(r["channel"]) == src]
    assert [t["seq"][i] for i in idx] == list(range(1200)), ch
    for k, i in enumerate(idx):
        r = mine[k % 600]
        assert t["t_s"][i] == float(r["t_s"]) + 600.0 * (k // 600), (ch, k, t["t_s"][i])
        assert t["a1"][i] == float(r["a1"]) and t["m3"][i] == float(r["m3"]), (ch, k)
print("ok", len(t["channel"]))
"#,
        ),
    );
    assert_eq!(said.trim(), "ok 9600");
}

#[test]
fn a_toa5_logger_file_imports_with_a_mapping_and_bad_ones_are_refused() {
    let dir = scratch();
    let d = dir.path();
    let sample = repo().join("tests/data/sample.toa5.dat");
    let archive = d.join("archive");
    let map = "a1=AccX,a2=AccY,a3=AccZ,m1=MagX,m2=MagY,m3=MagZ,temp_c=PanelT";
    let run = inclino(
        d,
        &[
            "import",
            "--format",
            "toa5",
            "--input",
            sample.to_str().unwrap(),
            "--output",
            archive.to_str().unwrap(),
            "--map",
            map,
            "--channel",
            "7",
        ],
    );
    assert!(run.ok(), "{}", run.stderr);
    assert!(run.stdout.contains("imported 4 samples"), "{}", run.stdout);
    let said = python(
        &archive_files(&archive),
        r#"
t = pa.concat_tables([ipc.open_file(f).read_all() for f in files]).to_pydict()
assert t["channel"] == [7, 7, 7, 7], t["channel"]
assert t["seq"] == [0, 1, 2, 3], t["seq"]
# 2026-12-13 00:00:00 UTC is 1797120000 s after 1970-01-01.
assert t["t_s"] == [1797120000.0, 1797120000.5, 1797120001.0, 1797120001.5], t["t_s"]
assert t["a1"][0] == -2.381937595991021 and t["m3"][0] == 1266.0497078098126
assert math.isnan(t["a1"][2]) and t["a2"][2] == 0.65752
assert math.isnan(t["temp_c"][3]) and t["temp_c"][1] == 12.01
assert t["flags"] == [0, 0, 32, 32], t["flags"]
assert all(math.isnan(x) for x in t["w1"])
print("ok")
"#,
    );
    assert_eq!(said.trim(), "ok");

    // Without the mapping the logger's names are not ours.
    let out = d.join("none");
    let run = inclino(
        d,
        &[
            "import",
            "--format",
            "toa5",
            "--input",
            sample.to_str().unwrap(),
            "--output",
            out.to_str().unwrap(),
        ],
    );
    assert_refused(&run, &["sample.toa5.dat:2:", "a1", "--map"], None);

    // A bad timestamp names the file, line and field; nothing is left behind.
    let text = std::fs::read_to_string(&sample)
        .unwrap()
        .replace("\"2026-12-13 00:00:01\"", "\"2026-12-13 25:00:01\"");
    let bad = crate::common::put(d, "bad.dat", &text);
    let out = d.join("bad-archive");
    let run = inclino(
        d,
        &[
            "import",
            "--format",
            "toa5",
            "--input",
            bad.to_str().unwrap(),
            "--output",
            out.to_str().unwrap(),
            "--map",
            map,
        ],
    );
    assert_refused(&run, &["bad.dat:7:", "TIMESTAMP", "25:00:01"], None);
    // Not even the folder: a failed import leaves nothing behind (docs/operating-mistakes.md).
    assert!(!out.exists(), "a failed import left {}", out.display());

    // Not a TOA5 file at all.
    let run = inclino(
        d,
        &[
            "import",
            "--format",
            "toa5",
            "--input",
            raw_csv().to_str().unwrap(),
            "--output",
            out.to_str().unwrap(),
        ],
    );
    assert_refused(&run, &["raw.csv:1:", "TOA5"], None);
}

#[test]
fn a_truncated_archive_file_is_reported_by_name_not_a_panic() {
    let dir = scratch();
    let d = dir.path();
    let archive = d.join("archive");
    let run = inclino(
        d,
        &[
            "import",
            "--input",
            raw_csv().to_str().unwrap(),
            "--output",
            archive.to_str().unwrap(),
        ],
    );
    assert!(run.ok(), "{}", run.stderr);
    let files = archive_files(&archive);
    assert_eq!(files.len(), 1);
    let bytes = std::fs::read(&files[0]).unwrap();
    for keep in [bytes.len() - 1, bytes.len() / 2, 10, 0] {
        std::fs::write(&files[0], &bytes[..keep]).unwrap();
        let run = inclino(
            d,
            &[
                "replay",
                "--site",
                &unique_site("truncated"),
                "--recording",
                files[0].to_str().unwrap(),
            ],
        );
        let name = files[0].file_name().unwrap().to_string_lossy().into_owned();
        assert_refused(
            &run,
            &[&name, "ends early at byte", "--allow-damaged"],
            None,
        );
    }
    // A file that is not there.
    let run = inclino(
        d,
        &["replay", "--site", "x", "--recording", "missing.arrow"],
    );
    assert_refused(&run, &["missing.arrow", "cannot read"], None);
}

#[test]
fn a_recorder_stopped_by_sigterm_closes_its_files_rotated_by_sample_time() {
    let _serial = serial();
    let dir = scratch();
    let d = dir.path();
    let archive = d.join("archive");
    let run = inclino(
        d,
        &[
            "import",
            "--input",
            raw_csv().to_str().unwrap(),
            "--output",
            archive.to_str().unwrap(),
        ],
    );
    assert!(run.ok(), "{}", run.stderr);
    let site_name = unique_site("sigterm");
    let recorded = d.join("recorded");
    let recorder = Proc::spawn(
        "recorder",
        bin()
            .args(["record", "--site", &site_name, "--output"])
            .arg(&recorded)
            .args(["--rotate-s", "100", "--ready-file"])
            .arg(d.join("record.ready")),
    );
    wait_for(&d.join("record.ready"), Duration::from_secs(20));
    let replay = Proc::spawn(
        "replay",
        bin()
            .args([
                "replay",
                "--site",
                &site_name,
                "--speed",
                "max",
                "--recording",
            ])
            .args(archive_files(&archive)),
    );
    let (code, out, err) = replay.finish(Duration::from_secs(60));
    assert_eq!(code, Some(0), "replay: {err}");
    assert!(out.contains("replayed 2400 samples"), "{out}");
    recorder.signal(crate::live::SIGTERM);
    let (code, out, err) = recorder.finish(Duration::from_secs(20));
    assert_eq!(code, Some(0), "recorder: {err}");
    assert!(out.contains("recorded 2400 samples"), "{out}");
    assert!(out.contains("missed 0 batches"), "{out}");
    // t_s 0 .. 599 s in files of 100 s of sample time, each named by its first t_s.
    let files = archive_files(&recorded);
    let names: Vec<String> = files
        .iter()
        .map(|f| f.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    let want: Vec<String> = (0..6)
        .map(|i| format!("raw-{i:06}-{}.000.arrow", i * 100))
        .collect();
    assert_eq!(names, want);
    let said = python(
        &files,
        r#"
n = [ipc.open_file(f).read_all().num_rows for f in files]
t = [ipc.open_file(f).read_all().column("t_s").to_pylist() for f in files]
assert all(min(x) >= 100 * i and max(x) < 100 * (i + 1) for i, x in enumerate(t)), [(min(x), max(x)) for x in t]
print(sum(n), n)
"#,
    );
    assert_eq!(said.trim(), "2400 [400, 400, 400, 400, 400, 400]");
}

/// Issue 16's "4096 samples missing", end to end: a replay started after the pipeline
/// subscribed is not connected to the pipeline's subscribers (iceoryx2's sense) until
/// they next receive. With the pipeline stopped (SIGSTOP) as the replay starts, the
/// 64-batch buffers fill, and the batches after were dropped at once, the replay's 10 s
/// wait for a slow pipeline notwithstanding. Resumed half a second later, the pipeline
/// must get every sample, none missing or dropped on the way.
#[test]
fn a_replay_into_a_pipeline_slow_to_wake_loses_nothing() {
    let _serial = serial();
    let dir = scratch();
    let d = dir.path();
    let archive = d.join("archive");
    let run = inclino(
        d,
        &[
            "import",
            "--input",
            raw_csv().to_str().unwrap(),
            "--output",
            archive.to_str().unwrap(),
        ],
    );
    assert!(run.ok(), "{}", run.stderr);
    let files = archive_files(&archive);
    let site_name = unique_site("late-replay");
    let site = ipc_site(d, &site_name);
    let ready = d.join("late.pipeline.ready");
    let pipeline = Proc::spawn(
        "pipeline",
        bin()
            .args(["run", "--role", "pipeline", "--quiet", "--config"])
            .arg(&site)
            .arg("--ready-file")
            .arg(&ready),
    );
    wait_for(&ready, Duration::from_secs(20));
    const SIGSTOP: i32 = 19;
    const SIGCONT: i32 = 18;
    pipeline.signal(SIGSTOP);
    // 200 passes of 2400: 480 000 samples, 118 batches, against buffers of 64.
    let replay = Proc::spawn(
        "replay",
        bin()
            .args(["replay", "--site", &site_name, "--speed", "max"])
            .args(["--loop", "200", "--recording"])
            .args(&files),
    );
    // Long enough for the replay to fill the buffers: the race, forced.
    std::thread::sleep(Duration::from_millis(500));
    pipeline.signal(SIGCONT);
    let (code, out, err) = replay.finish(Duration::from_secs(120));
    assert_eq!(code, Some(0), "replay: {err}");
    assert!(out.contains("replayed 480000 samples"), "{out}");
    assert!(
        out.contains("dropped for slow subscribers: 0 batches"),
        "{out}"
    );
    pipeline.signal(crate::live::SIGTERM);
    let (code, out, err) = pipeline.finish(Duration::from_secs(60));
    assert_eq!(code, Some(0), "pipeline: {err}");
    assert!(out.contains("raw batches missed         0\n"), "{out}");
    assert!(out.contains("gaps (samples missing)     0 (0)"), "{out}");
    assert!(out.contains("results published          480000"), "{out}");
}
