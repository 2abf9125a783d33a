//! The tilt-rate stage: per channel slot a `SlopeWindow` over tilt1 and tilt2 and a small
//! alarm state machine (hold to raise, hold to clear), all allocated at build.

use inclino_sdk::{Access, Columns};
use inclino_sdk::{
    Batch, BuildError, Event, EventKind, EventLevel, Flag, SiteContext, Stage, StageError,
    StagePlugin,
};
use serde::Deserialize;

use crate::window::SlopeWindow;

/// Seconds per hour: the window gives deg/s, the interface speaks deg/h.
const S_PER_H: f64 = 3600.0;

/// The largest window accepted: a day at 1 Hz. The ring costs 24 bytes a sample a channel,
/// so this bounds the memory at about 2 MB a channel.
pub const MAX_WINDOW_SAMPLES: u32 = 86_400;

/// `[[stages]] type = "tilt_rate"`. Every key has a default (the crate documentation says
/// why each is what it is).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TiltRateConfig {
    /// Samples the least-squares slope is fitted over (the ring buffer's length).
    #[serde(default = "default_window_samples")]
    pub window_samples: u32,
    /// The alarm rate, deg/h: the alarm counts samples where |rate of tilt1| or |rate of
    /// tilt2| exceeds it.
    #[serde(default = "default_alarm_deg_per_h")]
    pub alarm_deg_per_h: f64,
    /// Consecutive samples over the rate that raise the alarm.
    #[serde(default = "default_hold_samples")]
    pub hold_samples: u32,
    /// Consecutive samples at or under the rate that clear it.
    #[serde(default = "default_clear_samples")]
    pub clear_samples: u32,
}

fn default_window_samples() -> u32 {
    600
}
fn default_alarm_deg_per_h() -> f64 {
    0.1
}
fn default_hold_samples() -> u32 {
    600
}
fn default_clear_samples() -> u32 {
    600
}

impl Default for TiltRateConfig {
    fn default() -> Self {
        Self {
            window_samples: default_window_samples(),
            alarm_deg_per_h: default_alarm_deg_per_h(),
            hold_samples: default_hold_samples(),
            clear_samples: default_clear_samples(),
        }
    }
}

/// One channel's alarm state.
#[derive(Debug, Clone, Copy, Default)]
struct Alarm {
    active: bool,
    /// Consecutive samples over the rate (while not active).
    over: u32,
    /// Consecutive samples at or under it (while active).
    under: u32,
    /// When it was raised, s.
    since_t_s: f64,
    /// Peak |rate| of tilt1 and tilt2 while active, deg/h.
    peak: [f64; 2],
}

/// What one sample did to a channel's alarm.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Transition {
    None,
    Raised,
    Cleared { duration_s: f64, peak: [f64; 2] },
}

impl Alarm {
    fn observe(
        &mut self,
        over: bool,
        rate: [f64; 2],
        t_s: f64,
        hold: u32,
        clear: u32,
    ) -> Transition {
        if !self.active {
            if !over {
                self.over = 0;
                return Transition::None;
            }
            self.over += 1;
            if self.over < hold {
                return Transition::None;
            }
            *self = Alarm {
                active: true,
                over: 0,
                under: 0,
                since_t_s: t_s,
                peak: rate.map(f64::abs),
            };
            return Transition::Raised;
        }
        for (p, r) in self.peak.iter_mut().zip(rate) {
            *p = p.max(r.abs());
        }
        if over {
            self.under = 0;
            return Transition::None;
        }
        self.under += 1;
        if self.under < clear {
            return Transition::None;
        }
        let cleared = Transition::Cleared {
            duration_s: t_s - self.since_t_s,
            peak: self.peak,
        };
        *self = Alarm::default();
        cleared
    }
}

pub struct TiltRateStage {
    threshold_deg_per_h: f64,
    hold: u32,
    clear: u32,
    windows: Vec<SlopeWindow>,
    alarms: Vec<Alarm>,
}

fn bad(key: &'static str, reason: String) -> BuildError {
    BuildError::BadOption {
        stage: TiltRateStage::TYPE,
        key,
        reason,
    }
}

impl StagePlugin for TiltRateStage {
    const TYPE: &'static str = "tilt_rate";
    /// It watches the tilts (flags and events only).
    const ACCESS: Access = Access {
        reads: &[Columns::Tilts],
        writes: &[],
    };
    type Config = TiltRateConfig;

    fn build(config: TiltRateConfig, site: &SiteContext) -> Result<Box<dyn Stage>, BuildError> {
        let TiltRateConfig {
            window_samples,
            alarm_deg_per_h,
            hold_samples,
            clear_samples,
        } = config;
        if !(3..=MAX_WINDOW_SAMPLES).contains(&window_samples) {
            return Err(bad(
                "window_samples",
                format!(
                    "{window_samples} is not in 3..={MAX_WINDOW_SAMPLES} (a slope needs at least \
                     3 samples to be fitted rather than differenced)"
                ),
            ));
        }
        if !(alarm_deg_per_h.is_finite() && alarm_deg_per_h > 0.0) {
            return Err(bad(
                "alarm_deg_per_h",
                format!("{alarm_deg_per_h} is not a positive rate in deg/h"),
            ));
        }
        if hold_samples == 0 {
            return Err(bad("hold_samples", "0 is not at least 1 sample".into()));
        }
        if clear_samples == 0 {
            return Err(bad("clear_samples", "0 is not at least 1 sample".into()));
        }
        let slots = site.channels.len();
        Ok(Box::new(TiltRateStage {
            threshold_deg_per_h: alarm_deg_per_h,
            hold: hold_samples,
            clear: clear_samples,
            windows: (0..slots)
                .map(|_| SlopeWindow::new(window_samples as usize))
                .collect(),
            alarms: vec![Alarm::default(); slots],
        }))
    }
}

impl Stage for TiltRateStage {
    fn type_name(&self) -> &'static str {
        Self::TYPE
    }

    fn process(&mut self, batch: &mut Batch) -> Result<(), StageError> {
        for i in 0..batch.len() {
            let slot = batch.slot[i];
            let (Some(window), Some(alarm)) = (
                self.windows.get_mut(slot as usize),
                self.alarms.get_mut(slot as usize),
            ) else {
                return Err(StageError::UnknownSlot {
                    stage: Self::TYPE,
                    slot,
                });
            };
            let t_s = batch.t_s[i];
            let (tilt1, tilt2) = (batch.results.tilt1_deg[i], batch.results.tilt2_deg[i]);
            // NaN tilt (no valid gravity), or a time that does not advance: skipped, the
            // channel's state untouched.
            if !window.push(t_s, tilt1, tilt2) {
                continue;
            }
            let Some(slope) = window.slope() else {
                continue;
            };
            let rate = slope.map(|r| r * S_PER_H);
            let over = rate.iter().any(|r| r.abs() > self.threshold_deg_per_h);
            let transition = alarm.observe(over, rate, t_s, self.hold, self.clear);
            let (channel, seq) = (batch.channel[i], batch.seq[i]);
            let event = |kind, level| Event::new(kind, level, channel, seq, t_s);
            match transition {
                Transition::None => {}
                Transition::Raised => {
                    let e = event(EventKind::TiltRateAlarm, EventLevel::Warning).with_values(&[
                        rate[0],
                        rate[1],
                        self.threshold_deg_per_h,
                    ]);
                    batch.push_event(e);
                }
                Transition::Cleared { duration_s, peak } => {
                    let e = event(EventKind::TiltRateCleared, EventLevel::Info)
                        .with_values(&[duration_s, peak[0], peak[1]]);
                    batch.push_event(e);
                }
            }
            if alarm.active {
                batch.flags[i] |= Flag::TILT_RATE.0;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    //! From physics: a sensor whose true tilts follow a known law, seen through an
    //! accelerometer with 10 micro-g of white noise per axis, tilts computed as the
    //! orientation stage does (`asin(g_i / |g|)`), 10 Hz. Every bound is derived from that
    //! noise and the documented behaviour, not read off the code.

    use super::*;
    use inclino_sdk::{ChannelContext, RawInput};

    const DT_S: f64 = 0.1;
    /// Accelerometer noise per axis, g.
    const NOISE_G: f64 = 1e-5;

    /// splitmix64 with Box-Muller: deterministic, no dependency.
    struct Rng(u64);

    impl Rng {
        fn uniform(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            ((z >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        }

        fn normal(&mut self) -> f64 {
            let (u, v) = (self.uniform(), self.uniform());
            (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
        }
    }

    /// The tilts (deg) an accelerometer reports for true tilts `truth` (deg), with noise.
    fn measured_tilts(truth: [f64; 2], rng: &mut Rng) -> [f64; 2] {
        let [s1, s2] = truth.map(|t| t.to_radians().sin());
        let g = [s1, s2, (1.0 - s1 * s1 - s2 * s2).sqrt()].map(|x| x + NOISE_G * rng.normal());
        let norm = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
        [
            (g[0] / norm).asin().to_degrees(),
            (g[1] / norm).asin().to_degrees(),
        ]
    }

    /// The documented noise of the rate, deg/h: tilt noise (deg) times
    /// sqrt(12 / (N (N^2 - 1))) / dt.
    fn rate_sigma_deg_per_h(n: usize) -> f64 {
        let sigma_tilt_deg = NOISE_G.to_degrees(); // small angles: d tilt = d g / |g|
        let n = n as f64;
        sigma_tilt_deg * (12.0 / (n * (n * n - 1.0))).sqrt() / DT_S * S_PER_H
    }

    fn site(slots: usize) -> SiteContext {
        SiteContext {
            channels: (0..slots)
                .map(|i| ChannelContext {
                    id: 10 + i as u32,
                    sensor_path: "synthetic".into(),
                    sensor: Default::default(),
                    installation_azimuth_deg: None,
                    uncertainty: Default::default(),
                })
                .collect(),
            ..Default::default()
        }
    }

    /// One sample as the stage sees it after `orientation`.
    #[derive(Clone, Copy)]
    struct Sample {
        slot: u32,
        seq: u64,
        t_s: f64,
        tilt: [f64; 2],
        flags: u32,
    }

    fn sample(slot: u32, k: usize, tilt: [f64; 2]) -> Sample {
        Sample {
            slot,
            seq: k as u64,
            t_s: k as f64 * DT_S,
            tilt,
            flags: 0,
        }
    }

    /// Runs the samples through the stage in batches of 256; the flags of every sample and
    /// all events.
    fn run(stage: &mut dyn Stage, samples: &[Sample]) -> (Vec<u32>, Vec<Event>) {
        let mut batch = Batch::with_capacity(256);
        let (mut flags, mut events) = (Vec::new(), Vec::new());
        for chunk in samples.chunks(256) {
            batch.clear();
            for s in chunk {
                batch.push(&RawInput {
                    slot: s.slot,
                    channel: 10 + s.slot,
                    seq: s.seq,
                    t_s: s.t_s,
                    temp_c: f64::NAN,
                    accel: [f64::NAN; 3],
                    mag: [f64::NAN; 3],
                    gyro: [f64::NAN; 3],
                    flags: s.flags,
                });
                let i = batch.len() - 1;
                batch.results.tilt1_deg[i] = s.tilt[0];
                batch.results.tilt2_deg[i] = s.tilt[1];
            }
            stage.process(&mut batch).expect("known slots");
            assert_eq!(batch.events_dropped, 0);
            flags.extend_from_slice(&batch.flags);
            events.extend_from_slice(&batch.events);
        }
        (flags, events)
    }

    fn build(config: TiltRateConfig, slots: usize) -> Box<dyn Stage> {
        TiltRateStage::build(config, &site(slots)).expect("valid config")
    }

    fn flagged(bits: u32) -> bool {
        Flag::TILT_RATE.is_set(bits)
    }

    /// The rate of a sensor tilting steadily, estimated over every full window of a long
    /// run, is within 5 sigma of the truth, and its scatter is the documented sigma.
    #[test]
    fn rate_of_a_steadily_tilting_sensor() {
        let rate = [0.8, -0.3]; // deg/h
        let n = 600;
        let mut rng = Rng(7);
        let mut w = SlopeWindow::new(n);
        let sigma = rate_sigma_deg_per_h(n);
        let (mut sum_sq, mut count) = ([0.0; 2], 0.0);
        for k in 0..30_000 {
            let t = k as f64 * DT_S;
            let tilt = measured_tilts(rate.map(|r| 1.5 + r * t / S_PER_H), &mut rng);
            assert!(w.push(t, tilt[0], tilt[1]));
            if let Some(slope) = w.slope() {
                for a in 0..2 {
                    let err = slope[a] * S_PER_H - rate[a];
                    assert!(err.abs() < 5.0 * sigma, "sample {k} axis {a}: error {err}");
                    sum_sq[a] += err * err;
                }
                count += 1.0;
            }
        }
        // About 49 independent windows: the RMS is known to some 10 %.
        for s in sum_sq {
            let rms = (s / count).sqrt();
            assert!(
                (0.7 * sigma..1.3 * sigma).contains(&rms),
                "rms {rms} vs sigma {sigma}"
            );
        }
    }

    /// Defaults. Channel 10 tilts at 1 deg/h (ten times the threshold) from t = 0 to 300 s,
    /// then stands still; channel 11 stands still throughout. Channel 10's window is full at
    /// its sample 599 and the rate is beyond the threshold from then on, so the alarm comes
    /// after 600 consecutive samples over, at sample 1198; it clears 600 samples after the
    /// rate falls back, which is after the motion stops (sample 3000) and no later than a
    /// full still window (sample 3599) plus the 600.
    #[test]
    fn alarm_after_hold_cleared_after_the_motion_stops() {
        let config = TiltRateConfig::default();
        let (n, hold, clear) = (600, 600, 600);
        let mut stage = build(config, 2);
        let mut rng = Rng(11);
        let mut samples = Vec::new();
        for k in 0..6000 {
            let t = k as f64 * DT_S;
            let moving = [0.3 + 1.0 * t.min(300.0) / S_PER_H, -0.2];
            samples.push(sample(0, k, measured_tilts(moving, &mut rng)));
            samples.push(sample(1, k, measured_tilts([0.3, -0.2], &mut rng)));
        }
        let (flags, events) = run(stage.as_mut(), &samples);

        assert_eq!(events.len(), 2, "{events:?}");
        let (raised, cleared) = (events[0], events[1]);
        assert_eq!(raised.kind, EventKind::TiltRateAlarm);
        assert_eq!(raised.level, EventLevel::Warning);
        assert_eq!(raised.channel, 10);
        assert_eq!(raised.seq as usize, n - 1 + hold - 1);
        assert_eq!(raised.t_s, raised.seq as f64 * DT_S);
        let sigma = rate_sigma_deg_per_h(n);
        assert!((raised.values[0] - 1.0).abs() < 5.0 * sigma, "{raised:?}");
        assert!(raised.values[1].abs() < 5.0 * sigma, "{raised:?}");
        assert_eq!(raised.values[2], 0.1);

        assert_eq!(cleared.kind, EventKind::TiltRateCleared);
        assert_eq!(cleared.channel, 10);
        let c = cleared.seq as usize;
        assert!(
            (3000 + clear..=3599 + clear - 1).contains(&c),
            "cleared at {c}"
        );
        assert_eq!(cleared.values[0], cleared.t_s - raised.t_s);
        assert!((cleared.values[1] - 1.0).abs() < 5.0 * sigma, "{cleared:?}");
        assert!(cleared.values[2] < 5.0 * sigma, "{cleared:?}");

        for (i, (s, bits)) in samples.iter().zip(&flags).enumerate() {
            let k = s.seq as usize;
            let want = s.slot == 0 && (raised.seq as usize..c).contains(&k);
            assert_eq!(flagged(*bits), want, "sample {i}: slot {} seq {k}", s.slot);
        }
    }

    /// A still sensor knocked: a 2 deg step of tilt1, a one-sample 5 deg spike of tilt2, a
    /// -1 deg step of both, apart by more than a window, with noise. A step is inside the
    /// window for 599 samples and a spike's effect is beyond the threshold for under 300 in a
    /// row, so with the default hold of 600 none alarms; yet each moves the rate far beyond
    /// the threshold (a hold of one sample alarms on every one of them).
    #[test]
    fn steps_spikes_and_noise_do_not_alarm() {
        let mut rng = Rng(3);
        let samples: Vec<Sample> = (0..12_000)
            .map(|k| {
                let mut truth = [0.7, 0.4];
                if k >= 3000 {
                    truth[0] += 2.0;
                }
                if k == 6000 {
                    truth[1] += 5.0;
                }
                if k >= 9000 {
                    truth = truth.map(|t| t - 1.0);
                }
                sample(0, k, measured_tilts(truth, &mut rng))
            })
            .collect();
        let (flags, events) = run(build(TiltRateConfig::default(), 1).as_mut(), &samples);
        assert!(events.is_empty(), "{events:?}");
        assert!(!flags.iter().any(|b| flagged(*b)));

        let eager = TiltRateConfig {
            hold_samples: 1,
            clear_samples: 1,
            ..Default::default()
        };
        let (_, events) = run(build(eager, 1).as_mut(), &samples);
        let raised: Vec<u64> = events
            .iter()
            .filter(|e| e.kind == EventKind::TiltRateAlarm)
            .map(|e| e.seq)
            .collect();
        // The spike is beyond the threshold in two runs (entering and leaving the window).
        assert!(raised.len() >= 4, "{raised:?}");
        assert!(
            raised.iter().any(|s| (3000..3600).contains(s)),
            "{raised:?}"
        );
        assert!(
            raised.iter().any(|s| (6000..6600).contains(s)),
            "{raised:?}"
        );
        assert!(
            raised.iter().any(|s| (9000..9600).contains(s)),
            "{raised:?}"
        );
    }

    /// A sample with NaN tilt, or with a time that does not advance, changes nothing: the
    /// flags and events of the other samples are those of the run without it, and it is
    /// not flagged.
    #[test]
    fn nan_tilt_and_stale_time_are_skipped() {
        let config = || TiltRateConfig {
            window_samples: 50,
            alarm_deg_per_h: 0.5,
            hold_samples: 40,
            clear_samples: 30,
        };
        let mut rng = Rng(5);
        let clean: Vec<Sample> = (0..3000)
            .map(|k| {
                let t = k as f64 * DT_S;
                // 30 deg/h for 100 s, then still: well beyond the window's noise.
                let truth = [2.0 + 30.0 * t.min(100.0) / S_PER_H, 1.0];
                sample(0, k, measured_tilts(truth, &mut rng))
            })
            .collect();
        let mut dirty = Vec::new();
        let mut is_clean = Vec::new();
        for (k, s) in clean.iter().enumerate() {
            dirty.push(*s);
            is_clean.push(true);
            let between = s.t_s + 0.5 * DT_S;
            let odd = match k % 7 {
                0 => Some((between, [f64::NAN, f64::NAN])),
                3 => Some((between, [f64::NAN, 5.0])),
                5 => Some((s.t_s, [40.0, -40.0])), // the same time again
                _ => None,
            };
            if let Some((t_s, tilt)) = odd {
                dirty.push(Sample {
                    t_s,
                    tilt,
                    flags: Flag::INVALID_INPUT.0,
                    ..*s
                });
                is_clean.push(false);
            }
        }
        let (want_flags, want_events) = run(build(config(), 1).as_mut(), &clean);
        let (flags, events) = run(build(config(), 1).as_mut(), &dirty);
        assert_eq!(want_events.len(), 2, "the clean run alarms and clears");
        // Bit for bit (the unused values are NaN, which `==` would call different).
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
        assert_eq!(bits(&events), bits(&want_events));
        let kept: Vec<u32> = flags
            .iter()
            .zip(&is_clean)
            .filter(|(_, c)| **c)
            .map(|(f, _)| *f)
            .collect();
        assert_eq!(kept, want_flags);
        for (f, c) in flags.iter().zip(&is_clean) {
            if !c {
                assert_eq!(*f, Flag::INVALID_INPUT.0);
            }
        }
    }

    #[test]
    fn bad_options_name_their_key() {
        let cases = [
            (
                "window_samples",
                TiltRateConfig {
                    window_samples: 2,
                    ..Default::default()
                },
            ),
            (
                "window_samples",
                TiltRateConfig {
                    window_samples: MAX_WINDOW_SAMPLES + 1,
                    ..Default::default()
                },
            ),
            (
                "alarm_deg_per_h",
                TiltRateConfig {
                    alarm_deg_per_h: 0.0,
                    ..Default::default()
                },
            ),
            (
                "alarm_deg_per_h",
                TiltRateConfig {
                    alarm_deg_per_h: -1.0,
                    ..Default::default()
                },
            ),
            (
                "alarm_deg_per_h",
                TiltRateConfig {
                    alarm_deg_per_h: f64::NAN,
                    ..Default::default()
                },
            ),
            (
                "alarm_deg_per_h",
                TiltRateConfig {
                    alarm_deg_per_h: f64::INFINITY,
                    ..Default::default()
                },
            ),
            (
                "hold_samples",
                TiltRateConfig {
                    hold_samples: 0,
                    ..Default::default()
                },
            ),
            (
                "clear_samples",
                TiltRateConfig {
                    clear_samples: 0,
                    ..Default::default()
                },
            ),
        ];
        for (key, config) in cases {
            match TiltRateStage::build(config.clone(), &site(1)) {
                Err(e @ BuildError::BadOption { key: k, .. }) => {
                    assert_eq!(k, key, "{config:?}");
                    assert!(e.to_string().contains(key), "{e}");
                }
                Err(e) => panic!("{config:?}: {e}"),
                Ok(_) => panic!("{config:?} was accepted"),
            }
        }
        assert!(TiltRateStage::build(TiltRateConfig::default(), &site(0)).is_ok());
    }

    #[test]
    fn sample_of_an_unknown_slot_is_an_error() {
        let mut stage = build(TiltRateConfig::default(), 1);
        let mut batch = Batch::with_capacity(1);
        batch.push(&RawInput {
            slot: 1,
            channel: 11,
            seq: 0,
            t_s: 0.0,
            temp_c: f64::NAN,
            accel: [f64::NAN; 3],
            mag: [f64::NAN; 3],
            gyro: [f64::NAN; 3],
            flags: 0,
        });
        assert_eq!(
            stage.process(&mut batch),
            Err(StageError::UnknownSlot {
                stage: "tilt_rate",
                slot: 1
            })
        );
    }
}
