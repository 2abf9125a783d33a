//! Between the shared-memory payloads and the batch the stages work on.

use inclino_ipc::{EventSample, OrientationSample, RawSample};
use inclino_sdk::{Batch, Event, RawInput, Results};

/// A raw payload as a batch input for `slot`.
#[inline]
pub fn raw_input(s: &RawSample, slot: u32) -> RawInput {
    RawInput {
        slot,
        channel: s.channel,
        seq: s.seq,
        t_s: s.t_s,
        temp_c: s.temp_c,
        accel: s.accel_raw,
        mag: s.mag_raw,
        gyro: s.gyro_raw,
        flags: s.flags,
    }
}

/// A batch input as a raw payload (for publishers of raw samples).
#[inline]
pub fn raw_sample(s: &RawInput) -> RawSample {
    RawSample {
        t_s: s.t_s,
        seq: s.seq,
        channel: s.channel,
        flags: s.flags,
        accel_raw: s.accel,
        mag_raw: s.mag,
        gyro_raw: s.gyro,
        temp_c: s.temp_c,
    }
}

/// Sample `i` of a processed batch as a result payload.
#[inline]
pub fn orientation_sample(b: &Batch, i: usize) -> OrientationSample {
    let r = &b.results;
    OrientationSample {
        t_s: b.t_s[i],
        seq: b.seq[i],
        channel: b.channel[i],
        flags: b.flags[i],
        zenith_deg: r.zenith_deg[i],
        azimuth_deg: r.azimuth_deg[i],
        sighting_deg: r.sighting_deg[i],
        heading_deg: r.heading_deg[i],
        tilt1_deg: r.tilt1_deg[i],
        tilt2_deg: r.tilt2_deg[i],
        gravity_g: r.gravity[i],
        field_nt: r.field_nt[i],
        dip_deg: r.dip_deg[i],
        true_azimuth_deg: r.true_azimuth_deg[i],
        gyro_azimuth_deg: r.gyro_azimuth_deg[i],
        temp_c: b.temp_c[i],
        zenith_sd_deg: r.zenith_sd_deg[i],
        azimuth_sd_deg: r.azimuth_sd_deg[i],
        sighting_sd_deg: r.sighting_sd_deg[i],
        tilt1_change_deg: r.tilt1_change_deg[i],
        tilt2_change_deg: r.tilt2_change_deg[i],
        tilt_change_deg: r.tilt_change_deg[i],
        tilt_change_direction_deg: r.tilt_change_direction_deg[i],
        tilt_change_rate_deg_per_day: r.tilt_change_rate_deg_per_day[i],
        displacement_mm: r.displacement_mm[i],
        alarm_level: alarm_level_code(r.alarm_level[i]),
        reserved: 0,
    }
}

/// An event as its payload.
pub fn event_sample(e: &Event) -> EventSample {
    EventSample {
        t_s: e.t_s,
        seq: e.seq,
        channel: e.channel,
        kind: e.kind as u32,
        level: e.level as u32,
        reserved: 0,
        values: e.values,
    }
}

/// A result payload back into row `i` of a batch's result columns (for subscribers that
/// write the results CSV).
pub fn push_orientation(b: &mut Batch, o: &OrientationSample) {
    b.push(&RawInput {
        slot: 0,
        channel: o.channel,
        seq: o.seq,
        t_s: o.t_s,
        temp_c: o.temp_c,
        accel: [f64::NAN; 3],
        mag: [f64::NAN; 3],
        gyro: [f64::NAN; 3],
        flags: o.flags,
    });
    let i = b.len() - 1;
    set_results(&mut b.results, i, o);
}

/// Row `i` of the result columns from a result payload (the inverse of
/// `orientation_sample` for the results; flags and identity are the caller's).
pub(crate) fn set_results(r: &mut Results, i: usize, o: &OrientationSample) {
    r.zenith_deg[i] = o.zenith_deg;
    r.azimuth_deg[i] = o.azimuth_deg;
    r.sighting_deg[i] = o.sighting_deg;
    r.heading_deg[i] = o.heading_deg;
    r.tilt1_deg[i] = o.tilt1_deg;
    r.tilt2_deg[i] = o.tilt2_deg;
    r.gravity[i] = o.gravity_g;
    r.field_nt[i] = o.field_nt;
    r.dip_deg[i] = o.dip_deg;
    r.true_azimuth_deg[i] = o.true_azimuth_deg;
    r.gyro_azimuth_deg[i] = o.gyro_azimuth_deg;
    r.zenith_sd_deg[i] = o.zenith_sd_deg;
    r.azimuth_sd_deg[i] = o.azimuth_sd_deg;
    r.sighting_sd_deg[i] = o.sighting_sd_deg;
    r.tilt1_change_deg[i] = o.tilt1_change_deg;
    r.tilt2_change_deg[i] = o.tilt2_change_deg;
    r.tilt_change_deg[i] = o.tilt_change_deg;
    r.tilt_change_direction_deg[i] = o.tilt_change_direction_deg;
    r.tilt_change_rate_deg_per_day[i] = o.tilt_change_rate_deg_per_day;
    r.displacement_mm[i] = o.displacement_mm;
    r.alarm_level[i] = if o.alarm_level == inclino_ipc::ALARM_LEVEL_NONE {
        f64::NAN
    } else {
        f64::from(o.alarm_level)
    };
}

/// The results' alarm level (NaN: not evaluated) as the payload's code.
#[inline]
fn alarm_level_code(level: f64) -> u32 {
    if level.is_finite() && level >= 0.0 {
        level as u32
    } else {
        inclino_ipc::ALARM_LEVEL_NONE
    }
}
