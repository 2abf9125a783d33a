//! Tilt-rate alarm: the worked example of a stage in its own crate (docs/architecture.md,
//! "Adding a stage in its own crate").
//!
//! Per channel the stage estimates the rate of change of `tilt1_deg` and `tilt2_deg`, in
//! deg/h, from the samples' own time (`Batch::t_s`), and raises an alarm when either rate
//! stays beyond `alarm_deg_per_h` for `hold_samples` consecutive samples. It goes after
//! the `orientation` stage, which fills the tilts:
//!
//! ```toml
//! [[stages]]
//! type = "tilt_rate"
//! window_samples = 600      # least-squares slope over the last 600 samples
//! alarm_deg_per_h = 0.1     # |d tilt/dt| beyond this ...
//! hold_samples = 600        # ... for 600 consecutive samples raises the alarm
//! clear_samples = 600       # 600 consecutive samples at or under it clear it
//! ```
//!
//! # What it reports
//!
//! - Flag `tilt_rate` on every sample of a channel while its alarm is active: from the
//!   sample that raises it up to, not including, the sample that clears it.
//! - Event `tilt_rate_alarm` (warning) at the sample that raises it, `values` = rate of
//!   tilt1 deg/h, rate of tilt2 deg/h, threshold deg/h; event `tilt_rate_cleared` (info) at
//!   the sample that clears it, `values` = duration s, peak |rate of tilt1|, peak |rate of
//!   tilt2| (deg/h) while active.
//! - A sample whose tilt is NaN (no valid gravity reading, or the stage placed before
//!   `orientation`) or whose time does not come after the channel's previous one is
//!   skipped: it is not flagged and the channel's window, counters and alarm are untouched,
//!   exactly as if it had not arrived.
//! - Nothing until a channel's window is full (`window_samples` accepted samples): a slope
//!   over fewer samples is noisier than the threshold was chosen for.
//!
//! # The estimator: least-squares slope over a sliding window (`window`)
//!
//! The rate is the least-squares slope of tilt against `t_s` over the channel's last `N =
//! window_samples` accepted samples, kept in a ring buffer allocated at build, from running
//! sums (O(1) a sample). Why this and not an exponential average of differences:
//!
//! - It is the minimum-variance unbiased linear estimate of a constant rate in white noise
//!   (Gauss-Markov). With tilt noise `sigma` per sample and step `dt` its standard deviation
//!   is `sigma sqrt(12 / (N (N^2 - 1))) / dt`, about `3.46 sigma / (L sqrt(N))` for a window
//!   spanning `L = N dt` seconds. An exponential average of first differences with weight
//!   `a` telescopes to `a (y_n - EMA(y)) / dt`: its noise is dominated by the newest sample
//!   alone, about `a sigma / dt`, some 14 times the slope's at the same lag for `N = 600`.
//! - It forgets completely: a sample leaves the estimate after `N` samples. A step of any
//!   size (a knock that leaves an offset, a re-seated sensor) moves the slope only while it
//!   is inside the window, at most `N - 1` consecutive samples; a single spike moves it by
//!   `s (t_k - t_mean) / S_tt`, which changes sign across the window's middle, so it is
//!   beyond the threshold for two runs of fewer than `N / 2` samples each. With
//!   `hold_samples >= window_samples` (the defaults) neither can raise the alarm by itself,
//!   whatever its size. An exponential average's response to a step decays but never ends.
//! - It uses the samples' times, so uneven sampling and gaps give the right rate for a
//!   steady motion (a difference average assumes a constant step).
//!
//! The price is the ring (24 bytes a sample a channel) and the delay: a steady motion well
//! beyond the threshold that starts abruptly raises the alarm within `window_samples +
//! hold_samples - 2` samples of its start (the window holds only the motion after `N - 1`
//! samples, then the hold), and the alarm clears within `window_samples + clear_samples -
//! 2` samples of its end.
//!
//! # Defaults, for a fixed structure sampled at 10 Hz (the live default)
//!
//! - `alarm_deg_per_h = 0.1` (360 arc-seconds an hour, 1.75 mm/m an hour). Normal
//!   settlement of a foundation or containment is arc-seconds a day (1e-5 deg/h), and the
//!   daily thermal tilt of a structure in the sun tens of arc-seconds over hours (of the
//!   order of 0.01 deg/h): a structure tilting ten times faster than that is in distress
//!   (a failing foundation, an excavation beside it) and someone should look now.
//! - `window_samples = 600` (one minute at 10 Hz). With 10 micro-g of accelerometer noise
//!   (2 arc-seconds of tilt a sample) the slope's noise is 0.0049 deg/h, the threshold 20
//!   sigma away, so noise alone does not come near it. The window's span is what matters:
//!   at 100 Hz use about 6000 samples for the same minute, 0.0015 deg/h (600 samples would
//!   span 6 s and give 0.049 deg/h, the threshold only 2 sigma away); at 1 Hz 600 samples
//!   are ten minutes and ten times quieter.
//! - `hold_samples = 600` (= the window): no step and no spike of any size alarms alone
//!   (above), and the alarm needs a minute of sustained motion; together with the window
//!   the alarm comes within two minutes of the start of a fast motion.
//! - `clear_samples = 600`: the same hysteresis on the way down, so a motion that pauses
//!   and resumes does not make the alarm flap.
//!
//! Vibration of a real structure is not white: check the rate's noise on the site's own
//! quiet data before lowering the threshold.
//!
//! ## Public API
//!
//! Everything public at the crate's root (the `api_lists` test holds this list to the code):
//!
//! - `stage`: the tilt-rate stage.
//! - `window`: a sliding least-squares slope.
//! - `MAX_WINDOW_SAMPLES`, `TiltRateConfig`, `TiltRateStage`: re-exported from `stage`.
//! - `SlopeWindow`: re-exported from `window`.

#![forbid(unsafe_code)]

pub mod stage;
pub mod window;

pub use stage::{MAX_WINDOW_SAMPLES, TiltRateConfig, TiltRateStage};
pub use window::SlopeWindow;
