//! Measures the anomaly stage's detection performance on simulated episodes, against the
//! baseline per-sample tolerance checks (|T| within 300 nT, dip within 0.45 deg of the site
//! reference), and prints the figures:
//!
//! ```sh
//! cargo run --release --example anomaly_performance
//! ```
//!
//! Optional arguments: `--quiet-channel-days N` (default 300) and `--episodes N` (per
//! family, default 2000). Everything is deterministic (fixed seeds).
//!
//! What is simulated: sensors with random calibration errors (offsets, gains, misalignments,
//! hard iron; the sensor file holds the truth), fluxgate noise 1 nT and accelerometer noise
//! 10 micro-g per axis, 10 Hz, random attitudes (zenith 5..175 deg) that drift slowly in
//! tilt (up to 0.1 deg over a run; the structures do not turn). Half of the channels have
//! an installation azimuth, surveyed with an error of up to 1 deg. Two episode families:
//!
//! - `step/ramp`: dT of 50..2000 nT (log-uniform) in a random direction, a step (half of
//!   them) or a ramp of up to 60 s, held 150 s, then removed the same way;
//! - `crane`: a magnetic dipole (induced along the Earth field plus a random permanent part)
//!   that drives past on a straight track 8..25 m from the sensor at 0.5..1.5 m/s, parks at
//!   the closest point for 150 s (where |dT| is 50..2000 nT) and drives on.
//!
//! Every sample goes through the real stages: misalignment -> orientation, then two anomaly
//! stages on copies of the same batch: the default configuration and `detector = "none"`
//! (the baseline checks alone).

use std::fmt::Write as _;
use std::path::Path;

use inclino::registry::Registry;
use inclino::sensor_file::{self, SensorDocument};
use inclino::sim::{self, ErrorRanges, Rng};
use inclino::{Pipeline, Site};
use inclino_anomaly::{AnomalyConfig, AnomalyStage, arl};
use inclino_sdk::model::{Orientation, Vec3, wrap_180};
use inclino_sdk::{
    Batch, EventKind, Flag, InputColumns, RawInput, SensorCalibration, SiteContext, Stage,
    StagePlugin,
};

const F_NT: f64 = 50_945.0;
const DIP_DEG: f64 = 66.31;
const RATE_HZ: f64 = 10.0;
const DT_S: f64 = 1.0 / RATE_HZ;
const NOISE_MAG: f64 = 0.1; // counts at 0.1 count/nT: 1 nT
const NOISE_ACC: f64 = 2.5e-5; // V at 2.5 V/g: 10 micro-g
/// The anomaly "starts" when the injected |dT| first reaches this (10 sigma of one axis).
const START_NT: f64 = 10.0;
const HOLD: usize = 1500;
const CHANNELS: usize = 100;
const SAMPLES_PER_DAY: usize = 864_000;
const BINS: [f64; 6] = [50.0, 100.0, 200.0, 500.0, 1000.0, 2000.0 + 1e-9];
const SMALL_BINS: [f64; 5] = [3.0, 5.0, 10.0, 20.0, 30.0 + 1e-9];

fn sensor(rng: &mut Rng) -> SensorCalibration {
    let ranges = ErrorRanges {
        temp_offset: [0.0; 2],
        temp_scale: [0.0; 2],
        ..ErrorRanges::default()
    };
    let mut s = sim::random_sensor(rng, F_NT, &ranges);
    for t in [&mut s.accelerometer, &mut s.magnetometer] {
        t.as_mut().unwrap().temperature = None;
    }
    s
}

/// Writes the sensor files once, under `dir/sensors/`.
fn write_sensors(dir: &Path, sensors: &[SensorCalibration]) {
    std::fs::create_dir_all(dir.join("sensors")).unwrap();
    for (i, s) in sensors.iter().enumerate() {
        let doc = SensorDocument {
            calibration: s.clone(),
            fit: Default::default(),
        };
        let path = dir.join(format!("sensors/S{i:04}.toml"));
        std::fs::write(&path, sensor_file::to_toml(&doc)).unwrap();
    }
}

/// A site `name` of the first `channels` sensors, installation azimuths where given.
fn site(dir: &Path, name: &str, azimuths: &[Option<f64>]) -> Site {
    let mut text = format!(
        "[site]\nname = \"anomaly-performance\"\n\n[site.reference]\nfield_nt = {F_NT:?}\n\
         dip_deg = {DIP_DEG:?}\ndeclination_deg = 7.9\n\n"
    );
    for (i, a) in azimuths.iter().enumerate() {
        let _ = writeln!(
            text,
            "[[channels]]\nid = {}\nsensor = \"sensors/S{i:04}.toml\"",
            i + 1
        );
        if let Some(a) = a {
            let _ = writeln!(text, "installation_azimuth_deg = {a:?}");
        }
    }
    text += "\n[[stages]]\ntype = \"misalignment\"\n\n[[stages]]\ntype = \"orientation\"\n";
    let path = dir.join(format!("site-{name}.toml"));
    std::fs::write(&path, text).unwrap();
    Site::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

fn unit_vector(rng: &mut Rng) -> [f64; 3] {
    let z = rng.uniform(-1.0, 1.0);
    let a = rng.uniform(0.0, std::f64::consts::TAU);
    let r = (1.0 - z * z).sqrt();
    [r * a.cos(), r * a.sin(), z]
}

fn norm(v: [f64; 3]) -> f64 {
    v[0].hypot(v[1]).hypot(v[2])
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

#[derive(Clone, Copy, PartialEq)]
enum Family {
    StepRamp,
    Crane,
    /// Steps of 3..30 nT: a few sigma, where the delay is not one sample.
    SmallStep,
}

impl Family {
    fn bins(self) -> &'static [f64] {
        match self {
            Family::SmallStep => &SMALL_BINS,
            _ => &BINS,
        }
    }
}

/// One channel's run: attitude, its drift, and the anomaly.
#[derive(Clone)]
struct Episode {
    family: Family,
    amplitude: f64,
    azimuth_deg: f64,
    zenith_deg: f64,
    sighting_deg: f64,
    drift_zenith_deg: f64,
    drift_sighting_deg: f64,
    length: usize,
    t0: usize,
    // step/ramp
    direction: [f64; 3],
    ramp: usize,
    // crane: track closest point, direction, speed (m per sample), moment direction, scale
    closest: [f64; 3],
    track: [f64; 3],
    speed: f64,
    approach: usize,
    moment: [f64; 3],
    scale: f64,
}

const TRACK_M: f64 = 200.0;

fn dipole(moment: [f64; 3], dipole_at: [f64; 3]) -> [f64; 3] {
    // Field at the sensor (origin) of a dipole at `dipole_at`, up to mu0 / 4 pi.
    let rho = [-dipole_at[0], -dipole_at[1], -dipole_at[2]];
    let r = norm(rho);
    let u = rho.map(|x| x / r);
    let mu: f64 = (0..3).map(|i| moment[i] * u[i]).sum();
    let r3 = r * r * r;
    std::array::from_fn(|i| (3.0 * mu * u[i] - moment[i]) / r3)
}

impl Episode {
    fn random(rng: &mut Rng, family: Family) -> Episode {
        let bins = family.bins();
        let (lo, hi) = (bins[0], bins[bins.len() - 1]);
        let amplitude = (lo.ln() + rng.unit() * (hi.ln() - lo.ln())).exp();
        let t0 = 1200 + (rng.unit() * 600.0) as usize;
        let mut e = Episode {
            family,
            amplitude,
            azimuth_deg: rng.uniform(0.0, 360.0),
            zenith_deg: rng.uniform(5.0, 175.0),
            sighting_deg: rng.uniform(0.0, 360.0),
            drift_zenith_deg: rng.uniform(-0.1, 0.1),
            drift_sighting_deg: rng.uniform(-0.1, 0.1),
            length: 0,
            t0,
            direction: unit_vector(rng),
            ramp: 0,
            closest: [0.0; 3],
            track: [0.0; 3],
            speed: 0.0,
            approach: 0,
            moment: [0.0; 3],
            scale: 1.0,
        };
        match family {
            Family::SmallStep => {
                e.length = t0 + HOLD + 900;
            }
            Family::StepRamp => {
                e.ramp = if rng.unit() < 0.5 {
                    0
                } else {
                    (rng.unit() * 600.0) as usize
                };
                e.length = t0 + 2 * e.ramp + HOLD + 900;
            }
            Family::Crane => {
                let heading = rng.uniform(0.0, std::f64::consts::TAU);
                let d = rng.uniform(8.0, 25.0);
                e.track = [heading.cos(), heading.sin(), 0.0];
                e.closest = [
                    -heading.sin() * d,
                    heading.cos() * d,
                    rng.uniform(-8.0, 2.0),
                ];
                e.speed = rng.uniform(0.5, 1.5) * DT_S;
                e.approach = (TRACK_M / e.speed) as usize;
                let (s, c) = DIP_DEG.to_radians().sin_cos();
                let p = unit_vector(rng);
                let m = [c + 0.6 * p[0], 0.6 * p[1], s + 0.6 * p[2]];
                let mn = norm(m);
                e.moment = m.map(|x| x / mn);
                e.scale = amplitude / norm(dipole(e.moment, e.closest));
                e.length = t0 + 2 * e.approach + HOLD + 900;
            }
        }
        e
    }

    fn orientation(&self, k: usize) -> Orientation {
        let f = k as f64 / self.length as f64;
        Orientation::from_deg(
            self.azimuth_deg,
            self.zenith_deg + f * self.drift_zenith_deg,
            self.sighting_deg + f * self.drift_sighting_deg,
        )
    }

    /// The injected anomaly, fixed frame, nT.
    fn dt(&self, k: usize) -> [f64; 3] {
        if k < self.t0 {
            return [0.0; 3];
        }
        let j = k - self.t0;
        match self.family {
            Family::StepRamp | Family::SmallStep => {
                let r = self.ramp;
                let level = if j < r {
                    j as f64 / r as f64
                } else if j < r + HOLD {
                    1.0
                } else if j < 2 * r + HOLD {
                    1.0 - (j - r - HOLD) as f64 / r.max(1) as f64
                } else {
                    0.0
                };
                self.direction.map(|x| x * self.amplitude * level)
            }
            Family::Crane => {
                let a = self.approach;
                let s = if j < a {
                    -TRACK_M + j as f64 * self.speed
                } else if j < a + HOLD {
                    0.0
                } else if j < 2 * a + HOLD {
                    (j - a - HOLD) as f64 * self.speed
                } else {
                    return [0.0; 3];
                };
                let at = std::array::from_fn(|i| self.closest[i] + s * self.track[i]);
                // The field fades out over the outer half of the track, so that an episode
                // begins and ends at exactly zero (a simulation device: a real crane 200 m
                // away still leaves a nT or so).
                let fade = ((s.abs() - TRACK_M / 2.0) / (TRACK_M / 2.0)).clamp(0.0, 1.0);
                let w = (fade * std::f64::consts::FRAC_PI_2).cos().powi(2);
                dipole(self.moment, at).map(|x| x * self.scale * w)
            }
        }
    }

    /// The held (stationary) part: [start, end) samples.
    fn hold(&self) -> (usize, usize) {
        let lead = match self.family {
            Family::StepRamp | Family::SmallStep => self.ramp,
            Family::Crane => self.approach,
        };
        (self.t0 + lead, self.t0 + lead + HOLD)
    }
}

/// Noise-free raw signals: accelerometer, magnetometer.
type Signals = ([f64; 3], [f64; 3]);

fn exact_raw(s: &SensorCalibration, o: &Orientation, dt: [f64; 3]) -> Signals {
    let (g, t) = sim::body_vectors(o, 1.0, F_NT, DIP_DEG);
    let t = t + o.to_body(&Vec3::from(dt));
    let a = s.accelerometer.as_ref().unwrap().forward(&g);
    let m = s.magnetometer.as_ref().unwrap().forward(&t);
    ([a[0], a[1], a[2]], [m[0], m[1], m[2]])
}

/// Standard normal deviates from `sim::Rng`, both of each Box-Muller pair (twice as fast
/// as `Rng::normal`, which keeps one).
struct Normals {
    rng: Rng,
    spare: Option<f64>,
}

impl Normals {
    fn new(seed: u64) -> Self {
        Self {
            rng: Rng::new(seed),
            spare: None,
        }
    }

    fn next(&mut self) -> f64 {
        if let Some(x) = self.spare.take() {
            return x;
        }
        let u1 = self.rng.unit().max(f64::MIN_POSITIVE);
        let u2 = self.rng.unit();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        self.spare = Some(r * s);
        r * c
    }
}

fn raw(slot: usize, k: usize, exact: &Signals, rng: &mut Normals) -> RawInput {
    let noisy = |u: &[f64; 3], sigma: f64, rng: &mut Normals| u.map(|x| x + sigma * rng.next());
    RawInput {
        slot: slot as u32,
        channel: slot as u32 + 1,
        seq: k as u64,
        t_s: k as f64 * DT_S,
        temp_c: 20.0,
        accel: noisy(&exact.0, NOISE_ACC, rng),
        mag: noisy(&exact.1, NOISE_MAG, rng),
        gyro: [f64::NAN; 3],
        flags: 0,
    }
}

fn context(site: &Site) -> SiteContext {
    SiteContext {
        inputs: InputColumns {
            magnetometer: true,
            gyro: false,
            temperature: false,
        },
        ..site.context.clone()
    }
}

fn anomaly_stage(site: &Site, config: AnomalyConfig) -> Box<dyn Stage> {
    AnomalyStage::build(config, &context(site)).expect("anomaly stage builds")
}

fn baseline_config() -> AnomalyConfig {
    AnomalyConfig {
        detector: "none".into(),
        ..AnomalyConfig::default()
    }
}

/// What one episode gave.
#[derive(Clone, Default)]
struct EpisodeResult {
    amplitude: f64,
    has_reference: bool,
    /// First sample with any anomaly, first with |dT| >= START_NT, last with it, last
    /// with |dT| >= 1 nT (about one sigma: gone after it).
    first_nonzero: usize,
    start: usize,
    last_start: usize,
    gone: usize,
    last_nonzero: usize,
    hold: (usize, usize),
    redetections: usize,
    // detector
    false_onsets: usize,
    onset: Option<usize>,
    cleared: Option<usize>,
    onsets: usize,
    /// |error| nT and relative, of estimates made over the held part, and of the others.
    estimate_errors: Vec<f64>,
    estimate_rel_errors: Vec<f64>,
    moving_errors: Vec<f64>,
    /// The last reported estimate (while the anomaly is active).
    reported: Option<[f64; 3]>,
    // baseline
    base_false: usize,
    base_first: Option<usize>,
    base_last_flag: Option<usize>,
}

#[derive(Default)]
struct AzimuthErrors {
    /// Every 5th anomalous sample with an azimuth: |error| with the stage, without.
    with: Vec<f64>,
    without: Vec<f64>,
    /// The same, samples flagged `anomaly_corrected` only.
    with_corrected: Vec<f64>,
    without_corrected: Vec<f64>,
    /// Held part only (stationary anomaly).
    with_hold: Vec<f64>,
    without_hold: Vec<f64>,
    /// |reported estimate - dT| at corrected samples of the stationary part, nT.
    reported_hold: Vec<f64>,
    anomalous: usize,
    corrected: usize,
}

impl AzimuthErrors {
    fn merge(&mut self, a: AzimuthErrors) {
        self.with.extend(a.with);
        self.without.extend(a.without);
        self.with_corrected.extend(a.with_corrected);
        self.without_corrected.extend(a.without_corrected);
        self.with_hold.extend(a.with_hold);
        self.without_hold.extend(a.without_hold);
        self.reported_hold.extend(a.reported_hold);
        self.anomalous += a.anomalous;
        self.corrected += a.corrected;
    }
}

/// Runs `episodes` (one per channel slot, `CHANNELS` at a time) and returns their results.
///
/// Long: the example's whole program, read top to bottom as a worked example.
fn run_episodes(
    site: &Site,
    sensors: &[SensorCalibration],
    reference_error_deg: &[f64],
    episodes: &[Episode],
    seed: u64,
    az: &mut AzimuthErrors,
) -> Vec<EpisodeResult> {
    let inputs = context(site).inputs;
    let registry = Registry::builtin();
    let mut rng = Normals::new(seed);
    let mut results = Vec::new();
    for chunk in episodes.chunks(CHANNELS) {
        let mut front = Pipeline::build(site, inputs, &registry).expect("stages build");
        let mut stage = anomaly_stage(site, AnomalyConfig::default());
        let mut base = anomaly_stage(site, baseline_config());
        let mut res: Vec<EpisodeResult> = chunk
            .iter()
            .enumerate()
            .map(|(c, e)| {
                let mut first_nonzero = usize::MAX;
                let mut start = usize::MAX;
                let (mut last_start, mut gone, mut last_nonzero) = (0, 0, 0);
                for k in e.t0..e.length {
                    let n = norm(e.dt(k));
                    if n > 0.0 {
                        first_nonzero = first_nonzero.min(k);
                        last_nonzero = k;
                    }
                    if n >= 1.0 {
                        gone = k + 1;
                    }
                    if n >= START_NT {
                        start = start.min(k);
                        last_start = k;
                    }
                }
                // A step starts at the step (a small one may never reach START_NT).
                if e.family != Family::Crane && e.ramp == 0 {
                    start = first_nonzero;
                    last_start = last_nonzero;
                }
                EpisodeResult {
                    amplitude: e.amplitude,
                    has_reference: reference_error_deg[c].is_finite(),
                    first_nonzero,
                    start,
                    last_start,
                    gone,
                    last_nonzero,
                    hold: e.hold(),
                    ..Default::default()
                }
            })
            .collect();
        let length = chunk.iter().map(|e| e.length).max().unwrap();
        let mut batch = Batch::with_capacity(CHANNELS * 8);
        let mut copy = Batch::with_capacity(CHANNELS * 8);
        let mut process = |batch: &mut Batch, res: &mut [EpisodeResult], az: &mut AzimuthErrors| {
            front.process(batch).unwrap();
            copy.clone_from(batch);
            base.process(&mut copy).unwrap();
            stage.process(batch).unwrap();
            // Events in sample order, handled with their sample.
            let mut next_event = 0;
            for i in 0..batch.len() {
                while let Some(ev) = batch.events.get(next_event)
                    && ev.channel == batch.channel[i]
                    && ev.seq == batch.seq[i]
                {
                    next_event += 1;
                    let c = ev.channel as usize - 1;
                    let k = ev.seq as usize;
                    let r = &mut res[c];
                    match ev.kind {
                        EventKind::AnomalyOnset => {
                            r.reported = None;
                            r.onsets += 1;
                            // Before the anomaly or after it is exactly zero again: false.
                            if k < r.first_nonzero || k > r.last_nonzero {
                                r.false_onsets += 1;
                            } else if r.onset.is_none() && k <= r.last_start {
                                r.onset = Some(k);
                            } else {
                                r.redetections += 1;
                            }
                        }
                        EventKind::AnomalyCleared => {
                            r.reported = None;
                            if k > r.last_start && r.cleared.is_none() {
                                r.cleared = Some(k);
                            }
                        }
                        EventKind::AnomalyEstimate => {
                            let truth = chunk[c].dt(k);
                            let reported = [ev.values[0], ev.values[1], ev.values[2]];
                            r.reported = Some(reported);
                            let err = norm(sub(reported, truth));
                            // Held part: the whole window of the estimate (the samples up to
                            // and including this one) lies in it.
                            let window = AnomalyConfig::default().estimate_window;
                            if k + 1 >= r.hold.0 + window && k < r.hold.1 {
                                r.estimate_errors.push(err);
                                r.estimate_rel_errors.push(err / norm(truth).max(1.0));
                            } else {
                                r.moving_errors.push(err);
                            }
                        }
                        _ => {}
                    }
                }
                let c = batch.slot[i] as usize;
                let k = batch.seq[i] as usize;
                let e = &chunk[c];
                let r = &mut res[c];
                let base_flag = Flag::ANOMALY.is_set(copy.flags[i]);
                if base_flag {
                    if k < r.first_nonzero {
                        // Count onsets of the baseline: a flagged sample after an unflagged one.
                        if r.base_last_flag != Some(k.wrapping_sub(1)) {
                            r.base_false += 1;
                        }
                    } else if r.base_first.is_none() && k <= r.last_start {
                        r.base_first = Some(k);
                    }
                    r.base_last_flag = Some(k);
                }
                let significant = if e.family != Family::Crane && e.ramp == 0 {
                    f64::MIN_POSITIVE
                } else {
                    START_NT
                };
                if k >= r.start && k <= r.last_start && norm(e.dt(k)) >= significant {
                    let with = batch.results.azimuth_deg[i];
                    let without = copy.results.azimuth_deg[i];
                    if with.is_finite() && r.has_reference {
                        let truth = e.azimuth_deg;
                        let ew = wrap_180(with - truth).abs();
                        let eo = wrap_180(without - truth).abs();
                        let corrected = Flag::ANOMALY_CORRECTED.is_set(batch.flags[i]);
                        az.anomalous += 1;
                        az.corrected += corrected as usize;
                        if k.is_multiple_of(5) {
                            az.with.push(ew);
                            az.without.push(eo);
                            if corrected {
                                az.with_corrected.push(ew);
                                az.without_corrected.push(eo);
                            }
                            let (h0, h1) = e.hold();
                            if (h0..h1).contains(&k) {
                                az.with_hold.push(ew);
                                az.without_hold.push(eo);
                                if let (true, Some(est)) = (corrected, r.reported) {
                                    az.reported_hold.push(norm(sub(est, e.dt(k))));
                                }
                            }
                        }
                    }
                }
            }
            batch.clear();
        };
        let mut cache: Vec<(usize, Signals)> =
            vec![(usize::MAX, ([0.0; 3], [0.0; 3])); chunk.len()];
        for k in 0..length {
            for (c, e) in chunk.iter().enumerate() {
                if k >= e.length {
                    continue;
                }
                // The attitude drifts slowly: the forward model is refreshed every 10 samples
                // (0.1 deg over a run is 2e-4 deg per 10 samples), the anomaly every sample.
                let dt = e.dt(k);
                let exact = if dt == [0.0; 3] && cache[c].0 != usize::MAX && k - cache[c].0 < 10 {
                    cache[c].1
                } else {
                    let x = exact_raw(&sensors[c], &e.orientation(k), dt);
                    if dt == [0.0; 3] {
                        cache[c] = (k, x);
                    }
                    x
                };
                batch.push(&raw(c, k, &exact, &mut rng));
            }
            if batch.len() >= CHANNELS * 7 {
                process(&mut batch, &mut res, az);
            }
        }
        process(&mut batch, &mut res, az);
        results.extend(res);
    }
    results
}

/// Quiet data: every channel of `site` at its attitude for `samples`. Per configuration:
/// onset events on channels with and without an azimuth reference, and onsets of the
/// `anomaly` flag (a flagged sample after an unflagged one), which the baseline has too.
fn run_quiet(
    site: &Site,
    sensors: &[SensorCalibration],
    attitudes: &[Episode],
    configs: &[AnomalyConfig],
    samples: usize,
    seed: u64,
) -> Vec<[usize; 3]> {
    let inputs = context(site).inputs;
    let mut front = Pipeline::build(site, inputs, &Registry::builtin()).expect("stages build");
    let mut stages: Vec<Box<dyn Stage>> = configs
        .iter()
        .map(|c| anomaly_stage(site, c.clone()))
        .collect();
    let with_reference: Vec<bool> = site
        .context
        .channels
        .iter()
        .map(|c| c.installation_azimuth_deg.is_some())
        .collect();
    let n = attitudes.len();
    let mut counts = vec![[0usize; 3]; configs.len()];
    let mut last_flag = vec![vec![false; n]; configs.len()];
    let mut rng = Normals::new(seed);
    let mut batch = Batch::with_capacity(n * 16);
    let mut copy = Batch::with_capacity(n * 16);
    let mut exact = vec![([0.0; 3], [0.0; 3]); n];
    for k in 0..samples {
        for c in 0..n {
            // The tilt drifts by at most 0.1 deg a run: refreshed every 100 samples.
            if k % 100 == 0 {
                exact[c] = exact_raw(&sensors[c], &attitudes[c].orientation(k), [0.0; 3]);
            }
            batch.push(&raw(c, k, &exact[c], &mut rng));
        }
        if batch.len() >= n * 15 || k + 1 == samples {
            front.process(&mut batch).unwrap();
            let last = stages.len() - 1;
            for (j, s) in stages.iter_mut().enumerate() {
                // The last configuration works on the batch itself.
                let copy = if j == last {
                    &mut batch
                } else {
                    copy.clone_from(&batch);
                    &mut copy
                };
                s.process(copy).unwrap();
                for ev in &copy.events {
                    if ev.kind == EventKind::AnomalyOnset {
                        let c = ev.channel as usize - 1;
                        counts[j][if with_reference[c] { 0 } else { 1 }] += 1;
                    }
                }
                for i in 0..copy.len() {
                    let c = copy.slot[i] as usize;
                    let f = Flag::ANOMALY.is_set(copy.flags[i]);
                    if f && !last_flag[j][c] {
                        counts[j][2] += 1;
                    }
                    last_flag[j][c] = f;
                }
            }
            batch.clear();
        }
    }
    counts
}

/// Exact (Garwood) 95 % confidence interval of a Poisson mean from `n` events.
fn poisson_interval(n: usize) -> (f64, f64) {
    // P(X <= m; lambda).
    let cdf = |lambda: f64, m: usize| {
        let mut term = (-lambda).exp();
        let mut sum = term;
        for i in 1..=m {
            term *= lambda / i as f64;
            sum += term;
        }
        sum
    };
    // The lambda at which P(X <= m) = target (it decreases with lambda), by bisection.
    let solve = |target: f64, m: usize| {
        let (mut lo, mut hi) = (0.0, 10.0 + 10.0 * m as f64);
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if cdf(mid, m) > target {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        0.5 * (lo + hi)
    };
    let upper = solve(0.025, n);
    let lower = if n == 0 { 0.0 } else { solve(0.975, n - 1) };
    (lower, upper)
}

fn percentile(xs: &mut [f64], p: f64) -> f64 {
    if xs.is_empty() {
        return f64::NAN;
    }
    xs.sort_by(|a, b| a.total_cmp(b));
    let i = ((xs.len() - 1) as f64 * p).round() as usize;
    xs[i]
}

fn med_p95(xs: &[f64]) -> (f64, f64, usize) {
    let mut v = xs.to_vec();
    (percentile(&mut v, 0.5), percentile(&mut v, 0.95), v.len())
}

fn arg(name: &str, default: usize) -> usize {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .map(|v| v.parse().expect("a number"))
        .unwrap_or(default)
}

// Long: the example's whole program, read top to bottom as a worked example.
fn main() {
    let started = std::time::Instant::now();
    let quiet_days = arg("--quiet-channel-days", 300);
    let per_family = arg("--episodes", 2000);
    println!("inclino anomaly stage: detection performance on simulated data");
    println!(
        "command: cargo run --release --example anomaly_performance -- --quiet-channel-days {quiet_days} --episodes {per_family}"
    );
    let d = AnomalyConfig::default();
    println!(
        "detector defaults: reference = \"{}\" ({} samples), k = {}, h = {}, end {} samples within {} sigma, \
         window {}, change {} nT",
        d.reference,
        d.reference_samples,
        d.cusum_k,
        d.cusum_h,
        d.end_samples,
        d.end_z,
        d.estimate_window,
        d.estimate_change_nt
    );
    println!(
        "noise: fluxgate 1 nT, accelerometer 10 micro-g per axis; 10 Hz; |T| {F_NT} nT, dip {DIP_DEG} deg\n"
    );

    let dir = tempfile::tempdir().expect("a temp dir");
    let mut rng = Rng::new(2026);
    let sensors: Vec<SensorCalibration> = (0..CHANNELS).map(|_| sensor(&mut rng)).collect();
    write_sensors(dir.path(), &sensors);

    // ---- False alarms on quiet data -------------------------------------------------
    let k = d.cusum_k;
    println!("== false alarms on quiet data ==");
    let n_ref = d.reference_samples;
    let predict = |h: f64, pairs: usize| {
        (
            arl::false_alarms_per_day(k, h, 2 * pairs, RATE_HZ),
            arl::false_alarms_per_day_learned(k, h, pairs, RATE_HZ, n_ref),
        )
    };
    let (p6, l6) = predict(d.cusum_h, 3);
    let (p4, l4) = predict(d.cusum_h, 2);
    println!(
        "predicted at the default h = {} (Siegmund ARL, Gaussian noise): with an azimuth reference \
         (|T|, dip, east: 6 one-sided CUSUMs) {p6:.4} per channel-day for a known reference, {l6:.4} \
         with it learned from {n_ref} samples; without (4) {p4:.4}, learned {l4:.4}",
        d.cusum_h
    );
    // Fifty channels at random attitudes, every other one with its installation azimuth.
    let quiet_channels = 50usize;
    let mut arng = Rng::new(7);
    let attitudes: Vec<Episode> = (0..quiet_channels)
        .map(|_| {
            let mut e = Episode::random(&mut arng, Family::StepRamp);
            e.t0 = usize::MAX;
            e
        })
        .collect();
    let quiet_az: Vec<Option<f64>> = attitudes
        .iter()
        .enumerate()
        .map(|(c, e)| (c % 2 == 0).then_some(e.azimuth_deg))
        .collect();
    let qsite = site(dir.path(), "quiet", &quiet_az);
    let quiet_sensors = &sensors[..quiet_channels];
    let quiet = |configs: &[AnomalyConfig], samples_per_channel: usize, seed: u64| {
        // Two threads, each its own channel-runs (each re-learns its reference).
        let per_thread = samples_per_channel / 2;
        let mut attitudes = attitudes.clone();
        for e in &mut attitudes {
            e.length = per_thread;
        }
        let counts: Vec<Vec<[usize; 3]>> = std::thread::scope(|s| {
            let handles: Vec<_> = (0..2)
                .map(|t| {
                    let (site, attitudes) = (&qsite, &attitudes);
                    s.spawn(move || {
                        run_quiet(
                            site,
                            quiet_sensors,
                            attitudes,
                            configs,
                            per_thread,
                            seed + t,
                        )
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap()).collect()
        });
        let mut total = vec![[0usize; 3]; configs.len()];
        for c in &counts {
            for (t, x) in total.iter_mut().zip(c) {
                for i in 0..3 {
                    t[i] += x[i];
                }
            }
        }
        let learning = 2 * d.reference_samples as usize;
        let watched_days =
            (quiet_channels * (2 * per_thread - learning)) as f64 / SAMPLES_PER_DAY as f64;
        (total, watched_days)
    };
    // Low thresholds first, where alarms are frequent enough to check the prediction.
    let low = [3.0, 4.0, 5.0];
    let mut configs: Vec<AnomalyConfig> = low
        .iter()
        .map(|&h| AnomalyConfig {
            cusum_h: h,
            ..AnomalyConfig::default()
        })
        .collect();
    configs.push(baseline_config());
    let (counts, days) = quiet(&configs, 12 * 36_000, 100);
    println!(
        "check of the prediction at low thresholds ({days:.1} channel-days watched, half with an \
         azimuth reference):"
    );
    let baseline_quiet = (counts[low.len()][2], days);
    for (h, c) in low.iter().zip(&counts) {
        let (p6, l6) = predict(*h, 3);
        let (p4, l4) = predict(*h, 2);
        println!(
            "  h = {h}: with reference {} alarms = {:.1}/channel-day (predicted {p6:.1} known, \
             {l6:.1} learned); without {} = {:.1}/channel-day (predicted {p4:.1}, {l4:.1})",
            c[0],
            c[0] as f64 / (days / 2.0),
            c[1],
            c[1] as f64 / (days / 2.0),
        );
    }
    let samples_per_channel = quiet_days * SAMPLES_PER_DAY / quiet_channels;
    let (counts, days) = quiet(&[AnomalyConfig::default()], samples_per_channel, 200);
    let total = counts[0][0] + counts[0][1];
    let (lo, hi) = poisson_interval(total);
    println!(
        "defaults: {total} false alarms ({} on channels with an azimuth reference) in {days:.1} \
         channel-days ({:.0} channel-hours, {} samples): {:.4} per channel-day, 95 % interval \
         [{:.4}, {:.4}]; predicted (learned reference) {:.4}",
        counts[0][0],
        days * 24.0,
        quiet_channels * samples_per_channel,
        total as f64 / days,
        lo / days,
        hi / days,
        0.5 * (l6 + l4)
    );
    println!(
        "baseline per-sample checks (on the {:.1} channel-days of the low-threshold check): {} flag \
         onsets: {:.4} per channel-day\n",
        baseline_quiet.1,
        baseline_quiet.0,
        baseline_quiet.0 as f64 / baseline_quiet.1
    );

    eprintln!(
        "[quiet data: done at {:.1} s]",
        started.elapsed().as_secs_f64()
    );

    // ---- Episodes -------------------------------------------------------------------
    let reference_error: Vec<f64> = (0..CHANNELS)
        .map(|c| {
            if c % 2 == 0 {
                rng.uniform(-1.0, 1.0)
            } else {
                f64::NAN
            }
        })
        .collect();
    println!(
        "episodes: channels with an installation azimuth (every other one) have it surveyed with \
         an error of up to 1 deg; azimuth errors are against the true azimuth\n"
    );
    for family in [Family::SmallStep, Family::StepRamp, Family::Crane] {
        let name = match family {
            Family::SmallStep => "small steps",
            Family::StepRamp => "step/ramp",
            Family::Crane => "crane",
        };
        let mut erng = Rng::new(match family {
            Family::StepRamp => 11,
            Family::Crane => 12,
            Family::SmallStep => 13,
        });
        let episodes: Vec<Episode> = (0..per_family)
            .map(|_| Episode::random(&mut erng, family))
            .collect();
        let by_chunk: Vec<(Site, &[Episode])> = episodes
            .chunks(CHANNELS)
            .enumerate()
            .map(|(n, chunk)| {
                let az: Vec<Option<f64>> = chunk
                    .iter()
                    .enumerate()
                    .map(|(c, e)| {
                        reference_error[c]
                            .is_finite()
                            .then(|| e.azimuth_deg + reference_error[c])
                    })
                    .collect();
                let site_name = format!("{}-{n}", name.replace('/', "-"));
                (site(dir.path(), &site_name, &az), chunk)
            })
            .collect();
        let (results, az) = std::thread::scope(|s| {
            let handles: Vec<_> = (0..2)
                .map(|t| {
                    let (by_chunk, sensors, reference_error) =
                        (&by_chunk, &sensors, &reference_error);
                    s.spawn(move || {
                        let mut az = AzimuthErrors::default();
                        let mut out = Vec::new();
                        for (n, (site, chunk)) in by_chunk.iter().enumerate() {
                            if n % 2 == t {
                                out.push((
                                    n,
                                    run_episodes(
                                        site,
                                        sensors,
                                        reference_error,
                                        chunk,
                                        1000 + n as u64,
                                        &mut az,
                                    ),
                                ));
                            }
                        }
                        (out, az)
                    })
                })
                .collect();
            let mut results = Vec::new();
            let mut az = AzimuthErrors::default();
            for h in handles {
                let (r, a) = h.join().unwrap();
                results.extend(r);
                az.merge(a);
            }
            results.sort_by_key(|(n, _)| *n);
            let results: Vec<EpisodeResult> = results.into_iter().flat_map(|(_, r)| r).collect();
            (results, az)
        });
        report(name, family, &results, &az);
        eprintln!("[{name}: done at {:.1} s]", started.elapsed().as_secs_f64());
    }
    println!("elapsed {:.1} s", started.elapsed().as_secs_f64());
}

// Long: the example's whole program, read top to bottom as a worked example.
fn report(name: &str, family: Family, results: &[EpisodeResult], az: &AzimuthErrors) {
    println!("== episodes: {name} ({} episodes) ==", results.len());
    let bins = family.bins();
    let from_start =
        |r: &EpisodeResult, at: Option<usize>| at.map(|k| k.saturating_sub(r.start) as f64);
    let med = |xs: Vec<f64>| med_p95(&xs).0;
    println!(
        "  {:>11} | {:>5} | {:>25} | {:>10} | {:>23}",
        "|dT| nT", "n", "detected cusum: ref / none", "baseline", "median delay cusum / base"
    );
    for b in 0..bins.len() - 1 {
        let in_bin: Vec<&EpisodeResult> = results
            .iter()
            .filter(|r| r.amplitude >= bins[b] && r.amplitude < bins[b + 1])
            .collect();
        let rate = |f: &dyn Fn(&EpisodeResult) -> bool, v: &[&EpisodeResult]| {
            100.0 * v.iter().filter(|r| f(r)).count() as f64 / v.len().max(1) as f64
        };
        let with_ref: Vec<&EpisodeResult> =
            in_bin.iter().copied().filter(|r| r.has_reference).collect();
        let without: Vec<&EpisodeResult> = in_bin
            .iter()
            .copied()
            .filter(|r| !r.has_reference)
            .collect();
        let d_cusum = med(in_bin
            .iter()
            .filter_map(|r| from_start(r, r.onset))
            .collect());
        let d_base = med(in_bin
            .iter()
            .filter_map(|r| from_start(r, r.base_first))
            .collect());
        println!(
            "  {:>5}-{:<5} | {:>5} | {:>10.1} % / {:>8.1} % | {:>8.1} % | {:>10} / {}",
            bins[b],
            bins[b + 1].round(),
            in_bin.len(),
            rate(&|r| r.onset.is_some(), &with_ref),
            rate(&|r| r.onset.is_some(), &without),
            rate(&|r| r.base_first.is_some(), &in_bin),
            d_cusum,
            d_base
        );
    }
    let delays = |pick: &dyn Fn(&EpisodeResult) -> Option<usize>,
                  origin: &dyn Fn(&EpisodeResult) -> usize| {
        results
            .iter()
            .filter_map(|r| pick(r).map(|k| k.saturating_sub(origin(r)) as f64))
            .collect::<Vec<f64>>()
    };
    let start_label = if family == Family::Crane || family == Family::StepRamp {
        format!("the first sample with |dT| >= {START_NT} nT (steps: the step)")
    } else {
        "the step".to_string()
    };
    for (label, pick) in [
        (
            "cusum",
            &(|r: &EpisodeResult| r.onset) as &dyn Fn(&EpisodeResult) -> Option<usize>,
        ),
        ("baseline", &|r: &EpisodeResult| r.base_first),
    ] {
        let (m, p, n) = med_p95(&delays(pick, &|r| r.start));
        let (fm, fp, _) = med_p95(&delays(pick, &|r| r.first_nonzero));
        if n == 0 {
            println!("  detection delay, {label}: nothing detected");
            continue;
        }
        println!(
            "  detection delay, {label} (n = {n}), from {start_label}: median {m} samples ({:.1} s), p95 {p} ({:.1} s); \
             from the first nonzero sample: median {fm} ({:.1} s), p95 {fp} ({:.1} s)",
            m * DT_S,
            p * DT_S,
            fm * DT_S,
            fp * DT_S
        );
    }
    let false_cusum: usize = results.iter().map(|r| r.false_onsets).sum();
    let false_base: usize = results.iter().map(|r| r.base_false).sum();
    let redetections: usize = results.iter().map(|r| r.redetections).sum();
    println!(
        "  false alarms outside the anomaly: cusum {false_cusum}, baseline {false_base}; cusum re-detections while \
         it lasted (ended and began again as seen): {redetections}"
    );
    let ends: Vec<f64> = results
        .iter()
        .filter_map(|r| r.cleared.map(|c| c as f64 - r.gone as f64))
        .collect();
    let detected = results.iter().filter(|r| r.onset.is_some()).count();
    let (m, p, n) = med_p95(&ends);
    println!(
        "  end: cleared in {n} of {detected} detected episodes; from the last sample with |dT| >= 1 nT: \
         median {m} samples ({:.1} s), p95 {p} ({:.1} s)",
        m * DT_S,
        p * DT_S
    );
    let flat = |f: &dyn Fn(&EpisodeResult) -> &Vec<f64>| -> Vec<f64> {
        results.iter().flat_map(|r| f(r).iter().copied()).collect()
    };
    let with_ref = results
        .iter()
        .filter(|r| r.has_reference && r.onset.is_some())
        .count();
    let held = results
        .iter()
        .filter(|r| !r.estimate_errors.is_empty())
        .count();
    let (m, p, n) = med_p95(&flat(&|r| &r.estimate_errors));
    let (rm, rp, _) = med_p95(&flat(&|r| &r.estimate_rel_errors));
    if n == 0 {
        println!(
            "  anomaly vector estimate events with their whole window in the stationary part: none \
             (the estimate held before it stayed within estimate_change_nt, so no new event)"
        );
    } else {
        println!(
            "  anomaly vector estimate, stationary part ({held} of {with_ref} detected episodes with an azimuth reference \
         held one there; {n} estimates): |error| median {m:.2} nT, p95 {p:.2} nT; relative median {:.2} %, p95 {:.2} %",
            100.0 * rm,
            100.0 * rp
        );
    }
    let (m, p, n) = med_p95(&flat(&|r| &r.moving_errors));
    if n > 0 {
        println!(
            "  anomaly vector estimate, held while the anomaly was still changing slowly ({n} estimates): \
             |error| median {m:.2} nT, p95 {p:.2} nT"
        );
    }
    let (m, p, n) = med_p95(&az.reported_hold);
    println!(
        "  anomaly vector as reported (the last estimate event) at corrected samples of the stationary part \
         (n = {n}, every 5th): |error| median {m:.2} nT, p95 {p:.2} nT"
    );
    println!(
        "  azimuth, channels with a reference, samples during the anomaly with an azimuth: {} ({:.1} % corrected)",
        az.anomalous,
        100.0 * az.corrected as f64 / az.anomalous.max(1) as f64
    );
    let line = |label: &str, w: &[f64], o: &[f64]| {
        let (wm, wp, n) = med_p95(w);
        let (om, op, _) = med_p95(o);
        println!(
            "    |error| deg, {label} (n = {n}, every 5th sample): with the stage median {wm:.4}, p95 {wp:.4}; \
             uncorrected (baseline) median {om:.4}, p95 {op:.4}"
        );
    };
    line("all of them", &az.with, &az.without);
    line(
        "flagged anomaly_corrected",
        &az.with_corrected,
        &az.without_corrected,
    );
    line("stationary part", &az.with_hold, &az.without_hold);
    println!();
}
