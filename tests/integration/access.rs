//! Access: a site's shared memory belongs to the user that runs it. Another user, created
//! here, can neither read its results nor publish into its raw service, and nothing the
//! site creates in shared memory is writable (or readable) by others. Needs root (to add
//! the user); elsewhere the test says so and checks only the file modes.

use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::Path;
use std::process::Command;
use std::time::Duration;

use crate::live::{Proc, bin, serial, simulator_site, unique_site, wait_for};

const INTRUDER: &str = "inclino-intruder";

fn is_root() -> bool {
    inclino::ipc::access::current_uid() == Some(0)
}

/// The intruder, created once (a system user without a home or a login shell).
fn intruder() -> bool {
    let exists = Command::new("id")
        .arg(INTRUDER)
        .output()
        .is_ok_and(|o| o.status.success());
    exists
        || Command::new("useradd")
            .args([
                "--system",
                "--no-create-home",
                "--shell",
                "/usr/sbin/nologin",
                INTRUDER,
            ])
            .status()
            .is_ok_and(|s| s.success())
}

/// Runs `inclino args` as the intruder, from a copy of the binary it may execute.
fn as_intruder(exe: &Path, args: &[&str]) -> (Option<i32>, String) {
    let out = Command::new("runuser")
        .args(["-u", INTRUDER, "--"])
        .arg(exe)
        .args(args)
        .output()
        .expect("runuser runs");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// iceoryx2's files in shared memory and in its folder that this user owns, with their
/// modes (whenever made: they are all the site's kind).
fn own_files() -> Vec<(String, u32)> {
    let me = inclino::ipc::access::current_uid();
    let mut out = Vec::new();
    let mut stack = vec![
        std::path::PathBuf::from("/dev/shm"),
        std::path::PathBuf::from("/tmp/iceoryx2"),
    ];
    while let Some(dir) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for e in entries.flatten() {
            let Ok(m) = e.metadata() else { continue };
            if m.is_dir() {
                stack.push(e.path());
                continue;
            }
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with("iox2_") && Some(m.uid()) == me {
                out.push((
                    e.path().display().to_string(),
                    m.permissions().mode() & 0o777,
                ));
            }
        }
    }
    out
}

#[test]
fn another_user_can_neither_read_nor_publish_and_nothing_is_world_accessible() {
    let _serial = serial();
    let dir = crate::common::scratch();
    let d = dir.path();
    let name = unique_site("access");
    let site = simulator_site(d, &name, 1.0);
    let run = Proc::spawn(
        "site",
        bin()
            .args(["run", "--quiet", "--duration", "12", "--config"])
            .arg(&site)
            .arg("--ready-file")
            .arg(d.join("ready")),
    );
    wait_for(&d.join("ready"), Duration::from_secs(20));
    std::thread::sleep(Duration::from_millis(500));

    // Nothing in shared memory that others may write or read (iceoryx2's global
    // management segment is made owner-only when a node starts).
    let files = own_files();
    assert!(
        files.iter().any(|f| f.0.ends_with(".global_mgmt")),
        "{files:?}"
    );
    for (path, mode) in files {
        assert_eq!(mode & 0o007, 0, "{path} is accessible to others: {mode:o}");
    }

    if !is_root() || !intruder() {
        crate::common::skipped(
            "another_user_can_neither_read_nor_publish_and_nothing_is_world_accessible",
            if is_root() {
                "useradd failed: the other-user part is not run (the file modes were checked)"
            } else {
                "not root: the other-user part needs root to add a user (the file modes were checked)"
            },
        );
        let _ = run.finish(Duration::from_secs(30));
        return;
    }
    // A place the intruder can read the binary and the site file from, and write to.
    let open = tempfile::Builder::new()
        .prefix("inclino-access")
        .tempdir()
        .unwrap();
    std::fs::set_permissions(open.path(), std::fs::Permissions::from_mode(0o777)).unwrap();
    let exe = open.path().join("inclino");
    std::fs::copy(env!("CARGO_BIN_EXE_inclino"), &exe).unwrap();
    std::fs::set_permissions(&exe, std::fs::Permissions::from_mode(0o755)).unwrap();
    let their_site = open.path().join("site.toml");
    std::fs::copy(&site, &their_site).unwrap();
    std::fs::set_permissions(&their_site, std::fs::Permissions::from_mode(0o644)).unwrap();
    // The intruder can run inclino at all (so what fails below fails for access).
    let (code, err) = as_intruder(
        &exe,
        &[
            "field",
            "--lat",
            "48",
            "--lon",
            "35",
            "--date",
            "2026-12-13",
        ],
    );
    assert_eq!(
        code,
        Some(0),
        "the intruder cannot run inclino at all: {err}"
    );

    let stolen = open.path().join("stolen.csv");
    let (code, err) = as_intruder(
        &exe,
        &[
            "subscribe",
            "--site",
            &name,
            "--output",
            stolen.to_str().unwrap(),
            "--count",
            "1",
            "--duration",
            "3",
        ],
    );
    assert_eq!(code, Some(1), "the intruder subscribed: {err}");
    assert!(err.contains("owner-only"), "unclear refusal: {err}");
    assert!(!stolen.exists(), "the intruder got results");

    let (code, err) = as_intruder(
        &exe,
        &[
            "run",
            "--role",
            "publisher",
            "--quiet",
            "--duration",
            "3",
            "--config",
            their_site.to_str().unwrap(),
        ],
    );
    assert_eq!(code, Some(1), "the intruder published: {err}");
    assert!(err.contains("owner-only"), "unclear refusal: {err}");

    // The site saw only its own samples.
    let (code, out, err) = run.finish(Duration::from_secs(30));
    assert_eq!(code, Some(0), "{err}");
    let published = crate::live::summary_number(&out, "raw samples published");
    let received = crate::live::summary_number(&out, "raw samples received");
    assert_eq!(published, received, "{out}");
}
