//! `Stage::process` allocates nothing: a counting allocator (per thread, so other tests'
//! threads do not count) watches a run of eight channels through warm-up and every kind
//! of fault: failed and infinite readings, saturation, a stuck axis, spikes, a channel
//! that vanishes and comes back, time going backwards, episodes opening and ending.

use inclino_health::{HealthConfig, HealthStage};
use inclino_sdk::{
    Batch, ChannelContext, EventKind, Flag, InputColumns, RawInput, SensorCalibration, SiteContext,
    StagePlugin, TriadCalibration,
};

#[global_allocator]
static GLOBAL: inclino_testkit::CountingAllocator = inclino_testkit::CountingAllocator;

fn allocations() -> u64 {
    inclino_testkit::allocations_on_this_thread()
}

#[test]
fn process_allocates_nothing() {
    let sensor = SensorCalibration {
        kind: Default::default(),
        serial: None,
        accelerometer: Some(TriadCalibration::default()),
        magnetometer: Some(TriadCalibration::default()),
        gyro: None,
    };
    let site = SiteContext {
        channels: (0..8)
            .map(|i| ChannelContext {
                id: i + 1,
                sensor_path: "synthetic".into(),
                sensor: sensor.clone(),
                installation_azimuth_deg: None,
                uncertainty: Default::default(),
            })
            .collect(),
        inputs: InputColumns {
            magnetometer: true,
            gyro: false,
            temperature: false,
        },
        ..Default::default()
    };
    let config = HealthConfig {
        clear_samples: 20,
        vanish_periods: 5.0,
        ..Default::default()
    };
    let mut stage = HealthStage::build(config, &site).unwrap();
    let mut batch = Batch::with_capacity(128);
    let mut counted = 0;
    let mut kinds = std::collections::HashSet::new();
    let mut state = 1u64;
    let mut noise = move || {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1);
        (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    for b in 0..400u64 {
        batch.clear();
        for j in 0..128u64 {
            let k = b * 16 + j / 8;
            let slot = (j % 8) as u32;
            // Channel 8 is silent in bursts of 100 scans; channel 7's clock glitches.
            if slot == 7 && (k / 100) % 3 == 1 {
                continue;
            }
            let mut a = [
                0.3 + 1e-5 * noise(),
                -0.2 + 1e-5 * noise(),
                0.93 + 1e-5 * noise(),
            ];
            let mut m = [20e3 + noise(), 5e3 + noise(), 40e3 + noise()];
            let mut flags = 0;
            let mut t_s = k as f64 * 0.1;
            match (slot, k % 200) {
                (0, 50..=55) => a[0] = f64::NAN,
                (0, 56) => m[2] = f64::NEG_INFINITY,
                (1, 60..=80) => a[1] = 2.5,
                (2, 100..=150) => m[0] = 20e3,
                (3, 30) | (3, 130..=131) => a[2] += 0.05,
                (6, 77) => {
                    t_s -= 1.0;
                    flags = Flag::TIME_BACKWARDS.0;
                }
                _ => {}
            }
            batch.push(&RawInput {
                slot,
                channel: slot + 1,
                seq: k,
                t_s,
                temp_c: f64::NAN,
                accel: a,
                mag: m,
                gyro: [f64::NAN; 3],
                flags,
            });
        }
        let before = allocations();
        stage.process(&mut batch).unwrap();
        counted += allocations() - before;
        for e in &batch.events {
            kinds.insert(e.kind as u32);
        }
    }
    assert_eq!(counted, 0, "allocations inside process");
    for kind in [
        EventKind::InvalidInput,
        EventKind::Saturated,
        EventKind::Stuck,
        EventKind::Spike,
        EventKind::TimeBackwards,
        EventKind::ChannelVanished,
        EventKind::ChannelAppeared,
        EventKind::HealthCleared,
    ] {
        assert!(kinds.contains(&(kind as u32)), "no {} event", kind.name());
    }
}
