//! A moving median over the last `capacity` values, without allocating after build.

#[derive(Debug, Clone)]
pub(crate) struct MedianWindow {
    ring: Vec<f64>,
    next: usize,
    len: usize,
}

impl MedianWindow {
    pub(crate) fn new(capacity: usize) -> Self {
        Self {
            ring: vec![0.0; capacity.max(1)],
            next: 0,
            len: 0,
        }
    }

    pub(crate) fn push(&mut self, v: f64) {
        let cap = self.ring.len();
        self.ring[self.next] = v;
        self.next = (self.next + 1) % cap;
        self.len = (self.len + 1).min(cap);
    }

    pub(crate) fn is_full(&self) -> bool {
        self.len == self.ring.len()
    }

    /// The median of what it holds (the lower middle of an even count), using `scratch`
    /// (at least the capacity long); NaN when empty.
    pub(crate) fn median(&self, scratch: &mut [f64]) -> f64 {
        if self.len == 0 {
            return f64::NAN;
        }
        let start = (self.next + self.ring.len() - self.len) % self.ring.len();
        for (k, slot) in scratch.iter_mut().take(self.len).enumerate() {
            *slot = self.ring[(start + k) % self.ring.len()];
        }
        let values = &mut scratch[..self.len];
        let mid = (self.len - 1) / 2;
        let (_, m, _) = values.select_nth_unstable_by(mid, f64::total_cmp);
        *m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_of_the_last_values() {
        let mut w = MedianWindow::new(5);
        let mut scratch = [0.0; 5];
        assert!(w.median(&mut scratch).is_nan());
        for v in [1.0, 9.0, 2.0] {
            w.push(v);
        }
        assert_eq!(w.median(&mut scratch), 2.0);
        for v in [100.0, 3.0, 4.0, 5.0] {
            w.push(v);
        }
        // Holds 2, 100, 3, 4, 5: a single spike does not move the median past its neighbours.
        assert!(w.is_full());
        assert_eq!(w.median(&mut scratch), 4.0);
    }
}
