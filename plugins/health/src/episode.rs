//! Rate limiting: a fault of a channel is an episode with one event at its onset and one
//! at its end, not one a sample. The episode ends after `clear_samples` consecutive
//! samples of the channel without that fault, so a fault that comes and goes faster than
//! that is one episode, and a channel raises at most two events per `clear_samples + 1`
//! samples for each kind of fault.

/// One channel's episode of one kind of fault.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Episode {
    active: bool,
    onset_t_s: f64,
    last_t_s: f64,
    flagged: u64,
    clean: u32,
}

/// What one sample did to an episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Step {
    None,
    Onset,
    Cleared {
        /// Onset to the last flagged sample, s.
        duration_s: f64,
        /// Samples flagged in the episode.
        flagged: u64,
    },
}

impl Episode {
    pub fn active(&self) -> bool {
        self.active
    }

    #[inline]
    pub fn observe(&mut self, faulty: bool, t_s: f64, clear_samples: u32) -> Step {
        match (faulty, self.active) {
            (true, false) => {
                *self = Episode {
                    active: true,
                    onset_t_s: t_s,
                    last_t_s: t_s,
                    flagged: 1,
                    clean: 0,
                };
                Step::Onset
            }
            (true, true) => {
                self.flagged += 1;
                self.clean = 0;
                if t_s > self.last_t_s {
                    self.last_t_s = t_s;
                }
                Step::None
            }
            (false, true) => {
                self.clean += 1;
                if self.clean < clear_samples {
                    return Step::None;
                }
                let cleared = Step::Cleared {
                    duration_s: self.last_t_s - self.onset_t_s,
                    flagged: self.flagged,
                };
                *self = Episode::default();
                cleared
            }
            (false, false) => Step::None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_onset_and_one_end_per_episode() {
        let mut e = Episode::default();
        // Faulty at 0, 1, 3 (gap of one clean sample), then 3 clean: cleared at 6.
        let faults = [true, true, false, true, false, false, false, true];
        let steps: Vec<Step> = faults
            .iter()
            .enumerate()
            .map(|(k, f)| e.observe(*f, k as f64, 3))
            .collect();
        assert_eq!(steps[0], Step::Onset);
        assert!(steps[1..6].iter().all(|s| *s == Step::None));
        assert_eq!(
            steps[6],
            Step::Cleared {
                duration_s: 3.0,
                flagged: 3
            }
        );
        assert_eq!(steps[7], Step::Onset);
    }
}
