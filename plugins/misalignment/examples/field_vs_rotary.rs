//! The field calibration against the rotary-table fit on the same simulated sensors
//! (docs/calibration.md, "Field against rotary"): parameter errors and the angle errors of
//! fresh orientations, for the same number of poses / positions and the same noise.
//!
//! `cargo run --release -p inclino-misalignment --example field_vs_rotary [SENSORS]`
//!
//! Each sensor has every error of the forward model (`field_sim::random_sensor`). Field:
//! `SimConfig::default()` (24 still poses of 100 samples, tumble between them). Rotary: 24
//! table positions (zenith 30, 70, 110, 150 deg x sighting every 60 deg, azimuths 0, 90,
//! 180, 270 deg in turn), each reading the mean of the same number of samples as a field
//! pose keeps (100 less the two half-window trims), with the same noise and quantisation.

use inclino_misalignment::field::{FieldFit, FieldReference, StillRule, fit_field};
use inclino_misalignment::field_sim::{self, SimConfig};
use inclino_misalignment::{RotaryFit, RotaryPosition, fit_rotary};
use inclino_sdk::model::{self, Mat3, Orientation, Vec3};
use inclino_sdk::rng::Rng;
use inclino_sdk::{TriadCalibration, TriadKind};

fn rms(xs: &[f64]) -> f64 {
    (xs.iter().map(|x| x * x).sum::<f64>() / xs.len().max(1) as f64).sqrt()
}

fn wrap180(x: f64) -> f64 {
    (x + 540.0).rem_euclid(360.0) - 180.0
}

/// zenith, azimuth, tilt 1, tilt 2 in degrees.
fn angles(g: &Vec3, t: &Vec3) -> [f64; 4] {
    let a = model::angles(g, Some(t));
    [
        a.zenith_rad.to_degrees(),
        a.azimuth_rad.unwrap_or(f64::NAN).to_degrees(),
        a.tilt1_rad.to_degrees(),
        a.tilt2_rad.to_degrees(),
    ]
}

#[derive(Default)]
struct Errors {
    accel_offset: Vec<f64>,
    accel_matrix: Vec<f64>,
    mag_offset: Vec<f64>,
    mag_matrix: Vec<f64>,
    angles: [Vec<f64>; 4],
}

/// The simulation every sensor shares: the field log's configuration, the samples a
/// rotary reading averages (as many as a field pose keeps), and the fixed-frame references.
struct Sim {
    c: SimConfig,
    kept: usize,
    g_fixed: Vec3,
    t_fixed: Vec3,
}

fn main() {
    let sensors: u64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(10);
    let c = SimConfig::default();
    let kept = c.hold - 2 * (StillRule::default().window / 2);
    let g_fixed = model::gravity_fixed(1.0);
    let t_fixed = model::field_fixed(c.field_nt, c.dip_deg.to_radians());
    let sim = Sim {
        c,
        kept,
        g_fixed,
        t_fixed,
    };
    let (mut field, mut field_housing, mut rotary) =
        (Errors::default(), Errors::default(), Errors::default());
    for seed in 0..sensors {
        let mut rng = Rng::new(0xc0ffee + seed);
        let s = field_sim::random_sensor(&mut rng);
        let (l_true, q) = field_sim::lq(&s.accel.sensitivity());
        let f = field_fit(&s, &sim, &l_true, &mut rng, &mut field);
        let (ra, rm) = rotary_fits(&s, &sim, &mut rng, &mut rotary);
        fresh_orientations(
            &s,
            &sim,
            &q,
            &f,
            (&ra, &rm),
            &mut rng,
            [&mut field, &mut field_housing, &mut rotary],
        );
    }
    print_table(sensors, &sim, &field, &field_housing, &rotary);
}

/// The field calibration of one sensor from its simulated log, its parameter errors added
/// to `field` (the accelerometer's against its own frame, `l_true`).
fn field_fit(
    s: &field_sim::SimSensor,
    sim: &Sim,
    l_true: &Mat3,
    rng: &mut Rng,
    field: &mut Errors,
) -> FieldFit {
    let c = &sim.c;
    let truth = field_sim::true_params(s, c);
    let log = field_sim::simulate(s, c, rng);
    let f = fit_field(
        &log.samples,
        &StillRule::default(),
        FieldReference {
            gravity: 1.0,
            field_nt: Some(c.field_nt),
        },
    )
    .expect("the field log fits");
    for i in 0..3 {
        field
            .accel_offset
            .push(f.accelerometer.offset[i] - s.accel.offset[i]);
        field
            .mag_offset
            .push(f.magnetometer.as_ref().unwrap().offset[i] - truth[9 + i]);
        for j in 0..3 {
            field
                .accel_matrix
                .push(f.accelerometer.matrix[i][j] - l_true[(i, j)]);
            field
                .mag_matrix
                .push(f.magnetometer.as_ref().unwrap().matrix[i][j] - truth[12 + 3 * i + j]);
        }
    }
    f
}

/// The rotary fits of one sensor's accelerometer and magnetometer from its 24 table
/// positions, same noise, same samples per reading; their parameter errors (against the
/// housing) added to `rotary`.
fn rotary_fits(
    s: &field_sim::SimSensor,
    sim: &Sim,
    rng: &mut Rng,
    rotary: &mut Errors,
) -> (RotaryFit, RotaryFit) {
    let (c, kept, g_fixed, t_fixed) = (&sim.c, sim.kept, sim.g_fixed, sim.t_fixed);
    let mut acc_run = Vec::new();
    let mut mag_run = Vec::new();
    let mut k = 0;
    for zen in [30.0, 70.0, 110.0, 150.0] {
        for si in 0..6 {
            let sig = 60.0 * si as f64 + 15.0;
            let az = 90.0 * (k % 4) as f64;
            k += 1;
            let r = Orientation::from_deg(az, zen, sig).fixed_to_body();
            let (mut a, mut m) = (Vec3::zeros(), Vec3::zeros());
            for _ in 0..kept {
                let x = field_sim::reading(s, c, &(r * g_fixed), &(r * t_fixed), rng);
                a += Vec3::from(x.a);
                m += Vec3::from(x.m.unwrap());
            }
            let (a, m) = (a / kept as f64, m / kept as f64);
            acc_run.push(RotaryPosition {
                sighting_deg: sig,
                zenith_deg: zen,
                azimuth_deg: az,
                u: [a[0], a[1], a[2]],
            });
            mag_run.push(RotaryPosition {
                sighting_deg: sig,
                zenith_deg: zen,
                azimuth_deg: az,
                u: [m[0], m[1], m[2]],
            });
        }
    }
    let ra = fit_rotary(TriadKind::Accelerometer, &acc_run, g_fixed).expect("rotary accel");
    let rm = fit_rotary(TriadKind::Magnetometer, &mag_run, t_fixed).expect("rotary mag");
    let sm = s.mag.sensitivity();
    let c_true = s.mag.offset_vector() + sm * Vec3::from(s.mag.hard_iron.unwrap());
    let m_housing = sm * s.mag.soft_iron_matrix().try_inverse().unwrap();
    let sa = s.accel.sensitivity();
    for i in 0..3 {
        rotary.accel_offset.push(ra.offset[i] - s.accel.offset[i]);
        rotary.mag_offset.push(rm.offset[i] - c_true[i]);
        for j in 0..3 {
            rotary.accel_matrix.push(ra.matrix[i][j] - sa[(i, j)]);
            rotary.mag_matrix.push(rm.matrix[i][j] - m_housing[(i, j)]);
        }
    }
    (ra, rm)
}

/// The angle errors of 50 fresh orientations (zenith 10..170 deg), noise-free readings,
/// added to `errors`: the field fit against the accelerometer frame (`q`) and against the
/// housing, the rotary fit against the housing.
fn fresh_orientations(
    s: &field_sim::SimSensor,
    sim: &Sim,
    q: &Mat3,
    f: &FieldFit,
    (ra, rm): (&RotaryFit, &RotaryFit),
    rng: &mut Rng,
    errors: [&mut Errors; 3],
) {
    let [field, field_housing, rotary] = errors;
    let (g_fixed, t_fixed) = (sim.g_fixed, sim.t_fixed);
    let to_cal = |t: &TriadCalibration| (t.sensitivity().try_inverse().unwrap(), t.offset_vector());
    let (ra_inv, ra_o) = to_cal(&ra.to_triad());
    let (rm_inv, rm_o) = to_cal(&rm.to_triad());
    let mut n = 0;
    while n < 50 {
        let r: Mat3 = field_sim::random_pose(rng);
        let (g, t) = (r * g_fixed, r * t_fixed);
        let zen = model::zenith_rad(&g).to_degrees();
        if !(10.0..170.0).contains(&zen) {
            continue;
        }
        n += 1;
        let (ua, um) = (s.accel.forward(&g), s.mag.forward(&t));
        let (ua3, um3) = ([ua[0], ua[1], ua[2]], [um[0], um[1], um[2]]);
        let (fg, ft) = f.correct_with(&f.params, &ua3, Some(&um3));
        let est_field = angles(&fg, &ft.unwrap());
        let est_rot = angles(&(ra_inv * (ua - ra_o)), &(rm_inv * (um - rm_o)));
        let truth_acc = angles(&(q * g), &(q * t));
        let truth_housing = angles(&g, &t);
        for i in 0..4 {
            field.angles[i].push(wrap180(est_field[i] - truth_acc[i]));
            field_housing.angles[i].push(wrap180(est_field[i] - truth_housing[i]));
            rotary.angles[i].push(wrap180(est_rot[i] - truth_housing[i]));
        }
    }
}

/// The comparison as a Markdown table of RMS (and, for the angles, max) errors.
fn print_table(sensors: u64, sim: &Sim, field: &Errors, field_housing: &Errors, rotary: &Errors) {
    let (c, kept) = (&sim.c, sim.kept);
    println!(
        "{sensors} simulated sensors; {} field poses / rotary positions; noise {} g and {} nT a \
         reading (quantisation {} g, {} nT), {} samples a reading; F {} nT, dip {} deg; 50 \
         fresh orientations a sensor (zenith 10..170 deg), noise-free readings\n",
        c.poses, c.accel_noise, c.mag_noise, c.accel_lsb, c.mag_lsb, kept, c.field_nt, c.dip_deg
    );
    println!("| RMS error | field | rotary |");
    println!("|---|---|---|");
    println!(
        "| accelerometer offset, g | {:.2e} | {:.2e} |",
        rms(&field.accel_offset),
        rms(&rotary.accel_offset)
    );
    println!(
        "| accelerometer S element, raw/g | {:.2e} | {:.2e} |",
        rms(&field.accel_matrix),
        rms(&rotary.accel_matrix)
    );
    println!(
        "| magnetometer offset + hard iron, nT | {:.2} | {:.2} |",
        rms(&field.mag_offset),
        rms(&rotary.mag_offset)
    );
    println!(
        "| magnetometer S element, raw/nT | {:.2e} | {:.2e} |",
        rms(&field.mag_matrix),
        rms(&rotary.mag_matrix)
    );
    let names = ["zenith", "azimuth", "tilt 1", "tilt 2"];
    for (i, name) in names.iter().enumerate() {
        let max = |e: &Errors| e.angles[i].iter().fold(0.0f64, |m, x| m.max(x.abs()));
        println!(
            "| {name} (max), deg: accelerometer frame / housing | {:.4} ({:.4}) / {:.4} ({:.4}) | {:.4} ({:.4}) |",
            rms(&field.angles[i]),
            max(field),
            rms(&field_housing.angles[i]),
            max(field_housing),
            rms(&rotary.angles[i]),
            max(rotary)
        );
    }
    println!(
        "\nField parameters are those of the accelerometer's own frame (S lower triangular); \
         rotary ones of the housing. The field angles against the housing include the \
         accelerometer's mounting rotation, which only a table sees."
    );
}
