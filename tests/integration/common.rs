//! Helpers shared by the integration tests: running the real binary, scratch folders.

use std::path::{Path, PathBuf};
use std::process::Command;

/// What one run of the binary gave.
pub struct Run {
    pub code: Option<i32>,
    pub stdout: String,
    pub stderr: String,
}

impl Run {
    pub fn ok(&self) -> bool {
        self.code == Some(0)
    }
}

/// Runs `inclino` with `args` in `dir`.
pub fn inclino(dir: &Path, args: &[&str]) -> Run {
    let out = Command::new(env!("CARGO_BIN_EXE_inclino"))
        .args(args)
        .current_dir(dir)
        .output()
        .expect("the inclino binary runs");
    Run {
        code: out.status.code(),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    }
}

/// Asserts a failed run: non-zero exit, one message naming every `needles`, no panic, and
/// no output file (`output`, nor any partial file beside it).
pub fn assert_refused(run: &Run, needles: &[&str], output: Option<&Path>) {
    assert!(!run.ok(), "expected failure, got success: {}", run.stdout);
    assert_eq!(run.code, Some(1), "exit code; stderr: {}", run.stderr);
    assert!(!run.stderr.contains("panicked"), "panic: {}", run.stderr);
    assert!(
        run.stderr.starts_with("inclino: error: "),
        "stderr: {}",
        run.stderr
    );
    assert_eq!(
        run.stderr.trim_end().lines().count(),
        1,
        "one message: {}",
        run.stderr
    );
    for n in needles {
        assert!(run.stderr.contains(n), "stderr lacks `{n}`: {}", run.stderr);
    }
    if let Some(out) = output {
        assert!(!out.exists(), "{} was left behind", out.display());
        let dir = out.parent().unwrap();
        for entry in std::fs::read_dir(dir).unwrap() {
            let name = entry.unwrap().file_name().to_string_lossy().into_owned();
            assert!(
                !name.contains(".partial-"),
                "partial file {name} left behind"
            );
        }
    }
}

/// A fresh scratch folder, removed on drop.
pub fn scratch() -> tempfile::TempDir {
    tempfile::tempdir().expect("a temp dir")
}

/// Writes `text` to `dir/name`, returning the path.
pub fn put(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    if let Some(parent) = p.parent() {
        std::fs::create_dir_all(parent).unwrap();
    }
    std::fs::write(&p, text).unwrap();
    p
}

/// Reads a results CSV into its header and rows of cells.
pub fn read_results(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').map(String::from).collect();
    let rows = lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    (header, rows)
}

/// The root of the repository.
pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Says that a check of the test `test` was not run here and why, where it is seen: the
/// line goes straight to the process's stderr, past the test harness's capture (which
/// hides `eprintln!` of a passing test), and, when `INCLINO_TEST_SKIPS` names a file (as
/// `scripts/test` does), is appended there for the closing count. A skipped check is
/// never a silent pass (docs/verification.md, "Checks that need root").
pub fn skipped(test: &str, reason: &str) {
    use std::io::Write as _;
    let line = format!("skipped: {test}: {reason}\n");
    let _ = std::io::stderr().write_all(line.as_bytes());
    if let Some(path) = std::env::var_os("INCLINO_TEST_SKIPS") {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path);
        if let Ok(mut f) = file {
            let _ = f.write_all(line.as_bytes());
        }
    }
}
