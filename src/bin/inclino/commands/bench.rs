//! `inclino bench`: see `crate::bench`.

use std::path::PathBuf;

use crate::bench::soak::{self, SoakOptions};
use crate::bench::{BenchOptions, run};

/// `--soak` and its options.
#[derive(Debug, Clone)]
pub struct SoakArgs {
    pub minutes: f64,
    pub rate_hz: f64,
    pub seed: Option<u64>,
    pub dir: Option<PathBuf>,
    pub fault_every_s: Option<f64>,
    pub resume: bool,
}

pub fn bench(
    quick: bool,
    json: Option<PathBuf>,
    channels: u32,
    workers: Option<u16>,
    year_minutes: Option<f64>,
    soak_args: Option<SoakArgs>,
) -> Result<String, String> {
    if let Some(m) = year_minutes
        && !(m.is_finite() && m > 0.0)
    {
        return Err(format!("--year {m}: give the minutes to measure, above 0"));
    }
    let exe = std::env::current_exe()
        .map_err(|e| format!("cannot find the inclino binary to run: {e}"))?;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let workers = workers.map_or(cores.min(16), usize::from);
    if let Some(a) = soak_args {
        if !(a.minutes.is_finite() && a.minutes > 0.0) {
            return Err(format!(
                "--soak {}: give the minutes to run, above 0",
                a.minutes
            ));
        }
        if !(a.rate_hz.is_finite() && a.rate_hz > 0.0 && a.rate_hz <= 10_000.0) {
            return Err(format!(
                "--rate-hz {}: give a rate in (0, 10000] Hz",
                a.rate_hz
            ));
        }
        if let Some(e) = a.fault_every_s
            && !(e.is_finite() && e > 0.0)
        {
            return Err(format!("--fault-every-s {e}: give seconds above 0"));
        }
        let o = SoakOptions {
            minutes: a.minutes,
            channels,
            rate_hz: a.rate_hz,
            seed: a.seed,
            json,
            dir: a.dir,
            fault_every_s: a.fault_every_s,
            resume: a.resume,
            workers,
            exe,
        };
        let outcome = soak::run(&o).map_err(|e| e.to_string())?;
        if outcome.failures.is_empty() {
            return Ok(outcome.report);
        }
        // The report is the output either way; the error says why the run failed.
        print!("{}", outcome.report);
        return Err(format!("the soak failed: {}", outcome.failures.join("; ")));
    }
    let options = BenchOptions {
        quick,
        json,
        channels,
        workers,
        year_minutes,
        exe,
    };
    run(&options).map_err(|e| e.to_string())
}
