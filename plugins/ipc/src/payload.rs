//! The shared-memory payloads. `#[repr(C)]`, fixed size, units in the field names, and a
//! stable `type_name`, so a C, C++ or Python iceoryx2 program can subscribe. The layout
//! is an interface: docs/interfaces.md documents it field by field and `layout_is_stable` holds it.

use iceoryx2::prelude::ZeroCopySend;

/// The user header of every batch (slice) on the raw and orientation services.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("inclino::BatchHeader")]
#[repr(C)]
pub struct BatchHeader {
    /// Per publisher, +1 each batch: a jump at a subscriber means batches it did not get.
    pub batch_seq: u64,
    /// Identifies the publishing process (its source id, e.g. a logger or the pipeline).
    pub source_id: u64,
    /// Number of samples in the slice.
    pub sample_count: u32,
    /// Reserved, 0.
    pub reserved: u32,
}

/// One raw sample of one channel, as acquired. Signals in the sensor's raw units (volts,
/// counts: whatever its calibration file maps to g, nT and deg/h); `NaN` for a failed or
/// absent reading.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("inclino::RawSample")]
#[repr(C)]
pub struct RawSample {
    /// Sample time, seconds (any origin; Unix time by convention).
    pub t_s: f64,
    /// Per-channel sequence number, +1 each sample.
    pub seq: u64,
    pub channel: u32,
    /// Source-side flag bits (same bits as the results `flags`), usually 0.
    pub flags: u32,
    /// Accelerometer raw signals, axes 1..3.
    pub accel_raw: [f64; 3],
    /// Magnetometer raw signals, axes 1..3.
    pub mag_raw: [f64; 3],
    /// Gyro raw signals, axes 1..3.
    pub gyro_raw: [f64; 3],
    /// Sensor temperature, Celsius.
    pub temp_c: f64,
}

/// One result sample: the results CSV's columns, in degrees, g and nT; `NaN` where the
/// CSV has an empty cell.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("inclino::OrientationSample")]
#[repr(C)]
pub struct OrientationSample {
    pub t_s: f64,
    pub seq: u64,
    pub channel: u32,
    /// Flag bits (`inclino_sdk::FLAG_WORDS`, the flag table of docs/interfaces.md: bit 0
    /// near_vertical, 1 anomaly, 2 anomaly_corrected, 3 gravity, 4 gap, 5 invalid_input,
    /// 6 tilt_rate, 7 external_missed, 8 saturated, 9 stuck, 10 spike, 11 time_backwards,
    /// 12 channel_appeared; room for 32).
    pub flags: u32,
    pub zenith_deg: f64,
    pub azimuth_deg: f64,
    pub sighting_deg: f64,
    pub heading_deg: f64,
    pub tilt1_deg: f64,
    pub tilt2_deg: f64,
    pub gravity_g: f64,
    pub field_nt: f64,
    pub dip_deg: f64,
    pub true_azimuth_deg: f64,
    pub gyro_azimuth_deg: f64,
    pub temp_c: f64,
    /// 1-sigma uncertainties (NaN without an uncertainty stage).
    pub zenith_sd_deg: f64,
    pub azimuth_sd_deg: f64,
    pub sighting_sd_deg: f64,
    /// Change since the channel's baseline (NaN without a `movement` stage): tilt1, tilt2,
    /// the resultant and its direction (clockwise from north in the structure's frame
    /// when the channel's installation azimuth is known, else from axis 1 toward axis 2).
    pub tilt1_change_deg: f64,
    pub tilt2_change_deg: f64,
    pub tilt_change_deg: f64,
    pub tilt_change_direction_deg: f64,
    /// Rate of the smoothed resultant change, degrees a day.
    pub tilt_change_rate_deg_per_day: f64,
    /// Displacement over the channel's gauge length, mm.
    pub displacement_mm: f64,
    /// The channel's alarm level after this sample: 0 normal, 1 alert, 2 alarm, 3 action;
    /// `ALARM_LEVEL_NONE` where no `movement` stage evaluates it.
    pub alarm_level: u32,
    /// Reserved, 0.
    pub reserved: u32,
}

/// `OrientationSample::alarm_level` where no alarm is evaluated.
pub const ALARM_LEVEL_NONE: u32 = u32::MAX;

/// One event (see `inclino_sdk::EventKind` for `kind` and what `values` hold).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("inclino::EventSample")]
#[repr(C)]
pub struct EventSample {
    pub t_s: f64,
    pub seq: u64,
    pub channel: u32,
    /// `EventKind` as a number.
    pub kind: u32,
    /// 1 info, 2 warning, 3 error.
    pub level: u32,
    pub reserved: u32,
    pub values: [f64; 6],
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::{align_of, offset_of, size_of};

    /// The layout other languages are written against (docs/interfaces.md, "Shared-memory
    /// services and payloads").
    #[test]
    fn layout_is_stable() {
        assert_eq!(size_of::<BatchHeader>(), 24);
        assert_eq!(offset_of!(BatchHeader, batch_seq), 0);
        assert_eq!(offset_of!(BatchHeader, source_id), 8);
        assert_eq!(offset_of!(BatchHeader, sample_count), 16);
        assert_eq!(offset_of!(BatchHeader, reserved), 20);

        assert_eq!(size_of::<RawSample>(), 104);
        assert_eq!(align_of::<RawSample>(), 8);
        let raw = [
            (offset_of!(RawSample, t_s), 0),
            (offset_of!(RawSample, seq), 8),
            (offset_of!(RawSample, channel), 16),
            (offset_of!(RawSample, flags), 20),
            (offset_of!(RawSample, accel_raw), 24),
            (offset_of!(RawSample, mag_raw), 48),
            (offset_of!(RawSample, gyro_raw), 72),
            (offset_of!(RawSample, temp_c), 96),
        ];
        for (got, want) in raw {
            assert_eq!(got, want);
        }

        assert_eq!(size_of::<OrientationSample>(), 200);
        let o = [
            (offset_of!(OrientationSample, t_s), 0),
            (offset_of!(OrientationSample, seq), 8),
            (offset_of!(OrientationSample, channel), 16),
            (offset_of!(OrientationSample, flags), 20),
            (offset_of!(OrientationSample, zenith_deg), 24),
            (offset_of!(OrientationSample, azimuth_deg), 32),
            (offset_of!(OrientationSample, sighting_deg), 40),
            (offset_of!(OrientationSample, heading_deg), 48),
            (offset_of!(OrientationSample, tilt1_deg), 56),
            (offset_of!(OrientationSample, tilt2_deg), 64),
            (offset_of!(OrientationSample, gravity_g), 72),
            (offset_of!(OrientationSample, field_nt), 80),
            (offset_of!(OrientationSample, dip_deg), 88),
            (offset_of!(OrientationSample, true_azimuth_deg), 96),
            (offset_of!(OrientationSample, gyro_azimuth_deg), 104),
            (offset_of!(OrientationSample, temp_c), 112),
            (offset_of!(OrientationSample, zenith_sd_deg), 120),
            (offset_of!(OrientationSample, azimuth_sd_deg), 128),
            (offset_of!(OrientationSample, sighting_sd_deg), 136),
            (offset_of!(OrientationSample, tilt1_change_deg), 144),
            (offset_of!(OrientationSample, tilt2_change_deg), 152),
            (offset_of!(OrientationSample, tilt_change_deg), 160),
            (
                offset_of!(OrientationSample, tilt_change_direction_deg),
                168,
            ),
            (
                offset_of!(OrientationSample, tilt_change_rate_deg_per_day),
                176,
            ),
            (offset_of!(OrientationSample, displacement_mm), 184),
            (offset_of!(OrientationSample, alarm_level), 192),
            (offset_of!(OrientationSample, reserved), 196),
        ];
        for (got, want) in o {
            assert_eq!(got, want);
        }

        assert_eq!(size_of::<EventSample>(), 80);
        assert_eq!(offset_of!(EventSample, kind), 20);
        assert_eq!(offset_of!(EventSample, level), 24);
        assert_eq!(offset_of!(EventSample, values), 32);
    }

    #[test]
    fn type_names_are_the_documented_ones() {
        // SAFETY: `type_name` is marked unsafe by iceoryx2 because a wrong name breaks
        // cross-process type checks; reading it is harmless.
        unsafe {
            assert_eq!(RawSample::type_name(), "inclino::RawSample");
            assert_eq!(OrientationSample::type_name(), "inclino::OrientationSample");
            assert_eq!(EventSample::type_name(), "inclino::EventSample");
            assert_eq!(BatchHeader::type_name(), "inclino::BatchHeader");
        }
    }
}
