//! The repeat rule: a pipeline restarted from a checkpoint publishes again what it had
//! published after it, so a subscriber (`inclino subscribe`, `inclino record --results`)
//! keeps each result and event once (docs/record-replay-resume.md, "A pipeline restarted").

use crate::pipeline::already_taken;

/// Results seen again (a restarted pipeline publishes again up to a checkpoint interval
/// of them): dropped by `pipeline::already_taken`, the rule the pipeline takes samples
/// by, so each sample's result is written once.
#[derive(Debug, Default)]
pub struct Repeats {
    /// Per channel: (newest seq, newest t_s).
    positions: std::collections::HashMap<u32, (u64, f64)>,
    pub dropped: u64,
}

impl Repeats {
    /// Whether this result is new (and note it); a repeat is counted.
    pub fn is_new(&mut self, channel: u32, seq: u64, t_s: f64) -> bool {
        match self.positions.entry(channel) {
            std::collections::hash_map::Entry::Vacant(v) => {
                v.insert((seq, t_s));
                true
            }
            std::collections::hash_map::Entry::Occupied(mut o) => {
                let p = o.get_mut();
                if already_taken(*p, seq, t_s) {
                    self.dropped += 1;
                    return false;
                }
                // Newest time kept, as the intake does (a step back in time is flagged,
                // not a new position).
                *p = (seq, if t_s > p.1 { t_s } else { p.1 });
                true
            }
        }
    }
}

/// Events seen again: a restarted pipeline raises again, identically, the events of the
/// samples it publishes again. The same event (every field to the bit) among the last
/// `EVENT_WINDOW` is dropped and counted.
#[derive(Debug, Default)]
pub struct EventRepeats {
    seen: std::collections::HashSet<[u64; 10]>,
    order: std::collections::VecDeque<[u64; 10]>,
    pub dropped: u64,
}

/// Events remembered (far more than a checkpoint interval raises).
pub(crate) const EVENT_WINDOW: usize = 1 << 16;

impl EventRepeats {
    pub fn is_new(&mut self, e: &inclino_ipc::EventSample) -> bool {
        let mut key = [0u64; 10];
        key[0] = e.t_s.to_bits();
        key[1] = e.seq;
        key[2] = (u64::from(e.channel) << 32) | u64::from(e.kind);
        key[3] = u64::from(e.level);
        for (k, v) in key[4..].iter_mut().zip(&e.values) {
            *k = v.to_bits();
        }
        if !self.seen.insert(key) {
            self.dropped += 1;
            return false;
        }
        self.order.push_back(key);
        if self.order.len() > EVENT_WINDOW
            && let Some(old) = self.order.pop_front()
        {
            self.seen.remove(&old);
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn repeated_results_are_dropped_and_a_restarted_source_is_not() {
        let mut r = Repeats::default();
        assert!(r.is_new(1, 10, 100.0));
        assert!(r.is_new(1, 11, 100.1));
        assert!(r.is_new(2, 11, 100.1), "another channel");
        assert!(!r.is_new(1, 10, 100.0), "published again after a restart");
        assert!(!r.is_new(1, 11, 100.1));
        assert!(
            r.is_new(1, 12, 100.05),
            "time backwards: flagged upstream, kept"
        );
        assert!(!r.is_new(1, 12, 100.05));
        assert!(
            r.is_new(1, 0, 200.0),
            "a restarted source: seq again from 0"
        );
        assert!(r.is_new(1, 1, 200.1));
        assert_eq!(r.dropped, 3);
    }

    #[test]
    fn an_event_raised_again_is_dropped_and_a_different_one_kept() {
        let e = |t_s: f64, value: f64| inclino_ipc::EventSample {
            t_s,
            seq: 7,
            channel: 3,
            kind: 1,
            level: 2,
            reserved: 0,
            values: [value, 0.0, 0.0, 0.0, 0.0, f64::NAN],
        };
        let mut r = EventRepeats::default();
        assert!(r.is_new(&e(1.0, 5.0)));
        assert!(!r.is_new(&e(1.0, 5.0)));
        assert!(r.is_new(&e(1.0, 5.5)), "another value: another event");
        assert!(r.is_new(&e(2.0, 5.0)));
        for k in 0..EVENT_WINDOW {
            assert!(r.is_new(&e(10.0 + k as f64, 0.0)));
        }
        assert!(r.is_new(&e(1.0, 5.0)), "forgotten beyond the window");
        assert_eq!(r.dropped, 1);
    }
}
