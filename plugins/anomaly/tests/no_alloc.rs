//! `Stage::process` allocates nothing: a counting allocator (per thread, so other tests'
//! threads do not count) watches two channels learn their reference, an anomaly begin, be
//! estimated and corrected, and end, batch after batch.

use inclino_anomaly::{AnomalyConfig, AnomalyStage};
use inclino_sdk::model::{self, Orientation, Vec3};
use inclino_sdk::rng::Rng;
use inclino_sdk::{
    Batch, ChannelContext, EventKind, Flag, RawInput, SiteContext, SiteReference, StagePlugin,
};

#[global_allocator]
static GLOBAL: inclino_testkit::CountingAllocator = inclino_testkit::CountingAllocator;

fn allocations() -> u64 {
    inclino_testkit::allocations_on_this_thread()
}

/// One sample as the orientation stage leaves it: ideal body components and the angles.
fn push(batch: &mut Batch, slot: u32, k: usize, o: &Orientation, dt: [f64; 3], rng: &mut Rng) {
    let g = o.to_body(&model::gravity_fixed(1.0)) + Vec3::from_fn(|_, _| 1e-5 * rng.normal());
    let t_fixed = model::field_fixed(50_000.0, 66.0_f64.to_radians()) + Vec3::from(dt);
    let t = o.to_body(&t_fixed) + Vec3::from_fn(|_, _| rng.normal());
    batch.push(&RawInput {
        slot,
        channel: slot + 1,
        seq: k as u64,
        t_s: k as f64 * 0.1,
        temp_c: f64::NAN,
        accel: [g[0], g[1], g[2]],
        mag: [t[0], t[1], t[2]],
        gyro: [f64::NAN; 3],
        flags: 0,
    });
    let i = batch.len() - 1;
    let a = model::angles(&g, Some(&t));
    let r = &mut batch.results;
    r.zenith_deg[i] = a.zenith_rad.to_degrees();
    r.sighting_deg[i] = a.sighting_rad.to_degrees();
    r.azimuth_deg[i] = a.azimuth_rad.unwrap().to_degrees();
    r.heading_deg[i] = a.heading_rad.unwrap().to_degrees();
    r.gravity[i] = a.gravity;
    r.field_nt[i] = a.field.unwrap();
    r.dip_deg[i] = a.dip_rad.unwrap().to_degrees();
}

#[test]
fn process_allocates_nothing() {
    let orientations = [
        Orientation::from_deg(40.0, 80.0, 20.0),
        Orientation::from_deg(200.0, 120.0, 300.0),
    ];
    let site = SiteContext {
        reference: SiteReference {
            field_nt: Some(50_000.0),
            dip_deg: Some(66.0),
            ..Default::default()
        },
        channels: (0..2)
            .map(|i| ChannelContext {
                id: i + 1,
                sensor_path: "synthetic".into(),
                sensor: Default::default(),
                // Channel 1 has an azimuth reference: estimate and correction run too.
                installation_azimuth_deg: (i == 0).then_some(40.0),
                uncertainty: Default::default(),
            })
            .collect(),
        ..Default::default()
    };
    let mut stage = AnomalyStage::build(AnomalyConfig::default(), &site).unwrap();
    let mut rng = Rng::new(5);
    let mut batch = Batch::with_capacity(128);
    let (mut allocated, mut onsets, mut estimates, mut cleared, mut corrected) = (0, 0, 0, 0, 0);
    let dt = [300.0, -500.0, 200.0];
    for block in 0..50 {
        batch.clear();
        for j in 0..64 {
            let k = block * 64 + j;
            let d = if (1000..2000).contains(&k) {
                dt
            } else {
                [0.0; 3]
            };
            for (slot, o) in orientations.iter().enumerate() {
                push(&mut batch, slot as u32, k, o, d, &mut rng);
            }
        }
        let before = allocations();
        stage.process(&mut batch).unwrap();
        allocated += allocations() - before;
        for e in &batch.events {
            match e.kind {
                EventKind::AnomalyOnset => onsets += 1,
                EventKind::AnomalyEstimate => estimates += 1,
                EventKind::AnomalyCleared => cleared += 1,
                _ => {}
            }
        }
        corrected += batch
            .flags
            .iter()
            .filter(|f| Flag::ANOMALY_CORRECTED.is_set(**f))
            .count();
    }
    // Every path ran: both channels began and ended, channel 1 was estimated and corrected.
    assert_eq!((onsets, cleared), (2, 2));
    assert_eq!(estimates, 1);
    assert!(corrected > 800, "{corrected} corrected samples");
    assert_eq!(allocated, 0, "process allocated {allocated} times");
}
