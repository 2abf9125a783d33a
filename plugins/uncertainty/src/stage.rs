//! The uncertainty stage: a 1-sigma for each sample's zenith, azimuth and sighting angle
//! from the channel's rotary-fit covariance and reading noise (`ChannelContext::uncertainty`,
//! read from the sensor file's `[fit.rotary.<kind>]` tables), propagated linearly through
//! the angle functions (`propagate`). Configure it after `orientation` (and after
//! `deviation` and `anomaly` when they are used): it reads the corrected body vectors and
//! fills `zenith_sd_deg`, `azimuth_sd_deg`, `sighting_sd_deg` where the angle exists.
//!
//! What it covers: the rotary-table calibration's parameter uncertainty and the white noise
//! of one reading. What it does not: the thermal, hard-iron and deviation fits (each is
//! fitted on top of the rotary calibration and absorbs part of its error; the sensor file
//! does not record their cross-covariance), the change of the noise by the temperature
//! correction (a factor `1 / (1 + s1 dT + s2 dT^2)`, under 1 % over a normal range), and
//! errors of the reference field. A channel whose sensor file has no covariance for a
//! triad (calibrated before the covariance was recorded, or an ideal sensor) gets empty
//! cells for the angles that triad feeds.

use inclino_sdk::uncertainty::TriadUncertainty;
use inclino_sdk::{Access, Columns};
use inclino_sdk::{
    Batch, BuildError, Mat3, SiteContext, Stage, StageError, StagePlugin, TriadCalibration, Vec3,
};
use serde::Deserialize;

use crate::propagate::{body_covariance, jacobians, sd};

/// `[[stages]] type = "uncertainty"`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UncertaintyConfig {
    /// Scales the per-reading noise the rotary fit estimated: 1 when a sample is one reading
    /// like a table position, `1 / sqrt(n)` when it averages n such readings, 0 for the
    /// calibration part alone.
    #[serde(default = "one")]
    pub noise_factor: f64,
}

fn one() -> f64 {
    1.0
}

impl Default for UncertaintyConfig {
    fn default() -> Self {
        Self { noise_factor: 1.0 }
    }
}

/// One triad's precomputed propagation inputs.
#[derive(Debug, Clone)]
struct Triad {
    /// `W S^-1`, `W` the in-plane soft iron (docs/soft-iron.md), `S^-1` without it.
    s_inv: Mat3,
    hard_iron: Vec3,
    /// `W^-1` with a soft iron: the field before it, `W^-1 v`, is what the elements saw.
    soft_iron_inverse: Option<Mat3>,
    uncertainty: TriadUncertainty,
}

impl Triad {
    fn of(cal: Option<&TriadCalibration>, u: Option<&TriadUncertainty>) -> Option<Triad> {
        let (cal, u) = (cal?, u?);
        // The sensor file was validated: S and W are invertible.
        let s_inv = cal.sensitivity().try_inverse()?;
        let (s_inv, soft_iron_inverse) = match cal.soft_iron {
            Some(_) => {
                let w = cal.soft_iron_matrix();
                (w * s_inv, Some(w.try_inverse()?))
            }
            None => (s_inv, None),
        };
        Some(Triad {
            s_inv,
            hard_iron: Vec3::from(cal.hard_iron.unwrap_or([0.0; 3])),
            soft_iron_inverse,
            uncertainty: u.clone(),
        })
    }

    fn covariance(&self, v: &Vec3, noise_factor: f64) -> Mat3 {
        let seen = match &self.soft_iron_inverse {
            Some(w_inv) => w_inv * v + self.hard_iron,
            None => v + self.hard_iron,
        };
        body_covariance(&self.s_inv, &self.uncertainty, &seen, noise_factor)
    }
}

pub struct UncertaintyStage {
    noise_factor: f64,
    /// Per slot: accelerometer and magnetometer.
    triads: Vec<[Option<Triad>; 2]>,
}

impl StagePlugin for UncertaintyStage {
    const TYPE: &'static str = "uncertainty";
    /// The angles' 1-sigma from the body vectors, where the angle exists.
    const ACCESS: Access = Access {
        reads: &[Columns::CalibratedTriads, Columns::Angles],
        writes: &[Columns::Uncertainty],
    };
    type Config = UncertaintyConfig;

    fn build(config: UncertaintyConfig, site: &SiteContext) -> Result<Box<dyn Stage>, BuildError> {
        let f = config.noise_factor;
        if !(f.is_finite() && f >= 0.0) {
            return Err(BuildError::BadOption {
                stage: Self::TYPE,
                key: "noise_factor",
                reason: format!("{f} is not a factor >= 0"),
            });
        }
        let triads = site
            .channels
            .iter()
            .map(|c| {
                [
                    Triad::of(
                        c.sensor.accelerometer.as_ref(),
                        c.uncertainty.accelerometer.as_ref(),
                    ),
                    Triad::of(
                        c.sensor.magnetometer.as_ref(),
                        c.uncertainty.magnetometer.as_ref(),
                    ),
                ]
            })
            .collect();
        Ok(Box::new(UncertaintyStage {
            noise_factor: f,
            triads,
        }))
    }
}

impl Stage for UncertaintyStage {
    fn type_name(&self) -> &'static str {
        Self::TYPE
    }

    fn process(&mut self, batch: &mut Batch) -> Result<(), StageError> {
        for i in 0..batch.len() {
            let slot = batch.slot[i];
            let [accel, mag] = self
                .triads
                .get(slot as usize)
                .ok_or(StageError::UnknownSlot {
                    stage: Self::TYPE,
                    slot,
                })?;
            let r = &mut batch.results;
            r.zenith_sd_deg[i] = f64::NAN;
            r.azimuth_sd_deg[i] = f64::NAN;
            r.sighting_sd_deg[i] = f64::NAN;
            let Some(accel) = accel else { continue };
            let g = Vec3::from(Batch::triad_at(&batch.accel, i));
            if !(r.zenith_deg[i].is_finite() && g.iter().all(|x| x.is_finite())) {
                continue;
            }
            let t = Vec3::from(Batch::triad_at(&batch.mag, i));
            let has_t = r.azimuth_deg[i].is_finite() && t.iter().all(|x| x.is_finite());
            let j = jacobians(&g, has_t.then_some(&t));
            let cov_g = accel.covariance(&g, self.noise_factor);
            r.zenith_sd_deg[i] = sd(&j.zenith_g, &cov_g).to_degrees();
            if r.sighting_deg[i].is_finite() {
                r.sighting_sd_deg[i] = sd(&j.sighting_g, &cov_g).to_degrees();
            }
            if has_t && let Some(mag) = mag {
                let cov_t = mag.covariance(&t, self.noise_factor);
                let var = sd(&j.azimuth_g, &cov_g).powi(2) + sd(&j.azimuth_t, &cov_t).powi(2);
                r.azimuth_sd_deg[i] = var.sqrt().to_degrees();
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use inclino_sdk::model::{self, Orientation};
    use inclino_sdk::{
        CalibrationUncertainty, ChannelContext, RawInput, SensorCalibration, TriadUncertainty,
    };

    fn uncertainty(noise: f64) -> TriadUncertainty {
        let mut covariance = [[[0.0; 4]; 4]; 3];
        for c in covariance.iter_mut() {
            c[0][0] = 1e-8;
        }
        TriadUncertainty {
            covariance,
            noise: [noise; 3],
            dof: 100,
        }
    }

    fn channel(id: u32, with_uncertainty: bool) -> ChannelContext {
        ChannelContext {
            id,
            sensor_path: "test".into(),
            sensor: SensorCalibration {
                kind: Default::default(),
                serial: None,
                accelerometer: Some(TriadCalibration::default()),
                magnetometer: Some(TriadCalibration::default()),
                gyro: None,
            },
            installation_azimuth_deg: None,
            uncertainty: if with_uncertainty {
                CalibrationUncertainty {
                    accelerometer: Some(uncertainty(1e-4)),
                    magnetometer: Some(uncertainty(1.0)),
                }
            } else {
                CalibrationUncertainty::default()
            },
        }
    }

    /// With a soft iron, the propagated body covariance matches a Monte Carlo of the raw
    /// errors (offset, gain row and noise of each axis at the field the elements saw,
    /// `W^-1 t + h`) through the misalignment stage's correction `W (S^-1 (u - o) - h)`.
    #[test]
    fn soft_iron_covariance_matches_monte_carlo() {
        use inclino_sdk::rng::Rng;
        let cal = TriadCalibration {
            offset: [30.0, -20.0, 10.0],
            matrix: [[1.03, 0.02, 0.0], [-0.01, 0.98, 0.01], [0.0, 0.02, 1.01]],
            hard_iron: Some([400.0, -250.0, 150.0]),
            soft_iron: Some([[0.90, 0.03], [0.03, 1.05]]),
            ..Default::default()
        };
        let mut covariance = [[[0.0; 4]; 4]; 3];
        for (i, c) in covariance.iter_mut().enumerate() {
            c[0][0] = 4.0;
            c[i + 1][i + 1] = 4e-9;
            c[2][2] += 1e-8;
        }
        let unc = TriadUncertainty {
            covariance,
            noise: [1.5, 1.0, 2.0],
            dof: 1_000_000,
        };
        let triad = Triad::of(Some(&cal), Some(&unc)).unwrap();
        let t = Vec3::new(18_000.0, -9_000.0, 45_000.0);
        let predicted = triad.covariance(&t, 1.0);

        let s_inv = cal.sensitivity().try_inverse().unwrap();
        let w = cal.soft_iron_matrix();
        let h = Vec3::from(cal.hard_iron.unwrap());
        let seen = w.try_inverse().unwrap() * t + h;
        let mut rng = Rng::new(5);
        let n = 40_000;
        let draws: Vec<Vec3> = (0..n)
            .map(|_| {
                let mut u = cal.forward(&t);
                for i in 0..3 {
                    let c = &unc.covariance[i];
                    let mut e = c[0][0].sqrt() * rng.normal() + unc.noise[i] * rng.normal();
                    for k in 0..3 {
                        e += c[k + 1][k + 1].sqrt() * rng.normal() * seen[k];
                    }
                    u[i] += e;
                }
                w * (s_inv * (u - cal.offset_vector()) - h)
            })
            .collect();
        let mean = draws.iter().sum::<Vec3>() / n as f64;
        assert!((mean - t).norm() < 0.1, "{mean} vs {t}");
        let empirical = draws
            .iter()
            .map(|d| (d - mean) * (d - mean).transpose())
            .sum::<Mat3>()
            / (n - 1) as f64;
        for i in 0..3 {
            for j in 0..3 {
                let scale = (predicted[(i, i)] * predicted[(j, j)]).sqrt();
                assert!(
                    (empirical[(i, j)] - predicted[(i, j)]).abs() < 0.03 * scale,
                    "({i}, {j}): {} vs {}",
                    empirical[(i, j)],
                    predicted[(i, j)]
                );
            }
        }
        // Without the soft iron in the propagation the (0, 0) term is off by W's 0.9^2.
        let plain = Triad::of(
            Some(&TriadCalibration {
                soft_iron: None,
                ..cal.clone()
            }),
            Some(&unc),
        )
        .unwrap()
        .covariance(&t, 1.0);
        assert!((plain[(0, 0)] - empirical[(0, 0)]).abs() > 0.1 * empirical[(0, 0)]);
    }

    /// A batch as the orientation stage leaves it: ideal body vectors and the angles.
    fn batch(slots: &[u32], o: &Orientation, with_field: bool) -> Batch {
        let mut b = Batch::with_capacity(slots.len());
        let g = o.to_body(&model::gravity_fixed(1.0));
        let t = o.to_body(&model::field_fixed(50_000.0, 66.2f64.to_radians()));
        for (k, &slot) in slots.iter().enumerate() {
            b.push(&RawInput {
                slot,
                channel: slot + 1,
                seq: k as u64,
                t_s: k as f64,
                temp_c: f64::NAN,
                accel: [g[0], g[1], g[2]],
                mag: if with_field {
                    [t[0], t[1], t[2]]
                } else {
                    [f64::NAN; 3]
                },
                gyro: [f64::NAN; 3],
                flags: 0,
            });
            let a = model::angles(&g, with_field.then_some(&t));
            b.results.zenith_deg[k] = a.zenith_rad.to_degrees();
            b.results.sighting_deg[k] = a.sighting_rad.to_degrees();
            b.results.azimuth_deg[k] = a.azimuth_rad.map_or(f64::NAN, f64::to_degrees);
        }
        b
    }

    fn build(channels: Vec<ChannelContext>, noise_factor: f64) -> Box<dyn Stage> {
        let site = SiteContext {
            channels,
            ..Default::default()
        };
        UncertaintyStage::build(UncertaintyConfig { noise_factor }, &site).unwrap()
    }

    #[test]
    fn fills_every_angle_it_can_and_leaves_the_rest_empty() {
        let mut stage = build(vec![channel(1, true), channel(2, false)], 1.0);
        let o = Orientation::from_deg(40.0, 60.0, 100.0);
        let mut b = batch(&[0, 1], &o, true);
        stage.process(&mut b).unwrap();
        let r = &b.results;
        for sd in [
            r.zenith_sd_deg[0],
            r.azimuth_sd_deg[0],
            r.sighting_sd_deg[0],
        ] {
            assert!(sd.is_finite() && sd > 0.0, "{sd}");
        }
        // The channel without a recorded covariance: empty.
        for sd in [
            r.zenith_sd_deg[1],
            r.azimuth_sd_deg[1],
            r.sighting_sd_deg[1],
        ] {
            assert!(sd.is_nan());
        }
        // Without a field no azimuth, so no azimuth sigma.
        let mut b = batch(&[0], &o, false);
        stage.process(&mut b).unwrap();
        assert!(b.results.zenith_sd_deg[0].is_finite());
        assert!(b.results.azimuth_sd_deg[0].is_nan());
        // Where the orientation stage left the angles empty (near the vertical), so is sigma.
        let mut b = batch(&[0], &o, true);
        b.results.sighting_deg[0] = f64::NAN;
        b.results.azimuth_deg[0] = f64::NAN;
        stage.process(&mut b).unwrap();
        assert!(b.results.zenith_sd_deg[0].is_finite());
        assert!(b.results.sighting_sd_deg[0].is_nan() && b.results.azimuth_sd_deg[0].is_nan());
    }

    #[test]
    fn noise_factor_scales_the_noise_part_only() {
        let o = Orientation::from_deg(10.0, 90.0, 0.0);
        let sd_with = |f: f64| {
            let mut stage = build(vec![channel(1, true)], f);
            let mut b = batch(&[0], &o, true);
            stage.process(&mut b).unwrap();
            b.results.zenith_sd_deg[0].to_radians()
        };
        // At zenith 90 and sighting 0, g = (-1, 0, 0): theta moves with g3 alone, and the
        // variance of g3 is (noise^2 f^2 + var o3) dof / (dof - 2).
        let k = 100.0 / 98.0;
        for f in [0.0f64, 0.5, 1.0] {
            let want = ((1e-8 * f * f + 1e-8) * k).sqrt();
            assert!(
                (sd_with(f) - want).abs() < 1e-12 * want.max(1e-300),
                "factor {f}"
            );
        }
    }

    #[test]
    fn a_bad_noise_factor_is_refused() {
        let site = SiteContext::default();
        for f in [-1.0, f64::NAN] {
            let e = UncertaintyStage::build(UncertaintyConfig { noise_factor: f }, &site);
            assert!(matches!(
                e,
                Err(BuildError::BadOption {
                    key: "noise_factor",
                    ..
                })
            ));
        }
    }

    #[test]
    fn unknown_slot_is_an_error() {
        let mut stage = build(vec![channel(1, true)], 1.0);
        let mut b = batch(&[3], &Orientation::from_deg(1.0, 50.0, 2.0), true);
        assert!(stage.process(&mut b).is_err());
    }
}
