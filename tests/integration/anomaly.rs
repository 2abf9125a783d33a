//! The anomaly stage through the real pipeline (misalignment -> orientation -> anomaly) on
//! simulated sensors: random calibration errors (the sensor file holds the truth, so the
//! correction is exact), fluxgate noise of 1 nT and accelerometer noise of 10 micro-g per
//! axis, 10 Hz. Every bound below is derived from that noise, not read off the code.

use std::path::Path;

use inclino::registry::Registry;
use inclino::sensor_file::{self, SensorDocument};
use inclino::sim::{self, ErrorRanges, Rng};
use inclino::{Pipeline, Site};
use inclino_sdk::model::{self, Orientation, Vec3, wrap_180};
use inclino_sdk::{Batch, Event, EventKind, Flag, InputColumns, RawInput, SensorCalibration};

use crate::common::{put, scratch};

const F_NT: f64 = 50_945.0;
const DIP_DEG: f64 = 66.31;
/// Raw magnetometer noise, counts (0.1 count per nT nominal): 1 nT.
const NOISE_MAG: f64 = 0.1;
/// Raw accelerometer noise, volts (2.5 V per g nominal): 10 micro-g.
const NOISE_ACC: f64 = 2.5e-5;
const DT_S: f64 = 0.1;
/// Learning (600 samples by default) plus some quiet.
const ONSET: usize = 1000;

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

/// A site of `channels` (sensor, installation azimuth) with the three stages; `options` go
/// into the anomaly stage's table.
fn site(dir: &Path, channels: &[(SensorCalibration, Option<f64>)], options: &str) -> Site {
    let mut text = format!(
        "[site]\nname = \"anomaly-test\"\n\n[site.reference]\nfield_nt = {F_NT:?}\n\
         dip_deg = {DIP_DEG:?}\ndeclination_deg = {DECLINATION_DEG:?}\n\n"
    );
    for (i, (s, azimuth)) in channels.iter().enumerate() {
        let doc = SensorDocument {
            calibration: s.clone(),
            fit: Default::default(),
        };
        put(
            dir,
            &format!("sensors/S{i}.toml"),
            &sensor_file::to_toml(&doc),
        );
        text += &format!(
            "[[channels]]\nid = {}\nsensor = \"sensors/S{i}.toml\"\n",
            i + 1
        );
        if let Some(a) = azimuth {
            text += &format!("installation_azimuth_deg = {a:?}\n");
        }
        text += "\n";
    }
    text += "[[stages]]\ntype = \"misalignment\"\n\n[[stages]]\ntype = \"orientation\"\n\n\
             [[stages]]\ntype = \"anomaly\"\n";
    text += options;
    let path = put(dir, "site.toml", &text);
    Site::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

/// The truth of one sample: the attitude and the anomaly vector (fixed frame, nT).
#[derive(Clone, Copy, PartialEq)]
struct Truth {
    o: Orientation,
    dt: [f64; 3],
}

/// The noise-free raw signals of a sensor seeing `truth`.
/// Noise-free raw signals: accelerometer, magnetometer, gyro (NaN without a gyro).
type Exact = [[f64; 3]; 3];

/// The site's declination, and the Earth rate at its latitude (geographic frame, deg/h).
const DECLINATION_DEG: f64 = 7.9;
const LATITUDE_DEG: f64 = 48.46;
/// Raw gyro noise, deg/h (ideal gyro): 0.01 deg/h, 0.06 deg of gyro azimuth a sample.
const NOISE_GYRO: f64 = 0.01;

/// The noise-free raw signals of a sensor seeing `truth`.
fn exact_raw(s: &SensorCalibration, truth: &Truth) -> Exact {
    let (g, t) = sim::body_vectors(&truth.o, 1.0, F_NT, DIP_DEG);
    let t = t + truth.o.to_body(&Vec3::from(truth.dt));
    let a = s.accelerometer.as_ref().unwrap().forward(&g);
    let m = s.magnetometer.as_ref().unwrap().forward(&t);
    let w = s.gyro.as_ref().map_or([f64::NAN; 3], |gyro| {
        // The gyro sees the Earth rate in the geographic frame: azimuth plus declination.
        let geographic = Orientation {
            azimuth_rad: truth.o.azimuth_rad + DECLINATION_DEG.to_radians(),
            ..truth.o
        };
        let omega = model::earth_rate_fixed(LATITUDE_DEG.to_radians());
        let w = gyro.forward(&geographic.to_body(&omega));
        [w[0], w[1], w[2]]
    });
    [[a[0], a[1], a[2]], [m[0], m[1], m[2]], w]
}

/// One raw sample: the exact signals plus white noise (what `sim::raw_signal` does, with
/// the forward model evaluated once per distinct truth: quiet stretches are long).
fn raw(slot: u32, k: usize, exact: &Exact, rng: &mut Rng) -> RawInput {
    let noisy = |u: &[f64; 3], sigma: f64, rng: &mut Rng| u.map(|x| x + sigma * rng.normal());
    RawInput {
        slot,
        channel: slot + 1,
        seq: k as u64,
        t_s: k as f64 * DT_S,
        temp_c: 20.0,
        accel: noisy(&exact[0], NOISE_ACC, rng),
        mag: noisy(&exact[1], NOISE_MAG, rng),
        gyro: noisy(&exact[2], NOISE_GYRO, rng),
        flags: 0,
    }
}

/// Per channel: flags, azimuth, heading, sighting of every sample; and all events.
struct Output {
    flags: Vec<Vec<u32>>,
    azimuth: Vec<Vec<f64>>,
    heading: Vec<Vec<f64>>,
    sighting: Vec<Vec<f64>>,
    events: Vec<Event>,
}

impl Output {
    fn events_of(&self, channel: u32, kind: EventKind) -> Vec<Event> {
        self.events
            .iter()
            .filter(|e| e.channel == channel && e.kind == kind)
            .copied()
            .collect()
    }
}

/// `n` samples of every channel, interleaved, through the pipeline in batches of 997 (so
/// the state crosses batch boundaries at odd places).
fn run(
    site: &Site,
    sensors: &[SensorCalibration],
    n: usize,
    truth: impl Fn(usize, usize) -> Truth,
    seed: u64,
) -> Output {
    let inputs = InputColumns {
        magnetometer: true,
        gyro: sensors.iter().any(|s| s.gyro.is_some()),
        temperature: false,
    };
    let mut pipeline = Pipeline::build(site, inputs, &Registry::builtin()).expect("stages build");
    let mut rng = Rng::new(seed);
    let channels = sensors.len();
    let mut out = Output {
        flags: vec![Vec::with_capacity(n); channels],
        azimuth: vec![Vec::with_capacity(n); channels],
        heading: vec![Vec::with_capacity(n); channels],
        sighting: vec![Vec::with_capacity(n); channels],
        events: Vec::new(),
    };
    let mut batch = Batch::with_capacity(997);
    let mut flush = |batch: &mut Batch, out: &mut Output| {
        pipeline.process(batch).expect("pipeline runs");
        assert_eq!(batch.events_dropped, 0);
        for i in 0..batch.len() {
            let c = batch.slot[i] as usize;
            out.flags[c].push(batch.flags[i]);
            out.azimuth[c].push(batch.results.azimuth_deg[i]);
            out.heading[c].push(batch.results.heading_deg[i]);
            out.sighting[c].push(batch.results.sighting_deg[i]);
        }
        out.events.extend_from_slice(&batch.events);
        batch.clear();
    };
    let mut cache: Vec<Option<(Truth, Exact)>> = vec![None; channels];
    for k in 0..n {
        for (c, s) in sensors.iter().enumerate() {
            let t = truth(c, k);
            let exact = match &cache[c] {
                Some((last, exact)) if *last == t => *exact,
                _ => {
                    let exact = exact_raw(s, &t);
                    cache[c] = Some((t, exact));
                    exact
                }
            };
            batch.push(&raw(c as u32, k, &exact, &mut rng));
            if batch.len() == 997 {
                flush(&mut batch, &mut out);
            }
        }
    }
    flush(&mut batch, &mut out);
    out
}

fn field_direction() -> [f64; 3] {
    let (s, c) = DIP_DEG.to_radians().sin_cos();
    [c, 0.0, s]
}

/// |T + dT| - |T|.
fn field_change(dt: [f64; 3]) -> f64 {
    let t = scale(field_direction(), F_NT);
    let total: f64 = (0..3).map(|i| (t[i] + dt[i]).powi(2)).sum();
    total.sqrt() - F_NT
}

fn scale(v: [f64; 3], x: f64) -> [f64; 3] {
    v.map(|c| c * x)
}

fn flagged(bits: u32, f: Flag) -> bool {
    f.is_set(bits)
}

/// Steps of 4 to 5 sigma, one a channel: along the field (|T|), across it in the meridian
/// plane (dip), and east (only the east statistic sees that; |T| moves by 2.5e-4 nT).
#[test]
fn steps_of_a_few_sigma_are_found_within_a_bounded_delay() {
    let dir = scratch();
    let mut rng = Rng::new(31);
    let sensors: Vec<SensorCalibration> = (0..4).map(|_| sensor(&mut rng)).collect();
    let attitude = [
        (40.0, 88.0, 15.0),
        (130.0, 60.0, 200.0),
        (220.0, 92.0, 75.0),
        (300.0, 45.0, 120.0),
    ];
    let azimuths = [None, None, Some(attitude[2].0), None];
    let chans: Vec<_> = sensors.iter().cloned().zip(azimuths).collect();
    let site = site(dir.path(), &chans, "");
    let (s, c) = DIP_DEG.to_radians().sin_cos();
    let steps = [
        scale(field_direction(), 4.0),
        [-5.0 * s, 0.0, 5.0 * c],
        [0.0, 5.0, 0.0],
        [0.0, 5.0, 0.0],
    ];
    let n = ONSET + 400;
    let out = run(
        &site,
        &sensors,
        n,
        |ch, k| {
            let (a, z, si) = attitude[ch];
            Truth {
                o: Orientation::from_deg(a, z, si),
                dt: if k >= ONSET { steps[ch] } else { [0.0; 3] },
            }
        },
        32,
    );
    for ch in 0..3u32 {
        let onsets = out.events_of(ch + 1, EventKind::AnomalyOnset);
        assert_eq!(onsets.len(), 1, "channel {}: onsets {onsets:?}", ch + 1);
        let delay = onsets[0].seq as usize - ONSET;
        // A d-sigma step moves the CUSUM by d - k = 3 or more a sample: it passes h = 10
        // after about 4 samples; after 12 it is below h only with noise of 7 sigma.
        assert!(delay < 12, "channel {}: delay {delay} samples", ch + 1);
        assert!(onsets[0].values[2] > onsets[0].values[3]);
        let flags = &out.flags[ch as usize];
        assert!((0..onsets[0].seq as usize).all(|k| !flagged(flags[k], Flag::ANOMALY)));
        assert!((onsets[0].seq as usize..n).all(|k| flagged(flags[k], Flag::ANOMALY)));
    }
    // The east step without an azimuth reference: invisible to |T| and dip.
    assert!(out.events_of(4, EventKind::AnomalyOnset).is_empty());
    // The per-sample baseline checks (300 nT, 0.45 deg) see none of these.
    let any_without_reference = out.events_of(1, EventKind::AnomalyEstimate).len()
        + out.events_of(2, EventKind::AnomalyEstimate).len();
    assert_eq!(
        any_without_reference, 0,
        "no estimate without an azimuth reference"
    );
}

/// About 5.6 channel-hours of quiet data at 10 Hz: the defaults predict 0.002 false alarms
/// per channel-day, so none; a single-sample 4-sigma test on the same data would raise
/// dozens (P(|z| > 4) = 6e-5 per statistic and sample).
#[test]
fn long_quiet_data_raises_no_alarm() {
    let dir = scratch();
    let mut rng = Rng::new(41);
    let sensors: Vec<SensorCalibration> = (0..2).map(|_| sensor(&mut rng)).collect();
    let chans = vec![
        (sensors[0].clone(), Some(123.0)),
        (sensors[1].clone(), None),
    ];
    let site = site(dir.path(), &chans, "");
    let n = 100_000;
    let out = run(
        &site,
        &sensors,
        n,
        |ch, _| Truth {
            o: if ch == 0 {
                Orientation::from_deg(123.0, 85.0, 10.0)
            } else {
                Orientation::from_deg(10.0, 120.0, 250.0)
            },
            dt: [0.0; 3],
        },
        42,
    );
    assert!(
        out.events.is_empty(),
        "events on quiet data: {:?}",
        &out.events[..out.events.len().min(5)]
    );
    for ch in 0..2 {
        assert!(
            out.flags[ch].iter().all(|f| *f == 0),
            "channel {ch} flagged"
        );
    }
}

/// A 200 nT step for 60 s, then quiet: one onset, one end after a block of 50 quiet
/// samples, no flags after it; with and without an azimuth reference.
#[test]
fn the_end_is_found_and_the_flags_stop() {
    let dir = scratch();
    let mut rng = Rng::new(51);
    let sensors: Vec<SensorCalibration> = (0..2).map(|_| sensor(&mut rng)).collect();
    let chans = vec![
        (sensors[0].clone(), None),
        (sensors[1].clone(), Some(250.0)),
    ];
    let site = site(dir.path(), &chans, "");
    let off = ONSET + 600;
    let n = off + 600;
    let dt = [120.0, -100.0, 124.0];
    let out = run(
        &site,
        &sensors,
        n,
        |ch, k| Truth {
            o: Orientation::from_deg(if ch == 0 { 20.0 } else { 250.0 }, 70.0, 300.0),
            dt: if (ONSET..off).contains(&k) {
                dt
            } else {
                [0.0; 3]
            },
        },
        52,
    );
    for ch in 1..=2u32 {
        let onsets = out.events_of(ch, EventKind::AnomalyOnset);
        let cleared = out.events_of(ch, EventKind::AnomalyCleared);
        assert_eq!((onsets.len(), cleared.len()), (1, 1), "channel {ch}");
        let end = cleared[0].seq as usize;
        // The first 50 samples after the step are the block; a block broken by a 4-sigma
        // sample (1 % of blocks) or a mean off by k (never at 1/sqrt(50)) adds 50 more.
        assert!(
            (off + 49..off + 49 + 60).contains(&end),
            "channel {ch}: end at {end}"
        );
        let duration = cleared[0].values[0];
        let expected = (off - onsets[0].seq as usize) as f64 * DT_S;
        assert!(
            (duration - expected).abs() < 0.05,
            "duration {duration} vs {expected}"
        );
        // The peak |T| change is that of the step, plus a few sigma of noise.
        let expected = field_change(dt);
        assert!(
            (cleared[0].values[1] - expected).abs() < 5.0,
            "peak {}",
            cleared[0].values[1]
        );
        let flags = &out.flags[ch as usize - 1];
        assert!(
            (end..n).all(|k| flags[k] == 0),
            "channel {ch}: flags after the end"
        );
    }
}

/// A stationary anomaly with a large east component at a structure that does not turn:
/// the estimate against the injected vector, the corrected azimuth against the truth, and
/// then the structure tilts and turns while the anomaly stays: the corrected azimuth must
/// follow the turn (it is the magnetometer's, not a copy of the installation azimuth).
#[test]
fn estimate_and_corrected_azimuth_follow_the_truth() {
    let dir = scratch();
    let mut rng = Rng::new(61);
    let sensors = vec![sensor(&mut rng)];
    let (az0, ze0, si0) = (75.0, 82.0, 30.0);
    let chans = vec![(sensors[0].clone(), Some(az0))];
    let site = site(dir.path(), &chans, "");
    let dt = [300.0, -700.0, 250.0];
    let motion = ONSET + 800;
    let n = ONSET + 1600;
    let (turn, tilt, roll) = (0.25, 0.3, 2.0);
    let truth = |_: usize, k: usize| {
        let moved = k >= motion;
        Truth {
            o: Orientation::from_deg(
                az0 + if moved { turn } else { 0.0 },
                ze0 + if moved { tilt } else { 0.0 },
                si0 + if moved { roll } else { 0.0 },
            ),
            dt: if k >= ONSET { dt } else { [0.0; 3] },
        }
    };
    let out = run(&site, &sensors, n, truth, 62);

    let estimates = out.events_of(1, EventKind::AnomalyEstimate);
    assert_eq!(
        estimates.len(),
        1,
        "one stationary anomaly, one estimate: {estimates:?}"
    );
    let e = estimates[0];
    // The window median of 100 samples has a standard error of about 0.14 nT a component
    // (1.1 nT noise), the learned reference 0.05 nT: 1 nT is 7 of them.
    for (i, want) in dt.iter().enumerate() {
        assert!(
            (e.values[i] - want).abs() < 1.0,
            "dT[{i}] {} vs {want}",
            e.values[i]
        );
    }
    let expected = field_change(dt);
    assert!(
        (e.values[3] - expected).abs() < 1.0,
        "d|T| {} vs {expected}",
        e.values[3]
    );
    // The azimuth correction the event reports: the anomaly's declination, with the sign
    // that undoes it.
    let declination = dt[1]
        .atan2(F_NT * DIP_DEG.to_radians().cos() + dt[0])
        .to_degrees();
    assert!(
        (e.values[5] - declination).abs() < 0.01,
        "correction {} vs {declination}",
        e.values[5]
    );

    let known = e.seq as usize;
    // Held within the window (100 samples) plus a check period and the detection delay.
    assert!(
        known < ONSET + 100 + 10 + 5,
        "estimate held only at {known}"
    );
    let flags = &out.flags[0];
    let az = &out.azimuth[0];
    let error = |k: usize| wrap_180(az[k] - truth(0, k).o.azimuth_rad.to_degrees()).abs();
    // Before the estimate: flagged anomaly, not corrected, off by the anomaly's declination.
    for (k, &f) in flags.iter().enumerate().take(known + 1).skip(ONSET + 12) {
        assert!(flagged(f, Flag::ANOMALY) && !flagged(f, Flag::ANOMALY_CORRECTED));
        assert!(
            (error(k) - declination.abs()).abs() < 0.05,
            "uncorrected error {} at {k}",
            error(k)
        );
    }
    // After it: corrected, both before and after the structure moved. One sample's azimuth
    // noise is about 1.1 nT / 20 500 nT = 0.003 deg; 0.02 deg is 6 of it.
    let mut worst: f64 = 0.0;
    for k in known + 1..n {
        assert!(
            flagged(flags[k], Flag::ANOMALY_CORRECTED),
            "sample {k} not corrected"
        );
        worst = worst.max(error(k));
        // Heading stays alpha + phi.
        let h = wrap_180(out.heading[0][k] - az[k] - out.sighting[0][k]);
        assert!(h.abs() < 1e-9, "heading inconsistent by {h} at {k}");
    }
    assert!(worst < 0.02, "corrected azimuth error up to {worst} deg");
    // The turn is really seen: after the motion the output is the turned azimuth, a turn
    // away from the installation azimuth that a copy of it would miss by 0.25 deg.
    let after: f64 =
        (motion + 10..n).map(|k| wrap_180(az[k] - az0)).sum::<f64>() / (n - motion - 10) as f64;
    assert!(
        (after - turn).abs() < 0.005,
        "mean corrected azimuth after the turn {after}"
    );
    // The estimate still explains |T| and dip after the motion: no re-estimate.
    assert_eq!(out.events_of(1, EventKind::AnomalyCleared).len(), 0);
}

/// An anomaly that keeps changing (a ramp that never stops) is detected but never held, so
/// never corrected: a window that is not stationary gives no estimate.
#[test]
fn a_changing_anomaly_is_detected_but_not_corrected() {
    let dir = scratch();
    let mut rng = Rng::new(71);
    let sensors = vec![sensor(&mut rng)];
    let chans = vec![(sensors[0].clone(), Some(160.0))];
    let site = site(dir.path(), &chans, "");
    let n = ONSET + 1500;
    // 0.5 nT a sample: halves of the window 50 samples apart differ by 25 nT > 5 nT.
    let dir_v = [0.3, 0.8, -0.52];
    let out = run(
        &site,
        &sensors,
        n,
        |_, k| Truth {
            o: Orientation::from_deg(160.0, 95.0, 100.0),
            dt: scale(dir_v, 0.5 * k.saturating_sub(ONSET) as f64),
        },
        72,
    );
    assert_eq!(out.events_of(1, EventKind::AnomalyOnset).len(), 1);
    assert!(out.events_of(1, EventKind::AnomalyEstimate).is_empty());
    assert!(
        out.flags[0]
            .iter()
            .all(|f| !flagged(*f, Flag::ANOMALY_CORRECTED))
    );
}

/// A sensor within 0.5 deg of the vertical has no azimuth: the |T| step is detected, and
/// nothing is estimated or corrected even with an installation azimuth.
#[test]
fn near_the_vertical_nothing_is_corrected() {
    let dir = scratch();
    let mut rng = Rng::new(81);
    let sensors = vec![sensor(&mut rng)];
    let chans = vec![(sensors[0].clone(), Some(310.0))];
    let site = site(dir.path(), &chans, "");
    let n = ONSET + 400;
    let out = run(
        &site,
        &sensors,
        n,
        |_, k| Truth {
            o: Orientation::from_deg(310.0, 0.2, 0.0),
            dt: if k >= ONSET {
                [200.0, 300.0, 100.0]
            } else {
                [0.0; 3]
            },
        },
        82,
    );
    let onsets = out.events_of(1, EventKind::AnomalyOnset);
    assert_eq!(onsets.len(), 1);
    assert!(onsets[0].seq as usize - ONSET < 3);
    assert!(out.events_of(1, EventKind::AnomalyEstimate).is_empty());
    for k in 0..n {
        assert!(flagged(out.flags[0][k], Flag::NEAR_VERTICAL));
        assert!(!flagged(out.flags[0][k], Flag::ANOMALY_CORRECTED));
    }
}

/// With a gyro (and the declination) as the azimuth reference, the structure may turn: it
/// turns by 2 deg across the onset and while the anomaly is estimated; the estimate and the
/// corrected azimuth must still hold, and the turn alone must raise no alarm.
#[test]
fn a_gyro_reference_allows_the_structure_to_turn() {
    let dir = scratch();
    let mut rng = Rng::new(101);
    let mut s = sensor(&mut rng);
    s.gyro = Some(Default::default());
    let sensors = vec![s];
    let chans = vec![(sensors[0].clone(), None)];
    let site = site(dir.path(), &chans, "");
    let dt = [-400.0, 600.0, 300.0];
    let n = ONSET + 1200;
    let (turn_from, turn_to) = (ONSET - 300, ONSET + 300);
    let azimuth = |k: usize| {
        let f = (k.clamp(turn_from, turn_to) - turn_from) as f64 / (turn_to - turn_from) as f64;
        200.0 + 2.0 * f
    };
    let truth = |_: usize, k: usize| Truth {
        o: Orientation::from_deg(azimuth(k), 65.0, 140.0),
        dt: if k >= ONSET { dt } else { [0.0; 3] },
    };
    let out = run(&site, &sensors, n, truth, 102);
    let onsets = out.events_of(1, EventKind::AnomalyOnset);
    assert_eq!(onsets.len(), 1, "{onsets:?}");
    assert!(
        (ONSET..ONSET + 3).contains(&(onsets[0].seq as usize)),
        "the turn alone raised it"
    );
    let estimates = out.events_of(1, EventKind::AnomalyEstimate);
    assert!(!estimates.is_empty());
    // Per-sample gyro azimuth noise of 0.01 / (15.04 cos 48.5 deg) rad gives about 2 nT of
    // east noise; a median of 100 has 0.25 nT. The turn during the window is in the gyro.
    let e = estimates.last().unwrap();
    for (i, want) in dt.iter().enumerate() {
        assert!(
            (e.values[i] - want).abs() < 2.0,
            "dT[{i}] {} vs {want}",
            e.values[i]
        );
    }
    let known = estimates[0].seq as usize;
    let mut worst: f64 = 0.0;
    for k in known + 1..n {
        assert!(flagged(out.flags[0][k], Flag::ANOMALY_CORRECTED));
        worst = worst.max(wrap_180(out.azimuth[0][k] - azimuth(k)).abs());
    }
    assert!(worst < 0.03, "corrected azimuth error up to {worst} deg");
}

fn build_error(options: &str) -> String {
    let dir = scratch();
    let mut rng = Rng::new(91);
    let chans = vec![(sensor(&mut rng), None)];
    let site = site(dir.path(), &chans, options);
    match Pipeline::build(&site, InputColumns::default(), &Registry::builtin()) {
        Ok(_) => panic!("`{options}` was accepted"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn unknown_keys_and_bad_values_are_refused_naming_the_key() {
    let e = build_error("cusum_threshold = 5.0\n");
    assert!(e.contains("cusum_threshold"), "{e}");
    for (option, key) in [
        ("cusum_h = 0.0", "cusum_h"),
        ("cusum_k = -1.0", "cusum_k"),
        ("end_z = nan", "end_z"),
        ("end_samples = 0", "end_samples"),
        ("reference_samples = 3", "reference_samples"),
        ("estimate_window = 2", "estimate_window"),
        ("estimate_change_nt = -5.0", "estimate_change_nt"),
        ("min_sigma_nt = 0.0", "min_sigma_nt"),
        ("min_sigma_dip_deg = inf", "min_sigma_dip_deg"),
        ("track_tau_s = -1.0", "track_tau_s"),
        ("reference = \"wmm\"", "reference"),
        ("detector = \"threshold\"", "detector"),
        ("azimuth_reference = \"compass\"", "azimuth_reference"),
        ("field_tolerance_nt = 0.0", "field_tolerance_nt"),
    ] {
        let e = build_error(&format!("{option}\n"));
        assert!(e.contains(&format!("key `{key}`")), "`{option}`: {e}");
    }
}
