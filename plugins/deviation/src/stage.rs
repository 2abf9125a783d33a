//! The deviation stage: corrects the magnetic azimuth (and heading) by the sensor's A..E
//! deviation curve, `a + delta(a)`. Hard iron is removed earlier, as a body-frame vector, by
//! the misalignment stage (it is part of the triad correction in the sensor file).

use inclino_sdk::model::wrap_360;
use inclino_sdk::{Access, Columns};
use inclino_sdk::{Batch, BuildError, SiteContext, Stage, StageError, StagePlugin};
use serde::Deserialize;

use crate::curve::deviation_deg;

/// `[[stages]] type = "deviation"`: the coefficients come from each channel's sensor file
/// (`[magnetometer] deviation = [A, B, C, D, E]`).
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeviationConfig {}

pub struct DeviationStage {
    coefficients: Vec<Option<[f64; 5]>>,
}

impl StagePlugin for DeviationStage {
    const TYPE: &'static str = "deviation";
    /// It corrects the azimuth and heading.
    const ACCESS: Access = Access {
        reads: &[Columns::Angles],
        writes: &[Columns::Angles],
    };
    type Config = DeviationConfig;

    fn build(_config: DeviationConfig, site: &SiteContext) -> Result<Box<dyn Stage>, BuildError> {
        let coefficients = site
            .channels
            .iter()
            .map(|c| c.sensor.magnetometer.as_ref().and_then(|m| m.deviation))
            .collect();
        Ok(Box::new(DeviationStage { coefficients }))
    }
}

impl Stage for DeviationStage {
    fn type_name(&self) -> &'static str {
        Self::TYPE
    }

    fn process(&mut self, batch: &mut Batch) -> Result<(), StageError> {
        let r = &mut batch.results;
        for i in 0..batch.slot.len() {
            let slot = batch.slot[i];
            let c = self
                .coefficients
                .get(slot as usize)
                .ok_or(StageError::UnknownSlot {
                    stage: Self::TYPE,
                    slot,
                })?;
            let Some(c) = c else { continue };
            let azimuth = r.azimuth_deg[i];
            if azimuth.is_finite() {
                let delta = deviation_deg(c, azimuth);
                r.azimuth_deg[i] = wrap_360(azimuth + delta);
                r.heading_deg[i] = wrap_360(r.heading_deg[i] + delta);
            } else if r.heading_deg[i].is_finite() {
                // Near the vertical only the heading exists; the swing of a vertical sensor is
                // made in heading, so the curve is read at the heading.
                let heading = r.heading_deg[i];
                r.heading_deg[i] = wrap_360(heading + deviation_deg(c, heading));
            }
        }
        Ok(())
    }
}
