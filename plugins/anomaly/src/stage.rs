//! The anomaly stage's per-sample field checks: |g|, |T| and dip against the site
//! reference, each with a tolerance (the drilling industry's survey QC checks).
//! A |T| or dip outside tolerance flags `anomaly`; a |g| outside flags `gravity`.

use inclino_sdk::{Batch, BuildError, Flag, SiteContext, Stage, StageError, StagePlugin};
use serde::Deserialize;

/// `[[stages]] type = "anomaly"`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AnomalyConfig {
    /// Allowed | |g| - G |, in g.
    #[serde(default = "default_gravity_tolerance")]
    pub gravity_tolerance: f64,
    /// Allowed | |T| - F |, in nT.
    #[serde(default = "default_field_tolerance_nt")]
    pub field_tolerance_nt: f64,
    /// Allowed | dip - I |, in degrees.
    #[serde(default = "default_dip_tolerance_deg")]
    pub dip_tolerance_deg: f64,
}

fn default_gravity_tolerance() -> f64 {
    0.003
}
fn default_field_tolerance_nt() -> f64 {
    300.0
}
fn default_dip_tolerance_deg() -> f64 {
    0.45
}

impl Default for AnomalyConfig {
    fn default() -> Self {
        Self {
            gravity_tolerance: default_gravity_tolerance(),
            field_tolerance_nt: default_field_tolerance_nt(),
            dip_tolerance_deg: default_dip_tolerance_deg(),
        }
    }
}

pub struct AnomalyStage {
    gravity: f64,
    field_nt: f64,
    dip_deg: f64,
    config: AnomalyConfig,
}

impl StagePlugin for AnomalyStage {
    const TYPE: &'static str = "anomaly";
    type Config = AnomalyConfig;

    fn build(config: AnomalyConfig, site: &SiteContext) -> Result<Box<dyn Stage>, BuildError> {
        for (key, v) in [
            ("gravity_tolerance", config.gravity_tolerance),
            ("field_tolerance_nt", config.field_tolerance_nt),
            ("dip_tolerance_deg", config.dip_tolerance_deg),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(BuildError::BadOption {
                    stage: Self::TYPE,
                    key,
                    reason: format!("{v} is not a positive number"),
                });
            }
        }
        let reference = &site.reference;
        let (Some(field_nt), Some(dip_deg)) = (reference.field_nt, reference.dip_deg) else {
            return Err(BuildError::MissingInput {
                stage: Self::TYPE,
                what: "a site reference field: give [site] latitude_deg, longitude_deg and date \
                       (the World Magnetic Model), or a measured [site.reference] with field_nt \
                       and dip_deg"
                    .into(),
            });
        };
        Ok(Box::new(AnomalyStage {
            gravity: reference.gravity,
            field_nt,
            dip_deg,
            config,
        }))
    }
}

impl Stage for AnomalyStage {
    fn type_name(&self) -> &'static str {
        Self::TYPE
    }

    fn process(&mut self, batch: &mut Batch) -> Result<(), StageError> {
        let r = &batch.results;
        let c = &self.config;
        for i in 0..batch.flags.len() {
            // A NaN comparison is false: an absent figure raises no flag.
            if (r.gravity[i] - self.gravity).abs() > c.gravity_tolerance {
                batch.flags[i] |= Flag::GRAVITY.0;
            }
            if (r.field_nt[i] - self.field_nt).abs() > c.field_tolerance_nt
                || (r.dip_deg[i] - self.dip_deg).abs() > c.dip_tolerance_deg
            {
                batch.flags[i] |= Flag::ANOMALY.0;
            }
        }
        Ok(())
    }
}
