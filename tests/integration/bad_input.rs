//! Bad input: each case one clear message naming file, line or key; a non-zero exit; no
//! panic; no output file left behind. A failed sensor reading is not a file error.

use crate::common::{assert_refused, inclino, put, read_results, scratch};

const IDEAL_SENSOR: &str = "serial = \"IDEAL\"\n[accelerometer]\n[magnetometer]\n";

fn site(stages: &str) -> String {
    format!(
        "[site]\nname = \"t\"\n[site.reference]\nfield_nt = 50000.0\ndip_deg = 66.0\n\n\
         [[channels]]\nid = 7\nsensor = \"ideal.toml\"\n\n{stages}"
    )
}

const ORIENTATION: &str = "[[stages]]\ntype = \"orientation\"\n";

/// Two valid rows of channel 7 (an ideal sensor at zenith 30 deg).
const ROWS: &str = "7,0.0,-0.5,0.0,0.8660254037844386,20000,1000,45000\n\
                    7,1.0,-0.5,0.0,0.8660254037844386,20000,1000,45000\n";

fn setup(stages: &str, raw: &str) -> (tempfile::TempDir, std::path::PathBuf) {
    let dir = scratch();
    put(dir.path(), "ideal.toml", IDEAL_SENSOR);
    put(dir.path(), "site.toml", &site(stages));
    put(dir.path(), "raw.csv", raw);
    let out = dir.path().join("out.csv");
    (dir, out)
}

fn process(dir: &tempfile::TempDir) -> crate::common::Run {
    inclino(
        dir.path(),
        &[
            "process",
            "--config",
            "site.toml",
            "--input",
            "raw.csv",
            "--output",
            "out.csv",
        ],
    )
}

#[test]
fn missing_column() {
    let (dir, out) = setup(ORIENTATION, "channel,t_s,a1,a2\n7,0,0,0\n");
    assert_refused(&process(&dir), &["raw.csv", "`a3`", "missing"], Some(&out));
}

#[test]
fn unknown_column_but_x_prefixed_is_carried() {
    let (dir, out) = setup(
        ORIENTATION,
        &format!(
            "channel,t_s,a1,a2,a3,m1,m2,m3,wind\n{}",
            ROWS.replace('\n', ",0\n")
        ),
    );
    assert_refused(
        &process(&dir),
        &["raw.csv", "unknown column `wind`"],
        Some(&out),
    );
    // `x_` columns anywhere in the header, a quoted one holding a comma and a quote: each
    // result row ends with its own row's cells, as they were.
    put(
        dir.path(),
        "raw.csv",
        "x_wind,channel,t_s,a1,a2,a3,m1,m2,m3,x_note\n\
         3.5,7,0.0,-0.5,0.0,0.8660254037844386,20000,1000,45000,\"gust, \"\"strong\"\"\"\n\
         ,7,1.0,-0.5,0.0,0.8660254037844386,20000,1000,45000,calm\n",
    );
    let run = process(&dir);
    assert!(run.ok(), "{}", run.stderr);
    let text = std::fs::read_to_string(&out).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert!(
        lines[0].ends_with(",flags,tilt1_mm_per_m,tilt2_mm_per_m,x_wind,x_note"),
        "{}",
        lines[0]
    );
    assert!(lines[1].starts_with("7,0.00000000,"), "{}", lines[1]);
    assert!(
        lines[1].ends_with(",3.5,\"gust, \"\"strong\"\"\""),
        "{}",
        lines[1]
    );
    assert!(lines[2].starts_with("7,1.00000000,"), "{}", lines[2]);
    assert!(lines[2].ends_with(",,calm"), "{}", lines[2]);
    // And a CSV reader (Python's) reads them back as they were written.
    let check = std::process::Command::new("python3")
        .args([
            "-c",
            "import csv,sys; r=list(csv.DictReader(open(sys.argv[1]))); \
             assert [(x['x_wind'], x['x_note']) for x in r] == [('3.5', 'gust, \"strong\"'), ('', 'calm')], r; print('ok')",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(
        String::from_utf8_lossy(&check.stdout).trim(),
        "ok",
        "{}",
        String::from_utf8_lossy(&check.stderr)
    );
}

#[test]
fn partial_triad() {
    let (dir, out) = setup(ORIENTATION, "channel,t_s,a1,a2,a3,m1,m2\n7,0,0,0,1,0,0\n");
    assert_refused(
        &process(&dir),
        &["raw.csv", "m1, m2, m3", "all three or none"],
        Some(&out),
    );
}

#[test]
fn non_numeric_cell_names_file_line_and_column() {
    let raw = format!("channel,t_s,a1,a2,a3,m1,m2,m3\n{ROWS}7,2.0,-0.5,zero,0.8,1,1,1\n");
    let (dir, out) = setup(ORIENTATION, &raw);
    assert_refused(
        &process(&dir),
        &["raw.csv:4", "column `a2`", "`zero`"],
        Some(&out),
    );
}

#[test]
fn wrong_field_count() {
    let raw = format!("channel,t_s,a1,a2,a3,m1,m2,m3\n{ROWS}7,2.0,1\n");
    let (dir, out) = setup(ORIENTATION, &raw);
    assert_refused(
        &process(&dir),
        &["raw.csv:4", "3 fields", "8 columns"],
        Some(&out),
    );
}

#[test]
fn non_increasing_time_within_a_channel() {
    let raw = format!("channel,t_s,a1,a2,a3,m1,m2,m3\n{ROWS}7,1.0,-0.5,0,0.8,1,1,1\n");
    let (dir, out) = setup(ORIENTATION, &raw);
    assert_refused(
        &process(&dir),
        &["raw.csv:4", "channel 7", "t_s 1"],
        Some(&out),
    );
}

#[test]
fn unconfigured_channel() {
    let raw = format!("channel,t_s,a1,a2,a3,m1,m2,m3\n{ROWS}8,2.0,-0.5,0,0.8,1,1,1\n");
    let (dir, out) = setup(ORIENTATION, &raw);
    assert_refused(
        &process(&dir),
        &["raw.csv:4", "column `channel`", "not a channel configured"],
        Some(&out),
    );
}

#[test]
fn unknown_stage_type() {
    let stages = format!("{ORIENTATION}\n[[stages]]\ntype = \"kalman\"\n");
    let (dir, out) = setup(&stages, &format!("channel,t_s,a1,a2,a3,m1,m2,m3\n{ROWS}"));
    assert_refused(
        &process(&dir),
        &[
            "site.toml",
            "line 14",
            "stage 2",
            "kalman",
            "unknown stage type",
        ],
        Some(&out),
    );
}

#[test]
fn unknown_stage_key() {
    let stages = "[[stages]]\ntype = \"orientation\"\nnear_vertical = 1.0\n";
    let (dir, out) = setup(stages, &format!("channel,t_s,a1,a2,a3,m1,m2,m3\n{ROWS}"));
    assert_refused(
        &process(&dir),
        &[
            "site.toml",
            "line 11",
            "orientation",
            "unknown field `near_vertical`",
        ],
        Some(&out),
    );
}

#[test]
fn unknown_site_key() {
    let (dir, out) = setup(
        ORIENTATION,
        &format!("channel,t_s,a1,a2,a3,m1,m2,m3\n{ROWS}"),
    );
    put(
        dir.path(),
        "site.toml",
        &site(ORIENTATION).replace("name = \"t\"", "name = \"t\"\nlattitude_deg = 1.0"),
    );
    assert_refused(
        &process(&dir),
        &["site.toml", "line 3", "unknown field `lattitude_deg`"],
        Some(&out),
    );
}

/// A mistake in `[source]` is named when the site is read, by a command that never opens
/// the source (`process`), with a line (of the `type`, or of the table) and the key: an
/// unknown type, an unknown key, a simulator rate out of range.
#[test]
fn bad_source_table_is_refused_when_the_site_is_read() {
    let rows = format!("channel,t_s,a1,a2,a3,m1,m2,m3\n{ROWS}");
    for (source, needles) in [
        (
            "[source]\ntype = \"simulater\"\n",
            &["site.toml", "line 14", "unknown variant `simulater`"][..],
        ),
        (
            "[source]\ntype = \"csv\"\npath = \"raw.csv\"\nsped = 2.0\n",
            &["site.toml", "line 13", "unknown field `sped`"][..],
        ),
        (
            "[source]\ntype = \"simulator\"\nrate_hz = 0.0\n",
            &["site.toml", "line 13", "rate_hz = 0", "(0, 10000] Hz"][..],
        ),
    ] {
        let (dir, out) = setup(&format!("{ORIENTATION}{source}"), &rows);
        assert_refused(&process(&dir), needles, Some(&out));
    }
    // The same table, well formed, is no error for `process`.
    let (dir, out) = setup(
        &format!("{ORIENTATION}[source]\ntype = \"simulator\"\nrate_hz = 10.0\n"),
        &rows,
    );
    let run = process(&dir);
    assert!(run.ok(), "{}", run.stderr);
    assert!(out.exists());
}

#[test]
fn missing_sensor_file() {
    let (dir, out) = setup(
        ORIENTATION,
        &format!("channel,t_s,a1,a2,a3,m1,m2,m3\n{ROWS}"),
    );
    std::fs::remove_file(dir.path().join("ideal.toml")).unwrap();
    assert_refused(
        &process(&dir),
        &["site.toml", "channel 7", "ideal.toml", "cannot read"],
        Some(&out),
    );
}

#[test]
fn bad_sensor_file_key() {
    let (dir, out) = setup(
        ORIENTATION,
        &format!("channel,t_s,a1,a2,a3,m1,m2,m3\n{ROWS}"),
    );
    put(
        dir.path(),
        "ideal.toml",
        "[accelerometer]\nofset = [0.0, 0.0, 0.0]\n",
    );
    assert_refused(
        &process(&dir),
        &["ideal.toml", "line 2", "unknown field `ofset`"],
        Some(&out),
    );
}

#[test]
fn temperature_stage_without_temp_c() {
    let sensor = "[accelerometer]\n[accelerometer.temperature]\nreference_c = 20.0\n\
                  offset = [[1e-4, 0.0], [0.0, 0.0], [0.0, 0.0]]\n";
    let stages = format!("[[stages]]\ntype = \"temperature\"\n\n{ORIENTATION}");
    let (dir, out) = setup(&stages, &format!("channel,t_s,a1,a2,a3,m1,m2,m3\n{ROWS}"));
    put(dir.path(), "ideal.toml", sensor);
    assert_refused(
        &process(&dir),
        &["site.toml", "temperature", "`temp_c`", "channel 7"],
        Some(&out),
    );
}

#[test]
fn degenerate_rotary_design() {
    let dir = scratch();
    let mut csv = String::from("sighting_deg,zenith_deg,u1,u2,u3\n");
    for s in [0, 45, 90, 135, 180, 225, 270, 315] {
        csv.push_str(&format!("{s},0,0.01,0.02,1.0\n"));
    }
    put(dir.path(), "table.csv", &csv);
    let out = dir.path().join("s.toml");
    let run = inclino(
        dir.path(),
        &[
            "calibrate",
            "rotary",
            "--sensor",
            "accelerometer",
            "--input",
            "table.csv",
            "--output",
            "s.toml",
        ],
    );
    assert_refused(&run, &["table.csv", "zenith"], Some(&out));
}

#[test]
fn failed_readings_are_flagged_not_fatal() {
    let raw = "channel,t_s,a1,a2,a3,m1,m2,m3\n\
               7,0.0,-0.5,0.0,0.8660254037844386,20000,1000,45000\n\
               7,1.0,,0.0,0.8660254037844386,20000,1000,45000\n\
               7,2.0,-0.5,0.0,0.8660254037844386,NaN,1000,45000\n\
               7,3.0,-0.5,0.0,0.8660254037844386,20000,1000,45000\n";
    let (dir, out) = setup(ORIENTATION, raw);
    let run = process(&dir);
    assert!(run.ok(), "{}", run.stderr);
    let (header, rows) = read_results(&out);
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    assert_eq!(rows.len(), 4);
    // Row 2: accelerometer failed: nothing can be computed, and it says so.
    assert_eq!(rows[1][col("flags")], "invalid_input");
    assert_eq!(rows[1][col("zenith_deg")], "");
    // Row 3: magnetometer failed: zenith and sighting stand, azimuth is empty.
    assert_eq!(rows[2][col("flags")], "invalid_input");
    assert!(rows[2][col("zenith_deg")].parse::<f64>().is_ok());
    assert_eq!(rows[2][col("azimuth_deg")], "");
    assert_eq!(rows[2][col("field_nt")], "");
    // Rows 1 and 4 are whole.
    for r in [&rows[0], &rows[3]] {
        assert_eq!(r[col("flags")], "");
        let z: f64 = r[col("zenith_deg")].parse().unwrap();
        assert!((z - 30.0).abs() < 1e-9, "{z}");
    }
    assert!(run.stdout.contains("invalid_input"), "{}", run.stdout);
}

#[test]
fn bad_arguments_get_one_line_too() {
    let dir = scratch();
    let run = inclino(
        dir.path(),
        &[
            "process", "--config", "a.toml", "--inptu", "raw.csv", "--output", "o.csv",
        ],
    );
    assert_eq!(run.code, Some(2), "{}", run.stderr);
    assert_eq!(run.stderr.trim_end().lines().count(), 1, "{}", run.stderr);
    assert!(run.stderr.starts_with("inclino: error: "), "{}", run.stderr);
    assert!(run.stderr.contains("--inptu"), "{}", run.stderr);
    let run = inclino(
        dir.path(),
        &[
            "field",
            "--lat",
            "north",
            "--lon",
            "35",
            "--date",
            "2026-01-01",
        ],
    );
    assert_eq!(run.code, Some(2));
    assert!(
        run.stderr.contains("north") && run.stderr.contains("--lat"),
        "{}",
        run.stderr
    );
    // Help is not an error.
    let run = inclino(dir.path(), &["--help"]);
    assert!(run.ok() && run.stdout.contains("process"), "{}", run.stdout);
}
