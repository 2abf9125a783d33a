//! The misalignment stage: raw triad signals to ideal body components, `v = S^-1 (u - o)`
//! (minus the hard iron for the magnetometer), or the paper's first-order form.

use inclino_sdk::{Access, Columns};
use inclino_sdk::{
    Batch, BuildError, Mat3, SiteContext, Stage, StageError, StagePlugin, TriadCalibration,
    TriadColumns, Vec3,
};
use serde::Deserialize;

/// How the correction is applied.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CorrectionMethod {
    /// `v = S^-1 (u - o)`, exact for any misalignment.
    #[default]
    Exact,
    /// The paper's first-order form: `d_i = (u_i - o_i) / S_ii`, then
    /// `v_i = d_i - sum_{j != i} C_ij d_j` with `C_ij = S_ij / S_ii`; kept for comparison.
    FirstOrder,
}

/// `[[stages]] type = "misalignment"`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MisalignmentConfig {
    /// `"exact"` (default) or `"first_order"`.
    #[serde(default)]
    pub method: CorrectionMethod,
}

/// The precomputed correction of one triad: `v = W (M (u - o) - h)`, `W` the in-plane
/// soft iron of a magnetometer (the identity without it; docs/soft-iron.md).
#[derive(Debug, Clone, Copy)]
struct Correction {
    zero: Vec3,
    matrix: Mat3,
    hard_iron: Vec3,
    soft_iron: Option<Mat3>,
}

impl Correction {
    fn of(t: &TriadCalibration, method: CorrectionMethod) -> Correction {
        let s = t.sensitivity();
        let matrix = match method {
            // validate() has refused a singular S before any stage is built.
            CorrectionMethod::Exact => s.try_inverse().unwrap_or(Mat3::from_element(f64::NAN)),
            CorrectionMethod::FirstOrder => {
                // v = (2I - C) D^-1 (u - o), C_ij = S_ij / S_ii, D = diag(S_ii).
                let mut m = Mat3::zeros();
                for i in 0..3 {
                    for j in 0..3 {
                        let c = s[(i, j)] / s[(i, i)];
                        m[(i, j)] = if i == j { 1.0 } else { -c } / s[(j, j)];
                    }
                }
                m
            }
        };
        Correction {
            zero: t.offset_vector(),
            matrix,
            hard_iron: Vec3::from(t.hard_iron.unwrap_or([0.0; 3])),
            soft_iron: t.soft_iron.map(|_| t.soft_iron_matrix()),
        }
    }

    #[inline]
    fn apply(&self, cols: &mut TriadColumns, i: usize) {
        let u = Vec3::from(Batch::triad_at(cols, i));
        let mut v = self.matrix * (u - self.zero) - self.hard_iron;
        if let Some(w) = &self.soft_iron {
            v = w * v;
        }
        Batch::set_triad_at(cols, i, [v[0], v[1], v[2]]);
    }
}

/// Per slot: corrections of accelerometer, magnetometer, gyro (`None`: triad absent).
pub struct MisalignmentStage {
    corrections: Vec<[Option<Correction>; 3]>,
    /// Per slot: a tilt-only sensor, whose gravity vector is ideal already (left alone).
    tilt_only: Vec<bool>,
}

impl StagePlugin for MisalignmentStage {
    const TYPE: &'static str = "misalignment";
    /// It applies the sensor calibration to the signals as the stages before left them (the temperature drift removed).
    const ACCESS: Access = Access {
        reads: &[Columns::CorrectedTriads],
        writes: &[Columns::CalibratedTriads],
    };
    type Config = MisalignmentConfig;

    fn build(config: MisalignmentConfig, site: &SiteContext) -> Result<Box<dyn Stage>, BuildError> {
        let m = config.method;
        let corrections = site
            .channels
            .iter()
            .map(|c| {
                [
                    c.sensor
                        .accelerometer
                        .as_ref()
                        .map(|t| Correction::of(t, m)),
                    c.sensor.magnetometer.as_ref().map(|t| Correction::of(t, m)),
                    c.sensor.gyro.as_ref().map(|t| Correction::of(t, m)),
                ]
            })
            .collect();
        let tilt_only = site
            .channels
            .iter()
            .map(|c| c.sensor.kind == inclino_sdk::SensorKind::Tilt)
            .collect();
        Ok(Box::new(MisalignmentStage {
            corrections,
            tilt_only,
        }))
    }
}

impl Stage for MisalignmentStage {
    fn type_name(&self) -> &'static str {
        Self::TYPE
    }

    fn process(&mut self, batch: &mut Batch) -> Result<(), StageError> {
        for i in 0..batch.len() {
            let slot = batch.slot[i];
            let corrections =
                self.corrections
                    .get(slot as usize)
                    .ok_or(StageError::UnknownSlot {
                        stage: Self::TYPE,
                        slot,
                    })?;
            let tilt_only = self.tilt_only[slot as usize];
            let columns = [&mut batch.accel, &mut batch.mag, &mut batch.gyro];
            for (k, (correction, cols)) in corrections.iter().zip(columns).enumerate() {
                if tilt_only && k == 0 {
                    continue;
                }
                match correction {
                    Some(c) => c.apply(cols, i),
                    // A triad the sensor file does not declare is absent, whatever the input says.
                    None => Batch::set_triad_at(cols, i, [f64::NAN; 3]),
                }
            }
        }
        Ok(())
    }
}
