//! `Stage::process` allocates nothing: a counting allocator (per thread, so other tests'
//! threads do not count) watches a run of four channels through warm-up, alarms raised and
//! cleared, NaN tilts and batch after batch.

use inclino_sdk::{Batch, ChannelContext, EventKind, RawInput, SiteContext, StagePlugin};
use inclino_tilt_rate::{TiltRateConfig, TiltRateStage};

#[global_allocator]
static GLOBAL: inclino_testkit::CountingAllocator = inclino_testkit::CountingAllocator;

fn allocations() -> u64 {
    inclino_testkit::allocations_on_this_thread()
}

#[test]
fn process_allocates_nothing() {
    let site = SiteContext {
        channels: (0..4)
            .map(|i| ChannelContext {
                id: i + 1,
                sensor_path: "synthetic".into(),
                sensor: Default::default(),
                installation_azimuth_deg: None,
                uncertainty: Default::default(),
            })
            .collect(),
        ..Default::default()
    };
    let config = TiltRateConfig {
        window_samples: 20,
        alarm_deg_per_h: 1.0,
        hold_samples: 10,
        clear_samples: 10,
    };
    let mut stage = TiltRateStage::build(config, &site).unwrap();
    let mut batch = Batch::with_capacity(128);
    let mut counted = 0;
    let mut kinds = [0usize; 2];
    for b in 0..200u64 {
        batch.clear();
        for j in 0..128u64 {
            let k = b * 32 + j / 4;
            let slot = (j % 4) as u32;
            let t = k as f64;
            // Channel 1 moves at 36 deg/h in bursts of 200 s; the others stand still.
            let moving = slot == 1 && (k / 200) % 2 == 0;
            let tilt = if k % 13 == 0 {
                f64::NAN
            } else if moving {
                (k % 200) as f64 * 0.01
            } else {
                0.5
            };
            batch.push(&RawInput {
                slot,
                channel: slot + 1,
                seq: k,
                t_s: t,
                temp_c: f64::NAN,
                accel: [f64::NAN; 3],
                mag: [f64::NAN; 3],
                gyro: [f64::NAN; 3],
                flags: 0,
            });
            let i = batch.len() - 1;
            batch.results.tilt1_deg[i] = tilt;
            batch.results.tilt2_deg[i] = -tilt;
        }
        let before = allocations();
        stage.process(&mut batch).unwrap();
        counted += allocations() - before;
        for e in &batch.events {
            match e.kind {
                EventKind::TiltRateAlarm => kinds[0] += 1,
                EventKind::TiltRateCleared => kinds[1] += 1,
                _ => {}
            }
        }
    }
    assert_eq!(counted, 0, "allocations inside process");
    assert!(
        kinds[0] >= 5 && kinds[1] >= 5,
        "alarms and clears happened: {kinds:?}"
    );
}
