//! The Rerun sink at scale: a real `inclino run --role pipeline` process, fed with raw
//! scans by this process, run twice: without a sink (`--no-rerun`) and with the sink
//! thread writing an .rrd file (`--rrd`). Reports, for each: the pipeline's latency from
//! raw publish to result receive (this process subscribes too), the pipeline thread's CPU;
//! and for the sink: what it missed (0 = sustained), its CPU (every thread of the process
//! but the pipeline's), the file's size per channel-hour.
//!
//! `cargo bench --bench rerun` (1000 channels x 10 Hz, display 10 Hz, 60 s each run; the
//! raw signals carry sensor noise, so the file is as hard to compress as real data).
//! Environment: INCLINO_BENCH_CHANNELS, INCLINO_BENCH_RATE_HZ (sample rate),
//! INCLINO_BENCH_DISPLAY_HZ (the sink's display rate, 0 = every sample),
//! INCLINO_BENCH_SECONDS.

use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use inclino::procfs::cpu_seconds_at;
use inclino::sim::{self, ErrorRanges, Rng};
use inclino_ipc::{Delivery, Limits, OrientationTopic, RawSample, RawTopic, SiteServices};
use inclino_sdk::model::{self, Orientation};

fn env(name: &str, default: f64) -> f64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn write_site(dir: &Path, name: &str, channels: u32, display_hz: f64) -> std::path::PathBuf {
    let mut rng = Rng::new(5);
    let sensor = sim::random_sensor(&mut rng, 50_000.0, &ErrorRanges::default());
    let doc = inclino::sensor_file::SensorDocument {
        calibration: sensor,
        fit: Default::default(),
    };
    std::fs::write(dir.join("sensor.toml"), inclino::sensor_file::to_toml(&doc)).unwrap();
    let mut s = format!(
        "[site]\nname = \"{name}\"\n[site.reference]\nfield_nt = 50000.0\ndip_deg = 66.0\n\n[source]\ntype = \"ipc\"\n\n\
         [rerun]\ndisplay_rate_hz = {display_hz:?}\n\n"
    );
    let side = (f64::from(channels)).sqrt().ceil() as u32;
    for id in 0..channels {
        s.push_str(&format!(
            "[[channels]]\nid = {id}\nsensor = \"sensor.toml\"\ninstallation_azimuth_deg = 30.0\nposition_m = [{}.0, {}.0, 0.0]\n\n",
            (id / side) * 5,
            (id % side) * 5
        ));
    }
    for t in [
        "temperature",
        "misalignment",
        "orientation",
        "deviation",
        "anomaly",
    ] {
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

struct Outcome {
    latency_p50_us: f64,
    latency_p99_us: f64,
    pipeline_cpu_pct: f64,
    sink_cpu_pct: f64,
    samples_per_s: f64,
    summary: String,
    rrd_bytes: u64,
    data_s: f64,
}

// Long: the benchmark's whole program, its cases and its report in the order they run.
fn run_once(channels: u32, rate_hz: f64, display_hz: f64, seconds: f64, sink: bool) -> Outcome {
    let dir = tempfile::tempdir().unwrap();
    let name = format!("bench-rerun-{}-{}", std::process::id(), u8::from(sink));
    let site = write_site(dir.path(), &name, channels, display_hz);
    let ready = dir.path().join("ready");
    let rrd = dir.path().join("bench.rrd");
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_inclino"));
    cmd.args(["run", "--role", "pipeline", "--quiet", "--config"])
        .arg(&site)
        .arg("--ready-file")
        .arg(&ready);
    if sink {
        cmd.arg("--rrd").arg(&rrd);
    }
    let pipeline = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("the inclino binary");
    while !ready.exists() {
        std::thread::sleep(Duration::from_millis(20));
    }
    let pid = pipeline.id();

    let (node, _) = inclino_ipc::node("inclino-bench-rerun").unwrap();
    let names = SiteServices::for_site(&name);
    let orientation =
        OrientationTopic::open(&node, &names.orientation, Limits::ORIENTATION).unwrap();
    let mut results = orientation
        .subscriber(Limits::ORIENTATION.subscriber_buffer)
        .unwrap();
    let wakeups = orientation.wakeups().unwrap();
    let epoch = Instant::now();
    let stop = Arc::new(AtomicBool::new(false));

    // One scan of every channel each 1 / rate s, from the forward model; t_s from a
    // monotonic clock shared with the subscriber below.
    let publisher_stop = stop.clone();
    let raw_name = names.raw.clone();
    let publisher = std::thread::spawn(move || {
        let (node, _) = inclino_ipc::node("inclino-bench-rerun-pub").unwrap();
        let raw = RawTopic::open(&node, &raw_name, Limits::RAW).unwrap();
        let mut p = raw
            .publisher(
                1,
                channels as usize,
                Delivery::WaitForSlowSubscriber(Duration::from_millis(500)),
            )
            .unwrap();
        let mut rng = Rng::new(9);
        let sensor = sim::random_sensor(&mut Rng::new(5), 50_000.0, &ErrorRanges::default());
        let (a, m) = (sensor.accelerometer.unwrap(), sensor.magnetometer.unwrap());
        let scan: Vec<RawSample> = (0..channels)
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
        let mut noise = Rng::new(11);
        let period = Duration::from_secs_f64(1.0 / rate_hz);
        let start = Instant::now();
        let mut k: u64 = 0;
        let mut first_t = None;
        let mut last_t = 0.0;
        while !publisher_stop.load(Ordering::Relaxed) {
            let due = start + period * k as u32;
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
            let t_s = epoch.elapsed().as_secs_f64();
            first_t.get_or_insert(t_s);
            last_t = t_s;
            // Sensor noise (1e-5 g, 1 nT): real data, which the file compresses as little.
            let noisy: Vec<RawSample> = scan
                .iter()
                .map(|s| RawSample {
                    t_s,
                    seq: k,
                    accel_raw: s.accel_raw.map(|x| x + 1e-5 * noise.normal()),
                    mag_raw: s.mag_raw.map(|x| x + noise.normal()),
                    ..*s
                })
                .collect();
            p.publish(&noisy).unwrap();
            k += 1;
        }
        last_t - first_t.unwrap_or(last_t)
    });

    let warmup = 3.0;
    let mut latencies_us = Vec::new();
    let mut samples = 0u64;
    let mut start_ticks = None;
    let mut window_start = None;
    let run = Instant::now();
    let cpu = |path: &str| cpu_seconds_at(path).unwrap_or(0.0);
    let task = format!("/proc/{pid}/task/{pid}/stat");
    let process = format!("/proc/{pid}/stat");
    while run.elapsed().as_secs_f64() < seconds + warmup {
        wakeups.wait(Duration::from_millis(50));
        wakeups.drain();
        results
            .receive_all(|_, batch| {
                if run.elapsed().as_secs_f64() >= warmup {
                    latencies_us.push((epoch.elapsed().as_secs_f64() - batch[0].t_s) * 1e6);
                    samples += batch.len() as u64;
                }
            })
            .unwrap();
        if start_ticks.is_none() && run.elapsed().as_secs_f64() >= warmup {
            start_ticks = Some((cpu(&task), cpu(&process)));
            window_start = Some(Instant::now());
        }
    }
    let (task_end, process_end) = (cpu(&task), cpu(&process));
    let window = window_start.map_or(f64::NAN, |w| w.elapsed().as_secs_f64());
    stop.store(true, Ordering::Relaxed);
    let data_s = publisher.join().unwrap();
    let _ = Command::new("kill")
        .args(["-TERM", &pid.to_string()])
        .status();
    let out = pipeline.wait_with_output().unwrap();
    let (task_start, process_start) = start_ticks.unwrap_or((task_end, process_end));
    let pct = |cpu_s: f64| cpu_s / window * 100.0;
    latencies_us.sort_by(|a, b| a.total_cmp(b));
    Outcome {
        latency_p50_us: percentile(&latencies_us, 0.5),
        latency_p99_us: percentile(&latencies_us, 0.99),
        pipeline_cpu_pct: pct(task_end - task_start),
        sink_cpu_pct: pct((process_end - process_start) - (task_end - task_start)),
        samples_per_s: samples as f64 / window,
        summary: String::from_utf8_lossy(&out.stdout).into_owned(),
        rrd_bytes: std::fs::metadata(&rrd).map_or(0, |m| m.len()),
        data_s,
    }
}

fn main() {
    let channels = env("INCLINO_BENCH_CHANNELS", 1000.0) as u32;
    let rate_hz = env("INCLINO_BENCH_RATE_HZ", 10.0);
    let display_hz = env("INCLINO_BENCH_DISPLAY_HZ", 10.0);
    let seconds = env("INCLINO_BENCH_SECONDS", 60.0);
    println!(
        "rerun sink: {channels} channels x {rate_hz} Hz, display rate {display_hz} Hz, {seconds} s measured per run"
    );
    let without = run_once(channels, rate_hz, display_hz, seconds, false);
    let with = run_once(channels, rate_hz, display_hz, seconds, true);
    for (label, o) in [("without sink", &without), ("with sink   ", &with)] {
        println!(
            "  {label}: {:.0} results/s; latency p50 {:.0} us, p99 {:.0} us; pipeline thread CPU {:.2} % of one core",
            o.samples_per_s, o.latency_p50_us, o.latency_p99_us, o.pipeline_cpu_pct
        );
    }
    let per_channel_hour = with.rrd_bytes as f64 / (f64::from(channels) * with.data_s / 3600.0);
    println!(
        "  sink: CPU {:.2} % of one core (all its threads); file {} bytes over {:.1} s of data: {:.2} MB per channel-hour",
        with.sink_cpu_pct,
        with.rrd_bytes,
        with.data_s,
        per_channel_hour / 1e6
    );
    for line in with
        .summary
        .lines()
        .filter(|l| l.contains("rerun:") || l.contains("dropped for slow"))
    {
        println!("  pipeline:{line}");
    }
    println!(
        "{{\"channels\":{channels},\"rate_hz\":{rate_hz},\"display_hz\":{display_hz},\"seconds\":{seconds},\
         \"latency_p50_us\":[{:.1},{:.1}],\"latency_p99_us\":[{:.1},{:.1}],\"pipeline_cpu_percent\":[{:.3},{:.3}],\
         \"sink_cpu_percent\":{:.3},\"rrd_bytes\":{},\"bytes_per_channel_hour\":{:.0}}}",
        without.latency_p50_us,
        with.latency_p50_us,
        without.latency_p99_us,
        with.latency_p99_us,
        without.pipeline_cpu_pct,
        with.pipeline_cpu_pct,
        with.sink_cpu_pct,
        with.rrd_bytes,
        per_channel_hour
    );
}
