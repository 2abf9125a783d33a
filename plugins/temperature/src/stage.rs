//! The temperature stage: removes each axis's second-order offset and scale drift so that
//! the signal is what the triad would give at its reference temperature.
//!
//! Inverse of the model in docs/math.md: `u'_i = o_i + (u_i - o_i - o1 dT - o2 dT^2) /
//! (1 + s1 dT + s2 dT^2)`, after which the misalignment stage's `S^-1 (u' - o)` holds.

use inclino_sdk::{Access, Columns};
use inclino_sdk::{
    Batch, BuildError, Flag, SiteContext, Stage, StageError, StagePlugin, TriadCalibration,
    TriadColumns,
};
use serde::Deserialize;

/// `[[stages]] type = "temperature"`: no options; the coefficients come from each channel's
/// sensor file (`[<triad>.temperature]`).
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TemperatureConfig {}

/// Per-axis drift of one triad.
#[derive(Debug, Clone, Copy)]
struct Drift {
    reference_c: f64,
    zero: [f64; 3],
    offset: [[f64; 2]; 3],
    scale: [[f64; 2]; 3],
}

impl Drift {
    fn of(triad: Option<&TriadCalibration>) -> Option<Drift> {
        let t = triad?;
        let c = t.temperature.as_ref()?;
        Some(Drift {
            reference_c: c.reference_c,
            zero: t.offset,
            offset: c.offset,
            scale: c.scale,
        })
    }

    #[inline]
    fn correct(&self, cols: &mut TriadColumns, i: usize, temp_c: f64) {
        let dt = temp_c - self.reference_c;
        for (axis, col) in cols.iter_mut().enumerate() {
            let [o1, o2] = self.offset[axis];
            let [s1, s2] = self.scale[axis];
            let zero = self.zero[axis];
            col[i] =
                zero + (col[i] - zero - o1 * dt - o2 * dt * dt) / (1.0 + s1 * dt + s2 * dt * dt);
        }
    }
}

/// Per slot: drift of accelerometer, magnetometer, gyro.
pub struct TemperatureStage {
    drifts: Vec<[Option<Drift>; 3]>,
}

impl StagePlugin for TemperatureStage {
    const TYPE: &'static str = "temperature";
    /// Its drift model is in the raw signals; it removes the drift from them.
    const ACCESS: Access = Access {
        reads: &[Columns::RawTriads],
        writes: &[Columns::CorrectedTriads],
    };
    type Config = TemperatureConfig;

    fn build(_config: TemperatureConfig, site: &SiteContext) -> Result<Box<dyn Stage>, BuildError> {
        let drifts: Vec<[Option<Drift>; 3]> = site
            .channels
            .iter()
            .map(|c| {
                [
                    Drift::of(c.sensor.accelerometer.as_ref()),
                    Drift::of(c.sensor.magnetometer.as_ref()),
                    Drift::of(c.sensor.gyro.as_ref()),
                ]
            })
            .collect();
        if !site.inputs.temperature
            && let Some(c) = site
                .channels
                .iter()
                .zip(&drifts)
                .find(|(_, d)| d.iter().any(Option::is_some))
                .map(|(c, _)| c)
        {
            return Err(BuildError::MissingInput {
                stage: Self::TYPE,
                what: format!(
                    "a `temp_c` column in the input: channel {} ({}) has temperature coefficients",
                    c.id, c.sensor_path
                ),
            });
        }
        Ok(Box::new(TemperatureStage { drifts }))
    }
}

impl Stage for TemperatureStage {
    fn type_name(&self) -> &'static str {
        Self::TYPE
    }

    fn process(&mut self, batch: &mut Batch) -> Result<(), StageError> {
        for i in 0..batch.len() {
            let slot = batch.slot[i];
            let drifts = self
                .drifts
                .get(slot as usize)
                .ok_or(StageError::UnknownSlot {
                    stage: Self::TYPE,
                    slot,
                })?;
            if drifts.iter().all(Option::is_none) {
                continue;
            }
            let temp_c = batch.temp_c[i];
            let columns = [&mut batch.accel, &mut batch.mag, &mut batch.gyro];
            for (drift, cols) in drifts.iter().zip(columns) {
                let Some(drift) = drift else { continue };
                if temp_c.is_finite() {
                    drift.correct(cols, i, temp_c);
                } else {
                    // Without a temperature the drift cannot be removed: never pass an
                    // uncorrected value on as if it were corrected.
                    Batch::set_triad_at(cols, i, [f64::NAN; 3]);
                    batch.flags[i] |= Flag::INVALID_INPUT.0;
                }
            }
        }
        Ok(())
    }
}
