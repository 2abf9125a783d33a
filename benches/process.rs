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
//! - `process/process_file`: `commands::process::process_file` over a CSV of the same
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
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use criterion::{Criterion, SamplingMode, Throughput};
use inclino::commands::process::{BATCH_SAMPLES, process_file};
use inclino::raw_csv::RawCsvReader;
use inclino::results_csv::{ResultColumns, format_batch};
use inclino::sdk::model::wrap_180;
use inclino::sdk::{
    Batch, FLAG_WORDS, InputColumns, Orientation, RawInput, SensorCalibration,
    TemperatureCoefficients, TriadCalibration, Vec3,
};
use inclino::sensor_file::{self, SensorDocument};
use inclino::{Pipeline, Registry, Site};

// ---------------------------------------------------------------------------------------
// Counting allocator: checks that a pipeline pass (refill + stages) allocates nothing.

struct CountingAlloc;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

unsafe impl std::alloc::GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: std::alloc::Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { std::alloc::System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: std::alloc::Layout) {
        // SAFETY: `ptr` came from `alloc` above, i.e. from the system allocator.
        unsafe { std::alloc::System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: std::alloc::Layout, size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: as for `dealloc`.
        unsafe { std::alloc::System.realloc(ptr, layout, size) }
    }
}

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

// ---------------------------------------------------------------------------------------
// The synthetic site.

const SEED: u64 = 0x1c11_0b3e_4c4e_5eed;
const CHANNELS: usize = 100;
/// Samples when measuring (`cargo bench`).
const BENCH_SAMPLES: usize = 1_000_000;
/// Samples when only checking (`cargo test --benches`, `--list`).
const TEST_SAMPLES: usize = 10_000;
const BATCH: usize = BATCH_SAMPLES;

const FIELD_NT: f64 = 50_945.0;
const DIP_DEG: f64 = 66.31;
const GRAVITY: f64 = 1.0;
const GRAVITY_TOLERANCE: f64 = 0.003;
const FIELD_TOLERANCE_NT: f64 = 300.0;
const DIP_TOLERANCE_DEG: f64 = 0.45;
const NEAR_VERTICAL_DEG: f64 = 0.5;

/// Agreement demanded of numpy: angles in degrees (modulo 360).
const ANGLE_TOL_DEG: f64 = 1e-9;
/// Heading of near-vertical samples (zenith below 0.5 deg), where alpha and phi are each
/// ill-conditioned and only their sum is reported: rounding in g1, g2 (1e-16) is divided by
/// sin(zenith), so two correct implementations differ by more there.
const NEAR_VERTICAL_HEADING_TOL_DEG: f64 = 1e-6;
const GRAVITY_TOL: f64 = 1e-12;
const FIELD_TOL_NT: f64 = 1e-8;

/// SplitMix64: small, seeded, good enough for test data.
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Symmetric: uniform in [-a, a).
    fn sym(&mut self, a: f64) -> f64 {
        self.range(-a, a)
    }

    /// Standard normal (Box-Muller).
    fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.uniform();
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    fn normal3(&mut self, sigma: f64) -> Vec3 {
        Vec3::new(self.normal(), self.normal(), self.normal()) * sigma
    }
}

/// Drift coefficient amplitudes of one triad.
struct DriftSpec {
    o1: f64,
    o2: f64,
    s1: f64,
    s2: f64,
}

/// A triad with gain `gain` (raw per unit field, +-1 %), zero signals within `offset`,
/// misalignments within `misalign` rad and the given temperature drift.
fn triad(rng: &mut Rng, gain: f64, offset: f64, misalign: f64, d: &DriftSpec) -> TriadCalibration {
    let mut matrix = [[0.0; 3]; 3];
    for (i, row) in matrix.iter_mut().enumerate() {
        let k = gain * (1.0 + rng.sym(0.01));
        for (j, s) in row.iter_mut().enumerate() {
            *s = if i == j { k } else { k * rng.sym(misalign) };
        }
    }
    let pair = |rng: &mut Rng, a1: f64, a2: f64| [rng.sym(a1), rng.sym(a2)];
    TriadCalibration {
        offset: [rng.sym(offset), rng.sym(offset), rng.sym(offset)],
        matrix,
        hard_iron: None,
        deviation: None,
        temperature: Some(TemperatureCoefficients {
            reference_c: 20.0 + rng.sym(3.0),
            offset: [
                pair(rng, d.o1, d.o2),
                pair(rng, d.o1, d.o2),
                pair(rng, d.o1, d.o2),
            ],
            scale: [
                pair(rng, d.s1, d.s2),
                pair(rng, d.s1, d.s2),
                pair(rng, d.s1, d.s2),
            ],
        }),
    }
}

/// One sensor: a volts accelerometer (2.5 V/g) and a counts magnetometer with hard iron and
/// a deviation curve, both with second-order temperature drift.
fn sensor(rng: &mut Rng, index: usize) -> SensorCalibration {
    let accel = triad(
        rng,
        2.5,
        0.05,
        3e-3,
        &DriftSpec {
            o1: 2e-4,
            o2: 2e-6,
            s1: 1e-4,
            s2: 1e-6,
        },
    );
    let mut mag = triad(
        rng,
        1.0,
        200.0,
        5e-3,
        &DriftSpec {
            o1: 2.0,
            o2: 0.02,
            s1: 2e-4,
            s2: 2e-6,
        },
    );
    mag.hard_iron = Some([rng.sym(400.0), rng.sym(400.0), rng.sym(400.0)]);
    mag.deviation = Some([
        rng.sym(0.3),
        rng.sym(1.0),
        rng.sym(1.0),
        rng.sym(0.2),
        rng.sym(0.2),
    ]);
    SensorCalibration {
        serial: Some(format!("BENCH-{index:03}")),
        accelerometer: Some(accel),
        magnetometer: Some(mag),
        gyro: None,
    }
}

fn site_toml() -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "[site]\nname = \"bench\"\n\n[site.reference]\ngravity = {GRAVITY:?}\n\
         field_nt = {FIELD_NT:?}\ndip_deg = {DIP_DEG:?}\n"
    );
    for c in 0..CHANNELS {
        let _ = writeln!(
            s,
            "[[channels]]\nid = {}\nsensor = \"sensors/BENCH-{c:03}.toml\"\n",
            c + 1
        );
    }
    let _ = writeln!(
        s,
        "[[stages]]\ntype = \"temperature\"\n\n[[stages]]\ntype = \"misalignment\"\n\n\
         [[stages]]\ntype = \"orientation\"\nnear_vertical_deg = {NEAR_VERTICAL_DEG:?}\n\n\
         [[stages]]\ntype = \"deviation\"\n\n[[stages]]\ntype = \"anomaly\"\n\
         gravity_tolerance = {GRAVITY_TOLERANCE:?}\nfield_tolerance_nt = {FIELD_TOLERANCE_NT:?}\n\
         dip_tolerance_deg = {DIP_TOLERANCE_DEG:?}\n\
         # The baseline field checks only: the stateful CUSUM detector has no numpy twin.\n\
         detector = \"none\""
    );
    s
}

/// Raw samples in structure-of-arrays form, the prepared copy batches are refilled from.
#[derive(Default)]
struct Raw {
    slot: Vec<u32>,
    channel: Vec<u32>,
    /// Per-channel sequence number, as a file's row count per channel gives it.
    seq: Vec<u64>,
    t_s: Vec<f64>,
    temp_c: Vec<f64>,
    accel: [Vec<f64>; 3],
    mag: [Vec<f64>; 3],
    /// The zenith the samples were made with, degrees (sanity check only).
    true_zenith_deg: Vec<f64>,
}

impl Raw {
    fn len(&self) -> usize {
        self.slot.len()
    }
}

/// `n` samples, channel slots in turn, 10 Hz per channel, random orientations (zenith
/// uniform in [0, 180] deg so that some are near the vertical), temperatures in
/// [-10, 50] C, noise, 2 % with vibration and 2 % with a magnetic disturbance.
fn samples(rng: &mut Rng, sensors: &[SensorCalibration], n: usize) -> Raw {
    let mut raw = Raw::default();
    let gravity = Vec3::new(0.0, 0.0, GRAVITY);
    let (sd, cd) = DIP_DEG.to_radians().sin_cos();
    let field = Vec3::new(FIELD_NT * cd, 0.0, FIELD_NT * sd);
    for k in 0..n {
        let slot = k % CHANNELS;
        let o = Orientation::from_deg(
            rng.range(0.0, 360.0),
            rng.range(0.0, 180.0),
            rng.range(0.0, 360.0),
        );
        let r = o.fixed_to_body();
        let mut g = r * gravity + rng.normal3(2e-4);
        let mut t = r * field + rng.normal3(30.0);
        if rng.uniform() < 0.02 {
            g += rng.normal3(0.01);
        }
        if rng.uniform() < 0.02 {
            t += rng.normal3(800.0);
        }
        let temp_c = rng.range(-10.0, 50.0);
        let s = &sensors[slot];
        let ua = s
            .accelerometer
            .as_ref()
            .expect("generated")
            .forward_at(&g, temp_c);
        let um = s
            .magnetometer
            .as_ref()
            .expect("generated")
            .forward_at(&t, temp_c);
        raw.slot.push(slot as u32);
        raw.channel.push(slot as u32 + 1);
        raw.seq.push((k / CHANNELS) as u64);
        raw.t_s.push((k / CHANNELS) as f64 * 0.1);
        raw.temp_c.push(temp_c);
        for i in 0..3 {
            raw.accel[i].push(ua[i]);
            raw.mag[i].push(um[i]);
        }
        raw.true_zenith_deg.push(o.zenith_rad.to_degrees());
    }
    raw
}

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

fn write_f64s(path: &Path, cols: &[&[f64]]) {
    let mut bytes = Vec::with_capacity(cols.iter().map(|c| c.len() * 8).sum());
    for c in cols {
        for v in *c {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    std::fs::write(path, bytes).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
}

fn read_f64s(path: &Path) -> Vec<f64> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    bytes
        .chunks_exact(8)
        .map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes")))
        .collect()
}

/// Per channel, 61 numbers (the calibration as the site loaded it, after the TOML round
/// trip): for the accelerometer, then the magnetometer, 28 each: reference_c, offset[3],
/// temperature offset [o1, o2] per axis (6), temperature scale [s1, s2] per axis (6),
/// matrix row-major (9), hard_iron[3] (0 for the accelerometer); then deviation A..E.
fn channel_params(site: &Site) -> Vec<f64> {
    let mut p = Vec::new();
    for c in &site.context.channels {
        for t in [&c.sensor.accelerometer, &c.sensor.magnetometer] {
            let t = t.as_ref().expect("generated");
            let temp = t.temperature.as_ref().expect("generated");
            p.push(temp.reference_c);
            p.extend_from_slice(&t.offset);
            p.extend(temp.offset.iter().flatten());
            p.extend(temp.scale.iter().flatten());
            p.extend(t.matrix.iter().flatten());
            p.extend_from_slice(&t.hard_iron.unwrap_or([0.0; 3]));
        }
        let m = c.sensor.magnetometer.as_ref().expect("generated");
        p.extend_from_slice(&m.deviation.expect("generated"));
    }
    p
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
        let mut rng = Rng(SEED);
        let sensors: Vec<SensorCalibration> = (0..CHANNELS).map(|c| sensor(&mut rng, c)).collect();
        std::fs::create_dir_all(dir.join("sensors")).expect("sensors dir");
        for (c, s) in sensors.iter().enumerate() {
            let doc = SensorDocument {
                calibration: s.clone(),
                fit: Default::default(),
            };
            let path = dir.join(format!("sensors/BENCH-{c:03}.toml"));
            std::fs::write(&path, sensor_file::to_toml(&doc)).expect("sensor file");
        }
        let site_path = dir.join("site.toml");
        std::fs::write(&site_path, site_toml()).expect("site file");
        let site = Site::load(&site_path).unwrap_or_else(|e| panic!("the bench's site: {e}"));
        // Samples from the calibration as loaded, so the TOML round trip cannot differ.
        let loaded: Vec<SensorCalibration> = site
            .context
            .channels
            .iter()
            .map(|c| c.sensor.clone())
            .collect();
        assert_eq!(loaded, sensors, "sensor files do not read back as written");
        let raw = samples(&mut rng, &loaded, n);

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

        // The exchange with bench_numpy.py: plain little-endian arrays and a JSON header.
        let slots: Vec<u8> = raw.slot.iter().flat_map(|s| s.to_le_bytes()).collect();
        std::fs::write(dir.join("slot.u32"), slots).expect("slot.u32");
        write_f64s(
            &dir.join("raw.f64"),
            &[
                &raw.temp_c,
                &raw.accel[0],
                &raw.accel[1],
                &raw.accel[2],
                &raw.mag[0],
                &raw.mag[1],
                &raw.mag[2],
            ],
        );
        write_f64s(&dir.join("params.f64"), &[&channel_params(&site)]);
        let meta = format!(
            "{{\"samples\": {n}, \"channels\": {CHANNELS}, \"param_columns\": 61, \
             \"gravity\": {GRAVITY:?}, \"field_nt\": {FIELD_NT:?}, \"dip_deg\": {DIP_DEG:?}, \
             \"gravity_tolerance\": {GRAVITY_TOLERANCE:?}, \
             \"field_tolerance_nt\": {FIELD_TOLERANCE_NT:?}, \
             \"dip_tolerance_deg\": {DIP_TOLERANCE_DEG:?}, \
             \"near_vertical_deg\": {NEAR_VERTICAL_DEG:?}}}\n"
        );
        std::fs::write(dir.join("meta.json"), meta).expect("meta.json");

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
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    pipeline_pass(&mut pipeline, raw, &mut batch, |b| {
        black_box(b);
    });
    let allocations = ALLOCATIONS.load(Ordering::Relaxed) - before;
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
