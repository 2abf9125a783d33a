//! What a budget is computed for: the sensor grade (its error magnitudes), the site (the
//! dip) and the working range (orientations, temperatures). Plain numbers in SI-like units:
//! angles in radians, ratios as fractions; the command converts from its flags.

/// Error magnitudes of one sensor grade. Each is a limit: a drawn error lies within
/// `[-limit, +limit]` (see `Draw`). The same grade applies to the accelerometer and the
/// magnetometer triads, as in the paper's statements.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Grade {
    /// Each small misalignment angle of a triad (the paper's eps_ij and mu_ij, i != j),
    /// radians.
    pub misalignment_rad: f64,
    /// Zero signal of each sensing element as a fraction of its amplitude (U_i0 / U_im).
    pub zero_ratio: f64,
    /// The transfer ratios of the elements of one triad differ by at most this fraction
    /// (each element within +-half of it about the nominal).
    pub gain_mismatch: f64,
    /// Zero-signal drift of each element, fraction of amplitude per kelvin, either sign.
    pub temp_zero_per_k: f64,
    /// Transfer-ratio drift of each element, fraction per kelvin, either sign.
    pub temp_gain_per_k: f64,
    /// Setting error of each gimbal frame (the paper's delta: inner frame to the vertical
    /// plane of the tilt, beta: outer frame into the tilt plane), radians. Zero for a
    /// strapdown sensor.
    pub gimbal_rad: f64,
    /// White noise of each reading, 1-sigma, fraction of amplitude.
    pub noise: f64,
}

/// The orientations and temperatures a sensor works over.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorkingRange {
    /// Zenith angles, radians, `0 <= min <= max <= pi`. Azimuth and sighting angle take
    /// every value in [0, 2 pi).
    pub zenith_min_rad: f64,
    pub zenith_max_rad: f64,
    /// Temperatures, Celsius (equal for no drift).
    pub temp_min_c: f64,
    pub temp_max_c: f64,
    /// The temperature at which the zero signals and transfer ratios are stated.
    pub reference_c: f64,
}

impl WorkingRange {
    /// Largest |T - T_ref| over the range, kelvin.
    pub fn max_delta_t(&self) -> f64 {
        (self.temp_min_c - self.reference_c)
            .abs()
            .max((self.temp_max_c - self.reference_c).abs())
    }

    /// Largest |cot theta| over the zenith range (infinite when it reaches 0 or 180 deg).
    pub fn max_abs_cot(&self) -> f64 {
        let cot = |t: f64| {
            let s = t.sin();
            if s <= 0.0 {
                f64::INFINITY
            } else {
                (t.cos() / s).abs()
            }
        };
        cot(self.zenith_min_rad).max(cot(self.zenith_max_rad))
    }
}

/// How each error is drawn within its limit.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Draw {
    /// Uniform in `[-limit, +limit]`: a population of sensors that meet the grade.
    #[default]
    Uniform,
    /// `+-limit` with a random sign: every error at its limit, the corners where a
    /// worst-case bound is reached.
    Extreme,
}

/// What the paper's dip terms `b` and `b*` are taken to be (the paper calls `b*` "the
/// magnetic inclination of the measurement point" without saying in which form).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum DipTerm {
    /// `tan I` = Z / H: the ratio the rotation model gives for a frame tilt (see
    /// `analytic`).
    #[default]
    Tan,
    /// I in radians.
    Radians,
    /// `sec I` = F / H.
    Secant,
}

impl DipTerm {
    /// The value of the term for dip `dip_rad`.
    pub fn value(self, dip_rad: f64) -> f64 {
        match self {
            DipTerm::Tan => dip_rad.tan().abs(),
            DipTerm::Radians => dip_rad.abs(),
            DipTerm::Secant => 1.0 / dip_rad.cos().abs(),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            DipTerm::Tan => "tan(I)",
            DipTerm::Radians => "I in radians",
            DipTerm::Secant => "sec(I)",
        }
    }
}

/// The three angles a budget is stated for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Angle {
    Zenith,
    Azimuth,
    Sighting,
}

impl Angle {
    pub const ALL: [Angle; 3] = [Angle::Zenith, Angle::Azimuth, Angle::Sighting];

    pub fn name(self) -> &'static str {
        match self {
            Angle::Zenith => "zenith",
            Angle::Azimuth => "azimuth",
            Angle::Sighting => "sighting",
        }
    }

    /// Index into `[zenith, azimuth, sighting]` arrays.
    pub fn index(self) -> usize {
        match self {
            Angle::Zenith => 0,
            Angle::Azimuth => 1,
            Angle::Sighting => 2,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn range_figures() {
        let r = WorkingRange {
            zenith_min_rad: 10f64.to_radians(),
            zenith_max_rad: 160f64.to_radians(),
            temp_min_c: -10.0,
            temp_max_c: 45.0,
            reference_c: 20.0,
        };
        assert_eq!(r.max_delta_t(), 30.0);
        assert!((r.max_abs_cot() - 1.0 / 10f64.to_radians().tan()).abs() < 1e-12);
        let vertical = WorkingRange {
            zenith_min_rad: 0.0,
            ..r
        };
        assert!(vertical.max_abs_cot().is_infinite());
    }

    #[test]
    fn dip_terms() {
        let i = 66.2f64.to_radians();
        assert!((DipTerm::Tan.value(i) - i.tan()).abs() < 1e-15);
        assert!((DipTerm::Radians.value(i) - i).abs() < 1e-15);
        assert!((DipTerm::Secant.value(i) - 1.0 / i.cos()).abs() < 1e-15);
    }
}
