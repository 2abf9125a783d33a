//! The health stage: per channel slot the saturation limits of its elements, a stuck run
//! and a spike detector per axis, its presence, and one rate-limited episode per kind of
//! fault; all allocated at build.

use inclino_sdk::{Access, Columns};
use inclino_sdk::{
    Batch, BuildError, Event, EventKind, EventLevel, Flag, SiteContext, Stage, StageError,
    StagePlugin,
};
use serde::Deserialize;

use crate::axis::{Axis, Judge, TriadGeometry, Verdict, judge};
use crate::episode::{Episode, Step};
use crate::presence::Presence;
use crate::saturation::ElementLimit;
use crate::spike::{MAX_SPIKE_WINDOW, SpikeParams};

/// `[[stages]] type = "health"`. Every key has a default (the crate documentation says why
/// each is what it is); 0 turns a check off where the key says so.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HealthConfig {
    /// Accelerometer element full scale, g (0: off).
    #[serde(default = "default_accelerometer_full_scale_g")]
    pub accelerometer_full_scale_g: f64,
    /// Magnetometer element full scale, nT (0: off).
    #[serde(default = "default_magnetometer_full_scale_nt")]
    pub magnetometer_full_scale_nt: f64,
    /// Gyro element full scale, deg/h (0: off).
    #[serde(default = "default_gyro_full_scale_deg_per_h")]
    pub gyro_full_scale_deg_per_h: f64,
    /// Identical consecutive raw readings of one axis before it can be stuck (0: off);
    /// how many more its noise, quantum and hold make likely (docs/health-on-real-signals.md).
    #[serde(default = "default_stuck_samples")]
    pub stuck_samples: u32,
    /// Spike threshold, noise sigmas (0: off).
    #[serde(default = "default_spike_sigmas")]
    pub spike_sigmas: f64,
    /// Readings in the spike detector's median window.
    #[serde(default = "default_spike_window")]
    pub spike_window: u32,
    /// A channel has vanished after this many of its nominal steps without a sample
    /// (0: off).
    #[serde(default = "default_vanish_periods")]
    pub vanish_periods: f64,
    /// Consecutive samples without a fault that end its episode.
    #[serde(default = "default_clear_samples")]
    pub clear_samples: u32,
}

fn default_accelerometer_full_scale_g() -> f64 {
    2.0
}
fn default_magnetometer_full_scale_nt() -> f64 {
    100_000.0
}
fn default_gyro_full_scale_deg_per_h() -> f64 {
    360_000.0
}
fn default_stuck_samples() -> u32 {
    10
}
fn default_spike_sigmas() -> f64 {
    20.0
}
fn default_spike_window() -> u32 {
    9
}
fn default_vanish_periods() -> f64 {
    20.0
}
fn default_clear_samples() -> u32 {
    100
}

impl Default for HealthConfig {
    fn default() -> Self {
        Self {
            accelerometer_full_scale_g: default_accelerometer_full_scale_g(),
            magnetometer_full_scale_nt: default_magnetometer_full_scale_nt(),
            gyro_full_scale_deg_per_h: default_gyro_full_scale_deg_per_h(),
            stuck_samples: default_stuck_samples(),
            spike_sigmas: default_spike_sigmas(),
            spike_window: default_spike_window(),
            vanish_periods: default_vanish_periods(),
            clear_samples: default_clear_samples(),
        }
    }
}

/// The readings, in the `reading` numbering of the events.
const READINGS: usize = 3;
/// `reading` value of the temperature in events.
const TEMPERATURE: f64 = 3.0;

/// The kinds of fault kept as episodes, in this order.
const FAULTS: [(Flag, EventKind); 5] = [
    (Flag::INVALID_INPUT, EventKind::InvalidInput),
    (Flag::SATURATED, EventKind::Saturated),
    (Flag::STUCK, EventKind::Stuck),
    (Flag::SPIKE, EventKind::Spike),
    (Flag::TIME_BACKWARDS, EventKind::TimeBackwards),
];

/// One channel slot.
#[derive(Debug, Clone)]
struct Channel {
    id: u32,
    /// Per reading: whether its sensor has that triad and the input carries it.
    expected: [bool; READINGS],
    episodes: [Episode; FAULTS.len()],
    /// Per reading: its elements' limits (None: no triad, or the check is off).
    limits: [Option<[ElementLimit; 3]>; READINGS],
    /// Per reading: what the triad rule and the spike floor need of its calibration.
    geometry: [Option<TriadGeometry>; READINGS],
    axes: [[Axis; 3]; READINGS],
}

impl Channel {
    /// Starts every spike detector's reference again, keeping what was learned.
    fn restart_references(&mut self) {
        for axis in self.axes.iter_mut().flatten() {
            axis.spike.restart();
        }
    }
}

pub struct HealthStage {
    stuck_samples: u32,
    spike: Option<SpikeParams>,
    clear_samples: u32,
    vanish_periods: f64,
    channels: Vec<Channel>,
    /// The spike detectors' rings: per slot, per reading, per axis, `window`.
    rings: Vec<f64>,
    window: usize,
    presence: Presence,
}

/// Axes of a channel (three triads of three).
const AXES: usize = READINGS * 3;

fn bad(key: &'static str, reason: String) -> BuildError {
    BuildError::BadOption {
        stage: HealthStage::TYPE,
        key,
        reason,
    }
}

/// A full scale: finite and not negative (0: off).
fn full_scale(key: &'static str, value: f64, unit: &str) -> Result<f64, BuildError> {
    if value.is_finite() && value >= 0.0 {
        Ok(value)
    } else {
        Err(bad(
            key,
            format!("{value} is not a full scale in {unit} (a positive number, or 0 for off)"),
        ))
    }
}

impl StagePlugin for HealthStage {
    const TYPE: &'static str = "health";
    /// It checks the signals as acquired (its full scales are mapped through the raw calibration); a failed or saturated reading it empties, which corrects nothing.
    const ACCESS: Access = Access {
        reads: &[Columns::RawTriads],
        writes: &[],
    };
    type Config = HealthConfig;

    fn build(config: HealthConfig, site: &SiteContext) -> Result<Box<dyn Stage>, BuildError> {
        let HealthConfig {
            accelerometer_full_scale_g,
            magnetometer_full_scale_nt,
            gyro_full_scale_deg_per_h,
            stuck_samples,
            spike_sigmas,
            spike_window,
            vanish_periods,
            clear_samples,
        } = config;
        let scales = [
            full_scale(
                "accelerometer_full_scale_g",
                accelerometer_full_scale_g,
                "g",
            )?,
            full_scale(
                "magnetometer_full_scale_nt",
                magnetometer_full_scale_nt,
                "nT",
            )?,
            full_scale(
                "gyro_full_scale_deg_per_h",
                gyro_full_scale_deg_per_h,
                "deg/h",
            )?,
        ];
        if stuck_samples == 1 {
            return Err(bad(
                "stuck_samples",
                "1 would call every reading stuck: give at least 2, or 0 for off".into(),
            ));
        }
        if !(spike_sigmas.is_finite() && spike_sigmas >= 0.0) {
            return Err(bad(
                "spike_sigmas",
                format!(
                    "{spike_sigmas} is not a threshold in sigmas (a positive number, or 0 for off)"
                ),
            ));
        }
        let max = MAX_SPIKE_WINDOW as u32;
        if !(3..=max).contains(&spike_window) {
            return Err(bad(
                "spike_window",
                format!("{spike_window} is not in 3..={max} readings"),
            ));
        }
        if !(vanish_periods.is_finite() && (vanish_periods == 0.0 || vanish_periods >= 2.0)) {
            return Err(bad(
                "vanish_periods",
                format!(
                    "{vanish_periods} is not a number of periods of at least 2 (samples of one scan arrive about a period apart), or 0 for off"
                ),
            ));
        }
        if clear_samples == 0 {
            return Err(bad("clear_samples", "0 is not at least 1 sample".into()));
        }
        let inputs = [true, site.inputs.magnetometer, site.inputs.gyro];
        let channels = site
            .channels
            .iter()
            .map(|c| {
                let s = &c.sensor;
                let triads = [&s.accelerometer, &s.magnetometer, &s.gyro];
                Channel {
                    id: c.id,
                    // A tilt-only sensor's gravity vector comes from its angles.
                    expected: std::array::from_fn(|r| {
                        inputs[r]
                            && (triads[r].is_some()
                                || (r == 0 && s.kind == inclino_sdk::SensorKind::Tilt))
                    }),
                    limits: std::array::from_fn(|r| {
                        triads[r]
                            .as_ref()
                            .filter(|_| inputs[r])
                            .and_then(|t| ElementLimit::for_triad(t, scales[r]))
                    }),
                    geometry: std::array::from_fn(|r| {
                        triads[r]
                            .as_ref()
                            .filter(|_| inputs[r])
                            .and_then(|t| TriadGeometry::for_triad(t, scales[r]))
                    }),
                    axes: Default::default(),
                    episodes: Default::default(),
                }
            })
            .collect();
        let window = spike_window as usize;
        Ok(Box::new(HealthStage {
            rings: vec![0.0; site.channels.len() * AXES * window],
            window,
            stuck_samples,
            spike: (spike_sigmas > 0.0).then_some(SpikeParams {
                window,
                sigmas: spike_sigmas,
            }),
            clear_samples,
            vanish_periods,
            presence: Presence::new(site.channels.len(), vanish_periods, |slot| {
                site.share.takes(slot as u32)
            }),
            channels,
        }))
    }
}

/// The first faulty reading of a kind in a sample: what its onset event reports (unused
/// values NaN).
type Detail = [f64; 6];

fn detail(values: &[f64]) -> Detail {
    let mut v = [f64::NAN; 6];
    v[..values.len()].copy_from_slice(values);
    v
}

fn column(batch: &mut Batch, reading: usize) -> &mut [Vec<f64>; 3] {
    match reading {
        0 => &mut batch.accel,
        1 => &mut batch.mag,
        _ => &mut batch.gyro,
    }
}

impl Stage for HealthStage {
    fn type_name(&self) -> &'static str {
        Self::TYPE
    }

    fn process(&mut self, batch: &mut Batch) -> Result<(), StageError> {
        let HealthStage {
            stuck_samples,
            spike,
            clear_samples,
            vanish_periods,
            channels,
            rings,
            window,
            presence,
        } = self;
        let checks = Checks {
            stuck_samples: *stuck_samples,
            spike: spike.as_ref(),
            window: *window,
        };
        // Events already in the batch (the intake's): a restarted source's sample has one.
        let events_in = batch.events.len();
        let restarts = batch
            .events
            .iter()
            .any(|e| e.kind == EventKind::SourceRestart);
        for i in 0..batch.len() {
            let slot = batch.slot[i] as usize;
            if slot >= channels.len() {
                return Err(StageError::UnknownSlot {
                    stage: Self::TYPE,
                    slot: slot as u32,
                });
            }
            let at = At {
                i,
                slot,
                t_s: batch.t_s[i],
                seq: batch.seq[i],
                channel: batch.channel[i],
            };
            let mut found = Found {
                flags: batch.flags[i],
                details: [None; FAULTS.len()],
            };
            observe_presence(presence, channels, batch, &at, *vanish_periods, &mut found);
            // Nor what it read before a gap or its source's restart (docs/health-on-real-signals.md).
            if Flag::GAP.is_set(found.flags)
                || (restarts
                    && batch.events[..events_in].iter().any(|e| {
                        e.kind == EventKind::SourceRestart
                            && e.channel == at.channel
                            && e.seq == at.seq
                    }))
            {
                channels[slot].restart_references();
            }
            let ch = &mut channels[slot];
            check_readings(ch, batch, &at, rings, &checks, &mut found);
            batch.flags[i] = found.flags;
            report_episodes(ch, batch, &at, &found, *clear_samples);
        }
        Ok(())
    }
}

/// Which sample of the batch is being checked: its index, its channel's slot, its time,
/// sequence number and channel id.
struct At {
    i: usize,
    slot: usize,
    t_s: f64,
    seq: u64,
    channel: u32,
}

/// What the checks found in one sample: its flags, and per kind of fault (in the order of
/// [`FAULTS`]) the first faulty reading's detail.
struct Found {
    flags: u32,
    details: [Option<Detail>; FAULTS.len()],
}

/// The per-axis checks' settings, the same for every sample of a batch.
struct Checks<'a> {
    stuck_samples: u32,
    spike: Option<&'a SpikeParams>,
    window: usize,
}

// The three steps of a sample below are called once a sample in the hot loop of
// `process`: `#[inline]` keeps them in it, allocating nothing.

/// Presence, from samples whose time is right: the detail of a time going backwards, or
/// the sample observed, with an event for every channel that has vanished and for this one
/// if it appears (what it read before its silence then says nothing about now).
#[inline]
fn observe_presence(
    presence: &mut Presence,
    channels: &mut [Channel],
    batch: &mut Batch,
    at: &At,
    vanish_periods: f64,
    found: &mut Found,
) {
    if Flag::TIME_BACKWARDS.is_set(found.flags) {
        let previous = presence.last_t_s(at.slot);
        found.details[4] = Some(detail(&[previous, previous - at.t_s]));
    } else {
        let periods = vanish_periods;
        let appeared = {
            let events = &mut *batch;
            let ids_of = &*channels;
            presence.observe(at.slot, at.t_s, at.seq, &mut |v| {
                let id = ids_of[v.slot].id;
                events.push_event(
                    Event::new(
                        EventKind::ChannelVanished,
                        EventLevel::Warning,
                        id,
                        v.last_seq,
                        v.t_s,
                    )
                    .with_values(&[v.last_t_s, v.nominal_s, periods]),
                );
            })
        };
        if let Some(a) = appeared {
            found.flags |= Flag::CHANNEL_APPEARED.0;
            batch.push_event(
                Event::new(
                    EventKind::ChannelAppeared,
                    EventLevel::Info,
                    at.channel,
                    at.seq,
                    at.t_s,
                )
                .with_values(&[a.previous_t_s, a.silent_s]),
            );
            // What it read before its silence says nothing about now.
            channels[at.slot].restart_references();
        }
    }
}

/// The readings, raw: every axis of every triad the channel should have is failed (not
/// finite), saturated, or judged stuck or spiking; a failed or saturated reading is
/// emptied. Then the detail of a failed reading flagged upstream.
#[inline]
fn check_readings(
    ch: &mut Channel,
    batch: &mut Batch,
    at: &At,
    rings: &mut [f64],
    checks: &Checks,
    found: &mut Found,
) {
    let (i, slot, window) = (at.i, at.slot, checks.window);
    for r in 0..READINGS {
        if !ch.expected[r] {
            continue;
        }
        let triad: [f64; 3] = std::array::from_fn(|a| {
            let x = column(batch, r)[a][i];
            if x.is_finite() { x } else { f64::NAN }
        });
        for a in 0..3 {
            let x = column(batch, r)[a][i];
            let (rf, af) = (r as f64, (a + 1) as f64);
            if !x.is_finite() {
                // Infinite is a failed reading as NaN is: never passed on.
                column(batch, r)[a][i] = f64::NAN;
                found.flags |= Flag::INVALID_INPUT.0;
                found.details[0].get_or_insert(detail(&[rf, af]));
                continue;
            }
            if let Some(limit) = ch.limits[r].map(|l| l[a])
                && limit.saturated(x)
            {
                column(batch, r)[a][i] = f64::NAN;
                found.flags |= Flag::SATURATED.0 | Flag::INVALID_INPUT.0;
                found.details[1].get_or_insert(detail(&[
                    rf,
                    af,
                    x,
                    limit.reading(x),
                    limit.full_scale,
                ]));
                continue;
            }
            let at = ((slot * READINGS + r) * 3 + a) * window;
            let judged = Judge {
                stuck_samples: checks.stuck_samples,
                spike: checks.spike,
                geometry: ch.geometry[r].as_ref(),
                triad: &triad,
            };
            match judge(&mut ch.axes[r], a, x, &mut rings[at..at + window], &judged) {
                Verdict::Fine => {}
                Verdict::Stuck(run) => {
                    found.flags |= Flag::STUCK.0;
                    found.details[2].get_or_insert(detail(&[rf, af, x, run as f64]));
                }
                Verdict::Spike(s) => {
                    found.flags |= Flag::SPIKE.0;
                    let t = checks.spike.map_or(f64::NAN, |p| p.sigmas);
                    found.details[3].get_or_insert(detail(&[rf, af, x, s.median, s.sigmas, t]));
                }
            }
        }
    }
    if Flag::INVALID_INPUT.is_set(batch.flags[i]) && found.details[0].is_none() {
        // Flagged upstream (the reader, the runtime) for a reading not checked here.
        let reading = if batch.temp_c[i].is_finite() {
            f64::NAN
        } else {
            TEMPERATURE
        };
        found.details[0] = Some(detail(&[reading, f64::NAN]));
    }
}

/// One event at each episode's onset and end. A saturated reading is invalid because it
/// is saturated: that is its one episode.
#[inline]
fn report_episodes(
    ch: &mut Channel,
    batch: &mut Batch,
    at: &At,
    found: &Found,
    clear_samples: u32,
) {
    let (t_s, seq, channel) = (at.t_s, at.seq, at.channel);
    for (k, (flag, kind)) in FAULTS.iter().enumerate() {
        let faulty = if k == 0 {
            found.details[0].is_some()
        } else {
            flag.is_set(found.flags)
        };
        match ch.episodes[k].observe(faulty, t_s, clear_samples) {
            Step::None => {}
            Step::Onset => {
                let values = found.details[k].unwrap_or([f64::NAN; 6]);
                batch.push_event(
                    Event::new(*kind, EventLevel::Warning, channel, seq, t_s).with_values(&values),
                );
            }
            Step::Cleared {
                duration_s,
                flagged,
            } => {
                batch.push_event(
                    Event::new(
                        EventKind::HealthCleared,
                        EventLevel::Info,
                        channel,
                        seq,
                        t_s,
                    )
                    .with_values(&[
                        *kind as u32 as f64,
                        duration_s,
                        flagged as f64,
                        flagged.saturating_sub(1) as f64,
                    ]),
                );
            }
        }
    }
}

#[cfg(test)]
mod tests {
    //! From physics: still sensors at random attitudes, seen through the forward model of
    //! a calibrated accelerometer (2.5 V/g) and magnetometer (0.1 count/nT) with 10 micro-g
    //! and 1 nT of white noise, 10 Hz; faults injected at known samples.

    use super::*;
    use inclino_sdk::model::{self, Orientation, Vec3};
    use inclino_sdk::rng::Rng;
    use inclino_sdk::{
        ChannelContext, InputColumns, RawInput, SensorCalibration, TriadCalibration,
    };

    const DT_S: f64 = 0.1;
    const NOISE_G: f64 = 1e-5;
    const NOISE_NT: f64 = 1.0;
    const FIELD_NT: f64 = 50_000.0;
    const DIP_DEG: f64 = 66.0;

    fn triad(gain: f64, offset: [f64; 3], mis: f64) -> TriadCalibration {
        TriadCalibration {
            offset,
            matrix: [
                [gain, gain * mis, 0.0],
                [-gain * mis, gain * 1.01, gain * mis],
                [0.0, gain * mis, gain * 0.99],
            ],
            ..Default::default()
        }
    }

    fn sensor() -> SensorCalibration {
        SensorCalibration {
            kind: Default::default(),
            serial: Some("SIM".into()),
            accelerometer: Some(triad(2.5, [0.05, -0.03, 0.02], 0.004)),
            magnetometer: Some(TriadCalibration {
                hard_iron: Some([300.0, -200.0, 100.0]),
                ..triad(0.1, [12.0, -8.0, 5.0], 0.003)
            }),
            gyro: None,
        }
    }

    fn site(slots: usize) -> SiteContext {
        SiteContext {
            channels: (0..slots)
                .map(|i| ChannelContext {
                    id: 1 + i as u32,
                    sensor_path: "synthetic".into(),
                    sensor: sensor(),
                    installation_azimuth_deg: None,
                    uncertainty: Default::default(),
                })
                .collect(),
            inputs: InputColumns {
                magnetometer: true,
                gyro: false,
                temperature: false,
            },
            ..Default::default()
        }
    }

    /// `samples` scans of `slots` still sensors: raw inputs in arrival order.
    fn scans(slots: usize, samples: usize, seed: u64) -> Vec<RawInput> {
        let mut rng = Rng::new(seed);
        let s = sensor();
        let (acc, mag) = (s.accelerometer.unwrap(), s.magnetometer.unwrap());
        let attitudes: Vec<Orientation> = (0..slots)
            .map(|_| {
                Orientation::from_deg(
                    rng.uniform(0.0, 360.0),
                    rng.uniform(80.0, 100.0),
                    rng.uniform(0.0, 360.0),
                )
            })
            .collect();
        let g = model::gravity_fixed(1.0);
        let t = model::field_fixed(FIELD_NT, DIP_DEG.to_radians());
        let mut out = Vec::with_capacity(slots * samples);
        for k in 0..samples {
            for (slot, o) in attitudes.iter().enumerate() {
                let noisy = |v: Vec3, sd: f64, rng: &mut Rng| {
                    v + Vec3::new(sd * rng.normal(), sd * rng.normal(), sd * rng.normal())
                };
                let gb = noisy(o.to_body(&g), NOISE_G, &mut rng);
                let tb = noisy(o.to_body(&t), NOISE_NT, &mut rng);
                let (u, m) = (acc.forward(&gb), mag.forward(&tb));
                out.push(RawInput {
                    slot: slot as u32,
                    channel: 1 + slot as u32,
                    seq: k as u64,
                    t_s: k as f64 * DT_S,
                    temp_c: f64::NAN,
                    accel: [u[0], u[1], u[2]],
                    mag: [m[0], m[1], m[2]],
                    gyro: [f64::NAN; 3],
                    flags: 0,
                });
            }
        }
        out
    }

    /// Runs the samples through the stage in batches of `batch_len`: the flags of each
    /// sample, the readings it passed on, and every event.
    fn run(
        stage: &mut dyn Stage,
        samples: &[RawInput],
        batch_len: usize,
    ) -> (Vec<u32>, Vec<[f64; 6]>, Vec<Event>) {
        let mut batch = Batch::with_capacity(batch_len);
        let (mut flags, mut readings, mut events) = (Vec::new(), Vec::new(), Vec::new());
        for chunk in samples.chunks(batch_len) {
            batch.clear();
            for s in chunk {
                batch.push(s);
            }
            stage.process(&mut batch).expect("known slots");
            assert_eq!(batch.events_dropped, 0);
            flags.extend_from_slice(&batch.flags);
            for i in 0..batch.len() {
                let (a, m) = (
                    Batch::triad_at(&batch.accel, i),
                    Batch::triad_at(&batch.mag, i),
                );
                readings.push([a[0], a[1], a[2], m[0], m[1], m[2]]);
            }
            events.extend_from_slice(&batch.events);
        }
        (flags, readings, events)
    }

    fn build(config: HealthConfig, slots: usize) -> Box<dyn Stage> {
        HealthStage::build(config, &site(slots)).expect("valid config")
    }

    fn index(samples: &[RawInput], channel: u32, seq: u64) -> usize {
        samples
            .iter()
            .position(|s| s.channel == channel && s.seq == seq)
            .unwrap()
    }

    fn at(samples: &mut [RawInput], channel: u32, seq: u64) -> &mut RawInput {
        let i = index(samples, channel, seq);
        &mut samples[i]
    }

    /// Quiet, noise-realistic data of 16 channels for 20 000 samples each (33 minutes at
    /// 10 Hz): no flag, no event.
    #[test]
    fn quiet_sensors_raise_nothing() {
        let samples = scans(16, 20_000, 1);
        let (flags, _, events) = run(build(HealthConfig::default(), 16).as_mut(), &samples, 4096);
        assert!(events.is_empty(), "{:?}", &events[..events.len().min(5)]);
        assert!(flags.iter().all(|f| *f == 0));
    }

    // Long on purpose: one scenario read top to bottom, the six faults injected, then
    // each channel's flags and events checked in turn against them.
    /// Six channels, one fault each, at known samples; every faulty sample flagged and
    /// only those, one onset event with what the user needs, one end event with the
    /// count, whatever the batching.
    #[test]
    fn each_fault_is_flagged_and_reported_once() {
        let n = 2000;
        let mut samples = scans(7, n, 2);
        let acc = sensor().accelerometer.unwrap();
        // Channel 1: a1 NaN at 500..505, a3 +inf at 505.
        for k in 500..505 {
            at(&mut samples, 1, k).accel[0] = f64::NAN;
        }
        at(&mut samples, 1, 505).accel[2] = f64::INFINITY;
        // Channel 2: a shock of 3 g along element 2 for 20 samples (element reading 3 g
        // plus the 1 g of gravity's share).
        let row = acc.matrix[1];
        let gain = (row[0] * row[0] + row[1] * row[1] + row[2] * row[2]).sqrt();
        for k in 600..620 {
            at(&mut samples, 2, k).accel[1] += 3.0 * gain;
        }
        // Channel 3: m3 frozen at its sample-700 value for 50 samples.
        let frozen = at(&mut samples, 3, 700).mag[2];
        for k in 700..750 {
            at(&mut samples, 3, k).mag[2] = frozen;
        }
        // Channel 4: a 0.01 g spike (1000 sigma) on a2 at 800, a 2-sample 500 nT one on m1
        // at 1200.
        at(&mut samples, 4, 800).accel[1] += 0.01 * gain;
        for k in 1200..1202 {
            at(&mut samples, 4, k).mag[0] += 500.0 * 0.1;
        }
        // Channel 5: silent from 900 to 949 (5 s; the horizon is 20 x 0.1 s).
        samples.retain(|s| !(s.channel == 5 && (900..950).contains(&s.seq)));
        // Channel 6: its clock steps back 1 s for one sample at 1000 (the runtime flags it).
        let i6 = index(&samples, 6, 1000);
        samples[i6].t_s -= 1.0;
        samples[i6].flags |= Flag::TIME_BACKWARDS.0;

        let want_flag = |s: &RawInput| -> u32 {
            match (s.channel, s.seq) {
                (1, 500..=505) => Flag::INVALID_INPUT.0,
                (2, 600..=619) => Flag::SATURATED.0 | Flag::INVALID_INPUT.0,
                (3, 709..=749) => Flag::STUCK.0,
                (4, 800) | (4, 1200..=1201) => Flag::SPIKE.0,
                (5, 950) => Flag::CHANNEL_APPEARED.0,
                (6, 1000) => Flag::TIME_BACKWARDS.0,
                _ => 0,
            }
        };
        let mut results = Vec::new();
        for batch_len in [4096, 7] {
            let (flags, readings, events) = run(
                build(HealthConfig::default(), 7).as_mut(),
                &samples,
                batch_len,
            );
            for (k, (s, f)) in samples.iter().zip(&flags).enumerate() {
                assert_eq!(
                    *f,
                    want_flag(s),
                    "sample {k}: channel {} seq {}",
                    s.channel,
                    s.seq
                );
                // Failed and saturated readings go on as NaN, nothing else is touched.
                let r = &readings[k];
                let given = [s.accel, s.mag].concat();
                for (axis, (got, was)) in r.iter().zip(&given).enumerate() {
                    let emptied = (s.channel == 1 && (500..505).contains(&s.seq) && axis == 0)
                        || (s.channel == 1 && s.seq == 505 && axis == 2)
                        || (s.channel == 2 && (600..620).contains(&s.seq) && axis == 1);
                    if emptied {
                        assert!(got.is_nan(), "sample {k} axis {axis}: {got}");
                    } else {
                        assert_eq!(got.to_bits(), was.to_bits(), "sample {k} axis {axis}");
                    }
                }
            }
            results.push(events);
        }
        // Batching changes nothing, bit for bit.
        let bits = |es: &[Event]| -> Vec<(u64, u64, u32, u32, [u64; 6])> {
            es.iter()
                .map(|e| {
                    (
                        e.t_s.to_bits(),
                        e.seq,
                        e.channel,
                        e.kind as u32,
                        e.values.map(f64::to_bits),
                    )
                })
                .collect()
        };
        assert_eq!(bits(&results[0]), bits(&results[1]));
        let events = &results[0];
        let of = |channel: u32| -> Vec<&Event> {
            events.iter().filter(|e| e.channel == channel).collect()
        };

        let e = of(1);
        assert_eq!(e.len(), 2, "{e:?}");
        assert_eq!((e[0].kind, e[0].seq), (EventKind::InvalidInput, 500));
        assert_eq!(&e[0].values[..2], &[0.0, 1.0]);
        assert_eq!((e[1].kind, e[1].seq), (EventKind::HealthCleared, 505 + 100));
        assert_eq!(&e[1].values[..4], &[30.0, 0.5, 6.0, 5.0]);

        let e = of(2);
        assert_eq!(e.len(), 2, "{e:?}");
        assert_eq!((e[0].kind, e[0].seq), (EventKind::Saturated, 600));
        assert_eq!(&e[0].values[..2], &[0.0, 2.0]);
        // The element reads the 3 g shock plus gravity's component on it: more than 2 g.
        assert!(e[0].values[3] > 2.0 && e[0].values[3] < 4.0, "{:?}", e[0]);
        assert_eq!(e[0].values[4], 2.0);
        assert_eq!(e[1].kind, EventKind::HealthCleared);
        assert_eq!(&e[1].values[..3], &[31.0, 1.9000000000000057, 20.0]);

        let e = of(3);
        assert_eq!(e.len(), 2, "{e:?}");
        assert_eq!((e[0].kind, e[0].seq), (EventKind::Stuck, 709));
        assert_eq!(&e[0].values[..4], &[1.0, 3.0, frozen, 10.0]);
        assert_eq!(&e[1].values[..3], &[32.0, 4.0, 41.0]);

        let e = of(4);
        assert_eq!(e.len(), 4, "{e:?}");
        assert_eq!((e[0].kind, e[0].seq), (EventKind::Spike, 800));
        assert_eq!(&e[0].values[..2], &[0.0, 2.0]);
        assert!(
            e[0].values[4] > 500.0 && e[0].values[5] == 20.0,
            "{:?}",
            e[0]
        );
        assert_eq!((e[1].kind, e[1].seq), (EventKind::HealthCleared, 900));
        assert_eq!((e[2].kind, e[2].seq), (EventKind::Spike, 1200));
        assert_eq!(&e[2].values[..2], &[1.0, 1.0]);
        assert_eq!(e[3].values[2], 2.0);

        let e = of(5);
        assert_eq!(e.len(), 2, "{e:?}");
        assert_eq!((e[0].kind, e[0].seq), (EventKind::ChannelVanished, 899));
        assert!((e[0].t_s - (89.9 + 2.0)).abs() < 1e-9, "{:?}", e[0]);
        assert!((e[0].values[0] - 89.9).abs() < 1e-9 && (e[0].values[1] - DT_S).abs() < 1e-9);
        assert_eq!(e[0].values[2], 20.0);
        assert_eq!((e[1].kind, e[1].seq), (EventKind::ChannelAppeared, 950));
        assert!((e[1].values[1] - 5.1).abs() < 1e-9, "{:?}", e[1]);

        let e = of(6);
        assert_eq!(e.len(), 2, "{e:?}");
        assert_eq!((e[0].kind, e[0].seq), (EventKind::TimeBackwards, 1000));
        assert!((e[0].values[0] - 99.9).abs() < 1e-9 && (e[0].values[1] - 0.9).abs() < 1e-9);
        assert_eq!(e[1].values[0], 34.0);

        assert!(of(7).is_empty(), "{:?}", of(7));
    }

    /// A sensor stuck for 10 000 samples (1000 s at 10 Hz; 100 s at 100 Hz) gives two
    /// events, and the end event counts every flagged sample.
    #[test]
    fn a_long_fault_is_two_events() {
        let mut samples = scans(1, 12_000, 3);
        let frozen = samples[1000].accel;
        for s in &mut samples[1000..11_000] {
            s.accel = frozen;
        }
        let (flags, _, events) = run(build(HealthConfig::default(), 1).as_mut(), &samples, 4096);
        assert_eq!(
            flags.iter().filter(|f| Flag::STUCK.is_set(**f)).count(),
            10_000 - 9
        );
        assert_eq!(events.len(), 2, "{events:?}");
        assert_eq!(events[1].values[2], (10_000 - 9) as f64);
        assert_eq!(events[1].values[3], (10_000 - 10) as f64);
    }

    /// A level that changed during an outage (1000 noise sigmas on a1 from the first
    /// sample after it) is no spike when the intake flagged that sample `gap`, nor when a
    /// `source_restart` event for it is in the batch: the detector starts its reference
    /// again there. Without either, the same data is flagged on its first samples (the
    /// control), and a real spike 200 samples later is still found.
    #[test]
    fn a_gap_or_a_source_restart_restarts_the_spike_reference() {
        let gain = sensor().accelerometer.unwrap().matrix[0][0];
        let mut samples = scans(1, 2000, 9);
        for s in &mut samples[1000..] {
            s.accel[0] += 0.01 * gain;
        }
        samples[1200].accel[0] += 0.01 * gain;
        let spikes = |flags: &[u32]| -> Vec<usize> {
            (0..flags.len())
                .filter(|k| Flag::SPIKE.is_set(flags[*k]))
                .collect()
        };
        let (control, _, _) = run(build(HealthConfig::default(), 1).as_mut(), &samples, 500);
        let control = spikes(&control);
        assert!(
            control.contains(&1000) && control.contains(&1200),
            "{control:?}"
        );

        let mut gapped = samples.clone();
        gapped[1000].flags |= Flag::GAP.0;
        let (flags, _, _) = run(build(HealthConfig::default(), 1).as_mut(), &gapped, 500);
        assert_eq!(spikes(&flags), [1200]);

        let mut stage = build(HealthConfig::default(), 1);
        let mut batch = Batch::with_capacity(1000);
        let mut flags = Vec::new();
        for chunk in samples.chunks(1000) {
            batch.clear();
            for s in chunk {
                if s.seq == 1000 {
                    batch.push_event(
                        Event::new(
                            EventKind::SourceRestart,
                            EventLevel::Warning,
                            1,
                            1000,
                            s.t_s,
                        )
                        .with_values(&[1000.0, 1000.0]),
                    );
                }
                batch.push(s);
            }
            stage.process(&mut batch).unwrap();
            flags.extend_from_slice(&batch.flags);
        }
        assert_eq!(spikes(&flags), [1200]);
    }

    /// An accelerometer as the user met it (an LSM303-class part logged at 10 Hz):
    /// quantised at 1 mg, updated every 4th sample, 0.5 mg of noise, lying still for an
    /// hour: no spike and no stuck flag (before, about 60 % and 30 % of the samples).
    #[test]
    fn a_held_quantised_accelerometer_lying_still_raises_nothing() {
        let mut rng = Rng::new(11);
        let (q, sd) = (1e-3, 0.5e-3);
        let truth = [0.0123, -0.0271, 0.9992];
        let mut held = [0.0; 3];
        let samples: Vec<RawInput> = (0..36_000u64)
            .map(|k| {
                if k % 4 == 0 {
                    for (h, t) in held.iter_mut().zip(truth) {
                        *h = ((t + sd * rng.normal()) / q).round() * q;
                    }
                }
                RawInput {
                    slot: 0,
                    channel: 1,
                    seq: k,
                    t_s: k as f64 * DT_S,
                    temp_c: f64::NAN,
                    accel: held,
                    mag: [f64::NAN; 3],
                    gyro: [f64::NAN; 3],
                    flags: 0,
                }
            })
            .collect();
        let mut site = site(1);
        site.inputs.magnetometer = false;
        site.channels[0].sensor.accelerometer = Some(TriadCalibration::default());
        let mut stage = HealthStage::build(HealthConfig::default(), &site).unwrap();
        let (flags, _, events) = run(stage.as_mut(), &samples, 1000);
        let count = |f: Flag| flags.iter().filter(|x| f.is_set(**x)).count();
        assert_eq!(
            (count(Flag::SPIKE), count(Flag::STUCK)),
            (0, 0),
            "{events:?}"
        );
    }

    /// Checks that are off stay off.
    #[test]
    fn zero_turns_checks_off() {
        let mut samples = scans(2, 1000, 4);
        for s in samples.iter_mut().filter(|s| s.seq >= 500) {
            s.accel = [9.0; 3];
        }
        samples.retain(|s| !(s.channel == 2 && s.seq > 100));
        let config = HealthConfig {
            accelerometer_full_scale_g: 0.0,
            stuck_samples: 0,
            spike_sigmas: 0.0,
            vanish_periods: 0.0,
            ..Default::default()
        };
        let (flags, _, events) = run(build(config, 2).as_mut(), &samples, 100);
        assert!(events.is_empty(), "{events:?}");
        assert!(flags.iter().all(|f| *f == 0));
    }

    #[test]
    fn bad_options_name_their_key() {
        let cases: Vec<(&str, HealthConfig)> = vec![
            (
                "accelerometer_full_scale_g",
                HealthConfig {
                    accelerometer_full_scale_g: -1.0,
                    ..Default::default()
                },
            ),
            (
                "magnetometer_full_scale_nt",
                HealthConfig {
                    magnetometer_full_scale_nt: f64::NAN,
                    ..Default::default()
                },
            ),
            (
                "gyro_full_scale_deg_per_h",
                HealthConfig {
                    gyro_full_scale_deg_per_h: f64::INFINITY,
                    ..Default::default()
                },
            ),
            (
                "stuck_samples",
                HealthConfig {
                    stuck_samples: 1,
                    ..Default::default()
                },
            ),
            (
                "spike_sigmas",
                HealthConfig {
                    spike_sigmas: -3.0,
                    ..Default::default()
                },
            ),
            (
                "spike_window",
                HealthConfig {
                    spike_window: 2,
                    ..Default::default()
                },
            ),
            (
                "spike_window",
                HealthConfig {
                    spike_window: MAX_SPIKE_WINDOW as u32 + 1,
                    ..Default::default()
                },
            ),
            (
                "vanish_periods",
                HealthConfig {
                    vanish_periods: 1.5,
                    ..Default::default()
                },
            ),
            (
                "vanish_periods",
                HealthConfig {
                    vanish_periods: f64::NAN,
                    ..Default::default()
                },
            ),
            (
                "clear_samples",
                HealthConfig {
                    clear_samples: 0,
                    ..Default::default()
                },
            ),
        ];
        for (key, config) in cases {
            match HealthStage::build(config.clone(), &site(1)) {
                Err(e @ BuildError::BadOption { key: k, .. }) => {
                    assert_eq!(k, key, "{config:?}");
                    assert!(e.to_string().contains(key), "{e}");
                }
                Err(e) => panic!("{config:?}: {e}"),
                Ok(_) => panic!("{config:?} was accepted"),
            }
        }
    }

    #[test]
    fn sample_of_an_unknown_slot_is_an_error() {
        let mut stage = build(HealthConfig::default(), 1);
        let mut batch = Batch::with_capacity(1);
        let mut s = scans(1, 1, 5)[0];
        s.slot = 1;
        batch.push(&s);
        assert_eq!(
            stage.process(&mut batch),
            Err(StageError::UnknownSlot {
                stage: "health",
                slot: 1
            })
        );
    }
}
