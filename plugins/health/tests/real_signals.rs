//! The health stage on real-looking signals (docs/health-on-real-signals.md): synthetic
//! accelerometers whose readings are quantised (a quantum of 1e-6 to 1e-3 of the 2 g full
//! scale), held by the sensor for 1 to 20 samples (its update period longer than the
//! logger's sample period, also a period that is not a whole number of samples), with
//! white noise below and above one quantum, still and moving (turning at 0.05 quanta of
//! gravity a sample about a fixed axis). Into each, after 2000 samples of learning: eight
//! one-sample spikes (logger glitches) and, later, one element frozen for 4000 samples.
//!
//! Asserted in every cell: false `spike` and false `stuck` flags on below 0.1 % of the
//! samples; every spike found on an axis that had shown its quantum before it (one that
//! never changed its reading has no quantum to judge a step by: such spikes are counted
//! and reported, not asserted); the
//! frozen element found wherever its signals can tell (its noise at least 0.6 quanta, or
//! the triad moving). The table printed (`cargo test -p inclino-health --test
//! real_signals -- --nocapture`) is the one in the document.

use inclino_health::{HealthConfig, HealthStage};
use inclino_sdk::model::Orientation;
use inclino_sdk::rng::Rng;
use inclino_sdk::{
    Batch, ChannelContext, Flag, InputColumns, RawInput, SensorCalibration, SiteContext,
    StagePlugin, TriadCalibration, Vec3,
};

const FULL_SCALE_G: f64 = 2.0;
const SAMPLES: usize = 12_000;
const LEARN: usize = 2000;
const SPIKES: [usize; 8] = [2000, 2500, 3000, 3500, 4000, 4500, 5000, 5500];
const FREEZE: std::ops::Range<usize> = 7000..11_000;
/// Samples after a frozen element's run ends not counted as false: it jumps back to
/// where the triad is, a genuine jump.
const AFTER_FREEZE: usize = 10;
const SPEED_QUANTA: f64 = 0.05;
/// The size of a spike against noise above a quantum, sigmas: the window test's scale
/// (the MAD of 9 readings) scatters, so the default 20-sigma threshold finds spikes
/// reliably from about twice that.
const SPIKE_SIGMAS: f64 = 50.0;

#[derive(Debug, Clone, Copy)]
struct Cell {
    quantum_of_fs: f64,
    hold: f64,
    noise_quanta: f64,
    moving: bool,
}

#[derive(Debug, Default)]
struct Outcome {
    judged: usize,
    false_spike: usize,
    false_stuck: usize,
    spikes_judgeable: usize,
    spikes_found: usize,
    spikes_unjudgeable: usize,
    /// Found anyway (beyond `QUANTUM_FLOOR` times the coarsest quantum, 1e-3 FS).
    spikes_found_unjudgeable: usize,
    stuck_detectable: bool,
    stuck_delay: Option<usize>,
    /// At the freeze's end: the frozen element's error in |g|, and how far the others
    /// moved (the farther), in steps.
    norm_error_steps: f64,
    moved_steps: f64,
}

fn site() -> SiteContext {
    let sensor = SensorCalibration {
        serial: None,
        accelerometer: Some(TriadCalibration::default()),
        magnetometer: None,
        gyro: None,
        kind: Default::default(),
    };
    SiteContext {
        channels: vec![ChannelContext {
            id: 1,
            sensor_path: "synthetic".into(),
            sensor,
            installation_azimuth_deg: None,
            uncertainty: Default::default(),
        }],
        inputs: InputColumns {
            magnetometer: false,
            gyro: false,
            temperature: false,
        },
        ..Default::default()
    }
}

fn rotate(v: &Vec3, axis: &Vec3, angle: f64) -> Vec3 {
    let (s, c) = angle.sin_cos();
    v * c + axis.cross(v) * s + axis * (axis.dot(v) * (1.0 - c))
}

/// The cell's readings (element by element) and the spike sizes injected.
fn readings(cell: &Cell, seed: u64) -> (Vec<[f64; 3]>, f64) {
    let mut rng = Rng::new(seed);
    let q = cell.quantum_of_fs * FULL_SCALE_G;
    let sigma = cell.noise_quanta * q;
    let o = Orientation::from_deg(
        rng.uniform(0.0, 360.0),
        rng.uniform(20.0, 70.0),
        rng.uniform(0.0, 360.0),
    );
    let g0 = o.to_body(&Vec3::new(0.0, 0.0, 1.0));
    let axis = Vec3::new(rng.normal(), rng.normal(), rng.normal()).normalize();
    let rate = if cell.moving { SPEED_QUANTA * q } else { 0.0 };
    let mut held = [0.0; 3];
    let mut update = -1i64;
    let mut out = Vec::with_capacity(SAMPLES);
    for k in 0..SAMPLES {
        let u = (k as f64 / cell.hold).floor() as i64;
        if u != update {
            update = u;
            let g = rotate(&g0, &axis, rate * k as f64);
            for (h, gi) in held.iter_mut().zip(g.iter()) {
                *h = ((gi + sigma * rng.normal()) / q).round() * q;
            }
        }
        out.push(held);
    }
    // A spike the detector is meant to find: ten quanta, or `SPIKE_SIGMAS` when the noise
    // is larger, plus the motion of an update.
    let size = (10.0 * q).max(SPIKE_SIGMAS * sigma) + 3.0 * SPEED_QUANTA * q * cell.hold.ceil();
    (out, (size / q).round() * q)
}

/// Whether element `e`'s readings before `k` show one quantum three times.
fn quantum_shown(xs: &[[f64; 3]], e: usize, k: usize, q: f64) -> bool {
    xs[..k]
        .windows(2)
        .filter(|w| ((w[1][e] - w[0][e]).abs() - q).abs() < 1e-3 * q)
        .count()
        >= 3
}

fn run(cell: &Cell, seed: u64) -> Outcome {
    let q = cell.quantum_of_fs * FULL_SCALE_G;
    let (mut xs, spike) = readings(cell, seed);
    let clean = xs.clone();
    let mut out = Outcome::default();
    for (n, k) in SPIKES.iter().enumerate() {
        let e = n % 3;
        if quantum_shown(&clean, e, *k, q) {
            out.spikes_judgeable += 1;
        } else {
            out.spikes_unjudgeable += 1;
        }
        xs[*k][e] += if n % 2 == 0 { spike } else { -spike };
    }
    let frozen = (seed % 3) as usize;
    let value = xs[FREEZE.start][frozen];
    for x in &mut xs[FREEZE] {
        x[frozen] = value;
    }
    // What the frozen element's signals can tell: its noise (the own-history rule needs
    // 0.6 quanta of it), or the triad turning: by the freeze's end another element moved
    // by 10 steps (noise or quantum, the larger) and the frozen element's error in |g| is
    // 8 steps (the triad rule), each with a margin of 1.5.
    let step = q.max(cell.noise_quanta * q);
    let (a, b) = (clean[FREEZE.start], clean[FREEZE.end - 1]);
    let mut with_frozen = b;
    with_frozen[frozen] = value;
    let norm = |v: &[f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    out.norm_error_steps = (norm(&with_frozen) - norm(&b)).abs() / step;
    out.moved_steps = (0..3)
        .filter(|k| *k != frozen)
        .map(|k| (b[k] - a[k]).abs() / step)
        .fold(0.0, f64::max);
    let triad_can_tell = cell.moving && out.norm_error_steps >= 12.0 && out.moved_steps >= 15.0;
    out.stuck_detectable = triad_can_tell || cell.noise_quanta >= 0.6;
    // The run goes on past the freeze until the live reading differs from the frozen one.
    let released = (FREEZE.end..SAMPLES)
        .find(|k| xs[*k][frozen] != value)
        .unwrap_or(SAMPLES);

    let mut stage = HealthStage::build(HealthConfig::default(), &site()).unwrap();
    let mut batch = Batch::with_capacity(1000);
    let mut flags = Vec::with_capacity(SAMPLES);
    for (c, chunk) in xs.chunks(1000).enumerate() {
        batch.clear();
        for (j, a) in chunk.iter().enumerate() {
            let k = c * 1000 + j;
            batch.push(&RawInput {
                slot: 0,
                channel: 1,
                seq: k as u64,
                t_s: k as f64 * 0.1,
                temp_c: f64::NAN,
                accel: *a,
                mag: [f64::NAN; 3],
                gyro: [f64::NAN; 3],
                flags: 0,
            });
        }
        stage.process(&mut batch).unwrap();
        flags.extend_from_slice(&batch.flags);
    }
    for (k, f) in flags.iter().enumerate() {
        let spike = Flag::SPIKE.is_set(*f);
        let stuck = Flag::STUCK.is_set(*f);
        if SPIKES.contains(&k) {
            let n = SPIKES.iter().position(|s| *s == k).unwrap();
            if spike && quantum_shown(&clean, n % 3, k, q) {
                out.spikes_found += 1;
            } else if spike {
                out.spikes_found_unjudgeable += 1;
            }
            continue;
        }
        if FREEZE.contains(&k) {
            if stuck && out.stuck_delay.is_none() {
                out.stuck_delay = Some(k - FREEZE.start);
            }
            continue;
        }
        if k < LEARN || (FREEZE.end..released + AFTER_FREEZE).contains(&k) {
            continue;
        }
        out.judged += 1;
        out.false_spike += spike as usize;
        out.false_stuck += stuck as usize;
    }
    out
}

#[test]
fn quantised_held_noisy_sensors_still_and_moving() {
    let mut seed = 1;
    let mut rows = Vec::new();
    let mut failures = Vec::new();
    let (mut judged, mut false_spike, mut false_stuck) = (0, 0, 0);
    for quantum_of_fs in [1e-6, 1e-5, 1e-4, 1e-3] {
        for hold in [1.0, 2.5, 7.0, 20.0] {
            for noise_quanta in [0.1, 0.4, 0.8, 3.0] {
                for moving in [false, true] {
                    let cell = Cell {
                        quantum_of_fs,
                        hold,
                        noise_quanta,
                        moving,
                    };
                    seed += 1;
                    let o = run(&cell, seed);
                    let (fs, fk) = (
                        100.0 * o.false_spike as f64 / o.judged as f64,
                        100.0 * o.false_stuck as f64 / o.judged as f64,
                    );
                    judged += o.judged;
                    false_spike += o.false_spike;
                    false_stuck += o.false_stuck;
                    if fs >= 0.1 || fk >= 0.1 {
                        failures.push(format!("{cell:?}: false spike {fs:.3} %, stuck {fk:.3} %"));
                    }
                    if o.spikes_found < o.spikes_judgeable {
                        failures.push(format!(
                            "{cell:?}: {} of {} spikes found",
                            o.spikes_found, o.spikes_judgeable
                        ));
                    }
                    if o.stuck_detectable && o.stuck_delay.is_none() {
                        failures.push(format!(
                            "{cell:?}: the frozen element was not found (|g| error {:.1}, others moved {:.0} steps)",
                            o.norm_error_steps, o.moved_steps
                        ));
                    }
                    rows.push(format!(
                        "| {quantum_of_fs:.0e} | {hold} | {noise_quanta} | {} | {fs:.3} | {fk:.3} | {}/{}{} | {} |",
                        if moving { "moving" } else { "still" },
                        o.spikes_found,
                        o.spikes_judgeable,
                        if o.spikes_unjudgeable > 0 {
                            format!(
                                " (+{}/{} on an axis that had shown no quantum)",
                                o.spikes_found_unjudgeable, o.spikes_unjudgeable
                            )
                        } else {
                            String::new()
                        },
                        match (o.stuck_delay, o.stuck_detectable) {
                            (Some(d), _) => format!("after {d}"),
                            (None, true) => "MISSED".into(),
                            (None, false) if moving => format!(
                                "not detectable (|g| error {:.1}, others moved {:.0} steps)",
                                o.norm_error_steps, o.moved_steps
                            ),
                            (None, false) => "not detectable (still, noise < 0.6 q)".into(),
                        }
                    ));
                }
            }
        }
    }
    println!(
        "| quantum / FS | hold, samples | noise, quanta | motion | false spike % | false stuck % | spikes found | frozen element found |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- |");
    for r in &rows {
        println!("{r}");
    }
    println!(
        "all cells: {judged} samples judged, {false_spike} false spike ({:.4} %), {false_stuck} false stuck ({:.4} %)",
        100.0 * false_spike as f64 / judged as f64,
        100.0 * false_stuck as f64 / judged as f64
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
