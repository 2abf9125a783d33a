//! Monte Carlo over the forward model (docs/math.md "Sensor model"): for each sample a sensor
//! drawn from the grade, an orientation drawn from the working range and a temperature from
//! its range; the raw signals `u = o + o1 dT + (1 + s1 dT) (S v)` plus noise are processed
//! as an uncompensated instrument would (nominal calibration: `v = u`) and the angles of
//! `inclino_sdk::model` are compared with the truth.
//!
//! The draws: `S = diag(1 + k_i) (I + M)` with `k_i` within +-half the mismatch (so any two
//! transfer ratios differ by at most the mismatch) and each off-diagonal `M_ij` (the
//! paper's eps_ij, mu_ij) within the misalignment; zero signals `o_i` and the drift
//! coefficients within their limits; both triads independently. Gimbal frame errors turn
//! only the magnetometer's frame: it sees the field at zenith `theta + d delta` and
//! sighting `phi + d beta` while theta and phi come from the accelerometer (the model the
//! paper's gimbal formula follows from, see `analytic`). Orientations: azimuth and sighting
//! uniform in [0, 360), zenith uniform in its range.

use inclino_sdk::model::{self, Orientation};
use inclino_sdk::{TemperatureCoefficients, TriadCalibration, Vec3};

use crate::spec::{Angle, Draw, Grade, WorkingRange};
use inclino_sdk::rng::Rng;

/// One simulated sample: the true angles and the absolute errors, radians.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub azimuth_rad: f64,
    pub zenith_rad: f64,
    pub sighting_rad: f64,
    /// |error| of `[zenith, azimuth, sighting]`, radians (angle differences wrapped).
    pub error_rad: [f64; 3],
}

/// Worst case and 95th percentile of one angle's error, radians.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spread {
    pub max_rad: f64,
    pub p95_rad: f64,
}

fn draw(rng: &mut Rng, limit: f64, how: Draw) -> f64 {
    // Every draw takes the same numbers from the generator whatever the limit, so one seed
    // gives the same orientations for every grade.
    let x = match how {
        Draw::Uniform => rng.uniform(-1.0, 1.0),
        Draw::Extreme => rng.sign(),
    };
    limit * x
}

/// A triad with errors drawn from the grade; amplitude 1 (errors are fractions of it).
pub fn draw_triad(
    rng: &mut Rng,
    grade: &Grade,
    range: &WorkingRange,
    how: Draw,
) -> TriadCalibration {
    let mut matrix = [[0.0; 3]; 3];
    let mut offset = [0.0; 3];
    let mut t_offset = [[0.0; 2]; 3];
    let mut t_scale = [[0.0; 2]; 3];
    for i in 0..3 {
        let k = 1.0 + draw(rng, grade.gain_mismatch / 2.0, how);
        for (j, m) in matrix[i].iter_mut().enumerate() {
            let c = draw(rng, grade.misalignment_rad, how);
            *m = if i == j { k } else { k * c };
        }
        offset[i] = draw(rng, grade.zero_ratio, how);
        t_offset[i][0] = draw(rng, grade.temp_zero_per_k, how);
        t_scale[i][0] = draw(rng, grade.temp_gain_per_k, how);
    }
    TriadCalibration {
        offset,
        matrix,
        hard_iron: None,
        soft_iron: None,
        deviation: None,
        temperature: Some(TemperatureCoefficients {
            reference_c: range.reference_c,
            offset: t_offset,
            scale: t_scale,
        }),
    }
}

fn wrapped_abs(d: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    ((d + PI).rem_euclid(TAU) - PI).abs()
}

/// `samples` draws from `seed`; the same inputs give the same samples on every platform.
pub fn simulate(
    grade: &Grade,
    dip_rad: f64,
    range: &WorkingRange,
    how: Draw,
    samples: usize,
    seed: u64,
) -> Vec<Sample> {
    let mut rng = Rng::new(seed);
    let gravity = model::gravity_fixed(1.0);
    let field = model::field_fixed(1.0, dip_rad);
    let mut out = Vec::with_capacity(samples);
    for _ in 0..samples {
        let o = Orientation {
            azimuth_rad: rng.uniform(0.0, std::f64::consts::TAU),
            zenith_rad: rng.uniform(range.zenith_min_rad, range.zenith_max_rad),
            sighting_rad: rng.uniform(0.0, std::f64::consts::TAU),
        };
        let temp_c = rng.uniform(range.temp_min_c, range.temp_max_c);
        let accel = draw_triad(&mut rng, grade, range, how);
        let mag = draw_triad(&mut rng, grade, range, how);
        let frame = Orientation {
            zenith_rad: o.zenith_rad + draw(&mut rng, grade.gimbal_rad, how),
            sighting_rad: o.sighting_rad + draw(&mut rng, grade.gimbal_rad, how),
            ..o
        };
        let mut noisy = |t: &TriadCalibration, v: &Vec3| {
            let u = t.forward_at(v, temp_c);
            Vec3::new(
                u[0] + grade.noise * rng.normal(),
                u[1] + grade.noise * rng.normal(),
                u[2] + grade.noise * rng.normal(),
            )
        };
        let ua = noisy(&accel, &o.to_body(&gravity));
        let um = noisy(&mag, &frame.to_body(&field));
        let a = model::angles(&ua, Some(&um));
        let azimuth = a.azimuth_rad.unwrap_or(f64::NAN);
        out.push(Sample {
            azimuth_rad: o.azimuth_rad,
            zenith_rad: o.zenith_rad,
            sighting_rad: o.sighting_rad,
            error_rad: [
                (a.zenith_rad - o.zenith_rad).abs(),
                wrapped_abs(azimuth - o.azimuth_rad),
                wrapped_abs(a.sighting_rad - o.sighting_rad),
            ],
        });
    }
    out
}

/// Largest and 95th-percentile (nearest rank) error of `angle` over the samples.
pub fn spread(samples: &[Sample], angle: Angle) -> Spread {
    let mut e: Vec<f64> = samples.iter().map(|s| s.error_rad[angle.index()]).collect();
    if e.is_empty() {
        return Spread {
            max_rad: f64::NAN,
            p95_rad: f64::NAN,
        };
    }
    e.sort_by(f64::total_cmp);
    let rank = ((0.95 * e.len() as f64).ceil() as usize).clamp(1, e.len());
    Spread {
        max_rad: e[e.len() - 1],
        p95_rad: e[rank - 1],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analytic;
    use crate::spec::DipTerm;

    fn range(zmin: f64, zmax: f64) -> WorkingRange {
        WorkingRange {
            zenith_min_rad: zmin.to_radians(),
            zenith_max_rad: zmax.to_radians(),
            temp_min_c: 20.0,
            temp_max_c: 20.0,
            reference_c: 20.0,
        }
    }

    const DIP: f64 = 1.155; // about 66.2 deg

    #[test]
    fn an_ideal_sensor_has_no_error() {
        let s = simulate(
            &Grade::default(),
            DIP,
            &range(5.0, 175.0),
            Draw::Uniform,
            2000,
            3,
        );
        for a in Angle::ALL {
            assert!(spread(&s, a).max_rad < 1e-12, "{}", a.name());
        }
    }

    #[test]
    fn reproducible_for_a_seed() {
        let g = Grade {
            misalignment_rad: 1e-3,
            noise: 1e-4,
            ..Default::default()
        };
        let r = range(5.0, 175.0);
        let a = simulate(&g, DIP, &r, Draw::Uniform, 500, 9);
        assert_eq!(a, simulate(&g, DIP, &r, Draw::Uniform, 500, 9));
        assert_ne!(a, simulate(&g, DIP, &r, Draw::Uniform, 500, 10));
        // The orientations do not depend on the grade.
        let b = simulate(&Grade::default(), DIP, &r, Draw::Extreme, 500, 9);
        assert!(a.iter().zip(&b).all(|(x, y)| x.zenith_rad == y.zenith_rad
            && x.azimuth_rad == y.azimuth_rad
            && x.sighting_rad == y.sighting_rad));
    }

    #[test]
    fn orientations_cover_the_range() {
        let s = simulate(
            &Grade::default(),
            DIP,
            &range(20.0, 60.0),
            Draw::Uniform,
            5000,
            1,
        );
        let (lo, hi) = s.iter().fold((f64::MAX, f64::MIN), |(lo, hi), x| {
            (lo.min(x.zenith_rad), hi.max(x.zenith_rad))
        });
        assert!(lo >= 20f64.to_radians() && lo < 21f64.to_radians());
        assert!(hi <= 60f64.to_radians() && hi > 59f64.to_radians());
    }

    #[test]
    fn gimbal_errors_reach_the_first_order_worst_case_but_not_the_paper_bound() {
        // First order, d alpha = tan I sin a dd + (cos t - tan I sin t cos a) db; at the
        // corners dd, db = +-limit its largest magnitude over the orientations is
        // max_a tan I |sin a| + sqrt(1 + tan^2 I cos^2 a).
        let limit = 1e-3;
        let g = Grade {
            gimbal_rad: limit,
            ..Default::default()
        };
        let s = simulate(&g, DIP, &range(0.5, 179.5), Draw::Extreme, 100_000, 5);
        let got = spread(&s, Angle::Azimuth).max_rad;
        let b = DIP.tan();
        let worst = (0..=9000)
            .map(|k| {
                let a = (k as f64 / 100.0).to_radians();
                b * a.sin() + (1.0 + b * b * a.cos().powi(2)).sqrt()
            })
            .fold(0.0, f64::max)
            * limit;
        assert!(got <= worst * 1.01, "{got} > {worst}");
        assert!(got >= worst * 0.95, "{got} well below {worst}");
        let paper = analytic::gimbal(limit, limit, b);
        assert!(paper > worst * 1.4, "paper {paper}, model {worst}");
        // Zenith and sighting come from the accelerometer: untouched.
        assert!(spread(&s, Angle::Zenith).max_rad < 1e-12);
    }

    #[test]
    fn accelerometer_misalignment_stays_within_the_paper_zenith_bound() {
        let eps = 1e-3;
        let g = Grade {
            misalignment_rad: eps,
            ..Default::default()
        };
        let r = range(5.0, 175.0);
        let s = simulate(&g, DIP, &r, Draw::Extreme, 50_000, 2);
        let p = analytic::paper_bounds(&g, DIP, &r, DipTerm::Tan);
        let z = spread(&s, Angle::Zenith);
        assert!(z.max_rad <= p.zenith.total_rad(), "{z:?} vs {:?}", p.zenith);
        // And the simulation is not trivially small.
        assert!(z.max_rad > 0.5 * eps);
        assert!(z.p95_rad <= z.max_rad);
    }

    #[test]
    fn gain_mismatch_moves_zenith_although_the_paper_has_no_term_for_it() {
        // tan theta = rho / g3: a relative error k between axis 3 and the others moves theta
        // by k sin theta cos theta, up to k / 2 at 45 deg.
        let k = 6e-3;
        let g = Grade {
            gain_mismatch: k,
            ..Default::default()
        };
        let s = simulate(&g, DIP, &range(5.0, 175.0), Draw::Extreme, 50_000, 4);
        let z = spread(&s, Angle::Zenith).max_rad;
        assert!(z > 0.4 * k && z <= 0.5 * k * 1.01, "{z}");
        let p = analytic::paper_bounds(&g, DIP, &range(5.0, 175.0), DipTerm::Tan);
        assert_eq!(p.zenith.total_rad(), 0.0);
    }

    #[test]
    fn noise_spreads_as_its_sigma() {
        // Zenith at 90 deg: theta error = noise on axis 3 (in radians, for unit gravity).
        let sigma = 1e-4;
        let g = Grade {
            noise: sigma,
            ..Default::default()
        };
        let s = simulate(&g, DIP, &range(90.0, 90.0), Draw::Uniform, 40_000, 8);
        let p95 = spread(&s, Angle::Zenith).p95_rad;
        // |N(0, sigma)| has its 95th percentile at 1.96 sigma.
        assert!((p95 / sigma - 1.96).abs() < 0.05, "{}", p95 / sigma);
    }

    #[test]
    fn percentile_by_nearest_rank() {
        let s: Vec<Sample> = (1..=100)
            .map(|k| Sample {
                azimuth_rad: 0.0,
                zenith_rad: 0.0,
                sighting_rad: 0.0,
                error_rad: [k as f64; 3],
            })
            .collect();
        let sp = spread(&s, Angle::Azimuth);
        assert_eq!((sp.max_rad, sp.p95_rad), (100.0, 95.0));
        assert!(spread(&[], Angle::Zenith).max_rad.is_nan());
    }
}
