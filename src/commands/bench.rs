//! `inclino bench`: see `crate::bench`.

use std::path::PathBuf;

use crate::bench::{BenchOptions, run};

pub fn bench(
    quick: bool,
    json: Option<PathBuf>,
    channels: u32,
    workers: Option<u16>,
    year_minutes: Option<f64>,
) -> Result<String, String> {
    if let Some(m) = year_minutes
        && !(m.is_finite() && m > 0.0)
    {
        return Err(format!("--year {m}: give the minutes to measure, above 0"));
    }
    let exe = std::env::current_exe()
        .map_err(|e| format!("cannot find the inclino binary to run: {e}"))?;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let options = BenchOptions {
        quick,
        json,
        channels,
        workers: workers.map_or(cores.min(16), usize::from),
        year_minutes,
        exe,
    };
    run(&options).map_err(|e| e.to_string())
}
