//! The sensor calibration of one physical sensor, as the sensor TOML file holds it
//! (docs/interfaces.md), and the runtime correction it gives.
//!
//! Forward model of one triad (docs/math.md): `u = o + S v`, with temperature terms
//! `u_i = o_i + o1_i dT + o2_i dT^2 + (1 + s1_i dT + s2_i dT^2) (S v)_i`. Units: `v` in g
//! (accelerometer), nT (magnetometer) or deg/h (gyro); `u` in the sensor's raw unit.

use serde::{Deserialize, Serialize};

use crate::model::{Mat3, Vec3};

/// Second-order temperature coefficients of one triad, per axis `[linear, quadratic]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TemperatureCoefficients {
    /// T_ref, Celsius.
    pub reference_c: f64,
    /// Offset drift per axis: `[o1 (raw/K), o2 (raw/K^2)]`.
    #[serde(default)]
    pub offset: [[f64; 2]; 3],
    /// Scale drift per axis: `[s1 (1/K), s2 (1/K^2)]`.
    #[serde(default)]
    pub scale: [[f64; 2]; 3],
}

/// The calibration of one triad. `hard_iron` and `deviation` belong to the magnetometer only.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TriadCalibration {
    /// Zero signals o, raw units.
    #[serde(default)]
    pub offset: [f64; 3],
    /// S, rows per sensing axis: raw units per unit field.
    #[serde(default = "identity")]
    pub matrix: [[f64; 3]; 3],
    /// Body-fixed field removed after the matrix, nT (magnetometer only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hard_iron: Option<[f64; 3]>,
    /// In-plane soft-iron correction `W` (magnetometer only; docs/soft-iron.md):
    /// rows for body axes 1 and 2, applied after the hard iron, `(t1, t2) = W (v1 - h1,
    /// v2 - h2)`; axis 3 is left as it is. From `calibrate hard-iron --soft-iron`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub soft_iron: Option<[[f64; 2]; 2]>,
    /// Deviation coefficients A, B, C, D, E in degrees (magnetometer only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub deviation: Option<[f64; 5]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub temperature: Option<TemperatureCoefficients>,
}

fn identity() -> [[f64; 3]; 3] {
    [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
}

impl Default for TriadCalibration {
    fn default() -> Self {
        Self {
            offset: [0.0; 3],
            matrix: identity(),
            hard_iron: None,
            soft_iron: None,
            deviation: None,
            temperature: None,
        }
    }
}

/// What is wrong with a calibration's numbers.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    #[error("`{key}` holds a value that is not finite")]
    NotFinite { key: &'static str },
    #[error(
        "`matrix` is singular or nearly so (condition number {condition:.3e}); the triad cannot be corrected"
    )]
    SingularMatrix { condition: f64 },
    #[error(
        "`soft_iron` is singular or nearly so (determinant {det:.3e}); give an invertible 2x2 matrix"
    )]
    SingularSoftIron { det: f64 },
    #[error("`{key}` applies to the magnetometer only")]
    MagnetometerOnly { key: &'static str },
}

impl TriadCalibration {
    /// S as a matrix.
    pub fn sensitivity(&self) -> Mat3 {
        let m = &self.matrix;
        Mat3::new(
            m[0][0], m[0][1], m[0][2], m[1][0], m[1][1], m[1][2], m[2][0], m[2][1], m[2][2],
        )
    }

    /// o as a vector.
    pub fn offset_vector(&self) -> Vec3 {
        Vec3::from(self.offset)
    }

    /// Checks the numbers: finite, S invertible; `magnetometer` allows its own keys.
    pub fn validate(&self, magnetometer: bool) -> Result<(), CalibrationError> {
        let finite = |xs: &[f64]| xs.iter().all(|x| x.is_finite());
        if !finite(&self.offset) {
            return Err(CalibrationError::NotFinite { key: "offset" });
        }
        if !self.matrix.iter().all(|r| finite(r)) {
            return Err(CalibrationError::NotFinite { key: "matrix" });
        }
        if !magnetometer {
            if self.hard_iron.is_some() {
                return Err(CalibrationError::MagnetometerOnly { key: "hard_iron" });
            }
            if self.deviation.is_some() {
                return Err(CalibrationError::MagnetometerOnly { key: "deviation" });
            }
            if self.soft_iron.is_some() {
                return Err(CalibrationError::MagnetometerOnly { key: "soft_iron" });
            }
        }
        if let Some(w) = &self.soft_iron {
            if !w.iter().all(|r| finite(r)) {
                return Err(CalibrationError::NotFinite { key: "soft_iron" });
            }
            let det = w[0][0] * w[1][1] - w[0][1] * w[1][0];
            let scale = w.iter().flatten().fold(0.0f64, |m, x| m.max(x.abs()));
            // Entries are finite here, so `det` is too.
            if det.abs() <= 1e-6 * scale * scale {
                return Err(CalibrationError::SingularSoftIron { det });
            }
        }
        if let Some(h) = &self.hard_iron
            && !finite(h)
        {
            return Err(CalibrationError::NotFinite { key: "hard_iron" });
        }
        if let Some(d) = &self.deviation
            && !finite(d)
        {
            return Err(CalibrationError::NotFinite { key: "deviation" });
        }
        if let Some(t) = &self.temperature {
            let ok = t.reference_c.is_finite()
                && t.offset.iter().all(|r| finite(r))
                && t.scale.iter().all(|r| finite(r));
            if !ok {
                return Err(CalibrationError::NotFinite { key: "temperature" });
            }
        }
        let sv = self.sensitivity().singular_values();
        let condition = sv.max() / sv.min();
        if !(condition.is_finite() && condition < 1e12) {
            return Err(CalibrationError::SingularMatrix { condition });
        }
        Ok(())
    }

    /// `W` as a 3x3 matrix acting on axes 1 and 2 (the identity without soft iron).
    pub fn soft_iron_matrix(&self) -> Mat3 {
        match self.soft_iron {
            Some(w) => Mat3::new(w[0][0], w[0][1], 0.0, w[1][0], w[1][1], 0.0, 0.0, 0.0, 1.0),
            None => Mat3::identity(),
        }
    }

    /// The field the elements see for a true body field `v`: `W^-1 v` (soft iron).
    fn distorted(&self, v: &Vec3) -> Vec3 {
        match self.soft_iron {
            Some(_) => self
                .soft_iron_matrix()
                .try_inverse()
                .map_or(Vec3::from_element(f64::NAN), |w| w * v),
            None => *v,
        }
    }

    /// The forward model without temperature: `u = o + S (W^-1 v + h)` (soft iron and hard
    /// iron applied to v first).
    pub fn forward(&self, v: &Vec3) -> Vec3 {
        let h = Vec3::from(self.hard_iron.unwrap_or([0.0; 3]));
        self.offset_vector() + self.sensitivity() * (self.distorted(v) + h)
    }

    /// The forward model with temperature `temp_c` (docs/math.md): per axis
    /// `u_i = o_i + o1 dT + o2 dT^2 + (1 + s1 dT + s2 dT^2) (S (v + h))_i`.
    pub fn forward_at(&self, v: &Vec3, temp_c: f64) -> Vec3 {
        let h = Vec3::from(self.hard_iron.unwrap_or([0.0; 3]));
        let sv = self.sensitivity() * (self.distorted(v) + h);
        let mut u = self.offset_vector() + sv;
        if let Some(t) = &self.temperature {
            let dt = temp_c - t.reference_c;
            for i in 0..3 {
                let [o1, o2] = t.offset[i];
                let [s1, s2] = t.scale[i];
                u[i] += o1 * dt + o2 * dt * dt + (s1 * dt + s2 * dt * dt) * sv[i];
            }
        }
        u
    }
}

/// What an instrument delivers (the sensor file's `kind`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SensorKind {
    /// Raw triads (accelerometer, and optionally magnetometer and gyro), calibrated here.
    #[default]
    Triad,
    /// Two tilt angles (and a temperature) computed by the instrument itself: they enter
    /// as the ideal gravity vector they imply (docs/math.md, "Tilt-only sensors"), and the
    /// triad stages leave them alone. Such a sensor file has no triad sections.
    Tilt,
}

impl SensorKind {
    pub fn is_triad(&self) -> bool {
        *self == SensorKind::Triad
    }
}

/// One physical sensor: up to three triads. An absent triad is an absent sensor.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorCalibration {
    #[serde(default, skip_serializing_if = "SensorKind::is_triad")]
    pub kind: SensorKind,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub serial: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub accelerometer: Option<TriadCalibration>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub magnetometer: Option<TriadCalibration>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gyro: Option<TriadCalibration>,
}

/// Which triad of a sensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TriadKind {
    Accelerometer,
    Magnetometer,
    Gyro,
}

impl TriadKind {
    /// The section name in the sensor file.
    pub fn name(self) -> &'static str {
        match self {
            TriadKind::Accelerometer => "accelerometer",
            TriadKind::Magnetometer => "magnetometer",
            TriadKind::Gyro => "gyro",
        }
    }

    /// The unit of the ideal field `v`.
    pub fn field_unit(self) -> &'static str {
        match self {
            TriadKind::Accelerometer => "g",
            TriadKind::Magnetometer => "nT",
            TriadKind::Gyro => "deg/h",
        }
    }
}

impl SensorCalibration {
    pub fn triad(&self, kind: TriadKind) -> Option<&TriadCalibration> {
        match kind {
            TriadKind::Accelerometer => self.accelerometer.as_ref(),
            TriadKind::Magnetometer => self.magnetometer.as_ref(),
            TriadKind::Gyro => self.gyro.as_ref(),
        }
    }

    pub fn triad_mut(&mut self, kind: TriadKind) -> &mut Option<TriadCalibration> {
        match kind {
            TriadKind::Accelerometer => &mut self.accelerometer,
            TriadKind::Magnetometer => &mut self.magnetometer,
            TriadKind::Gyro => &mut self.gyro,
        }
    }

    /// Validates every present triad; the error names the section.
    pub fn validate(&self) -> Result<(), (TriadKind, CalibrationError)> {
        for kind in [
            TriadKind::Accelerometer,
            TriadKind::Magnetometer,
            TriadKind::Gyro,
        ] {
            if let Some(t) = self.triad(kind) {
                t.validate(kind == TriadKind::Magnetometer)
                    .map_err(|e| (kind, e))?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn singular_matrix_is_refused() {
        let t = TriadCalibration {
            matrix: [[1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
            ..Default::default()
        };
        assert!(matches!(
            t.validate(false),
            Err(CalibrationError::SingularMatrix { .. })
        ));
    }

    #[test]
    fn hard_iron_only_on_magnetometer() {
        let t = TriadCalibration {
            hard_iron: Some([1.0, 2.0, 3.0]),
            ..Default::default()
        };
        assert!(t.validate(true).is_ok());
        assert_eq!(
            t.validate(false),
            Err(CalibrationError::MagnetometerOnly { key: "hard_iron" })
        );
    }

    #[test]
    fn soft_iron_is_checked_and_only_on_magnetometer() {
        let w = |w: [[f64; 2]; 2]| TriadCalibration {
            soft_iron: Some(w),
            ..Default::default()
        };
        assert!(w([[0.95, 0.01], [0.01, 1.05]]).validate(true).is_ok());
        assert_eq!(
            w([[0.95, 0.0], [0.0, 1.05]]).validate(false),
            Err(CalibrationError::MagnetometerOnly { key: "soft_iron" })
        );
        assert!(matches!(
            w([[1.0, 2.0], [2.0, 4.0]]).validate(true),
            Err(CalibrationError::SingularSoftIron { .. })
        ));
        assert_eq!(
            w([[f64::NAN, 0.0], [0.0, 1.0]]).validate(true),
            Err(CalibrationError::NotFinite { key: "soft_iron" })
        );
    }

    /// The forward model with a soft iron, corrected as the misalignment stage does
    /// (`W (S^-1 (u - o) - h)`), gives the field back; without one it is unchanged.
    #[test]
    fn soft_iron_forward_and_correction_round_trip() {
        let mut t = TriadCalibration {
            offset: [10.0, -20.0, 5.0],
            matrix: [[1.02, 0.01, 0.0], [-0.01, 0.97, 0.02], [0.0, 0.01, 1.01]],
            hard_iron: Some([300.0, -200.0, 50.0]),
            ..Default::default()
        };
        let v = Vec3::new(18_000.0, -9_000.0, 45_000.0);
        let plain = t.forward(&v);
        t.soft_iron = Some([[0.94, 0.02], [0.02, 1.06]]);
        let u = t.forward(&v);
        assert!(
            (u - plain).norm() > 100.0,
            "the soft iron changes the readings"
        );
        let s_inv = t.sensitivity().try_inverse().unwrap();
        let h = Vec3::from(t.hard_iron.unwrap());
        let back = t.soft_iron_matrix() * (s_inv * (u - t.offset_vector()) - h);
        assert!((back - v).norm() < 1e-8 * v.norm(), "{back} vs {v}");
        assert_eq!(back[2], (s_inv * (u - t.offset_vector()) - h)[2]);
    }

    /// Old sensor files (no `soft_iron` key) load as before and write no such key.
    #[test]
    fn soft_iron_key_is_optional() {
        let t: TriadCalibration = toml::from_str("hard_iron = [1.0, 2.0, 3.0]").unwrap();
        assert_eq!(t.soft_iron, None);
        assert!(!toml::to_string(&t).unwrap().contains("soft_iron"));
        let t: TriadCalibration =
            toml::from_str("soft_iron = [[0.95, 0.01], [0.01, 1.05]]").unwrap();
        assert_eq!(t.soft_iron, Some([[0.95, 0.01], [0.01, 1.05]]));
    }
}
