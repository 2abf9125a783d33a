//! A process's CPU time and resident memory from Linux's /proc: what the benchmarks and
//! the soak measure other processes (and threads) by.

/// User + system CPU seconds of a process (`pid`, or `self`), from /proc (`None` once
/// it is gone).
pub fn cpu_seconds(pid: &str) -> Option<f64> {
    cpu_seconds_at(&format!("/proc/{pid}/stat"))
}

/// User + system CPU seconds from a `stat` file of /proc: a process's
/// (`/proc/PID/stat`) or one thread's (`/proc/PID/task/TID/stat`).
pub fn cpu_seconds_at(stat_path: &str) -> Option<f64> {
    let stat = std::fs::read_to_string(stat_path).ok()?;
    // Fields after the command name (which may hold spaces) in parentheses.
    let rest = &stat[stat.rfind(')')? + 2..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    // USER_HZ is 100 on Linux.
    Some((utime + stime) / 100.0)
}

/// Resident memory of a process, KiB.
pub fn rss_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status
        .lines()
        .find(|l| l.starts_with("VmRSS:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()
}
