//! The orientation stage: angles and quality figures from ideal body components
//! (docs/math.md, "Angles from corrected body components"), four samples at a time
//! through `kernel`, then the per-sample decisions (flags, what is left empty).

use inclino_sdk::{Access, Columns};
use inclino_sdk::{
    Batch, BuildError, Flag, SiteContext, Stage, StageError, StagePlugin, TriadColumns,
};
use serde::Deserialize;
use wide::f64x4;

use crate::kernel::{self, Lanes};

/// `[[stages]] type = "orientation"`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OrientationConfig {
    /// Below this zenith (and above 180 minus it) azimuth and sighting are ill-conditioned:
    /// they are left empty, the sample is flagged `near_vertical`, and heading is reported.
    #[serde(default = "default_near_vertical_deg")]
    pub near_vertical_deg: f64,
    /// A |g| further than this from 1 g is flagged `gravity`: a coarse check that every
    /// site has, tilt-only ones included (the anomaly stage's is against a measured
    /// reference and needs a magnetometer); a wrong calibration gives |g| of 0.4 or 2.
    /// 0 turns it off (docs/operating-mistakes.md).
    #[serde(default = "default_gravity_limit_g")]
    pub gravity_limit_g: f64,
}

fn default_near_vertical_deg() -> f64 {
    0.5
}

fn default_gravity_limit_g() -> f64 {
    0.2
}

impl Default for OrientationConfig {
    fn default() -> Self {
        Self {
            near_vertical_deg: default_near_vertical_deg(),
            gravity_limit_g: default_gravity_limit_g(),
        }
    }
}

pub struct OrientationStage {
    near_vertical_rad: f64,
    /// Infinite when off.
    gravity_limit_g: f64,
}

impl StagePlugin for OrientationStage {
    const TYPE: &'static str = "orientation";
    /// Angles and tilts from the ideal body components.
    const ACCESS: Access = Access {
        reads: &[Columns::CalibratedTriads],
        writes: &[Columns::Angles, Columns::Tilts],
    };
    type Config = OrientationConfig;

    fn build(config: OrientationConfig, _site: &SiteContext) -> Result<Box<dyn Stage>, BuildError> {
        let limit = config.near_vertical_deg;
        if !(limit.is_finite() && (0.0..90.0).contains(&limit)) {
            return Err(BuildError::BadOption {
                stage: Self::TYPE,
                key: "near_vertical_deg",
                reason: format!("{limit} is not in [0, 90) degrees"),
            });
        }
        let gravity = config.gravity_limit_g;
        if !(gravity.is_finite() && gravity >= 0.0) {
            return Err(BuildError::BadOption {
                stage: Self::TYPE,
                key: "gravity_limit_g",
                reason: format!("{gravity} is not a |g| tolerance in g, 0 (off) or more"),
            });
        }
        Ok(Box::new(OrientationStage {
            near_vertical_rad: limit.to_radians(),
            gravity_limit_g: if gravity == 0.0 {
                f64::INFINITY
            } else {
                gravity
            },
        }))
    }
}

/// Four samples of a column from `i` (NaN past the end).
#[inline(always)]
fn load(col: &[f64], i: usize, m: usize) -> f64x4 {
    let mut a = [f64::NAN; 4];
    a[..m].copy_from_slice(&col[i..i + m]);
    f64x4::new(a)
}

#[inline(always)]
fn load_triad(cols: &TriadColumns, i: usize, m: usize) -> [f64x4; 3] {
    [
        load(&cols[0], i, m),
        load(&cols[1], i, m),
        load(&cols[2], i, m),
    ]
}

fn finite(v: [f64; 3]) -> bool {
    v.iter().all(|x| x.is_finite())
}

impl Stage for OrientationStage {
    fn type_name(&self) -> &'static str {
        Self::TYPE
    }

    fn process(&mut self, batch: &mut Batch) -> Result<(), StageError> {
        let pi = std::f64::consts::PI;
        let n = batch.len();
        let any_gyro = batch.gyro[0].iter().any(|w| w.is_finite());
        let mut i = 0;
        while i < n {
            let m = (n - i).min(4);
            let g = load_triad(&batch.accel, i, m);
            let t = load_triad(&batch.mag, i, m);
            let k = kernel::angles(&Lanes { g, t });
            let gyro_azimuth = if any_gyro {
                let w = load_triad(&batch.gyro, i, m);
                let (_, _, st, ct, sp, cp) = kernel::theta_phi_sin_cos(&g);
                kernel::azimuth(&w, st, ct, sp, cp).to_array()
            } else {
                [f64::NAN; 4]
            };
            let [
                zenith,
                sighting,
                azimuth,
                heading,
                tilt1,
                tilt2,
                gravity,
                field,
                dip,
            ] = [
                k.zenith, k.sighting, k.azimuth, k.heading, k.tilt1, k.tilt2, k.gravity, k.field,
                k.dip,
            ]
            .map(|x| x.to_array());
            for j in 0..m {
                let s = i + j;
                let gs = Batch::triad_at(&batch.accel, s);
                if !finite(gs) {
                    continue;
                }
                if gravity[j] == 0.0 {
                    batch.flags[s] |= Flag::INVALID_INPUT.0;
                    continue;
                }
                let has_field = finite(Batch::triad_at(&batch.mag, s)) && field[j] > 0.0;
                let r = &mut batch.results;
                r.zenith_deg[s] = zenith[j].to_degrees();
                r.tilt1_deg[s] = tilt1[j].to_degrees();
                r.tilt2_deg[s] = tilt2[j].to_degrees();
                r.gravity[s] = gravity[j];
                if (gravity[j] - 1.0).abs() > self.gravity_limit_g {
                    batch.flags[s] |= Flag::GRAVITY.0;
                }
                if has_field {
                    r.field_nt[s] = field[j];
                    r.dip_deg[s] = dip[j].to_degrees();
                }
                let near_top = zenith[j] < self.near_vertical_rad;
                let near_bottom = zenith[j] > pi - self.near_vertical_rad;
                if near_top || near_bottom {
                    batch.flags[s] |= Flag::NEAR_VERTICAL.0;
                    // Only alpha + phi is defined at zenith 0; at 180 not even that.
                    if near_top && has_field {
                        r.heading_deg[s] = heading[j].to_degrees();
                    }
                    continue;
                }
                r.sighting_deg[s] = sighting[j].to_degrees();
                if has_field {
                    r.azimuth_deg[s] = azimuth[j].to_degrees();
                    r.heading_deg[s] = heading[j].to_degrees();
                }
                if gyro_azimuth[j].is_finite() {
                    r.gyro_azimuth_deg[s] = gyro_azimuth[j].to_degrees();
                }
            }
            i += m;
        }
        Ok(())
    }
}
