//! A stuck axis: the same raw reading again and again. A converter with noise of `sigma`
//! least significant bits gives two equal consecutive readings with a probability of about
//! `1 / (2 sigma sqrt(pi))` (for `sigma` of one LSB or more), so `N` equal in a row happen
//! by chance with about that to the power `N - 1`: a frozen converter, a cable that holds
//! the last value, or a logger repeating its last record.

/// The run of identical readings on one axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StuckRun {
    last: f64,
    run: u32,
}

impl Default for StuckRun {
    fn default() -> Self {
        Self {
            last: f64::NAN,
            run: 0,
        }
    }
}

impl StuckRun {
    /// Records a finite reading; the number of identical readings in a row, this one
    /// included.
    #[inline]
    pub fn observe(&mut self, x: f64) -> u32 {
        if x == self.last {
            self.run = self.run.saturating_add(1);
        } else {
            self.last = x;
            self.run = 1;
        }
        self.run
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_identical_readings_in_a_row() {
        let mut s = StuckRun::default();
        let runs: Vec<u32> = [1.0, 1.0, 1.0, 2.0, 2.0, 1.0]
            .iter()
            .map(|x| s.observe(*x))
            .collect();
        assert_eq!(runs, [1, 2, 3, 1, 2, 1]);
    }
}
