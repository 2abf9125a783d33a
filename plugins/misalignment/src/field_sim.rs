//! Simulated field-calibration logs from the forward model (docs/math.md), for the tests,
//! the comparison with the rotary fit (`examples/field_vs_rotary.rs`) and the CLI tests: a
//! sensor with every error of the model (accelerometer offsets, gains, misalignments;
//! magnetometer offsets, gains, misalignments, hard iron, in-plane soft iron), turned by
//! hand through still poses with a tumble in between (with motion acceleration), white
//! noise and quantisation. Deterministic for a seed.

use inclino_sdk::TriadCalibration;
use inclino_sdk::model::{self, Mat3, Vec3};
use inclino_sdk::rng::Rng;
use nalgebra::{Quaternion, UnitQuaternion};

use crate::field::LogSample;

/// A simulated sensor: the true triads in the housing frame.
#[derive(Debug, Clone, PartialEq)]
pub struct SimSensor {
    pub accel: TriadCalibration,
    /// With `hard_iron` and `soft_iron`.
    pub mag: TriadCalibration,
}

/// How the log is made.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimConfig {
    /// Still poses: the first six near the axes up and down (within 20 deg), the rest random.
    pub poses: usize,
    /// Samples held still at each pose, and samples of each move between poses.
    pub hold: usize,
    pub moves: usize,
    /// White noise of one reading and the quantisation step, raw units.
    pub accel_noise: f64,
    pub accel_lsb: f64,
    pub mag_noise: f64,
    pub mag_lsb: f64,
    /// Peak linear acceleration during a move, g.
    pub motion_g: f64,
    pub field_nt: f64,
    pub dip_deg: f64,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            poses: 24,
            hold: 100,
            moves: 60,
            accel_noise: 1e-3,
            accel_lsb: 5e-4,
            mag_noise: 100.0,
            mag_lsb: 100.0,
            motion_g: 0.3,
            field_nt: 50_000.0,
            dip_deg: 66.0,
        }
    }
}

/// A log and what made it.
#[derive(Debug, Clone)]
pub struct SimLog {
    pub samples: Vec<LogSample>,
    /// The fixed-to-housing rotation of each still pose.
    pub poses: Vec<Mat3>,
}

/// A sensor with random errors: accelerometer gains within 5 %, offsets within 0.05 g,
/// misalignments within 1 deg; magnetometer gains within 5 %, offsets within 1000 nT,
/// misalignments within 2 deg, hard iron within 5000 nT, soft iron within 5 %.
pub fn random_sensor(rng: &mut Rng) -> SimSensor {
    let triad = |rng: &mut Rng, mis_deg: f64, offset: f64| {
        let mis = mis_deg.to_radians();
        let mut matrix = [[0.0; 3]; 3];
        for (i, row) in matrix.iter_mut().enumerate() {
            let k = 1.0 + rng.uniform(-0.05, 0.05);
            for (j, m) in row.iter_mut().enumerate() {
                *m = if i == j {
                    k
                } else {
                    k * rng.uniform(-mis, mis)
                };
            }
        }
        TriadCalibration {
            offset: [0, 1, 2].map(|_| rng.uniform(-offset, offset)),
            matrix,
            ..Default::default()
        }
    };
    let accel = triad(rng, 1.0, 0.05);
    let mut mag = triad(rng, 2.0, 1000.0);
    mag.hard_iron = Some([0, 1, 2].map(|_| rng.uniform(-5000.0, 5000.0)));
    let off = rng.uniform(-0.03, 0.03);
    mag.soft_iron = Some([
        [1.0 + rng.uniform(-0.05, 0.05), off],
        [off, 1.0 + rng.uniform(-0.05, 0.05)],
    ]);
    SimSensor { accel, mag }
}

fn random_rotation(rng: &mut Rng) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(
        rng.normal(),
        rng.normal(),
        rng.normal(),
        rng.normal(),
    ))
}

/// A rotation taking the fixed vertical to `axis` (body axis `axis` along gravity, with
/// `sign`), turned about the vertical by a random angle and tilted by up to `tilt_deg`.
fn pose_near_axis(rng: &mut Rng, axis: usize, sign: f64, tilt_deg: f64) -> UnitQuaternion<f64> {
    // fixed_to_body R with R (0,0,1) = sign e_axis.
    let mut target = Vec3::zeros();
    target[axis] = sign;
    let base = UnitQuaternion::rotation_between(&Vec3::z(), &target)
        .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vec3::x_axis(), std::f64::consts::PI));
    let spin =
        UnitQuaternion::from_axis_angle(&Vec3::z_axis(), rng.uniform(0.0, 360.0f64.to_radians()));
    let tilt_axis =
        nalgebra::Unit::new_normalize(Vec3::new(rng.normal(), rng.normal(), rng.normal()));
    let tilt = UnitQuaternion::from_axis_angle(&tilt_axis, rng.uniform(0.0, tilt_deg.to_radians()));
    tilt * base * spin
}

fn quantise(x: f64, lsb: f64) -> f64 {
    if lsb > 0.0 {
        (x / lsb).round() * lsb
    } else {
        x
    }
}

/// Raw readings of the sensor for housing-frame gravity `g` (plus motion `acc`, g) and
/// field `t`, with noise and quantisation.
pub fn reading(s: &SimSensor, c: &SimConfig, g: &Vec3, t: &Vec3, rng: &mut Rng) -> LogSample {
    let a = s.accel.forward(g);
    let m = s.mag.forward(t);
    LogSample {
        a: [0, 1, 2].map(|i| quantise(a[i] + c.accel_noise * rng.normal(), c.accel_lsb)),
        m: Some([0, 1, 2].map(|i| quantise(m[i] + c.mag_noise * rng.normal(), c.mag_lsb))),
    }
}

/// The log of one session: `c.poses` poses, the first six near the axes up and down.
pub fn simulate(s: &SimSensor, c: &SimConfig, rng: &mut Rng) -> SimLog {
    let poses: Vec<Mat3> = (0..c.poses)
        .map(|k| {
            if k < 6 {
                pose_near_axis(rng, k / 2, if k % 2 == 0 { 1.0 } else { -1.0 }, 20.0)
            } else {
                random_rotation(rng)
            }
            .to_rotation_matrix()
            .into_inner()
        })
        .collect();
    simulate_at(s, c, &poses, rng)
}

/// An orientation with gravity along the housing direction `down` (a unit vector), turned
/// about the vertical by a random angle.
pub fn pose_with_gravity(rng: &mut Rng, down: &Vec3) -> Mat3 {
    let base = UnitQuaternion::rotation_between(&Vec3::z(), down)
        .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vec3::x_axis(), std::f64::consts::PI));
    let spin =
        UnitQuaternion::from_axis_angle(&Vec3::z_axis(), rng.uniform(0.0, std::f64::consts::TAU));
    (base * spin).to_rotation_matrix().into_inner()
}

/// A random orientation (fixed-to-housing rotation), uniform over the rotations.
pub fn random_pose(rng: &mut Rng) -> Mat3 {
    random_rotation(rng).to_rotation_matrix().into_inner()
}

/// The log of a session through the given poses (fixed-to-housing rotations).
pub fn simulate_at(s: &SimSensor, c: &SimConfig, poses: &[Mat3], rng: &mut Rng) -> SimLog {
    let g_fixed = model::gravity_fixed(1.0);
    let t_fixed = model::field_fixed(c.field_nt, c.dip_deg.to_radians());
    let quats: Vec<UnitQuaternion<f64>> = poses.iter().map(UnitQuaternion::from_matrix).collect();
    let mut samples = Vec::new();
    for (k, q) in quats.iter().enumerate() {
        let r = q.to_rotation_matrix().into_inner();
        for _ in 0..c.hold {
            samples.push(reading(s, c, &(r * g_fixed), &(r * t_fixed), rng));
        }
        if let Some(next) = quats.get(k + 1) {
            let push = Vec3::new(rng.normal(), rng.normal(), rng.normal()).normalize() * c.motion_g;
            for i in 1..=c.moves {
                let x = i as f64 / (c.moves + 1) as f64;
                let sm = x * x * (3.0 - 2.0 * x);
                let qi = q.slerp(next, sm);
                let ri = qi.to_rotation_matrix().into_inner();
                let acc = push * (std::f64::consts::TAU * x).sin();
                samples.push(reading(s, c, &(ri * g_fixed + acc), &(ri * t_fixed), rng));
            }
        }
    }
    SimLog {
        samples,
        poses: quats
            .iter()
            .map(|q| q.to_rotation_matrix().into_inner())
            .collect(),
    }
}

/// The accelerometer's `S = L Q`: `L` lower triangular with a positive diagonal (what the
/// field fit recovers) and `Q` the rotation of the accelerometer frame in the housing.
pub fn lq(s: &Mat3) -> (Mat3, Mat3) {
    let qr = s.transpose().qr();
    let (q, r) = (qr.q(), qr.r());
    let d = Mat3::from_diagonal(&Vec3::from_fn(|i, _| r[(i, i)].signum()));
    // S^T = Q R = (Q D)(D R); S = (D R)^T (Q D)^T.
    ((d * r).transpose(), (q * d).transpose())
}

/// The true parameters in the fit's order (`FieldFit::names`, misalignments fitted):
/// accelerometer `o`, `L` (S11, S21, S22, S31, S32, S33), magnetometer `c = o + S h`,
/// `M = S W^-1 Q^T` (row-major), dip (rad).
pub fn true_params(s: &SimSensor, c: &SimConfig) -> Vec<f64> {
    let (l, q) = lq(&s.accel.sensitivity());
    let mut p: Vec<f64> = s.accel.offset.to_vec();
    for (i, j) in [(0, 0), (1, 0), (1, 1), (2, 0), (2, 1), (2, 2)] {
        p.push(l[(i, j)]);
    }
    let sm = s.mag.sensitivity();
    let cm = s.mag.offset_vector() + sm * Vec3::from(s.mag.hard_iron.unwrap_or([0.0; 3]));
    let w_inv = s
        .mag
        .soft_iron_matrix()
        .try_inverse()
        .unwrap_or(Mat3::identity());
    let m = sm * w_inv * q.transpose();
    p.extend(cm.iter());
    for i in 0..3 {
        for j in 0..3 {
            p.push(m[(i, j)]);
        }
    }
    p.push(c.dip_deg.to_radians());
    p
}
