//! Where live raw samples come from: the simulator (the embedded default site), a raw
//! samples CSV replayed at its own timing (scaled), or the host's acquisition processes
//! publishing on the raw service (`ipc`: nothing to produce here).

use std::path::Path;

use inclino_sdk::model::{self, Orientation, Vec3};
use inclino_sdk::{Flag, RawInput, SiteContext};

use crate::raw_csv::RawCsvReader;
use crate::sim::Rng;
pub use crate::source_config::{
    AnomalyEpisode, CsvSourceConfig, FaultConfig, SimulatorConfig, SourceConfig, Speed, SpeedName,
};
use crate::table::TableError;

/// Paces a source: tick `k` is due `k * tick_s` source seconds after the start, scaled to
/// wall time by the speed (no waiting at `max`).
pub struct Pacer {
    start: std::time::Instant,
    tick_s: f64,
    wall_per_s: f64,
}

impl Pacer {
    pub fn new(tick_s: f64, wall_per_s: f64) -> Self {
        Self {
            start: std::time::Instant::now(),
            tick_s,
            wall_per_s,
        }
    }

    /// Whether the source waits at all (not at `max` speed).
    pub fn paced(&self) -> bool {
        self.wall_per_s > 0.0
    }

    /// Sleeps until tick `tick` is due (at `max`, only checks for a signal); `false` when a
    /// termination signal arrived.
    pub fn wait_for(
        &self,
        node: &inclino_ipc::iceoryx2::node::Node<inclino_ipc::iceoryx2::prelude::ipc::Service>,
        tick: u64,
    ) -> bool {
        if !self.paced() {
            return node.wait(std::time::Duration::ZERO).is_ok();
        }
        let due = std::time::Duration::from_secs_f64(tick as f64 * self.tick_s * self.wall_per_s);
        let now = self.start.elapsed();
        due <= now || node.wait(due - now).is_ok()
    }
}

/// A kind of injected fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FaultKind {
    Invalid,
    Spike,
    Saturation,
    Stuck,
    Dropout,
    Vanish,
    TimeBackwards,
}

impl FaultKind {
    pub const ALL: [FaultKind; 7] = [
        FaultKind::Invalid,
        FaultKind::Spike,
        FaultKind::Saturation,
        FaultKind::Stuck,
        FaultKind::Dropout,
        FaultKind::Vanish,
        FaultKind::TimeBackwards,
    ];

    pub fn name(self) -> &'static str {
        match self {
            FaultKind::Invalid => "invalid",
            FaultKind::Spike => "spike",
            FaultKind::Saturation => "saturation",
            FaultKind::Stuck => "stuck",
            FaultKind::Dropout => "dropout",
            FaultKind::Vanish => "vanish",
            FaultKind::TimeBackwards => "time_backwards",
        }
    }
}

/// One sample a fault touched (a dropped one included): what the pipeline should find.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InjectedFault {
    pub channel: u32,
    pub seq: u64,
    pub kind: FaultKind,
    /// 0 accelerometer, 1 magnetometer (where a reading is touched).
    pub reading: usize,
    /// 0..3.
    pub axis: usize,
    /// Samples since the fault began on this channel (0 at its first).
    pub since: u64,
}

/// A fault lasting several ticks on one channel.
#[derive(Debug, Clone, Copy)]
struct Lasting {
    kind: FaultKind,
    start_tick: u64,
    until_tick: u64,
    reading: usize,
    axis: usize,
    value: f64,
}

/// The fault injector's state.
struct Faults {
    config: FaultConfig,
    rng: Rng,
    /// Per slot: the fault lasting on it, if any (one at a time a channel).
    lasting: Vec<Option<Lasting>>,
    /// The samples touched in the last tick.
    injected: Vec<InjectedFault>,
    /// Faults begun, per `FaultKind::ALL`.
    begun: [u64; FaultKind::ALL.len()],
}

/// Produces the raw samples of one tick at a time.
pub trait Source: Send {
    /// The samples due at or before source time `until_s` (seconds from the start); `false`
    /// when the source has ended.
    fn next_tick(&mut self, out: &mut Vec<RawInput>) -> Result<bool, TableError>;
    /// Source seconds per tick, and wall seconds per source second.
    fn pacing(&self) -> (f64, f64);
    /// Lines for the run's summary (what the source did), empty by default.
    fn report(&self) -> String {
        String::new()
    }
    /// Whether the source raises events of its own (published on the events service).
    fn emits_events(&self) -> bool {
        false
    }
    /// The events raised since the last call.
    fn take_events(&mut self, _out: &mut Vec<inclino_sdk::Event>) {}
    /// Called once the samples of the last tick are published (a source that keeps its
    /// position between runs writes it here).
    fn published(&mut self) -> Result<(), TableError> {
        Ok(())
    }
}

/// One simulated sensor: its true attitude and site position.
struct SimChannel {
    id: u32,
    azimuth_deg: f64,
    zenith_deg: f64,
    sighting_deg: f64,
    position_m: [f64; 3],
    temp_offset_c: f64,
}

/// The simulator.
pub struct Simulator {
    config: SimulatorConfig,
    site: SiteContext,
    channels: Vec<SimChannel>,
    /// Per slot, per triad (accelerometer, magnetometer): each element's |S_i| (raw units
    /// per g or nT along its axis) and zero signal.
    elements: Vec<[[(f64, f64); 3]; 2]>,
    faults: Option<Faults>,
    rng: Rng,
    tick: u64,
    t0_s: f64,
    field_nt: f64,
    dip_deg: f64,
}

impl Simulator {
    /// Builds a simulator for a site; `t0_s` is the time stamp of the first tick.
    pub fn new(
        config: SimulatorConfig,
        site: &SiteContext,
        positions: &[Option<[f64; 3]>],
        t0_s: f64,
    ) -> Result<Self, String> {
        config.check()?;
        let t0_s = config.start_t_s.unwrap_or(t0_s);
        let mut rng = Rng::new(config.seed);
        let channels = site
            .channels
            .iter()
            .enumerate()
            .map(|(slot, c)| {
                // Most sensors lie along the structure's beams (axis 3 horizontal); every
                // eighth stands upright, within the near-vertical zone.
                let upright = config.upright || slot % 8 == 7;
                SimChannel {
                    id: c.id,
                    azimuth_deg: c
                        .installation_azimuth_deg
                        .unwrap_or_else(|| rng.uniform(0.0, 360.0)),
                    zenith_deg: if upright {
                        rng.uniform(0.05, 0.3)
                    } else {
                        rng.uniform(85.0, 95.0)
                    },
                    sighting_deg: rng.uniform(0.0, 360.0),
                    position_m: positions.get(slot).copied().flatten().unwrap_or([0.0; 3]),
                    temp_offset_c: rng.uniform(-1.0, 1.0),
                }
            })
            .collect();
        let elements = site
            .channels
            .iter()
            .map(|c| {
                let of = |t: &Option<inclino_sdk::TriadCalibration>| {
                    let t = t.clone().unwrap_or_default();
                    std::array::from_fn(|i| {
                        let r = t.matrix[i];
                        (
                            (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt(),
                            t.offset[i],
                        )
                    })
                };
                [of(&c.sensor.accelerometer), of(&c.sensor.magnetometer)]
            })
            .collect();
        let faults = config.faults.clone().map(|f| Faults {
            rng: Rng::new(f.seed),
            config: *f,
            lasting: vec![None; site.channels.len()],
            injected: Vec::new(),
            begun: [0; FaultKind::ALL.len()],
        });
        Ok(Self {
            elements,
            faults,
            field_nt: site.reference.field_nt.unwrap_or(50_000.0),
            dip_deg: site.reference.dip_deg.unwrap_or(66.0),
            config,
            site: site.clone(),
            channels,
            rng,
            tick: 0,
            t0_s,
        })
    }

    /// The anomaly field at a position and time, nT north/east/down.
    fn anomaly_nt(&self, elapsed_s: f64, p: &[f64; 3]) -> Vec3 {
        let mut total = Vec3::zeros();
        for a in &self.config.anomalies {
            let t = elapsed_s - a.start_s;
            let ramp = a.ramp_s.max(1e-9);
            let strength = if t < 0.0 || t > 2.0 * ramp + a.hold_s {
                0.0
            } else if t < ramp {
                t / ramp
            } else if t < ramp + a.hold_s {
                1.0
            } else {
                (2.0 * ramp + a.hold_s - t) / ramp
            };
            if strength == 0.0 {
                continue;
            }
            let d = ((p[0] - a.position_m[0]).powi(2)
                + (p[1] - a.position_m[1]).powi(2)
                + (p[2] - a.position_m[2]).powi(2))
            .sqrt();
            // A dipole's field falls with the cube of the distance.
            let decay = 1.0 / (1.0 + (d / a.half_distance_m).powi(3));
            total += Vec3::from(a.field_nt) * (strength * decay);
        }
        total
    }

    /// The samples the last tick's faults touched (dropped ones included).
    pub fn injected(&self) -> &[InjectedFault] {
        self.faults.as_ref().map_or(&[], |f| &f.injected)
    }

    /// Faults begun so far, per kind.
    pub(crate) fn faults_begun(&self) -> Vec<(FaultKind, u64)> {
        self.faults.as_ref().map_or_else(Vec::new, |f| {
            FaultKind::ALL.iter().copied().zip(f.begun).collect()
        })
    }

    /// Applies the faults to one channel's sample of this tick; `false`: not published.
    /// Long on purpose: every draw of the tick in one fixed order (a seed must give the
    /// same faults run after run), read top to bottom.
    fn inject(&mut self, sample: &mut RawInput) -> bool {
        let Some(f) = self.faults.as_mut() else {
            return true;
        };
        let (slot, tick) = (sample.slot as usize, self.tick);
        let dt_s = 1.0 / self.config.rate_hz;
        let c = &f.config;
        let has_mag = sample.mag[0].is_finite();
        // Fixed draw order, the same every tick, so a seed gives the same faults.
        let draws = [
            (FaultKind::Invalid, c.invalid_per_h),
            (FaultKind::Spike, c.spike_per_h),
            (FaultKind::Saturation, c.saturation_per_h),
            (FaultKind::Stuck, c.stuck_per_h),
            (FaultKind::Dropout, c.dropout_per_h),
            (FaultKind::Vanish, c.vanish_per_h),
            (FaultKind::TimeBackwards, c.time_backwards_per_h),
        ];
        let mut starts = [false; 7];
        for (k, (_, rate)) in draws.iter().enumerate() {
            let u = f.rng.unit();
            starts[k] = u < rate * dt_s / 3600.0;
        }
        let reading = if has_mag && f.rng.unit() < 0.5 { 1 } else { 0 };
        let axis = (f.rng.unit() * 3.0) as usize % 3;
        let choice = f.rng.unit();
        let sign = if f.rng.unit() < 0.5 { -1.0 } else { 1.0 };
        let ticks = |s: f64| ((s / dt_s).round() as u64).max(1);
        let touched = |kind, reading, axis, since| InjectedFault {
            channel: sample.channel,
            seq: sample.seq,
            kind,
            reading,
            axis,
            since,
        };
        // A fault lasting from an earlier tick goes on; only one lasts at a time.
        if let Some(l) = f.lasting[slot]
            && tick >= l.until_tick
        {
            f.lasting[slot] = None;
        }
        if f.lasting[slot].is_none() {
            let lasting = [
                (2, FaultKind::Saturation, c.saturation_s),
                (3, FaultKind::Stuck, c.stuck_s),
                (4, FaultKind::Dropout, c.dropout_s),
                (5, FaultKind::Vanish, c.vanish_s),
            ];
            if let Some(&(k, kind, s)) = lasting.iter().find(|(k, _, _)| starts[*k]) {
                let (reading, value) = match kind {
                    FaultKind::Saturation => {
                        let (gain, offset) = self.elements[slot][0][axis];
                        (0, offset + sign * gain * c.saturation_g)
                    }
                    FaultKind::Stuck => (
                        reading,
                        if reading == 0 {
                            sample.accel[axis]
                        } else {
                            sample.mag[axis]
                        },
                    ),
                    _ => (0, f64::NAN),
                };
                f.begun[k] += 1;
                f.lasting[slot] = Some(Lasting {
                    kind,
                    start_tick: tick,
                    until_tick: tick + ticks(s),
                    reading,
                    axis,
                    value,
                });
            }
        }
        if let Some(l) = f.lasting[slot] {
            let since = tick - l.start_tick;
            f.injected.push(touched(l.kind, l.reading, l.axis, since));
            match l.kind {
                FaultKind::Dropout | FaultKind::Vanish => return false,
                FaultKind::Saturation => sample.accel[l.axis] = l.value,
                _ => {
                    let r = if l.reading == 0 {
                        &mut sample.accel
                    } else {
                        &mut sample.mag
                    };
                    r[l.axis] = l.value;
                }
            }
        }
        if starts[0] {
            f.begun[0] += 1;
            f.injected
                .push(touched(FaultKind::Invalid, reading, axis, 0));
            let r = if reading == 0 {
                &mut sample.accel
            } else {
                &mut sample.mag
            };
            r[axis] = if choice < 1.0 / 3.0 {
                f64::NAN
            } else if choice < 2.0 / 3.0 {
                f64::INFINITY
            } else {
                f64::NEG_INFINITY
            };
        }
        if starts[1] {
            f.begun[1] += 1;
            f.injected.push(touched(FaultKind::Spike, reading, axis, 0));
            let noise = if reading == 0 {
                self.config.noise_g
            } else {
                self.config.noise_nt
            };
            let (gain, _) = self.elements[slot][reading][axis];
            let r = if reading == 0 {
                &mut sample.accel
            } else {
                &mut sample.mag
            };
            r[axis] += sign * c.spike_sigmas * noise * gain;
        }
        if starts[6] {
            f.begun[6] += 1;
            f.injected.push(touched(FaultKind::TimeBackwards, 0, 0, 0));
            sample.t_s -= c.time_backwards_s;
        }
        true
    }

    /// The true attitude of a channel at a time (settlement tilts it slowly).
    pub fn attitude(&self, slot: usize, elapsed_s: f64) -> Orientation {
        let c = &self.channels[slot];
        let settle = self.config.settlement_deg_per_h * elapsed_s / 3600.0
            * if slot.is_multiple_of(2) { 1.0 } else { -0.5 };
        Orientation::from_deg(c.azimuth_deg, c.zenith_deg + settle, c.sighting_deg)
    }
}

impl Source for Simulator {
    fn next_tick(&mut self, out: &mut Vec<RawInput>) -> Result<bool, TableError> {
        out.clear();
        if let Some(f) = self.faults.as_mut() {
            f.injected.clear();
        }
        let elapsed = self.tick as f64 / self.config.rate_hz;
        let t_s = self.t0_s + elapsed;
        let (temp_mean_c, temp_amplitude_c) = (
            self.config.temperature_mean_c,
            self.config.temperature_amplitude_c,
        );
        let (noise_g, noise_nt) = (self.config.noise_g, self.config.noise_nt);
        let phase = std::f64::consts::TAU * elapsed / self.config.temperature_period_s.max(1e-9);
        let g_fixed = model::gravity_fixed(self.site.reference.gravity);
        let t_earth = model::field_fixed(self.field_nt, self.dip_deg.to_radians());
        for slot in 0..self.channels.len() {
            let o = self.attitude(slot, elapsed);
            let c = &self.channels[slot];
            let temp_c = temp_mean_c + temp_amplitude_c * phase.sin() + c.temp_offset_c;
            let t_fixed = t_earth + self.anomaly_nt(elapsed, &c.position_m);
            let mut gb = o.to_body(&g_fixed);
            let mut tb = o.to_body(&t_fixed);
            for k in 0..3 {
                gb[k] += noise_g * self.rng.normal();
                tb[k] += noise_nt * self.rng.normal();
            }
            let sensor = &self.site.channels[slot].sensor;
            let accel = sensor
                .accelerometer
                .as_ref()
                .map(|a| a.forward_at(&gb, temp_c));
            let mag = sensor
                .magnetometer
                .as_ref()
                .map(|m| m.forward_at(&tb, temp_c));
            let triad = |v: Option<Vec3>| v.map_or([f64::NAN; 3], |v| [v[0], v[1], v[2]]);
            let mut sample = RawInput {
                slot: slot as u32,
                channel: c.id,
                seq: self.tick,
                t_s,
                temp_c,
                accel: triad(accel),
                mag: triad(mag),
                gyro: [f64::NAN; 3],
                flags: 0,
            };
            if self.inject(&mut sample) {
                out.push(sample);
            }
        }
        self.tick += 1;
        Ok(true)
    }

    fn pacing(&self) -> (f64, f64) {
        (
            1.0 / self.config.rate_hz,
            self.config.speed.wall_per_source_s(),
        )
    }

    fn report(&self) -> String {
        let begun = self.faults_begun();
        if begun.is_empty() {
            return String::new();
        }
        let parts: Vec<String> = begun
            .iter()
            .map(|(k, n)| format!("{} {n}", k.name()))
            .collect();
        format!("  faults injected            {}\n", parts.join(", "))
    }
}

/// A raw samples CSV replayed in ticks of `tick_s` of its own time.
pub struct CsvReplay {
    reader: RawCsvReader,
    tick_s: f64,
    speed: Speed,
    first_t_s: Option<f64>,
    pending: Option<RawInput>,
    ticks: u64,
    ended: bool,
}

impl CsvReplay {
    pub fn open(
        path: &Path,
        channel_ids: &[u32],
        speed: Speed,
        tick_s: f64,
    ) -> Result<Self, TableError> {
        Ok(Self {
            reader: RawCsvReader::open(path, channel_ids)?,
            tick_s,
            speed,
            first_t_s: None,
            pending: None,
            ticks: 0,
            ended: false,
        })
    }
}

impl Source for CsvReplay {
    fn next_tick(&mut self, out: &mut Vec<RawInput>) -> Result<bool, TableError> {
        out.clear();
        if self.ended {
            return Ok(false);
        }
        self.ticks += 1;
        loop {
            let sample = match self.pending.take() {
                Some(s) => s,
                None => match self.reader.next_sample()? {
                    Some(s) => s,
                    None => {
                        self.ended = true;
                        return Ok(!out.is_empty());
                    }
                },
            };
            let first = *self.first_t_s.get_or_insert(sample.t_s);
            // A sample of a later tick waits for it; ticks without samples stay empty, so
            // the replay keeps the recording's timing.
            if sample.t_s - first >= self.ticks as f64 * self.tick_s {
                self.pending = Some(sample);
                return Ok(true);
            }
            // Invalid readings travel as NaN with their flag, as in `process`.
            debug_assert!(sample.flags & !Flag::INVALID_INPUT.0 == 0);
            out.push(sample);
        }
    }

    fn pacing(&self) -> (f64, f64) {
        (self.tick_s, self.speed.wall_per_source_s())
    }
}
