//! Where live raw samples come from: the simulator (the embedded default site), a raw
//! samples CSV replayed at its own timing (scaled), or the host's acquisition processes
//! publishing on the raw service (`ipc`: nothing to produce here).

use std::path::{Path, PathBuf};

use inclino_sdk::model::{self, Orientation, Vec3};
use inclino_sdk::{Flag, RawInput, SiteContext};
use serde::Deserialize;

use crate::raw_csv::RawCsvReader;
use crate::sim::Rng;
use crate::table::TableError;

/// How fast a recorded or simulated source runs: a factor on its own time, or as fast as
/// it can.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum Speed {
    Factor(f64),
    Named(SpeedName),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SpeedName {
    Max,
}

impl Speed {
    /// Wall seconds per source second (0: no waiting).
    pub fn wall_per_source_s(self) -> f64 {
        match self {
            Speed::Factor(f) => 1.0 / f,
            Speed::Named(SpeedName::Max) => 0.0,
        }
    }
}

impl Default for Speed {
    fn default() -> Self {
        Speed::Factor(1.0)
    }
}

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

/// A temporary external magnetic anomaly (a crane that drives up, parks, and leaves).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AnomalyEpisode {
    /// When it starts ramping up, seconds after the start.
    pub start_s: f64,
    /// Ramp up and ramp down, each, seconds.
    #[serde(default = "default_ramp_s")]
    pub ramp_s: f64,
    /// Time parked at full strength, seconds.
    pub hold_s: f64,
    /// The added field at the nearest sensor, nT, north/east/down.
    pub field_nt: [f64; 3],
    /// Where it parks on the site, metres (x north, y east, z down).
    pub position_m: [f64; 3],
    /// Distance at which its field has fallen to half, metres.
    #[serde(default = "default_half_distance_m")]
    pub half_distance_m: f64,
}

fn default_ramp_s() -> f64 {
    5.0
}
fn default_half_distance_m() -> f64 {
    10.0
}

/// `[source] type = "simulator"`: a structure whose sensors have exactly the errors their
/// calibration files describe, so every stage has work to do and the results show it.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulatorConfig {
    #[serde(default = "default_rate_hz")]
    pub rate_hz: f64,
    #[serde(default)]
    pub speed: Speed,
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// The first tick's `t_s`, s (default: the wall clock when the run starts); a fixed
    /// one makes a run's time stamps reproducible.
    #[serde(default)]
    pub start_t_s: Option<f64>,
    /// Accelerometer noise, g (1-sigma per axis).
    #[serde(default = "default_noise_g")]
    pub noise_g: f64,
    /// Magnetometer noise, nT.
    #[serde(default = "default_noise_nt")]
    pub noise_nt: f64,
    /// Settlement: zenith change per simulated hour, degrees (sped up for a demo).
    #[serde(default = "default_settlement")]
    pub settlement_deg_per_h: f64,
    /// Every sensor stands upright (axis 3 vertical: a dual-axis tiltmeter on a floor, whose
    /// tilt1 and tilt2 follow the settlement one to one). Default: most lie along the
    /// structure's beams and every eighth stands upright.
    #[serde(default)]
    pub upright: bool,
    #[serde(default = "default_temp_mean")]
    pub temperature_mean_c: f64,
    #[serde(default = "default_temp_amp")]
    pub temperature_amplitude_c: f64,
    #[serde(default = "default_temp_period")]
    pub temperature_period_s: f64,
    #[serde(default)]
    pub anomalies: Vec<AnomalyEpisode>,
    /// Sensor faults injected at random (`[source.faults]`); none when absent. Boxed:
    /// it is large and most sites have none.
    #[serde(default)]
    pub faults: Option<Box<FaultConfig>>,
}

/// `[source.faults]`: sensor and link faults injected at random times, each kind at its
/// own rate per channel-hour of simulated time (Poisson), from their own seeded generator
/// (the clean signals are the same with and without faults). Every rate defaults to 0.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultConfig {
    #[serde(default = "default_fault_seed")]
    pub seed: u64,
    /// One reading of a random axis NaN, +inf or -inf (a third each).
    #[serde(default)]
    pub invalid_per_h: f64,
    /// One reading of a random axis off by `spike_sigmas` of its noise, either sign.
    #[serde(default)]
    pub spike_per_h: f64,
    #[serde(default = "default_spike_sigmas")]
    pub spike_sigmas: f64,
    /// An accelerometer axis pinned at `saturation_g` (a shock beyond its range) for
    /// `saturation_s`.
    #[serde(default)]
    pub saturation_per_h: f64,
    #[serde(default = "default_saturation_g")]
    pub saturation_g: f64,
    #[serde(default = "default_saturation_s")]
    pub saturation_s: f64,
    /// A random axis repeats its reading for `stuck_s`.
    #[serde(default)]
    pub stuck_per_h: f64,
    #[serde(default = "default_stuck_s")]
    pub stuck_s: f64,
    /// The channel publishes nothing for `dropout_s` (its sequence numbers run on).
    #[serde(default)]
    pub dropout_per_h: f64,
    #[serde(default = "default_dropout_s")]
    pub dropout_s: f64,
    /// The same for `vanish_s`: long enough for the health stage to call it vanished.
    #[serde(default)]
    pub vanish_per_h: f64,
    #[serde(default = "default_vanish_s")]
    pub vanish_s: f64,
    /// One sample stamped `time_backwards_s` early.
    #[serde(default)]
    pub time_backwards_per_h: f64,
    #[serde(default = "default_time_backwards_s")]
    pub time_backwards_s: f64,
}

fn default_fault_seed() -> u64 {
    7
}
fn default_spike_sigmas() -> f64 {
    1000.0
}
fn default_saturation_g() -> f64 {
    2.5
}
fn default_saturation_s() -> f64 {
    1.0
}
fn default_stuck_s() -> f64 {
    5.0
}
fn default_dropout_s() -> f64 {
    0.5
}
fn default_vanish_s() -> f64 {
    30.0
}
fn default_time_backwards_s() -> f64 {
    1.0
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

impl FaultConfig {
    fn check(&self) -> Result<(), String> {
        let rates = [
            ("invalid_per_h", self.invalid_per_h),
            ("spike_per_h", self.spike_per_h),
            ("saturation_per_h", self.saturation_per_h),
            ("stuck_per_h", self.stuck_per_h),
            ("dropout_per_h", self.dropout_per_h),
            ("vanish_per_h", self.vanish_per_h),
            ("time_backwards_per_h", self.time_backwards_per_h),
        ];
        for (key, v) in rates {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!(
                    "[source.faults] {key} = {v}: give a rate per channel-hour, 0 or more"
                ));
            }
        }
        let positive = [
            ("spike_sigmas", self.spike_sigmas),
            ("saturation_g", self.saturation_g),
            ("saturation_s", self.saturation_s),
            ("stuck_s", self.stuck_s),
            ("dropout_s", self.dropout_s),
            ("vanish_s", self.vanish_s),
            ("time_backwards_s", self.time_backwards_s),
        ];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!(
                    "[source.faults] {key} = {v}: give a positive number"
                ));
            }
        }
        Ok(())
    }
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

fn default_rate_hz() -> f64 {
    10.0
}
fn default_seed() -> u64 {
    1
}
fn default_noise_g() -> f64 {
    1e-5
}
fn default_noise_nt() -> f64 {
    1.0
}
fn default_settlement() -> f64 {
    0.5
}
fn default_temp_mean() -> f64 {
    15.0
}
fn default_temp_amp() -> f64 {
    8.0
}
fn default_temp_period() -> f64 {
    600.0
}

/// `[source] type = "csv"`: a raw samples file replayed at its own timing.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CsvSourceConfig {
    /// Relative to the site file.
    pub path: PathBuf,
    #[serde(default)]
    pub speed: Speed,
}

/// The `[source]` table.
#[derive(Debug, Clone, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum SourceConfig {
    Simulator(SimulatorConfig),
    Csv(CsvSourceConfig),
    /// Raw samples come from other processes on the raw service.
    Ipc {},
    /// Modbus TCP or RTU devices (`modbus`: read from the site file's text, with spans).
    Modbus(serde::de::IgnoredAny),
    /// A Campbell TOA5 file followed as the logger appends to it (`toa5_tail`: read from
    /// the site file's text, with spans).
    Toa5Tail(serde::de::IgnoredAny),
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
        if !(config.rate_hz.is_finite() && config.rate_hz > 0.0 && config.rate_hz <= 10_000.0) {
            return Err(format!(
                "[source] rate_hz = {}: give a rate in (0, 10000] Hz",
                config.rate_hz
            ));
        }
        if let Some(f) = &config.faults {
            f.check()?;
        }
        if let Some(t) = config.start_t_s
            && !t.is_finite()
        {
            return Err(format!("[source] start_t_s = {t}: give a time in seconds"));
        }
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
