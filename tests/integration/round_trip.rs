//! Calibrate, then process: sensors with random errors over the promised space (offsets up
//! to 5 % of amplitude, gains within 5 %, misalignments up to 2 deg, temperature
//! coefficients of both signs, hard iron up to 20 % of the Earth field), synthetic rotary,
//! thermal, turn and swing runs from the forward model, every fit, then the pipeline over
//! random orientations; the angles must come back.

use inclino::Pipeline;
use inclino::registry::Registry;
use inclino::sim::{self, ErrorRanges, Rng, TablePosition};
use inclino::site::Site;
use inclino_deviation::{DeviationPair, ReferenceField, TurnRow, fit_deviation, fit_hard_iron};
use inclino_misalignment::{RotaryFit, RotaryPosition, fit_rotary};
use inclino_sdk::model::{self, Orientation, Vec3, wrap_180};
use inclino_sdk::{
    Batch, InputColumns, RawInput, SensorCalibration, SiteReference, TriadCalibration, TriadKind,
};
use inclino_temperature::{ThermalRow, fit_thermal};
use proptest::prelude::*;

const F_NT: f64 = 50_000.0;
const REFERENCE_C: f64 = 20.0;

fn site_with(sensor: SensorCalibration, dip_deg: f64, stages: &[&str]) -> Site {
    let reference = SiteReference {
        field_nt: Some(F_NT),
        dip_deg: Some(dip_deg),
        ..Default::default()
    };
    Site::in_memory("round-trip", reference, vec![sensor], stages)
}

fn run_pipeline(site: &Site, samples: &[RawInput]) -> Batch {
    let inputs = InputColumns {
        magnetometer: true,
        gyro: false,
        temperature: true,
    };
    let mut pipeline = Pipeline::build(site, inputs, &Registry::builtin()).expect("stages build");
    let mut batch = Batch::with_capacity(samples.len());
    for s in samples {
        batch.push(s);
    }
    pipeline.process(&mut batch).expect("pipeline runs");
    batch
}

fn raw(t_s: f64, temp_c: f64, accel: [f64; 3], mag: [f64; 3]) -> RawInput {
    RawInput {
        slot: 0,
        channel: 1,
        seq: t_s as u64,
        t_s,
        temp_c,
        accel,
        mag,
        gyro: [f64::NAN; 3],
        flags: 0,
    }
}

fn rotary(
    kind: TriadKind,
    truth: &TriadCalibration,
    reference: Vec3,
    positions: &[TablePosition],
    noise: f64,
    rng: &mut Rng,
) -> RotaryFit {
    let rows: Vec<RotaryPosition> = positions
        .iter()
        .map(|p| RotaryPosition {
            sighting_deg: p.sighting_deg,
            zenith_deg: p.zenith_deg,
            azimuth_deg: p.azimuth_deg,
            u: sim::raw_signal(
                truth,
                &p.orientation().to_body(&reference),
                REFERENCE_C,
                noise,
                rng,
            ),
        })
        .collect();
    fit_rotary(kind, &rows, reference).expect("rotary fit")
}

fn thermal(
    truth: &TriadCalibration,
    base: &TriadCalibration,
    reference: Vec3,
    positions: &[TablePosition],
    kind: TriadKind,
    rng: &mut Rng,
) -> TriadCalibration {
    let mut rows = Vec::new();
    for temp_c in [-10.0, 3.0, 20.0, 31.0, 50.0] {
        for p in positions {
            rows.push(ThermalRow {
                sighting_deg: p.sighting_deg,
                zenith_deg: p.zenith_deg,
                azimuth_deg: p.azimuth_deg,
                u: sim::raw_signal(
                    truth,
                    &p.orientation().to_body(&reference),
                    temp_c,
                    0.0,
                    rng,
                ),
                temp_c,
            });
        }
    }
    let fit = fit_thermal(kind, base, &rows, reference, REFERENCE_C).expect("thermal fit");
    TriadCalibration {
        temperature: Some(fit.coefficients),
        ..base.clone()
    }
}

fn angle_error_deg(got: f64, want_rad: f64) -> f64 {
    wrap_180(got - want_rad.to_degrees()).abs()
}

/// The whole chain, noise-free; returns the worst angle error in degrees.
///
/// Long: one scenario with real processes and files, run once, each check beside the step it
/// checks (split, the steps would pass their state through arguments).
fn calibrate_then_process(seed: u64, dip_deg: f64) -> f64 {
    let mut rng = Rng::new(seed);
    let truth = sim::random_sensor(&mut rng, F_NT, &ErrorRanges::default());
    let true_accel = truth.accelerometer.clone().unwrap();
    let true_mag = truth.magnetometer.clone().unwrap();
    let g_ref = model::gravity_fixed(1.0);
    let t_ref = model::field_fixed(F_NT, dip_deg.to_radians());

    // Lab: rotary table at the reference temperature, unequal steps.
    let pos_a = sim::table_positions(&mut rng, false, 4.0);
    let pos_m = sim::table_positions(&mut rng, true, 4.0);
    let lab_mag = sim::in_the_lab(&true_mag);
    let accel = rotary(
        TriadKind::Accelerometer,
        &true_accel,
        g_ref,
        &pos_a,
        0.0,
        &mut rng,
    )
    .to_triad();
    let mag = rotary(
        TriadKind::Magnetometer,
        &lab_mag,
        t_ref,
        &pos_m,
        0.0,
        &mut rng,
    )
    .to_triad();

    // Lab: thermal chamber, a few orientations at five temperatures.
    let few_a: Vec<TablePosition> = pos_a.iter().step_by(6).copied().collect();
    let few_m: Vec<TablePosition> = pos_m.iter().step_by(9).copied().collect();
    let accel = thermal(
        &true_accel,
        &accel,
        g_ref,
        &few_a,
        TriadKind::Accelerometer,
        &mut rng,
    );
    let mag = thermal(
        &lab_mag,
        &mag,
        t_ref,
        &few_m,
        TriadKind::Magnetometer,
        &mut rng,
    );
    let mut sensor = SensorCalibration {
        kind: Default::default(),
        serial: None,
        accelerometer: Some(accel),
        magnetometer: Some(mag),
        gyro: None,
    };

    // Site: a turn about axis 3 at unequal steps, with the mounting's hard iron.
    let (az0, zen0) = (rng.uniform(0.0, 360.0), rng.uniform(20.0, 70.0));
    let mut turn = Vec::new();
    let mut psi = 0.0;
    while psi < 360.0 {
        let o = Orientation::from_deg(az0, zen0, 17.0 + psi);
        let (gb, tb) = sim::body_vectors(&o, 1.0, F_NT, dip_deg);
        turn.push(TurnRow {
            m: sim::raw_signal(&true_mag, &tb, REFERENCE_C, 0.0, &mut rng),
            turn_deg: Some(psi),
            accel: Some(sim::raw_signal(
                &true_accel,
                &gb,
                REFERENCE_C,
                0.0,
                &mut rng,
            )),
        });
        psi += rng.uniform(15.0, 40.0);
    }
    let reference = ReferenceField {
        field_nt: F_NT,
        dip_deg: Some(dip_deg),
    };
    let hard = fit_hard_iron(&sensor, &turn, Some(reference)).expect("hard-iron fit");
    sensor.magnetometer.as_mut().unwrap().hard_iron = Some(hard.hard_iron);

    // Site: a swing; the measured azimuths are what the pipeline reports so far.
    let stages = ["temperature", "misalignment", "orientation"];
    let mut swing_truth = Vec::new();
    let mut swing = Vec::new();
    let mut az = rng.uniform(0.0, 20.0);
    while az < 360.0 {
        let o = Orientation::from_deg(az, 40.0, 25.0);
        let (gb, tb) = sim::body_vectors(&o, 1.0, F_NT, dip_deg);
        let temp = rng.uniform(-10.0, 50.0);
        swing.push(raw(
            swing.len() as f64,
            temp,
            sim::raw_signal(&true_accel, &gb, temp, 0.0, &mut rng),
            sim::raw_signal(&true_mag, &tb, temp, 0.0, &mut rng),
        ));
        swing_truth.push(az);
        az += rng.uniform(25.0, 50.0);
    }
    let measured = run_pipeline(&site_with(sensor.clone(), dip_deg, &stages), &swing);
    let pairs: Vec<DeviationPair> = swing_truth
        .iter()
        .zip(&measured.results.azimuth_deg)
        .map(|(r, m)| DeviationPair {
            reference_azimuth_deg: *r,
            measured_azimuth_deg: *m,
        })
        .collect();
    let deviation = fit_deviation(&pairs).expect("deviation fit");
    sensor.magnetometer.as_mut().unwrap().deviation = Some(deviation.coefficients);

    // Monitoring: random orientations and temperatures through every stage.
    let all = [
        "temperature",
        "misalignment",
        "orientation",
        "deviation",
        "anomaly",
    ];
    let mut truths = Vec::new();
    let mut samples = Vec::new();
    for k in 0..300 {
        let o = sim::random_orientation(&mut rng, 0.6, 179.4);
        let (gb, tb) = sim::body_vectors(&o, 1.0, F_NT, dip_deg);
        let temp = rng.uniform(-10.0, 50.0);
        samples.push(raw(
            k as f64,
            temp,
            sim::raw_signal(&true_accel, &gb, temp, 0.0, &mut rng),
            sim::raw_signal(&true_mag, &tb, temp, 0.0, &mut rng),
        ));
        truths.push(o);
    }
    let out = run_pipeline(&site_with(sensor, dip_deg, &all), &samples);
    let r = &out.results;
    let mut worst: f64 = 0.0;
    for (i, o) in truths.iter().enumerate() {
        assert_eq!(out.flags[i], 0, "sample {i} flagged {:#x}", out.flags[i]);
        worst = worst
            .max((r.zenith_deg[i] - o.zenith_rad.to_degrees()).abs())
            .max(angle_error_deg(r.sighting_deg[i], o.sighting_rad))
            .max(angle_error_deg(r.azimuth_deg[i], o.azimuth_rad))
            .max((r.field_nt[i] - F_NT).abs() / F_NT)
            .max((r.dip_deg[i] - dip_deg).abs());
    }
    worst
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, ..ProptestConfig::default() })]

    #[test]
    fn noise_free_calibration_recovers_every_angle(seed in any::<u64>(), dip_deg in -75.0f64..80.0) {
        let worst = calibrate_then_process(seed, dip_deg);
        prop_assert!(worst < 1e-6, "worst angle error {worst} deg");
    }
}

/// With noise: rotary calibration from noisy table readings, then noisy samples. Each
/// angle's error must stay within 5 sigma of its propagated uncertainty: sample noise plus
/// the fit's own parameter covariance, pushed through the angle function by its Jacobian.
#[test]
fn noisy_errors_stay_within_the_propagated_bound() {
    let dip_deg: f64 = 66.0;
    let (noise_a, noise_m) = (1e-4, 0.1); // raw units: 40 micro-g, 1 nT
    let mut rng = Rng::new(7);
    let ranges = ErrorRanges {
        temp_offset: [0.0; 2],
        temp_scale: [0.0; 2],
        hard_iron_ratio: 0.0,
        ..ErrorRanges::default()
    };
    let mut truth = sim::random_sensor(&mut rng, F_NT, &ranges);
    for t in [&mut truth.accelerometer, &mut truth.magnetometer] {
        let t = t.as_mut().unwrap();
        t.temperature = None;
        t.hard_iron = None;
    }
    let (ta, tm) = (
        truth.accelerometer.clone().unwrap(),
        truth.magnetometer.clone().unwrap(),
    );
    let g_ref = model::gravity_fixed(1.0);
    let t_ref = model::field_fixed(F_NT, dip_deg.to_radians());
    let pos_a = sim::table_positions(&mut rng, false, 4.0);
    let pos_m = sim::table_positions(&mut rng, true, 4.0);
    let fa = rotary(
        TriadKind::Accelerometer,
        &ta,
        g_ref,
        &pos_a,
        noise_a,
        &mut rng,
    );
    let fm = rotary(
        TriadKind::Magnetometer,
        &tm,
        t_ref,
        &pos_m,
        noise_m,
        &mut rng,
    );
    let (ca, cm) = (fa.to_triad(), fm.to_triad());
    let correct = |c: &TriadCalibration, u: &[f64; 3]| {
        c.sensitivity().try_inverse().unwrap() * (Vec3::from(*u) - c.offset_vector())
    };
    let angles_of = |ua: &[f64; 3], um: &[f64; 3]| {
        let a = model::angles(&correct(&ca, ua), Some(&correct(&cm, um)));
        [a.zenith_rad, a.sighting_rad, a.azimuth_rad.unwrap()]
    };
    let mut checked = 0;
    let mut within_1_sigma = 0;
    for _ in 0..2000 {
        let o = sim::random_orientation(&mut rng, 5.0, 175.0);
        let (gb, tb) = sim::body_vectors(&o, 1.0, F_NT, dip_deg);
        let ua = sim::raw_signal(&ta, &gb, REFERENCE_C, noise_a, &mut rng);
        let um = sim::raw_signal(&tm, &tb, REFERENCE_C, noise_m, &mut rng);
        let got = angles_of(&ua, &um);
        let want = [o.zenith_rad, o.sighting_rad, o.azimuth_rad];
        // Raw-signal variance per axis: white noise plus the calibration's prediction variance
        // x^T Cov x with x = (1, v) at the true field. Six raw signals: accelerometer 0..3,
        // magnetometer 3..6.
        let exact = [ta.forward(&gb), tm.forward(&tb)];
        let mut var = [0.0; 6];
        for (k, (fit, v, n)) in [(&fa, gb, noise_a), (&fm, tb, noise_m)]
            .into_iter()
            .enumerate()
        {
            for (axis, stats) in fit.axes.iter().enumerate() {
                let cov = stats.covariance.expect("redundant design");
                let x = [1.0, v[0], v[1], v[2]];
                let p: f64 = (0..4)
                    .map(|r| (0..4).map(|c| x[r] * cov[r][c] * x[c]).sum::<f64>())
                    .sum();
                var[3 * k + axis] = n * n + p;
            }
        }
        // Jacobian of the angles in the raw signals, by central differences at the exact signal.
        let at = |signals: [f64; 6]| {
            angles_of(
                &[signals[0], signals[1], signals[2]],
                &[signals[3], signals[4], signals[5]],
            )
        };
        let base = [
            exact[0][0],
            exact[0][1],
            exact[0][2],
            exact[1][0],
            exact[1][1],
            exact[1][2],
        ];
        let mut sd = [0.0f64; 3];
        for (j, var_j) in var.iter().enumerate() {
            let h = var_j.sqrt() * 1e-3;
            let (mut up, mut down) = (base, base);
            up[j] += h;
            down[j] -= h;
            let (plus, minus) = (at(up), at(down));
            for q in 0..3 {
                let d = wrap_180((plus[q] - minus[q]).to_degrees()).to_radians() / (2.0 * h);
                sd[q] += d * d * var_j;
            }
        }
        for q in 0..3 {
            let sigma = sd[q].sqrt();
            let err = wrap_180((got[q] - want[q]).to_degrees()).to_radians().abs();
            assert!(
                err <= 5.0 * sigma + 1e-12,
                "angle {q}: error {err:e} rad > 5 sigma ({sigma:e}) at {o:?}"
            );
            checked += 1;
            if err <= sigma {
                within_1_sigma += 1;
            }
        }
    }
    // The bound must not be vacuous: most errors lie well inside it.
    let fraction = within_1_sigma as f64 / checked as f64;
    assert!(
        fraction > 0.55,
        "only {fraction} of errors within 1 sigma: bound too loose or wrong"
    );
}
