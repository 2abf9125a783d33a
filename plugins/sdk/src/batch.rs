//! A batch of samples in structure-of-arrays form, the unit every stage works on.
//!
//! Stages correct the sensor columns in place (raw signals in, ideal body components
//! out) and fill the result columns, so a batch passes through every stage without a copy.
//! Inside a batch `NaN` means "absent or not computable"; writers print it as an empty
//! cell, never as a number.

use crate::event::Event;

/// Triad columns: `[axis1, axis2, axis3]`, one value per sample each.
pub type TriadColumns = [Vec<f64>; 3];

/// Result columns, degrees where an angle.
#[derive(Debug, Default, Clone)]
pub struct Results {
    pub zenith_deg: Vec<f64>,
    pub azimuth_deg: Vec<f64>,
    pub sighting_deg: Vec<f64>,
    pub heading_deg: Vec<f64>,
    pub tilt1_deg: Vec<f64>,
    pub tilt2_deg: Vec<f64>,
    /// |g|, g.
    pub gravity: Vec<f64>,
    /// |T|, nT.
    pub field_nt: Vec<f64>,
    pub dip_deg: Vec<f64>,
    /// Geographic azimuth from the gyro triad and the Earth rate.
    pub gyro_azimuth_deg: Vec<f64>,
    /// Magnetic azimuth plus the site declination.
    pub true_azimuth_deg: Vec<f64>,
    /// 1-sigma of zenith, azimuth and sighting angle (the uncertainty stage), degrees.
    pub zenith_sd_deg: Vec<f64>,
    pub azimuth_sd_deg: Vec<f64>,
    pub sighting_sd_deg: Vec<f64>,
    /// Change since the channel's baseline (the `movement` stage), degrees: tilt1, tilt2,
    /// the resultant, and the resultant's direction (clockwise from north in the
    /// structure's frame when the channel's installation azimuth is known, else from
    /// the sensor's axis 1 toward axis 2).
    pub tilt1_change_deg: Vec<f64>,
    pub tilt2_change_deg: Vec<f64>,
    pub tilt_change_deg: Vec<f64>,
    pub tilt_change_direction_deg: Vec<f64>,
    /// Rate of the smoothed resultant change, degrees a day.
    pub tilt_change_rate_deg_per_day: Vec<f64>,
    /// Displacement over the channel's gauge length, mm.
    pub displacement_mm: Vec<f64>,
    /// The channel's alarm level after this sample (`AlarmLevel` as a number).
    pub alarm_level: Vec<f64>,
}

impl Results {
    fn columns_mut(&mut self) -> [&mut Vec<f64>; 21] {
        [
            &mut self.zenith_deg,
            &mut self.azimuth_deg,
            &mut self.sighting_deg,
            &mut self.heading_deg,
            &mut self.tilt1_deg,
            &mut self.tilt2_deg,
            &mut self.gravity,
            &mut self.field_nt,
            &mut self.dip_deg,
            &mut self.gyro_azimuth_deg,
            &mut self.true_azimuth_deg,
            &mut self.zenith_sd_deg,
            &mut self.azimuth_sd_deg,
            &mut self.sighting_sd_deg,
            &mut self.tilt1_change_deg,
            &mut self.tilt2_change_deg,
            &mut self.tilt_change_deg,
            &mut self.tilt_change_direction_deg,
            &mut self.tilt_change_rate_deg_per_day,
            &mut self.displacement_mm,
            &mut self.alarm_level,
        ]
    }
}

/// Samples of any channels, in arrival order.
#[derive(Debug, Default, Clone)]
pub struct Batch {
    /// Index of the sample's channel in the site's channel table (`SiteContext::channels`).
    pub slot: Vec<u32>,
    /// Channel id as configured.
    pub channel: Vec<u32>,
    /// Per-channel sequence number from the source (a jump is a gap, a repeat a duplicate).
    pub seq: Vec<u64>,
    /// Time, seconds, any origin.
    pub t_s: Vec<f64>,
    /// Sensor temperature, Celsius (`NaN` when not given).
    pub temp_c: Vec<f64>,
    /// Accelerometer: raw signals in; after correction, g in the ideal body frame.
    pub accel: TriadColumns,
    /// Magnetometer: raw signals in; after correction, nT (`NaN` when absent).
    pub mag: TriadColumns,
    /// Gyro: raw signals in; after correction, deg/h (`NaN` when absent).
    pub gyro: TriadColumns,
    pub results: Results,
    /// `Flag` bits per sample.
    pub flags: Vec<u32>,
    /// Events raised while processing this batch (bounded: see `push_event`).
    pub events: Vec<Event>,
    /// Events that did not fit (counted, never silently lost).
    pub events_dropped: u64,
}

/// Events one batch holds before it counts the rest as dropped: room for a few events a
/// channel of a large site at once (a source restarting raises one a channel, a gap
/// another); a driver flushes a batch early once half are taken (`Batch::events_half_full`).
pub const EVENTS_PER_BATCH: usize = 8192;

/// One sample's raw input, for `Batch::push`.
#[derive(Debug, Clone, Copy)]
pub struct RawInput {
    pub slot: u32,
    pub channel: u32,
    pub seq: u64,
    pub t_s: f64,
    pub temp_c: f64,
    pub accel: [f64; 3],
    pub mag: [f64; 3],
    pub gyro: [f64; 3],
    pub flags: u32,
}

impl Batch {
    /// A batch that holds `capacity` samples without reallocating.
    pub fn with_capacity(capacity: usize) -> Self {
        let col = || Vec::<f64>::with_capacity(capacity);
        let triad = || [col(), col(), col()];
        Self {
            slot: Vec::with_capacity(capacity),
            channel: Vec::with_capacity(capacity),
            seq: Vec::with_capacity(capacity),
            t_s: col(),
            temp_c: col(),
            accel: triad(),
            mag: triad(),
            gyro: triad(),
            results: Results {
                zenith_deg: col(),
                azimuth_deg: col(),
                sighting_deg: col(),
                heading_deg: col(),
                tilt1_deg: col(),
                tilt2_deg: col(),
                gravity: col(),
                field_nt: col(),
                dip_deg: col(),
                gyro_azimuth_deg: col(),
                true_azimuth_deg: col(),
                zenith_sd_deg: col(),
                azimuth_sd_deg: col(),
                sighting_sd_deg: col(),
                tilt1_change_deg: col(),
                tilt2_change_deg: col(),
                tilt_change_deg: col(),
                tilt_change_direction_deg: col(),
                tilt_change_rate_deg_per_day: col(),
                displacement_mm: col(),
                alarm_level: col(),
            },
            flags: Vec::with_capacity(capacity),
            events: Vec::with_capacity(EVENTS_PER_BATCH),
            events_dropped: 0,
        }
    }

    pub fn len(&self) -> usize {
        self.slot.len()
    }

    pub fn is_empty(&self) -> bool {
        self.slot.is_empty()
    }

    /// Empties the batch, keeping its capacity.
    pub fn clear(&mut self) {
        self.slot.clear();
        self.channel.clear();
        self.seq.clear();
        self.t_s.clear();
        self.temp_c.clear();
        for c in self
            .accel
            .iter_mut()
            .chain(self.mag.iter_mut())
            .chain(self.gyro.iter_mut())
        {
            c.clear();
        }
        for c in self.results.columns_mut() {
            c.clear();
        }
        self.flags.clear();
        self.events.clear();
        self.events_dropped = 0;
    }

    /// Half the events' room is taken: a driver that adds samples should process the
    /// batch now, so the stages have the other half.
    pub fn events_half_full(&self) -> bool {
        self.events.len() >= EVENTS_PER_BATCH / 2
    }

    /// Records an event without growing past `EVENTS_PER_BATCH` (the hot path never
    /// allocates); the rest are counted in `events_dropped`.
    pub fn push_event(&mut self, event: Event) {
        if self.events.len() < EVENTS_PER_BATCH {
            self.events.push(event);
        } else {
            self.events_dropped += 1;
        }
    }

    /// Appends one raw sample with empty results.
    pub fn push(&mut self, s: &RawInput) {
        self.slot.push(s.slot);
        self.channel.push(s.channel);
        self.seq.push(s.seq);
        self.t_s.push(s.t_s);
        self.temp_c.push(s.temp_c);
        for i in 0..3 {
            self.accel[i].push(s.accel[i]);
            self.mag[i].push(s.mag[i]);
            self.gyro[i].push(s.gyro[i]);
        }
        for c in self.results.columns_mut() {
            c.push(f64::NAN);
        }
        self.flags.push(s.flags);
    }

    /// Reads a triad column set at sample `i`.
    #[inline]
    pub fn triad_at(cols: &TriadColumns, i: usize) -> [f64; 3] {
        [cols[0][i], cols[1][i], cols[2][i]]
    }

    /// Writes a triad column set at sample `i`.
    #[inline]
    pub fn set_triad_at(cols: &mut TriadColumns, i: usize, v: [f64; 3]) {
        cols[0][i] = v[0];
        cols[1][i] = v[1];
        cols[2][i] = v[2];
    }
}
