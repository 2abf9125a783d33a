//! `Stage::process` allocates nothing: a counting allocator (per thread, so other tests'
//! threads do not count) watches four channels through the median's warm-up, levels raised
//! and cleared, flagged and NaN tilts, a silent channel and batch after batch.

use inclino_movement::{MovementConfig, MovementStage};
use inclino_sdk::{
    AlarmQuantity, AlarmRule, AlarmUnit, Batch, ChannelBaseline, ChannelContext, ChannelMonitoring,
    EventKind, Flag, Monitoring, RawInput, SiteContext, StagePlugin,
};

#[global_allocator]
static GLOBAL: inclino_testkit::CountingAllocator = inclino_testkit::CountingAllocator;

fn allocations() -> u64 {
    inclino_testkit::allocations_on_this_thread()
}

#[test]
fn process_allocates_nothing() {
    let base = ChannelBaseline {
        tilt1_deg: 0.5,
        tilt2_deg: 0.0,
        carried_tilt1_deg: 0.0,
        carried_tilt2_deg: 0.0,
        thermal: None,
    };
    let site = SiteContext {
        channels: (0..4)
            .map(|i| ChannelContext {
                id: i + 1,
                sensor_path: "synthetic".into(),
                sensor: Default::default(),
                installation_azimuth_deg: Some(30.0),
                uncertainty: Default::default(),
            })
            .collect(),
        monitoring: Monitoring {
            channels: vec![
                ChannelMonitoring {
                    baseline: Some(base),
                    gauge_length_m: Some(2.0),
                    ..Default::default()
                };
                4
            ],
            alarms: vec![
                AlarmRule {
                    line: 1,
                    slots: vec![0, 1, 2, 3],
                    quantity: AlarmQuantity::Tilt,
                    unit: AlarmUnit::Arcsec,
                    thresholds: [Some(20.0), Some(40.0), Some(80.0)],
                    persistence_s: 5.0,
                    hysteresis: 0.1,
                },
                AlarmRule {
                    line: 2,
                    slots: vec![1],
                    quantity: AlarmQuantity::Rate,
                    unit: AlarmUnit::MmPerMPerDay,
                    thresholds: [Some(1.0), None, None],
                    persistence_s: 5.0,
                    hysteresis: 0.1,
                },
            ],
        },
        ..Default::default()
    };
    let config = MovementConfig {
        smoothing_samples: 9,
        no_data_s: 30.0,
        rate_window_s: 600.0,
        rate_step_s: 10.0,
        thermal: true,
    };
    let mut stage = MovementStage::build(config, &site).unwrap();
    let mut batch = Batch::with_capacity(128);
    let mut counted = 0;
    let mut kinds = [0usize; 3];
    for b in 0..200u64 {
        batch.clear();
        for j in 0..128u64 {
            let k = b * 32 + j / 4;
            let slot = (j % 4) as u32;
            // Channel 4 is silent for a while (no data).
            if slot == 3 && (1000..1400).contains(&k) {
                continue;
            }
            let t = k as f64;
            // Channel 2 leans by 0.03 deg (108 arc-seconds) in bursts of 300 s.
            let lean = if slot == 1 && (k / 300) % 2 == 1 {
                0.03
            } else {
                0.0
            };
            let tilt = if k % 13 == 0 { f64::NAN } else { 0.5 + lean };
            batch.push(&RawInput {
                slot,
                channel: slot + 1,
                seq: k,
                t_s: t,
                temp_c: 20.0,
                accel: [f64::NAN; 3],
                mag: [f64::NAN; 3],
                gyro: [f64::NAN; 3],
                flags: if k % 17 == 0 { Flag::SPIKE.0 } else { 0 },
            });
            let i = batch.len() - 1;
            batch.results.tilt1_deg[i] = tilt;
            batch.results.tilt2_deg[i] = 0.0;
        }
        let before = allocations();
        stage.process(&mut batch).unwrap();
        counted += allocations() - before;
        for e in &batch.events {
            match e.kind {
                EventKind::AlarmRaised => kinds[0] += 1,
                EventKind::AlarmCleared => kinds[1] += 1,
                EventKind::NoData => kinds[2] += 1,
                _ => {}
            }
        }
    }
    assert!(
        kinds.iter().all(|n| *n > 0),
        "the run exercises raise, clear and no data: {kinds:?}"
    );
    assert_eq!(counted, 0, "allocations in process");
}
