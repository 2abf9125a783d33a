//! The benchmark's data: seeded synthetic sensors and samples from the forward model
//! (docs/math.md), a site that uses them, and the exchange files of the numpy twin
//! (`scripts/bench_numpy.py`). Shared by `inclino bench` and `benches/process.rs`.
//!
//! Every sensor has zero signals, gains, misalignments, second-order temperature drift,
//! hard iron and an A..E deviation curve; the samples are random orientations (zenith
//! uniform over 0..180 deg, so some are near the vertical), temperatures from -10 to
//! 50 C, noise, and a few vibration and magnetic-disturbance samples.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use inclino_ipc::RawSample;
use inclino_sdk::rng::Rng;
use inclino_sdk::{
    Orientation, SensorCalibration, TemperatureCoefficients, TriadCalibration, Vec3,
};

use crate::sensor_file::{self, SensorDocument};
use crate::site::{Site, SiteError};

pub const FIELD_NT: f64 = 50_945.0;
pub const DIP_DEG: f64 = 66.31;
pub const GRAVITY: f64 = 1.0;
pub const GRAVITY_TOLERANCE: f64 = 0.003;
pub const FIELD_TOLERANCE_NT: f64 = 300.0;
pub const DIP_TOLERANCE_DEG: f64 = 0.45;
pub const NEAR_VERTICAL_DEG: f64 = 0.5;
/// Distinct sensor files of the benchmark sites; channels beyond share them in turn.
pub const SENSORS: usize = 100;

/// Which stages the site runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StageSet {
    /// temperature -> misalignment -> orientation -> deviation -> anomaly (field checks
    /// only: the stateful CUSUM detector has no numpy twin).
    Checked,
    /// The same with the anomaly stage's CUSUM detector on (the default site's set).
    Full,
    /// No stage: the shared-memory path alone.
    None,
}

/// Raw samples in structure-of-arrays form.
#[derive(Debug, Default, Clone)]
pub struct Raw {
    pub slot: Vec<u32>,
    pub channel: Vec<u32>,
    /// Per-channel sequence number.
    pub seq: Vec<u64>,
    pub t_s: Vec<f64>,
    pub temp_c: Vec<f64>,
    pub accel: [Vec<f64>; 3],
    pub mag: [Vec<f64>; 3],
    /// The zenith the samples were made with, degrees (sanity checks only).
    pub true_zenith_deg: Vec<f64>,
}

impl Raw {
    pub fn len(&self) -> usize {
        self.slot.len()
    }

    pub fn is_empty(&self) -> bool {
        self.slot.is_empty()
    }

    /// The samples as the raw service carries them (no gyro).
    pub fn to_samples(&self) -> Vec<RawSample> {
        (0..self.len())
            .map(|k| RawSample {
                t_s: self.t_s[k],
                seq: self.seq[k],
                channel: self.channel[k],
                flags: 0,
                temp_c: self.temp_c[k],
                accel_raw: [self.accel[0][k], self.accel[1][k], self.accel[2][k]],
                mag_raw: [self.mag[0][k], self.mag[1][k], self.mag[2][k]],
                gyro_raw: [f64::NAN; 3],
            })
            .collect()
    }
}

/// A written site (sensor files + site.toml) and its samples.
pub struct Workload {
    pub site_path: PathBuf,
    pub site: Site,
    pub raw: Raw,
}

/// Drift coefficient amplitudes of one triad.
struct DriftSpec {
    o1: f64,
    o2: f64,
    s1: f64,
    s2: f64,
}

fn sym(rng: &mut Rng, a: f64) -> f64 {
    rng.uniform(-a, a)
}

fn normal3(rng: &mut Rng, sigma: f64) -> Vec3 {
    Vec3::new(rng.normal(), rng.normal(), rng.normal()) * sigma
}

/// A triad with gain `gain` (raw per unit field, +-1 %), zero signals within `offset`,
/// misalignments within `misalign` rad and the given temperature drift.
fn triad(rng: &mut Rng, gain: f64, offset: f64, misalign: f64, d: &DriftSpec) -> TriadCalibration {
    let mut matrix = [[0.0; 3]; 3];
    for (i, row) in matrix.iter_mut().enumerate() {
        let k = gain * (1.0 + sym(rng, 0.01));
        for (j, s) in row.iter_mut().enumerate() {
            *s = if i == j { k } else { k * sym(rng, misalign) };
        }
    }
    let pair = |rng: &mut Rng, a1: f64, a2: f64| [sym(rng, a1), sym(rng, a2)];
    TriadCalibration {
        offset: [sym(rng, offset), sym(rng, offset), sym(rng, offset)],
        matrix,
        hard_iron: None,
        soft_iron: None,
        deviation: None,
        temperature: Some(TemperatureCoefficients {
            reference_c: 20.0 + sym(rng, 3.0),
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
pub fn sensor(rng: &mut Rng, index: usize) -> SensorCalibration {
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
    mag.hard_iron = Some([sym(rng, 400.0), sym(rng, 400.0), sym(rng, 400.0)]);
    mag.deviation = Some([
        sym(rng, 0.3),
        sym(rng, 1.0),
        sym(rng, 1.0),
        sym(rng, 0.2),
        sym(rng, 0.2),
    ]);
    SensorCalibration {
        kind: Default::default(),
        serial: Some(format!("BENCH-{index:03}")),
        accelerometer: Some(accel),
        magnetometer: Some(mag),
        gyro: None,
    }
}

/// The site file: `channels` channels with ids 1..=channels on `sensors` sensor files in
/// turn.
pub fn site_toml(name: &str, channels: usize, sensors: usize, stages: StageSet) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "[site]\nname = \"{name}\"\n\n[site.reference]\ngravity = {GRAVITY:?}\n\
         field_nt = {FIELD_NT:?}\ndip_deg = {DIP_DEG:?}\n\n[source]\ntype = \"ipc\"\n"
    );
    for c in 0..channels {
        let _ = writeln!(
            s,
            "[[channels]]\nid = {}\nsensor = \"sensors/BENCH-{:03}.toml\"\n",
            c + 1,
            c % sensors
        );
    }
    let detector = match stages {
        StageSet::None => return s,
        // The baseline field checks only: the stateful CUSUM detector has no numpy twin.
        StageSet::Checked => "detector = \"none\"",
        StageSet::Full => "",
    };
    let _ = writeln!(
        s,
        "[[stages]]\ntype = \"temperature\"\n\n[[stages]]\ntype = \"misalignment\"\n\n\
         [[stages]]\ntype = \"orientation\"\nnear_vertical_deg = {NEAR_VERTICAL_DEG:?}\n\n\
         [[stages]]\ntype = \"deviation\"\n\n[[stages]]\ntype = \"anomaly\"\n\
         gravity_tolerance = {GRAVITY_TOLERANCE:?}\nfield_tolerance_nt = {FIELD_TOLERANCE_NT:?}\n\
         dip_tolerance_deg = {DIP_TOLERANCE_DEG:?}\n{detector}"
    );
    s
}

/// `n` samples, channel slots in turn, one scan every `dt_s` seconds, random orientations,
/// temperatures in [-10, 50] C, noise, 2 % with vibration and 2 % with a magnetic
/// disturbance. `sensors[slot]` makes the raw signals of slot `slot`.
pub fn samples(rng: &mut Rng, sensors: &[SensorCalibration], n: usize, dt_s: f64) -> Raw {
    let channels = sensors.len();
    let mut raw = Raw::default();
    let gravity = Vec3::new(0.0, 0.0, GRAVITY);
    let (sd, cd) = DIP_DEG.to_radians().sin_cos();
    let field = Vec3::new(FIELD_NT * cd, 0.0, FIELD_NT * sd);
    for k in 0..n {
        let slot = k % channels;
        let o = Orientation::from_deg(
            rng.uniform(0.0, 360.0),
            rng.uniform(0.0, 180.0),
            rng.uniform(0.0, 360.0),
        );
        let r = o.fixed_to_body();
        let mut g = r * gravity + normal3(rng, 2e-4);
        let mut t = r * field + normal3(rng, 30.0);
        if rng.unit() < 0.02 {
            g += normal3(rng, 0.01);
        }
        if rng.unit() < 0.02 {
            t += normal3(rng, 800.0);
        }
        let temp_c = rng.uniform(-10.0, 50.0);
        let s = &sensors[slot];
        let forward = |t: &Option<TriadCalibration>, v: &Vec3| {
            t.as_ref()
                .map_or(Vec3::repeat(f64::NAN), |t| t.forward_at(v, temp_c))
        };
        let ua = forward(&s.accelerometer, &g);
        let um = forward(&s.magnetometer, &t);
        let scan = k / channels;
        raw.slot.push(slot as u32);
        raw.channel.push(slot as u32 + 1);
        raw.seq.push(scan as u64);
        raw.t_s.push(scan as f64 * dt_s);
        raw.temp_c.push(temp_c);
        for i in 0..3 {
            raw.accel[i].push(ua[i]);
            raw.mag[i].push(um[i]);
        }
        raw.true_zenith_deg.push(o.zenith_rad.to_degrees());
    }
    raw
}

impl Workload {
    /// Writes `sensors` sensor files and a site of `channels` channels into `dir`, and
    /// makes `n` samples (one scan of every channel every `dt_s`) from the calibration as
    /// the site loaded it, so that the TOML round trip cannot differ. The same seed gives
    /// the same sensors, whatever the channel count.
    #[allow(clippy::too_many_arguments)]
    pub fn create(
        dir: &Path,
        name: &str,
        channels: usize,
        sensors: usize,
        stages: StageSet,
        n: usize,
        dt_s: f64,
        seed: u64,
    ) -> Result<Workload, WorkloadError> {
        let io = |path: &Path, e: std::io::Error| WorkloadError::Io {
            path: path.to_owned(),
            reason: e.to_string(),
        };
        let mut rng = Rng::new(seed);
        let sensors_dir = dir.join("sensors");
        std::fs::create_dir_all(&sensors_dir).map_err(|e| io(&sensors_dir, e))?;
        let sensors = sensors.clamp(1, channels.max(1));
        for c in 0..sensors {
            let doc = SensorDocument {
                calibration: sensor(&mut rng, c),
                fit: Default::default(),
            };
            let path = sensors_dir.join(format!("BENCH-{c:03}.toml"));
            std::fs::write(&path, sensor_file::to_toml(&doc)).map_err(|e| io(&path, e))?;
        }
        let site_path = dir.join("site.toml");
        std::fs::write(&site_path, site_toml(name, channels, sensors, stages))
            .map_err(|e| io(&site_path, e))?;
        let site = Site::load(&site_path)?;
        let loaded: Vec<SensorCalibration> = site
            .context
            .channels
            .iter()
            .map(|c| c.sensor.clone())
            .collect();
        let raw = samples(&mut rng, &loaded, n, dt_s);
        Ok(Workload {
            site_path,
            site,
            raw,
        })
    }

    /// The exchange with `scripts/bench_numpy.py`: plain little-endian arrays and a JSON
    /// header (the script's docstring describes them).
    pub fn write_numpy_exchange(&self, dir: &Path) -> Result<(), WorkloadError> {
        Self::write_numpy_exchange_of(&self.site, &self.raw, dir)
    }

    /// The exchange files of `raw` on `site`.
    pub fn write_numpy_exchange_of(
        site: &Site,
        raw: &Raw,
        dir: &Path,
    ) -> Result<(), WorkloadError> {
        let write = |name: &str, bytes: Vec<u8>| {
            let path = dir.join(name);
            std::fs::write(&path, bytes).map_err(|e| WorkloadError::Io {
                path,
                reason: e.to_string(),
            })
        };
        write(
            "slot.u32",
            raw.slot.iter().flat_map(|s| s.to_le_bytes()).collect(),
        )?;
        let columns: [&[f64]; 7] = [
            &raw.temp_c,
            &raw.accel[0],
            &raw.accel[1],
            &raw.accel[2],
            &raw.mag[0],
            &raw.mag[1],
            &raw.mag[2],
        ];
        write("raw.f64", f64_bytes(&columns))?;
        write("params.f64", f64_bytes(&[&channel_params(site)?]))?;
        let meta = format!(
            "{{\"samples\": {}, \"channels\": {}, \"param_columns\": 61, \
             \"gravity\": {GRAVITY:?}, \"field_nt\": {FIELD_NT:?}, \"dip_deg\": {DIP_DEG:?}, \
             \"gravity_tolerance\": {GRAVITY_TOLERANCE:?}, \
             \"field_tolerance_nt\": {FIELD_TOLERANCE_NT:?}, \
             \"dip_tolerance_deg\": {DIP_TOLERANCE_DEG:?}, \
             \"near_vertical_deg\": {NEAR_VERTICAL_DEG:?}}}\n",
            raw.len(),
            site.context.channels.len()
        );
        write("meta.json", meta.into_bytes())
    }
}

/// Columns one after the other, little-endian.
pub(crate) fn f64_bytes(cols: &[&[f64]]) -> Vec<u8> {
    cols.iter()
        .flat_map(|c| c.iter().flat_map(|v| v.to_le_bytes()))
        .collect()
}

/// Per channel, 61 numbers (the calibration as the site loaded it): for the
/// accelerometer, then the magnetometer, 28 each: reference_c, offset[3], temperature
/// offset [o1, o2] per axis (6), temperature scale [s1, s2] per axis (6), matrix
/// row-major (9), hard_iron[3] (0 for the accelerometer); then deviation A..E.
pub(crate) fn channel_params(site: &Site) -> Result<Vec<f64>, WorkloadError> {
    let mut p = Vec::new();
    for c in &site.context.channels {
        let missing = |what: &str| WorkloadError::NotBenchSensor {
            path: PathBuf::from(&c.sensor_path),
            what: what.to_string(),
        };
        for t in [&c.sensor.accelerometer, &c.sensor.magnetometer] {
            let t = t.as_ref().ok_or_else(|| missing("a triad"))?;
            let temp = t
                .temperature
                .as_ref()
                .ok_or_else(|| missing("temperature coefficients"))?;
            p.push(temp.reference_c);
            p.extend_from_slice(&t.offset);
            p.extend(temp.offset.iter().flatten());
            p.extend(temp.scale.iter().flatten());
            p.extend(t.matrix.iter().flatten());
            p.extend_from_slice(&t.hard_iron.unwrap_or([0.0; 3]));
        }
        let m = c
            .sensor
            .magnetometer
            .as_ref()
            .ok_or_else(|| missing("a magnetometer"))?;
        p.extend_from_slice(&m.deviation.ok_or_else(|| missing("a deviation curve"))?);
    }
    Ok(p)
}

#[derive(Debug, thiserror::Error)]
pub enum WorkloadError {
    #[error("{path}: {reason}")]
    Io { path: PathBuf, reason: String },
    #[error(transparent)]
    Site(#[from] SiteError),
    #[error("{path}: the numpy twin needs {what} in every sensor file")]
    NotBenchSensor { path: PathBuf, what: String },
}
