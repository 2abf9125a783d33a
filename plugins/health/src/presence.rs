//! Channels that vanish and appear, from the data's own time (never the wall clock: the
//! same samples give the same verdicts live and offline, in any batching).
//!
//! The site's data time is the newest `t_s` of any channel. A channel has vanished when
//! the site's data time is more than `K = vanish_periods` of its nominal step past its
//! last sample. The nominal step is the mean step over its last `STEPS` samples (known
//! from its `STEPS + 1`th sample on; until then it cannot vanish): a
//! smallest step would be fooled by time stamps that come in bursts (a logger that
//! delivers a backlog, stamps taken on arrival), a mean over a few is not; after a long
//! silence it is longer for a while, which only makes the next vanishing reported later. A channel not heard from since the run
//! began (or heard from once, so with no step of its own) vanishes the same way, from the
//! site's first `t_s` (or its one sample) and the longest nominal step any channel has had.
//! Its next sample *appears*. A channel heard from
//! within the horizon of the start is simply present: a run's start is not a fault. Nor
//! is a pause of the whole site (its source stopped or restarted: the data time jumps by
//! more than any channel's horizon): every channel was silent, none is singled out, and
//! each has its horizon again from the data time the site came back.
//!
//! Data time is judged per channel: a sample far behind the site's data time (more than
//! its channel's horizon) says that channel's stream is being read from the past, as in a
//! file sorted by channel (all of channel 1, then all of channel 2: concatenated
//! per-logger exports). Such a channel is *behind*: present in its own time, it is not
//! judged by the site's data time until it has caught up with it. Only its silence before
//! its first sample can still be reported, once (docs/operating-mistakes.md).
//!
//! Checking every channel at every sample would cost the channel count a sample. Instead
//! the earliest deadline of all channels is kept; only when the data time passes it are
//! the channels swept (and the earliest recomputed). A channel's deadline only moves later
//! as its samples arrive, and each new deadline is folded in, so the kept one is never
//! later than the true one: a sweep comes
//! about once every `K - 1` periods, one channel count of work per `(K - 1)` samples a
//! channel.

/// How a channel stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Status {
    /// Not heard from yet, not yet overdue.
    Expected,
    /// Another pipeline's (worker's) channel: never missing here.
    Elsewhere,
    Present,
    /// Vanished (or never heard from and overdue).
    Absent,
}

/// Samples the nominal step is averaged over.
pub const STEPS: usize = 16;

#[derive(Debug, Clone, Copy)]
struct Channel {
    status: Status,
    /// Its newest sample's time and sequence number (NaN, 0 before the first).
    last_t_s: f64,
    last_seq: u64,
    /// Mean step over its last `STEPS` samples, s (infinite until it has two).
    nominal_s: f64,
    /// The times of its last `STEPS` samples (a ring; `count` of them filled).
    times: [f64; STEPS],
    count: u32,
    /// Its stream runs behind the site's data time (read from the past): not judged by it.
    behind: bool,
}

/// A channel that went silent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vanished {
    pub slot: usize,
    /// When it became overdue: its last t_s (or the site's first) plus the horizon.
    pub t_s: f64,
    /// Its last sample's t_s (NaN: never heard from) and seq (0 then).
    pub last_t_s: f64,
    pub last_seq: u64,
    /// The step the horizon was counted in, s.
    pub nominal_s: f64,
}

/// A channel that was absent sent a sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Appeared {
    /// Its previous sample's t_s (NaN: never heard from).
    pub previous_t_s: f64,
    /// How long it was silent, s (from the site's first sample if never heard from).
    pub silent_s: f64,
}

/// Presence of every channel of a site.
#[derive(Debug, Clone)]
pub struct Presence {
    /// The horizon in nominal steps; 0: channels never vanish.
    periods: f64,
    channels: Vec<Channel>,
    first_t_s: f64,
    newest_t_s: f64,
    /// No channel is overdue before this data time.
    earliest_deadline_s: f64,
    /// The longest nominal step any channel has had (NaN until one has two samples): the
    /// step of a channel whose own is not known.
    longest_nominal_s: f64,
    /// The data time the whole site came back after a silence longer than every horizon
    /// (NaN: none): each channel's horizon counts from it, as from a start.
    resumed_t_s: f64,
}

impl Presence {
    /// Every slot of `slots` this pipeline takes (`takes`) is watched.
    pub fn new(slots: usize, periods: f64, takes: impl Fn(usize) -> bool) -> Self {
        Self {
            periods,
            channels: (0..slots)
                .map(|slot| Channel {
                    status: if takes(slot) {
                        Status::Expected
                    } else {
                        Status::Elsewhere
                    },
                    last_t_s: f64::NAN,
                    last_seq: 0,
                    nominal_s: f64::INFINITY,
                    times: [f64::NAN; STEPS],
                    count: 0,
                    behind: false,
                })
                .collect(),
            first_t_s: f64::NAN,
            newest_t_s: f64::NAN,
            earliest_deadline_s: f64::INFINITY,
            longest_nominal_s: f64::NAN,
            resumed_t_s: f64::NAN,
        }
    }

    /// The newest t_s of `slot` (NaN before its first sample).
    pub fn last_t_s(&self, slot: usize) -> f64 {
        self.channels[slot].last_t_s
    }

    /// The step a channel's horizon is counted in (infinite while no step is known).
    fn step(&self, c: &Channel) -> f64 {
        if c.nominal_s.is_finite() {
            c.nominal_s
        } else if self.longest_nominal_s.is_nan() {
            f64::INFINITY
        } else {
            self.longest_nominal_s
        }
    }

    fn deadline(&self, c: &Channel) -> f64 {
        let step = self.step(c);
        let since = if c.last_t_s.is_nan() {
            self.first_t_s
        } else {
            c.last_t_s
        };
        // `max` passes over a NaN: no resumption yet.
        since.max(self.resumed_t_s) + self.periods * step
    }

    fn sweep(&mut self, vanished: &mut dyn FnMut(Vanished)) {
        let mut earliest = f64::INFINITY;
        for slot in 0..self.channels.len() {
            let c = self.channels[slot];
            if matches!(c.status, Status::Absent | Status::Elsewhere) || c.behind {
                continue;
            }
            let deadline = self.deadline(&c);
            if deadline < self.newest_t_s {
                self.channels[slot].status = Status::Absent;
                vanished(Vanished {
                    slot,
                    t_s: deadline,
                    last_t_s: c.last_t_s,
                    last_seq: c.last_seq,
                    nominal_s: self.step(&c),
                });
            } else {
                earliest = earliest.min(deadline);
            }
        }
        self.earliest_deadline_s = earliest;
    }

    /// Records a sample of `slot` whose time comes after the channel's previous one (the
    /// runtime flags the others `time_backwards`; they are not given here). Channels found
    /// overdue on the way are reported to `vanished` first, this one included when its
    /// own sample comes after its horizon; `Some` when this sample makes it appear.
    pub fn observe(
        &mut self,
        slot: usize,
        t_s: f64,
        seq: u64,
        vanished: &mut dyn FnMut(Vanished),
    ) -> Option<Appeared> {
        if self.first_t_s.is_nan() {
            self.first_t_s = t_s;
        }
        // The whole site silent for longer than any channel's horizon (its source paused,
        // or was restarted): every channel was, none is singled out as vanished; as at a
        // start, each has its horizon from now. The pause itself is the runtime's `gap`.
        // The horizon judged by is the arriving channel's own (the longest any channel has
        // had only when it has none): one channel's long silence long ago must not hide a
        // pause of the whole site, and a slow channel's normal step, coming while a fast
        // one is dead, is no pause.
        let own = self.channels[slot].nominal_s;
        let step = if own.is_finite() {
            own.min(self.longest_nominal_s)
        } else {
            self.longest_nominal_s
        };
        if self.periods > 0.0 && t_s - self.newest_t_s > self.periods * step {
            self.resumed_t_s = t_s;
        }
        let behind = {
            let c = &self.channels[slot];
            self.periods > 0.0 && t_s < self.newest_t_s - self.periods * self.step(c)
        };
        self.channels[slot].behind = behind;
        if self.newest_t_s.is_nan() || t_s > self.newest_t_s {
            self.newest_t_s = t_s;
        }
        if self.periods > 0.0 && self.newest_t_s > self.earliest_deadline_s {
            self.sweep(vanished);
        }
        let first = self.first_t_s;
        let c = &mut self.channels[slot];
        let appeared = match c.status {
            Status::Expected | Status::Present | Status::Elsewhere => None,
            Status::Absent => Some(Appeared {
                previous_t_s: c.last_t_s,
                silent_s: t_s
                    - if c.last_t_s.is_nan() {
                        first
                    } else {
                        c.last_t_s
                    },
            }),
        };
        c.status = Status::Present;
        c.last_t_s = t_s;
        c.last_seq = seq;
        // The ring's oldest is where this one goes; the mean step spans it.
        let at = c.count as usize % STEPS;
        let n = (c.count as usize).min(STEPS);
        let oldest = if n < STEPS { c.times[0] } else { c.times[at] };
        c.times[at] = t_s;
        c.count = c.count.saturating_add(1);
        // Known once the ring is full: the mean of a few first steps is no better than
        // the smallest.
        let mut new_step = None;
        if n == STEPS && t_s > oldest {
            c.nominal_s = (t_s - oldest) / STEPS as f64;
            new_step = Some(c.nominal_s);
        }
        let c = *c;
        if let Some(step) = new_step
            && (self.longest_nominal_s.is_nan() || step > self.longest_nominal_s)
        {
            self.longest_nominal_s = step;
            // Every channel without a step of its own is due from at least the first t_s.
            let bound = self.first_t_s + self.periods * step;
            self.earliest_deadline_s = self.earliest_deadline_s.min(bound);
        }
        // A channel behind has its deadline in the site's past: folded in, it would
        // sweep at every sample.
        if self.periods > 0.0 && !c.behind {
            self.earliest_deadline_s = self.earliest_deadline_s.min(self.deadline(&c));
        }
        appeared
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Feeds `(slot, t_s)` in order; the vanishings and appearances, as (sample index,
    /// what).
    fn run(slots: usize, periods: f64, samples: &[(usize, f64)]) -> Vec<(usize, String)> {
        let mut p = Presence::new(slots, periods, |_| true);
        let mut out = Vec::new();
        for (k, (slot, t)) in samples.iter().enumerate() {
            let mut v = Vec::new();
            let a = p.observe(*slot, *t, k as u64, &mut |x| v.push(x));
            for x in v {
                out.push((
                    k,
                    format!("vanished {} at {} (last {})", x.slot, x.t_s, x.last_t_s),
                ));
            }
            if let Some(a) = a {
                out.push((k, format!("appeared {slot} after {} s", a.silent_s)));
            }
        }
        out
    }

    /// Three channels at 1 s; channel 1 silent from t = 30 to t = 40 (exclusive), channel 2
    /// never heard from. With K = 5: the first nominal step is known at a channel's 17th
    /// sample (t = 16), so channel 2 is found overdue then, dated 0 + 5 x 1 s; channel 1
    /// once the data time passes 29 + 5 s. Each is reported by the first sample beyond its
    /// horizon, with the horizon's time; channel 1's return is an appearance.
    #[test]
    fn vanish_and_appear_by_data_time() {
        let mut samples = Vec::new();
        for t in 0..60 {
            samples.push((0, t as f64));
            if !(30..40).contains(&t) {
                samples.push((1, t as f64));
            }
        }
        let got = run(3, 5.0, &samples);
        let index = |slot: usize, t: f64| samples.iter().position(|s| *s == (slot, t)).unwrap();
        assert_eq!(
            got,
            vec![
                (index(1, 16.0), "vanished 2 at 5 (last NaN)".to_string()),
                (index(0, 35.0), "vanished 1 at 34 (last 29)".to_string()),
                (index(1, 40.0), "appeared 1 after 11 s".to_string()),
            ]
        );
    }

    /// A file sorted by channel: all of channel 0, then all of 1, then all of 2. Each
    /// later channel's silence before its first sample is reported once (it cannot be
    /// known to come until it does), and its samples, behind the site's data time, are
    /// not taken for vanishing again and again.
    #[test]
    fn a_stream_sorted_by_channel_is_not_a_flood() {
        let mut samples = Vec::new();
        for slot in 0..3 {
            for t in 0..200 {
                samples.push((slot, t as f64));
            }
        }
        let got = run(3, 5.0, &samples);
        let index = |slot: usize, t: f64| samples.iter().position(|s| *s == (slot, t)).unwrap();
        assert_eq!(
            got,
            vec![
                (index(0, 17.0), "vanished 1 at 5 (last NaN)".to_string()),
                (index(0, 17.0), "vanished 2 at 5 (last NaN)".to_string()),
                (index(1, 0.0), "appeared 1 after 0 s".to_string()),
                (index(2, 0.0), "appeared 2 after 0 s".to_string()),
            ]
        );
    }

    /// The whole site silent from t = 30 to t = 40 (its source restarted): no channel is
    /// singled out, although each sample after the pause is far beyond the others'
    /// horizons. Channel 2 does not come back: vanished 5 s after the site did.
    #[test]
    fn a_pause_of_the_whole_site_is_not_every_channel_vanishing() {
        let mut samples = Vec::new();
        for t in (0..30).chain(40..60) {
            for slot in 0..3 {
                if slot != 2 || t < 30 {
                    samples.push((slot, t as f64));
                }
            }
        }
        let got = run(3, 5.0, &samples);
        let index = |slot: usize, t: f64| samples.iter().position(|s| *s == (slot, t)).unwrap();
        assert_eq!(
            got,
            vec![(index(0, 46.0), "vanished 2 at 45 (last 29)".to_string())]
        );
    }

    /// Channel 1 was silent for 40 s early on (so the longest step any channel has had is
    /// 40/16 s, a horizon of 12.5 s); a later pause of the whole site of 8 s is still a
    /// pause, not every channel vanishing. And a slow channel's normal step while a fast
    /// one is dead is no pause: the fast one vanishes.
    #[test]
    fn a_site_pause_is_judged_by_the_arriving_channels_own_step() {
        let mut samples = Vec::new();
        for t in 0..200 {
            samples.push((0, t as f64));
            if !(20..60).contains(&t) {
                samples.push((1, t as f64));
            }
        }
        for t in 208..230 {
            samples.extend([(0, t as f64), (1, t as f64)]);
        }
        let got = run(2, 5.0, &samples);
        assert_eq!(got.len(), 2, "only channel 1's silence: {got:?}");
        assert!(got[0].1.starts_with("vanished 1 at 24"), "{got:?}");
        assert!(got[1].1.starts_with("appeared 1"), "{got:?}");

        let mut mixed = Vec::new();
        for k in 0..400 {
            let t = k as f64 * 0.1;
            if t < 20.0 {
                mixed.push((0, t));
            }
            if k % 10 == 0 {
                mixed.push((1, t));
            }
        }
        let got = run(2, 5.0, &mixed);
        assert!(
            got.iter().any(|(_, w)| w.starts_with("vanished 0")),
            "the dead fast channel: {got:?}"
        );
    }

    /// A worker of a live pipeline with two takes every other slot: the other worker's
    /// channels, which it never sees, are not missing; its own silent one is.
    #[test]
    fn another_workers_channels_never_vanish() {
        let mut p = Presence::new(4, 5.0, |slot| slot % 2 == 0);
        let mut vanished = Vec::new();
        for t in 0..60 {
            p.observe(0, t as f64, t, &mut |v| vanished.push(v.slot));
        }
        assert_eq!(vanished, [2]);
    }

    /// A silence of exactly K periods is not a vanishing; one sample of another channel
    /// beyond it is. Off (K = 0): nothing ever.
    #[test]
    fn horizon_is_strict_and_zero_is_off() {
        // Both channels at 1 s up to t = 19, then channel 0 alone at `tail`.
        let with = |tail: &[f64]| {
            let mut samples: Vec<(usize, f64)> = Vec::new();
            for t in 0..20 {
                samples.extend([(0, t as f64), (1, t as f64)]);
            }
            samples.extend(tail.iter().map(|t| (0, *t)));
            samples
        };
        // Channel 1's horizon ends at 19 + 3 x 1 s = 22: a sample at 22 is within it.
        assert!(run(2, 3.0, &with(&[20.0, 21.0, 22.0])).is_empty());
        let got = run(2, 3.0, &with(&[20.0, 21.0, 22.5]));
        assert_eq!(got.len(), 1, "{got:?}");
        assert!(got[0].1.starts_with("vanished 1 at 22"), "{got:?}");
        // The whole site silent beyond the horizon (19 to 22.5): nobody is singled out;
        // channel 1, not back, is vanished a horizon after the site came back.
        let got = run(2, 3.0, &with(&[22.5, 23.5, 24.5, 25.5, 26.0]));
        assert_eq!(got.len(), 1, "{got:?}");
        assert!(got[0].1.starts_with("vanished 1 at 25.5"), "{got:?}");
        assert!(run(2, 0.0, &with(&[20.0, 21.0, 22.5])).is_empty());
    }

    /// Stamps that come in bursts: pairs of scans 1 ms apart every 2 s (a mean step of
    /// 1 s, a smallest of 1 ms). With K = 5 nothing vanishes; a real 10 s silence does.
    #[test]
    fn bursty_stamps_are_not_silences() {
        let mut samples = Vec::new();
        for pair in 0..100 {
            let t = pair as f64 * 2.0;
            for dt in [0.0, 0.001] {
                samples.push((0, t + dt));
                if !(100.0..110.0).contains(&t) {
                    samples.push((1, t + dt));
                }
            }
        }
        let got = run(2, 5.0, &samples);
        assert_eq!(got.len(), 2, "{got:?}");
        assert!(got[0].1.starts_with("vanished 1"), "{got:?}");
        assert!(got[1].1.starts_with("appeared 1 after 11.99"), "{got:?}");
    }

    /// The verdicts do not depend on how the samples are split (there is no batch here:
    /// each is judged as it comes) nor on interleaving within the horizon.
    #[test]
    fn interleaving_within_the_horizon_is_harmless() {
        // Channel 1 lags channel 0 by 3 s throughout (two loggers with skewed clocks): with
        // K = 5 it is never overdue.
        let mut samples = Vec::new();
        for t in 0..100 {
            samples.push((0, t as f64));
            if t >= 3 {
                samples.push((1, (t - 3) as f64));
            }
        }
        assert!(run(2, 5.0, &samples).is_empty());
    }
}
