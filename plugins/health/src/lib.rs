//! Sensor health: every way a sensor or its link fails is flagged on the samples it
//! touches and reported as rate-limited events, and nothing crashes or passes on a
//! failed reading as a number (docs/live.md, "Sensor health").
//!
//! ```toml
//! [[stages]]
//! type = "health"                        # first: it works on the raw signals
//! accelerometer_full_scale_g = 2.0       # an element at or beyond this is saturated
//! magnetometer_full_scale_nt = 100000.0
//! gyro_full_scale_deg_per_h = 360000.0
//! stuck_samples = 10                     # identical raw readings in a row before stuck
//! spike_sigmas = 20.0                    # a jump of this many noise sigmas: a spike
//! spike_window = 9                       # readings in the spike detector's median
//! vanish_periods = 20.0                  # no sample for this many steps: vanished
//! clear_samples = 100                    # fault-free samples that end an episode
//! ```
//!
//! # What it reports
//!
//! | fault | found by | flag | events |
//! | --- | --- | --- | --- |
//! | failed reading (empty, NaN, inf) | the reader or the runtime; here for infinities too | `invalid_input` | `invalid_input`, `health_cleared` |
//! | saturation | an element's reading at or beyond its full scale (`saturation`) | `saturated` + `invalid_input` | `saturated`, `health_cleared` |
//! | stuck axis | at least `stuck_samples` identical raw readings in a row, more than its noise, quantum and hold make likely, or while the rest of its triad moves (`stuck`, `learn`) | `stuck` | `stuck`, `health_cleared` |
//! | spike | a robust causal detector per axis, never for a step of one or two quanta (`spike`, `learn`) | `spike` | `spike`, `health_cleared` |
//! | time backwards | the runtime (live; `process` refuses it) | `time_backwards` | `time_backwards`, `health_cleared` |
//! | channel vanishes | no sample for `vanish_periods` steps, by data time (`presence`) | (none: there is no sample) | `channel_vanished` |
//! | channel appears | its first sample after that, or its first if overdue | `channel_appeared` | `channel_appeared` |
//! | dropout, gap | the runtime, from sequence numbers and time steps | `gap` | `gap` (the runtime's) |
//!
//! Known wrong and suspect are told apart. A failed or saturated reading is known wrong:
//! it is set to NaN, the sample is flagged `invalid_input` too, and every quantity it
//! feeds is empty (a clipped accelerometer axis empties the zenith, tilts, azimuth; a
//! clipped magnetometer axis empties the azimuth, |T| and dip; the rest is computed). A
//! stuck or spiking reading may be right (a structure that is very still, a real sudden
//! change), so it is kept and flagged; stages that learn from the data skip samples with
//! any of `Flag::SUSPECT_BITS` (the anomaly stage does not learn its reference from them,
//! nor run its CUSUM on them), so a spike cannot poison a reference.
//!
//! # Order
//!
//! Place it first, before `temperature`: it reads the raw signals (saturation is of an
//! element's raw signal, a stuck converter repeats raw values, a spike is a raw jump) and
//! its flags must be set before the stages that read them (`anomaly`).
//!
//! # Rate limiting (`episode`)
//!
//! Each kind of fault of each channel is an episode: one event at its onset (with the
//! reading, axis and value that started it) and one `health_cleared` at its end, after
//! `clear_samples` consecutive samples without it, carrying its duration, the samples it
//! flagged and how many of them had no event of their own. A stuck sensor at 100 Hz gives
//! two events, not 100 a second; a channel gives at most two events per `clear_samples +
//! 1` samples for each kind. The flags are per sample, always.
//!
//! # Defaults, and why
//!
//! - Full scales: `2 g` (a fixed structure's accelerometer sees at most 1 g; inclinometer
//!   accelerometers span 1.7 to 3 g), `100 000 nT` (fluxgates span 70 000 to 100 000 nT or
//!   more; the Earth's field is at most 67 000 nT), `360 000 deg/h` (100 deg/s). Set them
//!   to the data sheet's range: a sensor whose range is narrower clips unseen otherwise.
//! - `stuck_samples = 10`: the least; a quantised or held axis needs more, by the rule
//!   in `stuck` (docs/health-on-real-signals.md has the rule and its false-alarm figures).
//!   With noise of `sigma` least significant bits, two consecutive
//!   readings are equal with a probability of about `p = 1 / (2 sigma sqrt(pi))`, ten in a
//!   row about `p^9`. A 24-bit converter over 4 g has a 0.24 micro-g LSB, so 10 micro-g of
//!   noise is 42 LSB, `p = 0.0067`, `p^9 = 3e-20`: never. A logger printing volts to 1
//!   micro-V with 25 micro-V of noise: `p = 0.011`, `p^9 = 3e-18`. A coarser converter
//!   whose noise is about 1 LSB (`p = 0.28`, `p^9 = 1e-5` a sample: a false alarm a few
//!   hours per axis at 10 Hz) needs 20 or more.
//! - `spike_sigmas = 20`, `spike_window = 9`: see `spike`. At the default noise (10
//!   micro-g, 1 nT) a jump of 0.2 milli-g or 20 nT in one sample. Real changes are slower:
//!   the default site's crane moves its nearest sensor's field by at most 13 nT a sample
//!   (13 sigma) and is never a spike; noise alone never gives two 20-sigma deviations. A
//!   window of 9 flags a spike of up to 4 samples on each of them, and a real step of more
//!   than 20 sigma on at most its first 5 samples.
//! - `vanish_periods = 20`: 2 s at 10 Hz. Samples of one scan arrive within a period of
//!   each other, and loggers on different clocks some periods apart, so a horizon of a few
//!   periods would call a late scan a vanishing; much longer would leave a dead channel
//!   unreported. A site whose channels run at different rates is fine: the horizon is in
//!   each channel's own nominal step (the mean of its last 16 steps).
//! - `clear_samples = 100` (10 s at 10 Hz, 1 s at 100 Hz): an intermittent fault stays one
//!   episode instead of an event pair each time it comes back.
//!
//! ## Public API
//!
//! Everything public at the crate's root (the `api_lists` test holds this list to the code):
//!
//! - `axis`: one triad's elements as the stage judges them.
//! - `episode`: a fault as an episode: one event at its onset, one at its end.
//! - `learn`: an axis's quantum, hold and noise, learned from its readings.
//! - `presence`: channels that vanish and appear, by the data's time.
//! - `saturation`: the saturation limits of an element.
//! - `spike`: the causal spike detector of one axis.
//! - `stage`: the health stage.
//! - `stuck`: the stuck-element rule.
//! - `HealthConfig`, `HealthStage`: re-exported from `stage`.

pub mod axis;
pub mod episode;
pub mod learn;
pub mod presence;
pub mod saturation;
pub mod spike;
pub mod stage;
pub mod stuck;

pub use stage::{HealthConfig, HealthStage};
