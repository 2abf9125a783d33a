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
    /// Accelerometer noise, g (1-sigma per axis).
    #[serde(default = "default_noise_g")]
    pub noise_g: f64,
    /// Magnetometer noise, nT.
    #[serde(default = "default_noise_nt")]
    pub noise_nt: f64,
    /// Settlement: zenith change per simulated hour, degrees (sped up for a demo).
    #[serde(default = "default_settlement")]
    pub settlement_deg_per_h: f64,
    #[serde(default = "default_temp_mean")]
    pub temperature_mean_c: f64,
    #[serde(default = "default_temp_amp")]
    pub temperature_amplitude_c: f64,
    #[serde(default = "default_temp_period")]
    pub temperature_period_s: f64,
    #[serde(default)]
    pub anomalies: Vec<AnomalyEpisode>,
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
}

/// Produces the raw samples of one tick at a time.
pub trait Source: Send {
    /// The samples due at or before source time `until_s` (seconds from the start); `false`
    /// when the source has ended.
    fn next_tick(&mut self, out: &mut Vec<RawInput>) -> Result<bool, TableError>;
    /// Source seconds per tick, and wall seconds per source second.
    fn pacing(&self) -> (f64, f64);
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
        let mut rng = Rng::new(config.seed);
        let channels = site
            .channels
            .iter()
            .enumerate()
            .map(|(slot, c)| {
                // Most sensors lie along the structure's beams (axis 3 horizontal); every
                // eighth stands upright, within the near-vertical zone.
                let upright = slot % 8 == 7;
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
        Ok(Self {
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
        let elapsed = self.tick as f64 / self.config.rate_hz;
        let t_s = self.t0_s + elapsed;
        let cfg = &self.config;
        let phase = std::f64::consts::TAU * elapsed / cfg.temperature_period_s.max(1e-9);
        let g_fixed = model::gravity_fixed(self.site.reference.gravity);
        let t_earth = model::field_fixed(self.field_nt, self.dip_deg.to_radians());
        for slot in 0..self.channels.len() {
            let o = self.attitude(slot, elapsed);
            let c = &self.channels[slot];
            let temp_c = cfg.temperature_mean_c
                + cfg.temperature_amplitude_c * phase.sin()
                + c.temp_offset_c;
            let t_fixed = t_earth + self.anomaly_nt(elapsed, &c.position_m);
            let (noise_g, noise_nt) = (cfg.noise_g, cfg.noise_nt);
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
            out.push(RawInput {
                slot: slot as u32,
                channel: c.id,
                seq: self.tick,
                t_s,
                temp_c,
                accel: triad(accel),
                mag: triad(mag),
                gyro: [f64::NAN; 3],
                flags: 0,
            });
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
