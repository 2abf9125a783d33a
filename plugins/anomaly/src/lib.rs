//! External magnetic anomaly ("type 2", docs/math.md): the baseline field checks of |g|, |T| and
//! dip against the site reference, and per channel a noise-aware detector of an anomaly's
//! onset and end, the anomaly vector `dT` (nT, north/east/down) and the azimuth corrected
//! for it, with events for the onset, the estimate and the end.
//!
//! # The reference (`reference = "learn"` | `"site"`)
//!
//! The paper records |g|, |T| and the dip *at installation*. With `"learn"` (the default)
//! each channel takes its reference from its own first `reference_samples` clean samples
//! (600, one minute at 10 Hz): the mean |T| (`F_ref`) and dip (`I_ref`), their standard
//! deviations (the channel's noise), and, where an azimuth reference exists, the mean field
//! vector in the reference's frame with its covariance. A sensor's own |T| differs from
//! WMM's by its residual calibration error (tens of nT are usual) and WMM itself is off by
//! the crustal field, so comparing each channel with itself is what makes a detector at
//! the noise level possible. The noise is floored at `min_sigma_nt` (0.5 nT) and
//! `min_sigma_dip_deg` (0.0005 deg), so a noise-free or suspiciously quiet channel does not
//! get an infinitely tight test. The learned sigma's own error (about `1/sqrt(2 N)`, 3 % for
//! N = 600) is part of the false-alarm budget below. With `"site"` the site reference is
//! used as it is and the floors are the noise. Nothing is detected while a channel learns:
//! an anomaly present at installation becomes part of its reference (as in the paper).
//!
//! # Onset: a two-sided CUSUM on normalised deviations
//!
//! Per sample `z_T = (|T| - F_ref) / sigma_T`, `z_I = (dip - I_ref) / sigma_I`, and where an
//! azimuth reference exists `z_E = dT_E / sigma_E` (the east component of the anomaly
//! vector below: an anomaly perpendicular to the magnetic meridian plane, as under a
//! north-south cable, moves the azimuth at first order while |T| and dip change only at
//! second order). Each drives a two-sided CUSUM `S+ = max(0, S+ + z - k)`,
//! `S- = max(0, S- - z - k)`; an onset is declared when any exceeds `h`. Samples with
//! invalid input, readings the health stage calls suspect (`Flag::SUSPECT_BITS`: stuck,
//! a spike, time going backwards) or |g| outside `gravity_tolerance` (shock, vibration)
//! do not move it.
//!
//! Defaults `cusum_k = 1`, `cusum_h = 10` (sigma), chosen from the false-alarm budget of
//! at most one per channel-day at 10 Hz (864 000 samples). By Siegmund's approximation
//! (`arl`) one side's in-control average run length is
//! `ARL_0 = (exp(2 k b) - 2 k b - 1) / (2 k^2)`, `b = h + 1.166`: 2.5e9 samples, so six sides
//! (|T|, dip, east) give 6 / 2.5e9 x 864 000 = 0.0021 false alarms per channel-day for a
//! known reference. A reference learned from 600 samples is a little off (mean by
//! `sigma / sqrt(600)`, sigma by 3 %), which raises one side's rate far more than it lowers
//! the other's; averaged over those errors (`arl::false_alarms_per_day_learned`) the rate is
//! 0.0054 per channel-day with an azimuth reference, 0.0036 without: still 200 times under
//! the budget, a margin kept for noise tails heavier than Gaussian and for slow drift. The
//! example `anomaly_performance` checks the learned-reference prediction against simulated
//! quiet data at h = 3, 4, 5 (within about 10 %) and measures the defaults over 300
//! channel-days. A step of `d` sigma is found after about `(h + 1.166) / (d - k)` samples:
//! 5.5 for 3 sigma, 2.8 for 5 sigma, at once for the tens of sigma of a 50 nT anomaly.
//! A single-sample test with the same false-alarm rate needs a threshold of 6.1 sigma; a
//! sustained 4-sigma step crosses it on 1.8 % of its samples, so it is found after about 56
//! samples instead of 4.
//!
//! # End: hysteresis
//!
//! The anomaly ends after a block of `end_samples` (50) consecutive clean samples with every
//! `|z| <= end_z` (4) *and* each block mean `|mean z| <= k / 2`: a residual shift the CUSUM
//! would find again keeps the anomaly open instead of making it flap (an onset needs a
//! sustained shift of about `k`, the end one below `k / 2`; the block mean's standard error,
//! `1 / sqrt(50) = 0.14`, keeps a true end from being held up).
//!
//! # The anomaly vector
//!
//! Where an azimuth reference `alpha_ref` exists, `dT = C_fixed<-body(alpha_ref, theta, phi)
//! t_B - T_ref` with `T_ref = F_ref (cos I_ref, 0, sin I_ref)`. The reference is the
//! channel's `installation_azimuth_deg` (read in the magnetic frame, the frame of
//! `azimuth_deg`: a structure that does not turn), else the gyro azimuth minus the site
//! declination. With `"learn"` the mean reference vector also gives the offset `eps` of the
//! reference azimuth from the sensor's own magnetic azimuth at installation (a survey error
//! of the installation azimuth, the sensor's residual azimuth error); `dT` is expressed in
//! the frame turned by `eps`, so that error does not appear as an east anomaly and the
//! corrected azimuth continues the azimuth the channel reported before the anomaly.
//! So with `"learn"` the installation azimuth's *value* only orients the north/east/down
//! frame of the reported `dT` (to within its survey error); its *presence* is what matters:
//! it declares that the structure does not turn.
//!
//! The estimate is the component-wise median of the per-sample `dT` over a window of
//! `estimate_window` (100) clean samples of the active anomaly. It is *held* (the anomaly
//! is "known") once the window is stationary: the medians of its two halves differ by less
//! than `estimate_change_nt` (5 nT) or 4 standard errors of noise, whichever is larger. An
//! anomaly that keeps changing faster than that is never held and never corrected; a crane
//! is held near the closest point of its track, where its field changes slowest, and while
//! it is parked. While known,
//! a residual monitor (a CUSUM on the corrected |T| and dip, drift at least
//! `estimate_change_nt / 2`) watches whether the estimate still explains the field; when it
//! no longer does, the anomaly is estimated again. While the new estimate forms, the
//! doubted one goes on correcting (a CUSUM alarm is not proof: a slow sensor drift raises
//! one without any change of the anomaly), unless what it leaves of |T| or of the dip (as
//! nT across the field) averages beyond `estimate_change_nt` over 10 samples: then it is
//! wrong (the crane moved) and nothing is corrected until the new estimate is held
//! (docs/health-on-real-signals.md has the measured restart rates). An `anomaly_estimate` event is raised
//! when an estimate is first held and again when a new one differs by more than
//! `estimate_change_nt`.
//!
//! # The corrected azimuth
//!
//! Removing `dT` in the fixed frame and asking for no east component gives, from the rotation
//! model (`vector`), `alpha = alpha_m + asin(dT_E / r)` with `r` the horizontal field the
//! sensor sees: the fixed point of docs/math.md's iteration, in closed form. It is applied to the
//! reported azimuth and heading (after the deviation stage) and flags `anomaly_corrected`.
//! Near the vertical (no azimuth) nothing is corrected. The estimate used for a sample comes
//! from earlier samples only.
//!
//! # What is and is not independent
//!
//! The estimate of `dT` uses `alpha_ref`. Applying the estimate from a sample to that same
//! sample gives back `alpha_ref` exactly, whatever the magnetometer says: that would be a
//! check that cannot fail, so the stage never does it. What the held estimate buys is the
//! correction of *other* samples: the fixed-frame `dT` of a stationary source does not
//! depend on the sensor's attitude, so after it is held the corrected azimuth is the
//! magnetometer's own, at whatever tilt or turn the structure then has: a real turn after
//! the estimate is held shows in the corrected azimuth (the integration tests turn the
//! structure to show it). What it cannot separate: a turn of the structure *while* the
//! estimate is made is absorbed into `dT_E` (it is the same signal), and so is a change of
//! the anomaly's east component after it is held (the residual monitor sees only |T| and
//! dip); with the installation azimuth the assumption is that the structure does not turn,
//! and a turn beyond the noise raises `z_E` like an anomaly does. A gyro removes that
//! ambiguity, because it measures the turn.
//!
//! # Geomagnetic variation
//!
//! The Earth's field itself varies by tens of nT a day (more in a storm). Against a fixed
//! installation reference (`track_tau_s = 0`, the paper's method and the default) a channel
//! with 1 nT noise will see that as an anomaly. `track_tau_s` lets a quiet channel's
//! reference follow slow changes (120 s follows a 10 nT/h drift to well within `k sigma`),
//! at the price of absorbing anomalies that grow as slowly; a site-wide common-mode
//! reference (every channel sees the same geomagnetic variation) would be the better cure.
//!
//! # Other limits
//!
//! - The reference vector is learned at the installation attitude. The body field still
//!   holds the mounting's soft iron (the deviation stage corrects it in azimuth only), so a
//!   large change of attitude shows a small apparent anomaly; structures move by tenths of
//!   a degree, which is negligible.
//! - The correction is added to the azimuth after the deviation stage; the deviation curve is
//!   read at the uncorrected azimuth, which differs from the corrected one by the anomaly's
//!   declination (its slope times that is the error, second order).
//!
//! # Measured
//!
//! `cargo run --release --example anomaly_performance` simulates quiet channels and three
//! families of episodes (small steps of 3..30 nT, steps and ramps of 50..2000 nT, a crane
//! that drives past, parks and leaves) and prints detection rate and delay per amplitude,
//! false alarms per channel-day, the error of the anomaly vector and of the corrected
//! azimuth, each beside the baseline checks.
//!
//! ## Public API
//!
//! Everything public at the crate's root (the `api_lists` test holds this list to the code):
//!
//! - `arl`: average run lengths of the CUSUM, for its drift and threshold.
//! - `detector`: one channel's detector: reference, CUSUM, anomaly vector, residual monitor.
//! - `stage`: the anomaly stage.
//! - `vector`: the field vector, the anomaly vector and the corrected azimuth.
//! - `AnomalyConfig`, `AnomalyStage`: re-exported from `stage`.

#![forbid(unsafe_code)]

pub mod arl;
pub mod detector;
pub mod stage;
pub mod vector;

pub use stage::{AnomalyConfig, AnomalyStage};
