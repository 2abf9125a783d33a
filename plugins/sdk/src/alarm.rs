//! The words of structural alarms, shared by the `movement` stage that raises them, the
//! notifier that delivers them and every program that reads the events service: levels,
//! the quantity a rule watches and the unit its thresholds are in. The numeric codes are
//! an interface (the alarm events' `values`, the results' `alarm_level`).

use crate::model::tilt_mm_per_m;

/// Arc-seconds per degree.
pub const ARCSEC_PER_DEG: f64 = 3600.0;

/// An alarm state of one channel, in increasing severity (the names are Leica GeoMoS's
/// and most monitoring specifications': alert, alarm, action).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
#[repr(u32)]
pub enum AlarmLevel {
    #[default]
    Normal = 0,
    Alert = 1,
    Alarm = 2,
    Action = 3,
}

impl AlarmLevel {
    /// The levels above normal, in increasing order.
    pub const RAISED: [AlarmLevel; 3] = [AlarmLevel::Alert, AlarmLevel::Alarm, AlarmLevel::Action];

    pub fn name(self) -> &'static str {
        match self {
            AlarmLevel::Normal => "normal",
            AlarmLevel::Alert => "alert",
            AlarmLevel::Alarm => "alarm",
            AlarmLevel::Action => "action",
        }
    }

    pub fn from_name(name: &str) -> Option<AlarmLevel> {
        [AlarmLevel::Normal]
            .into_iter()
            .chain(Self::RAISED)
            .find(|l| l.name() == name)
    }

    pub fn from_code(code: u32) -> Option<AlarmLevel> {
        Some(match code {
            0 => AlarmLevel::Normal,
            1 => AlarmLevel::Alert,
            2 => AlarmLevel::Alarm,
            3 => AlarmLevel::Action,
            _ => return None,
        })
    }

    /// From an event value (an f64 that holds a code).
    pub fn from_value(v: f64) -> Option<AlarmLevel> {
        if v.is_finite() && v >= 0.0 && v.fract() == 0.0 && v <= u32::MAX as f64 {
            Self::from_code(v as u32)
        } else {
            None
        }
    }
}

/// What an alarm rule watches.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum AlarmQuantity {
    /// The resultant tilt change since the baseline.
    Tilt = 1,
    /// The change of tilt1 since the baseline (its magnitude).
    Tilt1 = 2,
    /// The change of tilt2 since the baseline (its magnitude).
    Tilt2 = 3,
    /// The displacement over the channel's gauge length.
    Displacement = 4,
    /// The rate of the resultant tilt change.
    Rate = 5,
}

impl AlarmQuantity {
    pub const ALL: [AlarmQuantity; 5] = [
        AlarmQuantity::Tilt,
        AlarmQuantity::Tilt1,
        AlarmQuantity::Tilt2,
        AlarmQuantity::Displacement,
        AlarmQuantity::Rate,
    ];

    pub fn name(self) -> &'static str {
        match self {
            AlarmQuantity::Tilt => "tilt",
            AlarmQuantity::Tilt1 => "tilt1",
            AlarmQuantity::Tilt2 => "tilt2",
            AlarmQuantity::Displacement => "displacement",
            AlarmQuantity::Rate => "rate",
        }
    }

    pub fn from_name(name: &str) -> Option<AlarmQuantity> {
        Self::ALL.into_iter().find(|q| q.name() == name)
    }

    pub fn from_value(v: f64) -> Option<AlarmQuantity> {
        Self::ALL.into_iter().find(|q| *q as u32 as f64 == v)
    }

    /// The units a threshold on this quantity may be given in.
    pub fn units(self) -> &'static [AlarmUnit] {
        match self {
            AlarmQuantity::Tilt | AlarmQuantity::Tilt1 | AlarmQuantity::Tilt2 => {
                &[AlarmUnit::Deg, AlarmUnit::Arcsec, AlarmUnit::MmPerM]
            }
            AlarmQuantity::Displacement => &[AlarmUnit::Mm],
            AlarmQuantity::Rate => &[AlarmUnit::MmPerMPerDay, AlarmUnit::ArcsecPerDay],
        }
    }
}

/// The unit of an alarm rule's thresholds (and of the values its events carry).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum AlarmUnit {
    Deg = 1,
    Arcsec = 2,
    MmPerM = 3,
    Mm = 4,
    MmPerMPerDay = 5,
    ArcsecPerDay = 6,
}

impl AlarmUnit {
    pub const ALL: [AlarmUnit; 6] = [
        AlarmUnit::Deg,
        AlarmUnit::Arcsec,
        AlarmUnit::MmPerM,
        AlarmUnit::Mm,
        AlarmUnit::MmPerMPerDay,
        AlarmUnit::ArcsecPerDay,
    ];

    pub fn name(self) -> &'static str {
        match self {
            AlarmUnit::Deg => "deg",
            AlarmUnit::Arcsec => "arcsec",
            AlarmUnit::MmPerM => "mm_per_m",
            AlarmUnit::Mm => "mm",
            AlarmUnit::MmPerMPerDay => "mm_per_m_per_day",
            AlarmUnit::ArcsecPerDay => "arcsec_per_day",
        }
    }

    pub fn from_name(name: &str) -> Option<AlarmUnit> {
        Self::ALL.into_iter().find(|u| u.name() == name)
    }

    pub fn from_value(v: f64) -> Option<AlarmUnit> {
        Self::ALL.into_iter().find(|u| *u as u32 as f64 == v)
    }

    /// The unit as people write it: `mm/m`, `arcsec`, `mm/m/day`.
    pub fn symbol(self) -> &'static str {
        match self {
            AlarmUnit::Deg => "deg",
            AlarmUnit::Arcsec => "arcsec",
            AlarmUnit::MmPerM => "mm/m",
            AlarmUnit::Mm => "mm",
            AlarmUnit::MmPerMPerDay => "mm/m/day",
            AlarmUnit::ArcsecPerDay => "arcsec/day",
        }
    }

    /// Whether values in this unit are angles (of a tilt), convertible with `from_deg`.
    pub fn is_angle(self) -> bool {
        matches!(self, AlarmUnit::Deg | AlarmUnit::Arcsec | AlarmUnit::MmPerM)
    }

    /// An angle in degrees (or an angular rate in degrees a day, or a length in mm) in
    /// this unit. mm/m is `1000 tan(angle)`, exact for any angle.
    pub fn from_deg(self, v_deg: f64) -> f64 {
        match self {
            AlarmUnit::Deg | AlarmUnit::Mm => v_deg,
            AlarmUnit::Arcsec | AlarmUnit::ArcsecPerDay => v_deg * ARCSEC_PER_DEG,
            AlarmUnit::MmPerM | AlarmUnit::MmPerMPerDay => tilt_mm_per_m(v_deg.to_radians()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_codes_round_trip() {
        for l in [AlarmLevel::Normal].into_iter().chain(AlarmLevel::RAISED) {
            assert_eq!(AlarmLevel::from_name(l.name()), Some(l));
            assert_eq!(AlarmLevel::from_value(l as u32 as f64), Some(l));
        }
        assert_eq!(AlarmLevel::from_value(1.5), None);
        for q in AlarmQuantity::ALL {
            assert_eq!(AlarmQuantity::from_name(q.name()), Some(q));
            assert_eq!(AlarmQuantity::from_value(q as u32 as f64), Some(q));
        }
        for u in AlarmUnit::ALL {
            assert_eq!(AlarmUnit::from_name(u.name()), Some(u));
            assert_eq!(AlarmUnit::from_value(u as u32 as f64), Some(u));
        }
    }

    #[test]
    fn unit_conversions() {
        assert_eq!(AlarmUnit::Arcsec.from_deg(1.0), 3600.0);
        // 1 mm/m is atan(0.001) = 0.0572957... deg = 206.2647 arc-seconds (206.2648 x
        // atan(0.001) / 0.001).
        let deg = 0.001f64.atan().to_degrees();
        assert!((AlarmUnit::MmPerM.from_deg(deg) - 1.0).abs() < 1e-12);
        assert!((AlarmUnit::Arcsec.from_deg(deg) - 206.264_737).abs() < 1e-5);
    }
}
