//! `[source] type = "toa5_tail"` through the real binary: a writer process (a stand-in for
//! a Campbell logger, tests/integration/toa5_writer.py) appends a TOA5 file at 10 rows/s
//! for 60 s (INCLINO_TOA5_TAIL_S shortens it for a local run), each row in two writes;
//! half way it rotates the file as LoggerNet does (renamed to `.backup`, a new file with a
//! fresh header and record numbers from 0). `inclino run --role publisher` follows it and
//! is stopped and started again a quarter of the way in; `inclino record` archives the raw
//! service throughout. Read back by pyarrow: every row published exactly once, in order,
//! with the writer's time stamps and values, and `seq` counting rows 0..N across the
//! rotation and the restart. Bad configurations: one clear error naming file, line and key.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use crate::common::{assert_refused, inclino, repo, scratch};
use crate::live::{Proc, bin, serial, unique_site, wait_for};

const SIGTERM: i32 = 15;

/// A one-channel site whose source follows `logger/Incl.dat`.
fn site(d: &Path, name: &str, source_extra: &str) -> std::path::PathBuf {
    let sensor = repo().join("config/example/sensors/INC-0001.toml");
    let text = format!(
        "[site]\nname = \"{name}\"\nlatitude_deg = 48.46\nlongitude_deg = 35.04\nheight_m = 100.0\ndate = \"2026-12-13\"\n\n[[channels]]\nid = 3\nsensor = \"{}\"\n\n[source]\ntype = \"toa5_tail\"\npath = \"logger/Incl.dat\"\nstate = \"state/tail.json\"\nmap = {{ a1 = \"AccX\", a2 = \"AccY\", a3 = \"AccZ\", temp_c = \"PTemp\" }}\npoll_ms = 50\n{source_extra}\n[[stages]]\ntype = \"misalignment\"\n\n[[stages]]\ntype = \"orientation\"\n",
        sensor.display()
    );
    let p = d.join("site.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn progress(path: &Path) -> u64 {
    std::fs::read_to_string(path)
        .ok()
        .and_then(|s| s.trim().parse().ok())
        .unwrap_or(0)
}

fn wait_progress(path: &Path, rows: u64, limit: Duration) {
    let start = Instant::now();
    while progress(path) < rows {
        assert!(
            start.elapsed() < limit,
            "the writer did not reach row {rows}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn publisher(site: &Path, ready: &Path) -> Proc {
    let _ = std::fs::remove_file(ready);
    let p = Proc::spawn(
        "inclino run --role publisher",
        bin()
            .args(["run", "--role", "publisher", "--quiet", "--config"])
            .arg(site)
            .args(["--wait-for-subscribers", "1", "--ready-file"])
            .arg(ready),
    );
    wait_for(ready, Duration::from_secs(30));
    p
}

fn stop(p: Proc) -> String {
    p.signal(SIGTERM);
    let (code, out, err) = p.finish(Duration::from_secs(60));
    assert_eq!(code, Some(0), "publisher: {err}");
    assert!(!err.contains("panicked"), "{err}");
    out
}

#[test]
fn toa5_tail_publishes_every_row_once_through_a_rotation_and_a_restart() {
    let _serial = serial();
    let seconds: u64 = std::env::var("INCLINO_TOA5_TAIL_S")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(60);
    let rows = seconds * 10;
    let dir = scratch();
    let d = dir.path();
    std::fs::create_dir_all(d.join("logger")).unwrap();
    std::fs::create_dir_all(d.join("state")).unwrap();
    let name = unique_site("toa5tail");
    let site = site(d, &name, "");
    let data = d.join("logger/Incl.dat");
    let progress_file = d.join("writer.progress");

    let recorder = Proc::spawn(
        "inclino record",
        bin()
            .args(["record", "--site", &name, "--output"])
            .arg(d.join("archive"))
            .args(["--flush-s", "0.2", "--ready-file"])
            .arg(d.join("record.ready")),
    );
    wait_for(&d.join("record.ready"), Duration::from_secs(30));

    // The logger has written its header (and maybe a row) before inclino first starts.
    let mut writer = Command::new("python3")
        .arg(repo().join("tests/integration/toa5_writer.py"))
        .arg(&data)
        .arg(rows.to_string())
        .arg("10")
        .arg((rows / 2).to_string())
        .arg(&progress_file)
        .spawn()
        .expect("python3 runs");
    let limit = Duration::from_secs(seconds + 120);
    wait_for(&data, Duration::from_secs(30));
    let first = publisher(&site, &d.join("run1.ready"));
    wait_progress(&progress_file, rows / 4, limit);
    let out1 = stop(first);
    // Down for two seconds: twenty rows are written meanwhile.
    std::thread::sleep(Duration::from_secs(2));
    assert!(
        d.join("state/tail.json").exists(),
        "no state file after the first run: {out1}"
    );
    let second = publisher(&site, &d.join("run2.ready"));
    assert!(writer.wait().unwrap().success(), "the writer failed");
    assert_eq!(progress(&progress_file), rows);
    // The last rows reach the publisher within a poll or two.
    std::thread::sleep(Duration::from_secs(2));
    let out2 = stop(second);
    std::thread::sleep(Duration::from_secs(1));
    recorder.signal(SIGTERM);
    let (code, _, err) = recorder.finish(Duration::from_secs(60));
    assert_eq!(code, Some(0), "recorder: {err}");

    let published = |out: &str| -> u64 {
        out.lines()
            .find_map(|l| l.trim().strip_prefix("raw samples published"))
            .map_or(0, |n| n.trim().parse().unwrap())
    };
    let (p1, p2) = (published(&out1), published(&out2));
    assert!(p1 >= rows / 4 - 10, "first run published {p1}: {out1}");
    assert_eq!(p1 + p2, rows, "first run:\n{out1}\nsecond run:\n{out2}");
    assert!(out2.contains("rows from 2 file(s)"), "{out2}");
    assert!(out2.contains("resumed "), "{out2}");

    // The archive, read by pyarrow: row k is the writer's row k, once, in order.
    let mut files: Vec<_> = std::fs::read_dir(d.join("archive"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    let list: Vec<String> = files
        .iter()
        .map(|f| format!("{:?}", f.display().to_string()))
        .collect();
    let script = format!(
        r#"
import pyarrow as pa, pyarrow.ipc as ipc, datetime
files = [{}]
t = pa.concat_tables([ipc.open_file(f).read_all() for f in files]).to_pydict()
n = len(t["seq"])
assert n == {rows}, "rows archived: %d" % n
t0 = datetime.datetime(2026, 12, 13, tzinfo=datetime.timezone.utc).timestamp()
for k in range(n):
    assert t["seq"][k] == k, (k, t["seq"][k])
    assert t["channel"][k] == 3, (k, t["channel"][k])
    assert t["a1"][k] == float(k), (k, t["a1"][k])
    assert t["a2"][k] == -k / 8, (k, t["a2"][k])
    assert t["a3"][k] == 1 + k / 1024, (k, t["a3"][k])
    assert t["temp_c"][k] == 14.5
    assert abs(t["t_s"][k] - (t0 + k / 10)) < 1e-6, (k, t["t_s"][k])
print("ok", n)
"#,
        list.join(", ")
    );
    let out = Command::new("python3")
        .args(["-c", &script])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "pyarrow check: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    eprintln!(
        "toa5_tail: {rows} rows over {seconds} s, first run {p1}, second run {p2}: {}",
        String::from_utf8_lossy(&out.stdout).trim()
    );
}

#[test]
fn toa5_tail_bad_configurations_name_the_key() {
    let dir = scratch();
    let d = dir.path();
    std::fs::create_dir_all(d.join("state")).unwrap();
    let check = |site: &Path, needles: &[&str]| {
        let run = inclino(
            d,
            &[
                "run",
                "--role",
                "publisher",
                "--quiet",
                "--duration",
                "1",
                "--config",
                site.to_str().unwrap(),
            ],
        );
        assert_refused(&run, needles, None);
    };
    // No file yet.
    let s = site(d, "toa5bad", "");
    check(
        &s,
        &[
            "site.toml",
            "line 14",
            "[source] path",
            "cannot open",
            "Incl.dat",
        ],
    );
    // A mapped field the file does not have.
    std::fs::create_dir_all(d.join("logger")).unwrap();
    std::fs::write(
        d.join("logger/Incl.dat"),
        "\"TOA5\",\"S\",\"CR1000X\",\"1\",\"OS\",\"P\",\"1\",\"Incl\"\r\n\"TIMESTAMP\",\"RECORD\",\"AccX\",\"AccY\",\"AccZ\",\"T\"\r\n\"TS\",\"RN\",\"\",\"\",\"\",\"\"\r\n\"\",\"\",\"Smp\",\"Smp\",\"Smp\",\"Smp\"\r\n",
    )
    .unwrap();
    check(
        &s,
        &["line 16", "[source] map.temp_c", "no field `PTemp`", "AccX"],
    );
    // Not one of our columns.
    let text = std::fs::read_to_string(&s)
        .unwrap()
        .replace("temp_c = \"PTemp\"", "tc = \"T\"");
    std::fs::write(&s, text).unwrap();
    check(
        &s,
        &["line 16", "[source] map.tc", "not one of our columns"],
    );
    // A channel the site does not have; an unknown key; a missing state folder.
    let text = std::fs::read_to_string(&s)
        .unwrap()
        .replace("tc = \"T\"", "temp_c = \"T\"");
    let with = |extra: &str| text.replace("poll_ms = 50\n", &format!("poll_ms = 50\n{extra}\n"));
    std::fs::write(&s, with("channel = 9")).unwrap();
    check(
        &s,
        &["line 18", "[source] channel", "channel 9 is not one of"],
    );
    std::fs::write(&s, with("pol_ms = 9")).unwrap();
    check(&s, &["line 18", "pol_ms"]);
    std::fs::write(&s, text.replace("poll_ms = 50", "poll_ms = -1")).unwrap();
    check(&s, &["line 17", "[source] poll_ms", "-1 is not"]);
    std::fs::write(&s, text.replace("state/tail.json", "nowhere/tail.json")).unwrap();
    check(&s, &["line 15", "[source] state", "does not exist"]);
    // A state file that is not one.
    std::fs::write(&s, &text).unwrap();
    std::fs::write(d.join("state/tail.json"), "{ not json").unwrap();
    check(&s, &["[source] state", "not a toa5_tail state file"]);
}
