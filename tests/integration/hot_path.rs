//! The fast hot path (structure of arrays, `wide::f64x4` angles, batches of any size)
//! against the plain computation: every stage's mathematics done sample by sample with
//! libm (the forward model inverted, `sdk::model::angles`, the deviation curve with its
//! own sin/cos of 2a), over the whole orientation space. Every angle within 1e-9 deg.

use inclino::sdk::model::{angles, wrap_360};
use inclino::sdk::{Batch, Flag, InputColumns, TriadCalibration, Vec3};
use inclino::workload::{self, StageSet, Workload};
use inclino::{Pipeline, Registry};

const TOL_DEG: f64 = 1e-9;

/// `v` from raw `u` at `temp_c`, inverting `TriadCalibration::forward_at` per axis.
fn plain_correct(t: &TriadCalibration, u: [f64; 3], temp_c: f64) -> Vec3 {
    let mut sv = Vec3::from(u) - t.offset_vector();
    if let Some(c) = &t.temperature {
        let dt = temp_c - c.reference_c;
        for i in 0..3 {
            let [o1, o2] = c.offset[i];
            let [s1, s2] = c.scale[i];
            sv[i] = (sv[i] - o1 * dt - o2 * dt * dt) / (1.0 + s1 * dt + s2 * dt * dt);
        }
    }
    let s_inv = t.sensitivity().try_inverse().expect("invertible");
    s_inv * sv - Vec3::from(t.hard_iron.unwrap_or([0.0; 3]))
}

fn plain_deviation_deg(c: &[f64; 5], a_deg: f64) -> f64 {
    let a = a_deg.to_radians();
    c[0] + c[1] * a.sin() + c[2] * a.cos() + c[3] * (2.0 * a).sin() + c[4] * (2.0 * a).cos()
}

fn angle_diff_deg(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(360.0);
    d.min(360.0 - d)
}

// Long: one scenario with real processes and files, run once, each check beside the step it
// checks (split, the steps would pass their state through arguments).
#[test]
fn every_angle_of_the_fast_path_is_within_1e_9_deg_of_plain_libm() {
    let dir = tempfile::tempdir().unwrap();
    let channels = 37;
    let n = 60_000;
    let w = Workload::create(
        dir.path(),
        "hot-path",
        channels,
        channels,
        StageSet::Checked,
        n,
        0.1,
        2026,
    )
    .unwrap();
    let inputs = InputColumns {
        magnetometer: true,
        gyro: false,
        temperature: true,
    };
    let mut pipeline = Pipeline::build(&w.site, inputs, &Registry::builtin()).unwrap();
    let raw = &w.raw;
    let samples = raw.to_samples();
    // Batch sizes that leave every tail length of the 4-lane kernel.
    let sizes = [1usize, 2, 3, 4, 5, 7, 64, 333, 4096];
    let (mut start, mut k) = (0, 0);
    let mut compared = [0usize; 2];
    let mut worst = 0.0f64;
    let mut batch = Batch::with_capacity(4096);
    while start < n {
        let end = (start + sizes[k % sizes.len()]).min(n);
        k += 1;
        batch.clear();
        for (j, s) in samples[start..end].iter().enumerate() {
            batch.push(&inclino::convert::raw_input(s, raw.slot[start + j]));
        }
        pipeline.process(&mut batch).unwrap();
        for j in 0..batch.len() {
            let i = start + j;
            let sensor = &w.site.context.channels[raw.slot[i] as usize].sensor;
            let (a, m) = (
                sensor.accelerometer.as_ref().unwrap(),
                sensor.magnetometer.as_ref().unwrap(),
            );
            let temp_c = raw.temp_c[i];
            let g = plain_correct(a, samples[i].accel_raw, temp_c);
            let t = plain_correct(m, samples[i].mag_raw, temp_c);
            let plain = angles(&g, Some(&t));
            let r = &batch.results;
            let check = |what: &str, ours: f64, plain_deg: f64, worst: &mut f64| {
                let d = angle_diff_deg(ours, plain_deg);
                assert!(
                    d <= TOL_DEG,
                    "sample {i} (zenith {:.6} deg): {what} {ours} vs plain {plain_deg} ({d:e} deg)",
                    raw.true_zenith_deg[i]
                );
                *worst = worst.max(d);
            };
            check(
                "zenith",
                r.zenith_deg[j],
                plain.zenith_rad.to_degrees(),
                &mut worst,
            );
            check(
                "tilt1",
                r.tilt1_deg[j],
                plain.tilt1_rad.to_degrees(),
                &mut worst,
            );
            check(
                "tilt2",
                r.tilt2_deg[j],
                plain.tilt2_rad.to_degrees(),
                &mut worst,
            );
            check(
                "dip",
                r.dip_deg[j],
                plain.dip_rad.unwrap().to_degrees(),
                &mut worst,
            );
            assert!((r.gravity[j] - plain.gravity).abs() < 1e-12);
            assert!((r.field_nt[j] - plain.field.unwrap()).abs() < 1e-8);
            let dev = m.deviation.unwrap();
            let near_vertical = Flag::NEAR_VERTICAL.is_set(batch.flags[j]);
            assert_eq!(
                near_vertical,
                plain.zenith_rad.to_degrees() < workload::NEAR_VERTICAL_DEG
                    || plain.zenith_rad.to_degrees() > 180.0 - workload::NEAR_VERTICAL_DEG,
                "sample {i}: near_vertical flag"
            );
            if near_vertical {
                // Near the top only the heading exists (the curve read at the heading);
                // near the bottom not even that.
                if plain.zenith_rad.to_degrees() < 90.0 {
                    let h = plain.heading_rad.unwrap().to_degrees();
                    let expected = wrap_360(h + plain_deviation_deg(&dev, h));
                    check("heading", r.heading_deg[j], expected, &mut worst);
                } else {
                    assert!(
                        r.heading_deg[j].is_nan(),
                        "sample {i}: heading at the bottom"
                    );
                }
                assert!(r.azimuth_deg[j].is_nan() && r.sighting_deg[j].is_nan());
                compared[1] += 1;
            } else {
                let az = plain.azimuth_rad.unwrap().to_degrees();
                let delta = plain_deviation_deg(&dev, az);
                check(
                    "sighting",
                    r.sighting_deg[j],
                    plain.sighting_rad.to_degrees(),
                    &mut worst,
                );
                check(
                    "azimuth",
                    r.azimuth_deg[j],
                    wrap_360(az + delta),
                    &mut worst,
                );
                let h = plain.heading_rad.unwrap().to_degrees();
                check("heading", r.heading_deg[j], wrap_360(h + delta), &mut worst);
                compared[0] += 1;
            }
        }
        start = end;
    }
    // Both branches were exercised over the orientation space.
    assert_eq!(compared[0] + compared[1], n);
    assert!(
        compared[1] > 50,
        "too few near-vertical samples: {compared:?}"
    );
    eprintln!("hot path vs plain libm: {n} samples, worst {worst:e} deg");
}
