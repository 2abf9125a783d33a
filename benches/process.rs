//! The `process` speed benchmark, beside a numpy implementation of the same math measured in
//! the same run (see `benches/README.md`).
//!
//! Seeded synthetic data from the forward model: 100 channels, each a sensor with offsets,
//! gains, misalignments, temperature coefficients, hard iron and a deviation curve (written
//! as sensor TOML files into a temporary directory with a site file whose stages are
//! temperature -> misalignment -> orientation -> deviation -> anomaly), and 1 M samples of
//! random orientations interleaved over the channels.
//!
//! - `process/pipeline`: `Pipeline::process` over batches of 4096 samples, refilled from a
//!   prepared raw copy each time without allocating (the stage math).
//! - `process/refill_only`: the refill alone, to subtract from `pipeline` if wanted.
//! - `process/process_file`: `offline::process_file` over a CSV of the same
//!   samples (parse + stages + write).
//! - numpy: `scripts/bench_numpy.py` runs the same per-sample math vectorised, on the same
//!   samples; its results must agree with the pipeline's (1e-9 deg) or the bench fails.
//!
//! `cargo bench --bench process` measures; under `cargo test --benches` it runs a small
//! data set once through every check and measures nothing.

use std::fmt::Write as _;
use std::hint::black_box;
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use criterion::{Criterion, SamplingMode, Throughput};
use inclino::offline::process_file;
use inclino::pipeline::BATCH_SAMPLES;
use inclino::raw_csv::RawCsvReader;
use inclino::results_csv::{ResultColumns, format_batch};
use inclino::sdk::model::wrap_180;
use inclino::sdk::{Batch, FLAG_WORDS, InputColumns, RawInput};
use inclino::{Pipeline, Registry, Site};

// ---------------------------------------------------------------------------------------
// Counting allocator: checks that a pipeline pass (refill + stages) allocates nothing.

#[global_allocator]
static GLOBAL: inclino_testkit::CountingAllocator = inclino_testkit::CountingAllocator;

// ---------------------------------------------------------------------------------------
// The synthetic site.

const SEED: u64 = 0x1c11_0b3e_4c4e_5eed;
const CHANNELS: usize = 100;
/// Samples when measuring (`cargo bench`).
const BENCH_SAMPLES: usize = 1_000_000;
/// Samples when only checking (`cargo test --benches`, `--list`).
const TEST_SAMPLES: usize = 10_000;
const BATCH: usize = BATCH_SAMPLES;

use inclino::workload::{
    DIP_DEG, DIP_TOLERANCE_DEG, FIELD_NT, FIELD_TOLERANCE_NT, GRAVITY, GRAVITY_TOLERANCE,
    NEAR_VERTICAL_DEG, Raw, StageSet, Workload,
};

/// Agreement demanded of numpy: angles in degrees (modulo 360).
const ANGLE_TOL_DEG: f64 = 1e-9;
/// Heading of near-vertical samples (zenith below 0.5 deg), where alpha and phi are each
/// ill-conditioned and only their sum is reported: rounding in g1, g2 (1e-16) is divided by
/// sin(zenith), so two correct implementations differ by more there.
const NEAR_VERTICAL_HEADING_TOL_DEG: f64 = 1e-6;
const GRAVITY_TOL: f64 = 1e-12;
const FIELD_TOL_NT: f64 = 1e-8;

/// Empties `batch` and fills it with `raw[range]` as `Batch::push` would (no gyro, empty
/// results, no flags), by copying columns: no allocation once the batch has the capacity.
fn refill(batch: &mut Batch, raw: &Raw, range: Range<usize>) {
    let n = range.len();
    batch.clear();
    batch.slot.extend_from_slice(&raw.slot[range.clone()]);
    batch.channel.extend_from_slice(&raw.channel[range.clone()]);
    batch.seq.extend_from_slice(&raw.seq[range.clone()]);
    batch.t_s.extend_from_slice(&raw.t_s[range.clone()]);
    batch.temp_c.extend_from_slice(&raw.temp_c[range.clone()]);
    for i in 0..3 {
        batch.accel[i].extend_from_slice(&raw.accel[i][range.clone()]);
        batch.mag[i].extend_from_slice(&raw.mag[i][range.clone()]);
        batch.gyro[i].resize(n, f64::NAN);
    }
    let r = &mut batch.results;
    for c in [
        &mut r.zenith_deg,
        &mut r.azimuth_deg,
        &mut r.sighting_deg,
        &mut r.heading_deg,
        &mut r.tilt1_deg,
        &mut r.tilt2_deg,
        &mut r.gravity,
        &mut r.field_nt,
        &mut r.dip_deg,
        &mut r.gyro_azimuth_deg,
        &mut r.true_azimuth_deg,
        &mut r.zenith_sd_deg,
        &mut r.azimuth_sd_deg,
        &mut r.sighting_sd_deg,
    ] {
        c.resize(n, f64::NAN);
    }
    batch.flags.resize(n, 0);
}

/// `refill` must give exactly the batch `Batch::push` gives (every column, including any
/// a later SDK adds): compared through `Debug`, which prints every field.
fn check_refill(raw: &Raw) {
    let range = 0..BATCH.min(raw.len());
    let mut pushed = Batch::with_capacity(BATCH);
    for k in range.clone() {
        pushed.push(&RawInput {
            slot: raw.slot[k],
            channel: raw.channel[k],
            seq: raw.seq[k],
            t_s: raw.t_s[k],
            temp_c: raw.temp_c[k],
            accel: [raw.accel[0][k], raw.accel[1][k], raw.accel[2][k]],
            mag: [raw.mag[0][k], raw.mag[1][k], raw.mag[2][k]],
            gyro: [f64::NAN; 3],
            flags: 0,
        });
    }
    let mut refilled = Batch::with_capacity(BATCH);
    refill(&mut refilled, raw, range);
    assert!(
        format!("{pushed:?}") == format!("{refilled:?}"),
        "the bench's refill no longer builds the batch Batch::push builds (has Batch gained a \
         column?); update refill() in benches/process.rs"
    );
}

/// One pass over every sample: refill and process batch after batch; `sink` sees each.
fn pipeline_pass(
    pipeline: &mut Pipeline,
    raw: &Raw,
    batch: &mut Batch,
    mut sink: impl FnMut(&Batch),
) {
    for start in (0..raw.len()).step_by(BATCH) {
        refill(batch, raw, start..(start + BATCH).min(raw.len()));
        pipeline
            .process(batch)
            .expect("the bench's site has every slot");
        sink(batch);
    }
}

/// The result columns compared with numpy, in the exchange file's order.
const RESULT_NAMES: [&str; 9] = [
    "zenith_deg",
    "azimuth_deg",
    "sighting_deg",
    "heading_deg",
    "tilt1_deg",
    "tilt2_deg",
    "gravity",
    "field_nt",
    "dip_deg",
];

/// The pipeline's results over all samples.
struct Collected {
    columns: [Vec<f64>; 9],
    flags: Vec<u32>,
}

fn collect(pipeline: &mut Pipeline, raw: &Raw) -> Collected {
    let mut out = Collected {
        columns: Default::default(),
        flags: Vec::with_capacity(raw.len()),
    };
    let mut batch = Batch::with_capacity(BATCH);
    pipeline_pass(pipeline, raw, &mut batch, |b| {
        let r = &b.results;
        let cols = [
            &r.zenith_deg,
            &r.azimuth_deg,
            &r.sighting_deg,
            &r.heading_deg,
            &r.tilt1_deg,
            &r.tilt2_deg,
            &r.gravity,
            &r.field_nt,
            &r.dip_deg,
        ];
        for (o, c) in out.columns.iter_mut().zip(cols) {
            o.extend_from_slice(c);
        }
        out.flags.extend_from_slice(&b.flags);
    });
    out
}

// ---------------------------------------------------------------------------------------
// Files: the site for `process_file`, and the exchange with scripts/bench_numpy.py.

struct Fixture {
    _dir: tempfile::TempDir,
    dir: PathBuf,
    site_path: PathBuf,
    csv_path: PathBuf,
    out_path: PathBuf,
    site: Site,
    raw: Raw,
}

fn read_f64s(path: &Path) -> Vec<f64> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    bytes
        .chunks_exact(8)
        .map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes")))
        .collect()
}

impl Fixture {
    fn new(n: usize) -> Fixture {
        let tmp = tempfile::tempdir().expect("a temporary directory");
        // INCLINO_BENCH_DIR keeps the files, e.g. to rerun scripts/bench_numpy.py by hand.
        let dir = match std::env::var_os("INCLINO_BENCH_DIR") {
            Some(d) => {
                let d = PathBuf::from(d);
                std::fs::create_dir_all(&d).expect("INCLINO_BENCH_DIR");
                println!("bench files in {}", d.display());
                d
            }
            None => tmp.path().to_owned(),
        };
        let workload = Workload::create(
            &dir,
            "bench",
            CHANNELS,
            CHANNELS,
            StageSet::Checked,
            n,
            0.1,
            SEED,
        )
        .unwrap_or_else(|e| panic!("the bench's site: {e}"));
        let Workload {
            site_path,
            site,
            raw,
        } = workload;
        // The exchange with bench_numpy.py.
        Workload::write_numpy_exchange_of(&site, &raw, &dir)
            .unwrap_or_else(|e| panic!("the numpy exchange: {e}"));

        let csv_path = dir.join("raw.csv");
        let mut w = BufWriter::new(std::fs::File::create(&csv_path).expect("raw.csv"));
        writeln!(w, "channel,t_s,a1,a2,a3,m1,m2,m3,temp_c").expect("write raw.csv");
        for k in 0..n {
            // `{}` prints the shortest text that reads back to the same f64.
            writeln!(
                w,
                "{},{},{},{},{},{},{},{},{}",
                raw.channel[k],
                raw.t_s[k],
                raw.accel[0][k],
                raw.accel[1][k],
                raw.accel[2][k],
                raw.mag[0][k],
                raw.mag[1][k],
                raw.mag[2][k],
                raw.temp_c[k]
            )
            .expect("write raw.csv");
        }
        w.flush().expect("write raw.csv");

        Fixture {
            out_path: dir.join("results.csv"),
            _dir: tmp,
            dir,
            site_path,
            csv_path,
            site,
            raw,
        }
    }

    fn pipeline(&self) -> Pipeline {
        let inputs = InputColumns {
            magnetometer: true,
            gyro: false,
            temperature: true,
        };
        Pipeline::build(&self.site, inputs, &Registry::builtin())
            .unwrap_or_else(|e| panic!("the bench's stages: {e}"))
    }
}

// ---------------------------------------------------------------------------------------
// Checks.

/// The data is what it claims: the pipeline recovers the zenith the samples were made with.
fn check_forward_model(raw: &Raw, rust: &Collected) {
    let mut errors: Vec<f64> = raw
        .true_zenith_deg
        .iter()
        .zip(&rust.columns[0])
        .map(|(t, z)| (t - z).abs())
        .collect();
    errors.sort_by(f64::total_cmp);
    let median = errors[errors.len() / 2];
    println!("forward model check: median |zenith - true zenith| = {median:.2e} deg");
    assert!(
        median < 0.05,
        "the pipeline does not invert the bench's forward model (median zenith error {median} deg)"
    );
}

/// Flag counts per word, in `FLAG_WORDS` order.
fn flag_counts(flags: &[u32]) -> Vec<(&'static str, u64)> {
    FLAG_WORDS
        .iter()
        .map(|(f, w, _)| (*w, flags.iter().filter(|b| f.is_set(**b)).count() as u64))
        .collect()
}

/// Whether a flag difference at sample `i` is a value sitting on a tolerance (a rounding
/// difference can then tip either way).
fn borderline(rust: &Collected, i: usize) -> bool {
    let c = &rust.columns;
    let near = |v: f64, reference: f64, tol: f64| ((v - reference).abs() - tol).abs() < 1e-9;
    near(c[6][i], GRAVITY, GRAVITY_TOLERANCE)
        || near(c[7][i], FIELD_NT, FIELD_TOLERANCE_NT)
        || near(c[8][i], DIP_DEG, DIP_TOLERANCE_DEG)
        || (c[0][i] - NEAR_VERTICAL_DEG).abs() < 1e-9
        || (c[0][i] - (180.0 - NEAR_VERTICAL_DEG)).abs() < 1e-9
}

/// numpy's results against the pipeline's: every column, every sample. Panics on any
/// disagreement.
fn check_agreement(dir: &Path, rust: &Collected) {
    let n = rust.flags.len();
    let numpy = read_f64s(&dir.join("numpy_results.f64"));
    assert_eq!(numpy.len(), 9 * n, "numpy_results.f64 has the wrong size");
    let flag_bytes = std::fs::read(dir.join("numpy_flags.u32")).expect("numpy_flags.u32");
    let numpy_flags: Vec<u32> = flag_bytes
        .chunks_exact(4)
        .map(|b| u32::from_le_bytes(b.try_into().expect("4 bytes")))
        .collect();
    assert_eq!(numpy_flags.len(), n, "numpy_flags.u32 has the wrong size");

    let near_vertical = inclino::sdk::Flag::NEAR_VERTICAL;
    let mut report = String::new();
    let mut failures = Vec::new();
    for (k, name) in RESULT_NAMES.iter().enumerate() {
        let ours = &rust.columns[k];
        let theirs = &numpy[k * n..(k + 1) * n];
        let angle = name.ends_with("_deg");
        let mut max = 0.0_f64;
        let mut bad = 0usize;
        let mut first_bad = None;
        for i in 0..n {
            let (a, b) = (ours[i], theirs[i]);
            let ok = if a.is_nan() || b.is_nan() {
                a.is_nan() && b.is_nan()
            } else {
                let d = if angle {
                    wrap_180(a - b).abs()
                } else {
                    (a - b).abs()
                };
                max = max.max(d);
                let tol = match *name {
                    "gravity" => GRAVITY_TOL,
                    "field_nt" => FIELD_TOL_NT,
                    "heading_deg" if near_vertical.is_set(rust.flags[i]) => {
                        NEAR_VERTICAL_HEADING_TOL_DEG
                    }
                    _ => ANGLE_TOL_DEG,
                };
                d <= tol
            };
            if !ok {
                bad += 1;
                first_bad.get_or_insert(i);
            }
        }
        let _ = write!(report, " {name} {max:.1e};");
        if let Some(i) = first_bad {
            failures.push(format!(
                "{name}: {bad} of {n} samples disagree; first at sample {i}: rust {} numpy {}",
                ours[i], theirs[i]
            ));
        }
    }
    let flag_bad: Vec<usize> = (0..n)
        .filter(|&i| rust.flags[i] != numpy_flags[i] && !borderline(rust, i))
        .collect();
    if let Some(&i) = flag_bad.first() {
        failures.push(format!(
            "flags: {} of {n} samples disagree; first at sample {i}: rust {:#x} numpy {:#x}",
            flag_bad.len(),
            rust.flags[i],
            numpy_flags[i]
        ));
    }
    assert!(
        failures.is_empty(),
        "numpy does NOT compute the same math as the Rust pipeline; its speed would mean \
         nothing:\n  {}",
        failures.join("\n  ")
    );
    println!("numpy agrees with the pipeline on {n} samples; max differences:{report} flags equal");
}

/// The first `rows` rows of process_file's results CSV against the pipeline (the same
/// numbers, printed in shortest round-trip form).
fn check_results_csv(path: &Path, rust: &Collected, rows: usize) {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = BufReader::new(file).lines();
    let header = lines.next().expect("a header").expect("readable");
    assert!(
        header.starts_with("channel,t_s,zenith_deg,azimuth_deg"),
        "results header: {header}"
    );
    for (i, line) in lines.take(rows).enumerate() {
        let line = line.expect("readable");
        let cells: Vec<&str> = line.split(',').collect();
        for (k, cell) in cells[2..11].iter().enumerate() {
            let v: f64 = if cell.is_empty() {
                f64::NAN
            } else {
                cell.parse().expect("a number")
            };
            let ours = rust.columns[k][i];
            assert!(
                v.to_bits() == ours.to_bits() || (v.is_nan() && ours.is_nan()),
                "results.csv row {}: {} = {v}, but the pipeline gives {ours}",
                i + 1,
                RESULT_NAMES[k]
            );
        }
    }
}

// ---------------------------------------------------------------------------------------
// numpy.

enum Numpy {
    /// Samples per second, best of the repeats.
    Measured(f64),
    Skipped(String),
}

fn run_numpy(dir: &Path, repeats: usize) -> Numpy {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/bench_numpy.py");
    let output = Command::new("python3")
        .arg(&script)
        .arg(dir)
        .args(["--repeats", &repeats.to_string()])
        .output();
    let output = match output {
        Ok(o) => o,
        Err(e) => return Numpy::Skipped(format!("cannot run python3 ({e})")),
    };
    let stderr = String::from_utf8_lossy(&output.stderr);
    if output.status.code() == Some(3) {
        return Numpy::Skipped(format!("numpy is not available: {}", stderr.trim()));
    }
    assert!(
        output.status.success(),
        "{} failed ({}):\n{stderr}",
        script.display(),
        output.status
    );
    let stdout = String::from_utf8_lossy(&output.stdout);
    let line = stdout
        .lines()
        .rev()
        .find(|l| l.contains("\"numpy_samples_per_s\""))
        .unwrap_or_else(|| {
            panic!(
                "{} printed no numpy_samples_per_s line:\n{stdout}",
                script.display()
            )
        });
    println!("{line}");
    let value = line
        .split("\"numpy_samples_per_s\":")
        .nth(1)
        .and_then(|rest| rest.split([',', '}']).next())
        .and_then(|v| v.trim().parse::<f64>().ok())
        .unwrap_or_else(|| panic!("cannot read numpy_samples_per_s from: {line}"));
    Numpy::Measured(value)
}

// ---------------------------------------------------------------------------------------

/// Seconds of the fastest of `runs` calls of `f`.
fn best_of(runs: usize, mut f: impl FnMut()) -> f64 {
    (0..runs)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

/// Where `process_file`'s time goes, each part the best of two passes: reading the CSV
/// (`RawCsvReader`), the stages (the pipeline's best pass, given) and formatting the
/// results (`format_batch`). What they leave of the total is gap checks, `Batch::push`,
/// flag counts, writing and syncing the file, and noise.
fn file_breakdown(fixture: &Fixture, pipeline: &mut Pipeline, file_s: f64, stages_s: f64) {
    let n = fixture.raw.len() as f64;
    let ids: Vec<u32> = fixture.site.context.channels.iter().map(|c| c.id).collect();
    let read_s = best_of(2, || {
        let mut reader = RawCsvReader::open(&fixture.csv_path, &ids).expect("raw.csv");
        while let Some(sample) = reader.next_sample().expect("raw.csv") {
            black_box(sample);
        }
    });

    let columns = ResultColumns {
        true_azimuth: false,
        gyro_azimuth: false,
        uncertainty: false,
        movement: false,
    };
    let mut text = String::with_capacity(1 << 20);
    let mut batch = Batch::with_capacity(BATCH);
    let mut format_s = f64::INFINITY;
    for _ in 0..2 {
        let mut pass_s = 0.0;
        pipeline_pass(pipeline, &fixture.raw, &mut batch, |b| {
            text.clear();
            let t = Instant::now();
            format_batch(b, columns, &mut text);
            pass_s += t.elapsed().as_secs_f64();
            black_box(&text);
        });
        format_s = format_s.min(pass_s);
    }
    let ns = |s: f64| s / n * 1e9;
    println!(
        "process_file {:.0} ns/sample, of which: read + parse CSV {:.0}, stages {:.0}, format \
         results {:.0} (sum {:.0}; the remainder is gap checks, batch push, write + fsync, and \
         noise)",
        ns(file_s),
        ns(read_s),
        ns(stages_s),
        ns(format_s),
        ns(read_s + stages_s + format_s)
    );
}

// Long: the benchmark's whole program, its cases and its report in the order they run.
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let has = |flag: &str| args.iter().any(|a| a == flag);
    // `cargo bench` passes --bench; `cargo test --benches` does not (criterion then runs
    // every benchmark once as a test): measure only in the former.
    let measuring = has("--bench") && !has("--test") && !has("--list");
    let n = if measuring {
        BENCH_SAMPLES
    } else {
        TEST_SAMPLES
    };

    let fixture = Fixture::new(n);
    let raw = &fixture.raw;
    let mut pipeline = fixture.pipeline();
    check_refill(raw);
    let rust = collect(&mut pipeline, raw);
    check_forward_model(raw, &rust);
    let counts: Vec<String> = flag_counts(&rust.flags)
        .iter()
        .filter(|(_, c)| *c > 0)
        .map(|(w, c)| format!("{w} {c}"))
        .collect();
    println!("pipeline flags over {n} samples: {}", counts.join(", "));

    // No allocation in a pass once the batch has its capacity.
    let mut batch = Batch::with_capacity(BATCH);
    let before = inclino_testkit::allocations_on_this_thread();
    pipeline_pass(&mut pipeline, raw, &mut batch, |b| {
        black_box(b);
    });
    let allocations = inclino_testkit::allocations_on_this_thread() - before;
    if allocations == 0 {
        println!("a pipeline pass allocates nothing (counting allocator)");
    } else {
        println!(
            "WARNING: a pipeline pass over {n} samples allocated {allocations} times; the stage \
             contract says process() allocates nothing"
        );
    }

    let numpy = run_numpy(&fixture.dir, if measuring { 5 } else { 1 });
    match &numpy {
        Numpy::Measured(_) => check_agreement(&fixture.dir, &rust),
        Numpy::Skipped(why) => println!("NOTE: skipping the numpy comparison: {why}"),
    }

    // process_file once: its summary and its first rows must be the pipeline's.
    let start = measuring.then(Instant::now);
    let summary = process_file(&fixture.site_path, &fixture.csv_path, &fixture.out_path)
        .unwrap_or_else(|e| panic!("process_file: {e}"));
    let file_seconds = start.map(|s| s.elapsed().as_secs_f64());
    assert_eq!(
        summary.samples, n as u64,
        "process_file saw a different number of samples"
    );
    assert_eq!(summary.channels_seen, CHANNELS);
    assert_eq!(
        summary.flag_counts,
        flag_counts(&rust.flags),
        "process_file flags differ from the pipeline's"
    );
    check_results_csv(&fixture.out_path, &rust, BATCH + 10);

    // Criterion.
    let mut criterion = Criterion::default().configure_from_args();
    {
        let mut group = criterion.benchmark_group("process");
        group.throughput(Throughput::Elements(n as u64));
        group.sampling_mode(SamplingMode::Flat);
        group.sample_size(20);
        group.warm_up_time(Duration::from_secs(1));
        group.measurement_time(Duration::from_secs(6));
        group.bench_function("pipeline", |b| {
            b.iter(|| {
                pipeline_pass(&mut pipeline, raw, &mut batch, |b| {
                    black_box(b);
                })
            })
        });
        group.sample_size(10);
        group.measurement_time(Duration::from_secs(2));
        group.bench_function("refill_only", |b| {
            b.iter(|| {
                for start in (0..raw.len()).step_by(BATCH) {
                    refill(&mut batch, raw, start..(start + BATCH).min(raw.len()));
                    black_box(&batch);
                }
            })
        });
        // About 20 runs of process_file: criterion warns whenever it can fit only one
        // iteration per sample, and its warm-up estimate may be slower than our run.
        let per_run = file_seconds.unwrap_or(1.0);
        group.measurement_time(Duration::from_secs_f64((per_run * 16.0).max(5.0)));
        group.warm_up_time(Duration::from_millis(500));
        group.bench_function("process_file", |b| {
            b.iter(|| {
                process_file(&fixture.site_path, &fixture.csv_path, &fixture.out_path)
                    .unwrap_or_else(|e| panic!("process_file: {e}"))
            })
        });
        group.finish();
    }
    criterion.final_summary();

    if !measuring {
        println!("(not measuring: run `cargo bench --bench process` for figures)");
        return;
    }
    // The summary, timed again here: the pipeline best of 10 passes (numpy: best of 5),
    // process_file best of 3 runs (with the checked one).
    let best = best_of(10, || {
        pipeline_pass(&mut pipeline, raw, &mut batch, |b| {
            black_box(b);
        })
    });
    let rust_rate = n as f64 / best;
    let file_seconds = file_seconds.expect("measuring").min(best_of(2, || {
        process_file(&fixture.site_path, &fixture.csv_path, &fixture.out_path)
            .unwrap_or_else(|e| panic!("process_file: {e}"));
    }));
    let file_rate = n as f64 / file_seconds;
    file_breakdown(&fixture, &mut pipeline, file_seconds, best);
    let mut line = format!(
        "process pipeline: {:.2} M samples/s ({:.0} ns/sample); process_file: {:.2} M samples/s",
        rust_rate / 1e6,
        1e9 / rust_rate,
        file_rate / 1e6
    );
    match numpy {
        Numpy::Measured(np_rate) => {
            let _ = write!(
                line,
                "; numpy: {:.2} M samples/s ({:.0} ns/sample); ratio {:.2} (pipeline / numpy)",
                np_rate / 1e6,
                1e9 / np_rate,
                rust_rate / np_rate
            );
        }
        Numpy::Skipped(why) => {
            let _ = write!(line, "; numpy: skipped ({why})");
        }
    }
    println!("{line}");
}
