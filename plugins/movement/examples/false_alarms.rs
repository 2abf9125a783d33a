//! False alarms of the `movement` stage on a quiet structure, per channel-year, at the
//! default settings (docs/monitoring.md, "False alarms"):
//!
//! ```sh
//! cargo run --release -p inclino-movement --example false_alarms -- --channel-days 1000
//! ```
//!
//! What is simulated: channels that do not move, read as tilts the way `orientation` leaves
//! them from a real accelerometer: white noise of `NOISE_G` per axis, quantised to
//! `QUANTUM_G`, the output held for 1 to 3 samples (a sensor slower than its logger), a
//! spike of 50 sigma on one axis every ~1000 samples that no health stage flagged, and a
//! per-channel baseline error drawn like the robust mean of a one-hour baseline. A sample
//! every `--period-s` (10 s). The stage runs with its defaults (a median of 61 samples) and
//! a rule of the issue's example shape, `persistence_s = 60`, `hysteresis = 0.1`, with the
//! alert threshold at several multiples of the per-sample tilt noise (alarm at 2x, action
//! at 4x). Deterministic for a seed.

use inclino_movement::{MovementConfig, MovementStage};
use inclino_sdk::rng::Rng;
use inclino_sdk::{
    AlarmQuantity, AlarmRule, AlarmUnit, Batch, ChannelBaseline, ChannelContext, ChannelMonitoring,
    EventKind, Monitoring, RawInput, SiteContext, StagePlugin,
};

/// Accelerometer noise per axis, g (a good MEMS inclinometer: about 1 arc-second).
const NOISE_G: f64 = 5e-6;
const QUANTUM_G: f64 = 1e-6;
const CHANNELS: usize = 100;
const BATCH_SAMPLES: usize = 4096;

fn arg(name: &str, default: f64) -> f64 {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .map_or(default, |v| v.parse().expect("a number"))
}

/// Runs `channel_days` of quiet data with the alert at `alert_mm_per_m`; returns
/// (alarm_raised events, samples).
fn run(channel_days: f64, period_s: f64, alert_mm_per_m: f64, seed: u64) -> (u64, u64) {
    let mut rng = Rng::new(seed);
    let baseline_samples = 3600.0 / period_s;
    let bases: Vec<ChannelBaseline> = (0..CHANNELS)
        .map(|_| {
            // The error of a one-hour robust mean (white noise: sigma / sqrt(n)).
            let e = NOISE_G.to_degrees() / baseline_samples.sqrt();
            ChannelBaseline {
                tilt1_deg: 0.2 + e * rng.normal(),
                tilt2_deg: -0.1 + e * rng.normal(),
                carried_tilt1_deg: 0.0,
                carried_tilt2_deg: 0.0,
                thermal: None,
            }
        })
        .collect();
    let site = SiteContext {
        channels: (0..CHANNELS)
            .map(|i| ChannelContext {
                id: i as u32 + 1,
                sensor_path: "simulated".into(),
                sensor: Default::default(),
                installation_azimuth_deg: None,
                uncertainty: Default::default(),
            })
            .collect(),
        monitoring: Monitoring {
            channels: bases
                .iter()
                .map(|b| ChannelMonitoring {
                    baseline: Some(*b),
                    ..Default::default()
                })
                .collect(),
            alarms: vec![AlarmRule {
                line: 0,
                slots: (0..CHANNELS as u32).collect(),
                quantity: AlarmQuantity::Tilt,
                unit: AlarmUnit::MmPerM,
                thresholds: [
                    Some(alert_mm_per_m),
                    Some(2.0 * alert_mm_per_m),
                    Some(4.0 * alert_mm_per_m),
                ],
                persistence_s: 60.0,
                hysteresis: 0.1,
            }],
        },
        ..Default::default()
    };
    let mut stage = MovementStage::build(MovementConfig::default(), &site).expect("builds");
    let steps = (channel_days * 86_400.0 / period_s / CHANNELS as f64).ceil() as u64;
    let true_g = [(0.2f64).to_radians().sin(), (-0.1f64).to_radians().sin()];
    let mut held = vec![([0.0f64; 2], 0u32); CHANNELS];
    let mut batch = Batch::with_capacity(BATCH_SAMPLES);
    let (mut raised, mut samples) = (0u64, 0u64);
    for k in 0..steps {
        for (slot, h) in held.iter_mut().enumerate() {
            if h.1 == 0 {
                let mut g = [0.0; 2];
                for (axis, v) in g.iter_mut().enumerate() {
                    let mut x = true_g[axis] + NOISE_G * rng.normal();
                    if rng.unit() < 1e-3 {
                        x += 50.0 * NOISE_G * rng.sign();
                    }
                    *v = (x / QUANTUM_G).round() * QUANTUM_G;
                }
                *h = (g, 1 + (rng.unit() * 3.0) as u32);
            }
            h.1 -= 1;
            let (g1, g2) = (h.0[0], h.0[1]);
            let g3 = (1.0 - g1 * g1 - g2 * g2).sqrt();
            batch.push(&RawInput {
                slot: slot as u32,
                channel: slot as u32 + 1,
                seq: k,
                t_s: k as f64 * period_s,
                temp_c: 20.0,
                accel: [f64::NAN; 3],
                mag: [f64::NAN; 3],
                gyro: [f64::NAN; 3],
                flags: 0,
            });
            let i = batch.len() - 1;
            batch.results.tilt1_deg[i] = g1.atan2(g2.hypot(g3)).to_degrees();
            batch.results.tilt2_deg[i] = g2.atan2(g1.hypot(g3)).to_degrees();
            if batch.len() == BATCH_SAMPLES {
                stage.process(&mut batch).expect("processes");
                samples += batch.len() as u64;
                raised += batch
                    .events
                    .iter()
                    .filter(|e| e.kind == EventKind::AlarmRaised)
                    .count() as u64;
                batch.clear();
            }
        }
    }
    stage.process(&mut batch).expect("processes");
    samples += batch.len() as u64;
    raised += batch
        .events
        .iter()
        .filter(|e| e.kind == EventKind::AlarmRaised)
        .count() as u64;
    (raised, samples)
}

fn main() {
    let channel_days = arg("--channel-days", 1000.0);
    let period_s = arg("--period-s", 10.0);
    let seed = arg("--seed", 1.0) as u64;
    // The per-sample tilt noise in mm/m (small angles: d tilt = d g).
    let sigma_mm_per_m = NOISE_G * 1000.0;
    println!(
        "quiet structure: {channel_days} channel-days, a sample every {period_s} s, noise {} micro-g \
         ({:.4} mm/m, {:.2} arc-seconds) per sample, quantum {} micro-g, held 1-3 samples, \
         50-sigma spikes at 1e-3 a sample; movement defaults (median of 61), persistence 60 s, \
         hysteresis 0.1",
        NOISE_G * 1e6,
        sigma_mm_per_m,
        NOISE_G.to_degrees() * 3600.0,
        QUANTUM_G * 1e6
    );
    println!("| alert threshold | x sample noise | alarms raised | per channel-year |");
    println!("| --- | --- | --- | --- |");
    for multiple in [0.5, 0.75, 1.0, 1.5, 2.0, 3.0] {
        let alert = multiple * sigma_mm_per_m;
        let (raised, samples) = run(channel_days, period_s, alert, seed);
        let years = samples as f64 * period_s / 86_400.0 / 365.25;
        println!(
            "| {alert:.4} mm/m ({:.2} arcsec) | {multiple} | {raised} | {:.3} |",
            inclino_sdk::AlarmUnit::Arcsec.from_deg((alert / 1000.0).atan().to_degrees()),
            raised as f64 / years
        );
    }
}
