//! Live pipeline latency and CPU at 1000 channels x 100 Hz (100 k samples/s): this process
//! publishes raw scans on the raw service and subscribes to the results; a real
//! `inclino run --role pipeline` process sits between. Latency is from raw publish to
//! result receive (both ends in this process, one monotonic clock carried in `t_s`); CPU is
//! the pipeline process's user + system time from /proc over the measured window.
//!
//! `cargo bench --bench live` (60 s); `INCLINO_BENCH_SECONDS=10` for a shorter run;
//! `INCLINO_BENCH_SCAN_SPLIT=10` publishes each 10 ms scan as 10 batches of 100, 1 ms apart.

use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use inclino::procfs::cpu_seconds;
use inclino::sim::{self, ErrorRanges, Rng};
use inclino_ipc::{Delivery, Limits, OrientationTopic, RawSample, RawTopic, SiteServices};
use inclino_sdk::model::{self, Orientation};

const CHANNELS: u32 = 1000;
const RATE_HZ: f64 = 100.0;

fn write_site(dir: &Path, name: &str) -> std::path::PathBuf {
    let mut rng = Rng::new(5);
    let sensor = sim::random_sensor(&mut rng, 50_000.0, &ErrorRanges::default());
    let doc = inclino::sensor_file::SensorDocument {
        calibration: sensor,
        fit: Default::default(),
    };
    std::fs::write(dir.join("sensor.toml"), inclino::sensor_file::to_toml(&doc)).unwrap();
    let mut s = format!(
        "[site]\nname = \"{name}\"\n[site.reference]\nfield_nt = 50000.0\ndip_deg = 66.0\n\n[source]\ntype = \"ipc\"\n\n"
    );
    for id in 0..CHANNELS {
        s.push_str(&format!(
            "[[channels]]\nid = {id}\nsensor = \"sensor.toml\"\ninstallation_azimuth_deg = 30.0\n\n"
        ));
    }
    // INCLINO_BENCH_STAGES=none measures the shared-memory path alone (no stage).
    let stages = std::env::var("INCLINO_BENCH_STAGES")
        .unwrap_or_else(|_| "temperature,misalignment,orientation,deviation,anomaly".into());
    for t in stages.split(',').filter(|t| !t.is_empty() && *t != "none") {
        s.push_str(&format!("[[stages]]\ntype = \"{t}\"\n\n"));
    }
    let path = dir.join("site.toml");
    std::fs::write(&path, s).unwrap();
    path
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

// Long: the benchmark's whole program, its cases and its report in the order they run.
fn main() {
    let seconds: f64 = std::env::var("INCLINO_BENCH_SECONDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(60.0);
    let split: usize = std::env::var("INCLINO_BENCH_SCAN_SPLIT")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1)
        .max(1);
    // `cargo bench` passes `--bench`; `cargo test --benches` would pass nothing: run short.
    let dir = tempfile::tempdir().unwrap();
    let name = format!("bench-live-{}", std::process::id());
    let site = write_site(dir.path(), &name);
    let ready = dir.path().join("ready");
    let pipeline = Command::new(env!("CARGO_BIN_EXE_inclino"))
        .args(["run", "--role", "pipeline", "--quiet", "--config"])
        .arg(&site)
        .arg("--ready-file")
        .arg(&ready)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("the inclino binary");
    while !ready.exists() {
        std::thread::sleep(Duration::from_millis(20));
    }
    let pid = pipeline.id();

    let (node, _) = inclino_ipc::node("inclino-bench-live").unwrap();
    let names = SiteServices::for_site(&name);
    let raw = RawTopic::open(&node, &names.raw, Limits::RAW).unwrap();
    let orientation =
        OrientationTopic::open(&node, &names.orientation, Limits::ORIENTATION).unwrap();
    let mut results = orientation
        .subscriber(Limits::ORIENTATION.subscriber_buffer)
        .unwrap();
    let wakeups = orientation.wakeups().unwrap();
    let epoch = Instant::now();
    let stop = Arc::new(AtomicBool::new(false));

    // Publisher: one scan of every channel each 10 ms, from the forward model.
    let publisher_stop = stop.clone();
    let raw_name = names.raw.clone();
    let publisher = std::thread::spawn(move || {
        let (node, _) = inclino_ipc::node("inclino-bench-live-pub").unwrap();
        let raw = RawTopic::open(&node, &raw_name, Limits::RAW).unwrap();
        let mut p = raw
            .publisher(
                1,
                CHANNELS as usize,
                Delivery::WaitForSlowSubscriber(Duration::from_millis(500)),
            )
            .unwrap();
        let mut rng = Rng::new(9);
        let sensor = sim::random_sensor(&mut Rng::new(5), 50_000.0, &ErrorRanges::default());
        let (a, m) = (sensor.accelerometer.unwrap(), sensor.magnetometer.unwrap());
        let scan: Vec<RawSample> = (0..CHANNELS)
            .map(|c| {
                let o =
                    Orientation::from_deg(30.0, rng.uniform(80.0, 100.0), rng.uniform(0.0, 360.0));
                let gb = o.to_body(&model::gravity_fixed(1.0));
                let tb = o.to_body(&model::field_fixed(50_000.0, 66f64.to_radians()));
                let (u, w) = (a.forward_at(&gb, 20.0), m.forward_at(&tb, 20.0));
                RawSample {
                    t_s: 0.0,
                    seq: 0,
                    channel: c,
                    flags: 0,
                    accel_raw: [u[0], u[1], u[2]],
                    mag_raw: [w[0], w[1], w[2]],
                    gyro_raw: [f64::NAN; 3],
                    temp_c: 20.0,
                }
            })
            .collect();
        let period = Duration::from_secs_f64(1.0 / RATE_HZ / split as f64);
        let per_batch = CHANNELS as usize / split;
        let start = Instant::now();
        let mut k: u64 = 0;
        let mut sent: u64 = 0;
        while !publisher_stop.load(Ordering::Relaxed) {
            let due = start + period * k as u32;
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
            let part = (k as usize) % split;
            let seq = k / split as u64;
            let t_s = epoch.elapsed().as_secs_f64();
            let slice = &scan[part * per_batch..(part + 1) * per_batch];
            p.publish_with(slice.len(), |i| RawSample {
                t_s,
                seq,
                ..slice[i]
            })
            .unwrap();
            sent += slice.len() as u64;
            k += 1;
        }
        (sent, p.drops())
    });
    let _ = raw;

    // Subscriber: wait on wake-ups, take latency per batch (every sample of it shares it).
    let warmup = 2.0;
    let mut latencies_us: Vec<f64> =
        Vec::with_capacity((seconds * RATE_HZ * split as f64) as usize + 16);
    let mut samples = 0u64;
    let mut cpu_start = None;
    let mut window_start = None;
    let run = Instant::now();
    while run.elapsed().as_secs_f64() < seconds + warmup {
        wakeups.wait(Duration::from_millis(50));
        wakeups.drain();
        let now_s = epoch.elapsed().as_secs_f64();
        results
            .receive_all(|_, batch| {
                if run.elapsed().as_secs_f64() >= warmup {
                    let lat = (epoch.elapsed().as_secs_f64() - batch[0].t_s) * 1e6;
                    latencies_us.push(lat);
                    samples += batch.len() as u64;
                }
                let _ = now_s;
            })
            .unwrap();
        if cpu_start.is_none() && run.elapsed().as_secs_f64() >= warmup {
            cpu_start = Some(cpu_seconds(&pid.to_string()).unwrap_or(0.0));
            window_start = Some(Instant::now());
        }
    }
    let cpu_end = cpu_seconds(&pid.to_string()).unwrap_or(0.0);
    let window = window_start
        .map(|w| w.elapsed().as_secs_f64())
        .unwrap_or(f64::NAN);
    stop.store(true, Ordering::Relaxed);
    let (sent, raw_drops) = publisher.join().unwrap();
    let _ = Command::new("kill")
        .args(["-TERM", &pid.to_string()])
        .status();
    let out = pipeline.wait_with_output().unwrap();
    let summary = String::from_utf8_lossy(&out.stdout);

    let cpu_pct = (cpu_end - cpu_start.unwrap_or(cpu_end)) / window * 100.0;
    latencies_us.sort_by(|a, b| a.total_cmp(b));
    let (p50, p99, max) = (
        percentile(&latencies_us, 0.5),
        percentile(&latencies_us, 0.99),
        latencies_us.last().copied().unwrap_or(f64::NAN),
    );
    println!(
        "live pipeline: {CHANNELS} channels x {RATE_HZ} Hz, scans in {split} batch(es) of {}, {seconds} s measured after {warmup} s warm-up",
        CHANNELS as usize / split
    );
    println!(
        "  samples received {samples} ({:.0}/s); raw published {sent}; raw drops {:?}",
        samples as f64 / window,
        raw_drops
    );
    println!(
        "  latency raw publish -> result receive: p50 {p50:.1} us, p99 {p99:.1} us, max {max:.1} us ({} batches)",
        latencies_us.len()
    );
    println!("  pipeline CPU: {cpu_pct:.2} % of one core");
    println!(
        "{{\"channels\":{CHANNELS},\"rate_hz\":{RATE_HZ},\"batches_per_scan\":{split},\"seconds\":{seconds},\"samples_per_s\":{:.1},\"latency_p50_us\":{p50:.2},\"latency_p99_us\":{p99:.2},\"latency_max_us\":{max:.2},\"pipeline_cpu_percent\":{cpu_pct:.3}}}",
        samples as f64 / window
    );
    for line in summary
        .lines()
        .filter(|l| l.contains("dropped") || l.contains("missed") || l.contains("gaps"))
    {
        println!("  pipeline:{line}");
    }
}
