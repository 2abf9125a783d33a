//! The one process harness of the integration tests: a child process of the real binary
//! (or a peer program) that is killed on drop, so a failing test leaves nothing running;
//! its output either piped (read at the end) or written to a log file (read while it
//! runs: a pipe nobody reads would fill and stall a long-running process).

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

pub(crate) const SIGTERM: i32 = 15;
pub(crate) const SIGKILL: i32 = 9;

/// Where a child's output goes.
enum Output {
    Piped,
    /// stdout and stderr, in the order written, to one file.
    Log(PathBuf),
    /// stdout piped, stderr to a file (read while it runs).
    StderrTo(PathBuf),
}

/// A child process killed on drop.
pub(crate) struct Proc {
    name: String,
    child: Option<Child>,
    output: Output,
}

impl Proc {
    /// Output piped, read by `finish`.
    pub(crate) fn spawn(name: &str, cmd: &mut Command) -> Proc {
        cmd.stdout(Stdio::piped()).stderr(Stdio::piped());
        Self::start(name, cmd, Output::Piped)
    }

    /// stdout and stderr into the file `log` (appended), stdin closed.
    pub(crate) fn spawn_logged(name: &str, cmd: &mut Command, log: PathBuf) -> Proc {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&log)
            .unwrap_or_else(|e| panic!("{name}: {}: {e}", log.display()));
        cmd.stdout(Stdio::from(file.try_clone().unwrap()))
            .stderr(Stdio::from(file))
            .stdin(Stdio::null());
        Self::start(name, cmd, Output::Log(log))
    }

    /// stdout piped, stderr into the file `stderr`.
    pub(crate) fn spawn_stderr_to(name: &str, cmd: &mut Command, stderr: PathBuf) -> Proc {
        let file = std::fs::File::create(&stderr)
            .unwrap_or_else(|e| panic!("{name}: {}: {e}", stderr.display()));
        cmd.stdout(Stdio::piped()).stderr(Stdio::from(file));
        Self::start(name, cmd, Output::StderrTo(stderr))
    }

    fn start(name: &str, cmd: &mut Command, output: Output) -> Proc {
        let child = cmd.spawn().unwrap_or_else(|e| panic!("{name}: {e}"));
        Proc {
            name: name.to_string(),
            child: Some(child),
            output,
        }
    }

    pub(crate) fn pid(&self) -> i32 {
        self.child.as_ref().unwrap().id() as i32
    }

    pub(crate) fn signal(&self, sig: i32) {
        // kill(1), not libc: the project has no `unsafe` outside iceoryx2's payloads.
        let _ = Command::new("kill")
            .arg(format!("-{sig}"))
            .arg(self.pid().to_string())
            .status();
    }

    /// What the file of a logged child holds so far (empty for a piped one).
    pub(crate) fn log(&self) -> String {
        match &self.output {
            Output::Piped => String::new(),
            Output::Log(p) | Output::StderrTo(p) => std::fs::read_to_string(p).unwrap_or_default(),
        }
    }

    /// Waits (bounded) until the log holds `needle`.
    pub(crate) fn wait_for_log(&self, needle: &str, limit: Duration) {
        let start = Instant::now();
        while !self.log().contains(needle) {
            assert!(
                start.elapsed() < limit,
                "{}: `{needle}` not in its output within {limit:?}: {}",
                self.name,
                self.log()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Waits for the exit (bounded; killed and a panic past it); returns (status code,
    /// stdout, stderr). A logged child's whole log is its stdout and its stderr.
    pub(crate) fn finish(mut self, limit: Duration) -> (Option<i32>, String, String) {
        let mut child = self.child.take().unwrap();
        let start = Instant::now();
        while child.try_wait().unwrap().is_none() {
            if start.elapsed() > limit {
                let _ = child.kill();
                let out = child.wait_with_output().unwrap();
                panic!(
                    "{} did not finish within {limit:?}; stderr: {}{}",
                    self.name,
                    String::from_utf8_lossy(&out.stderr),
                    self.log()
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let out = child.wait_with_output().unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
        let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
        match &self.output {
            Output::Piped => (out.status.code(), stdout, stderr),
            Output::Log(_) => (out.status.code(), self.log(), self.log()),
            Output::StderrTo(_) => (out.status.code(), stdout, self.log()),
        }
    }

    /// SIGTERM, then `finish` within 60 s; the exit code and the log.
    pub(crate) fn stop(self) -> (Option<i32>, String) {
        self.signal(SIGTERM);
        let (code, _, log) = self.finish(Duration::from_secs(60));
        (code, log)
    }

    /// SIGKILL and reap.
    pub(crate) fn kill(mut self) {
        self.signal(SIGKILL);
        let _ = self.child.take().unwrap().wait();
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}
