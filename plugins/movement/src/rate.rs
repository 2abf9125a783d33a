//! The rate of the smoothed change: a least-squares slope over a window of points taken
//! every `step_s` of data time (a day at 1 Hz would otherwise be 86 400 values a channel).

#[derive(Debug, Clone)]
pub(crate) struct RateWindow {
    /// (t_s, change of tilt1, change of tilt2), degrees.
    points: Vec<(f64, f64, f64)>,
    next: usize,
    len: usize,
    step_s: f64,
    window_s: f64,
    last_t_s: f64,
    /// deg/s, NaN until the window spans half its length.
    rate: [f64; 2],
}

impl RateWindow {
    pub(crate) fn new(window_s: f64, step_s: f64) -> Self {
        let capacity = ((window_s / step_s).ceil() as usize + 1).max(2);
        Self {
            points: vec![(0.0, 0.0, 0.0); capacity],
            next: 0,
            len: 0,
            step_s,
            window_s,
            last_t_s: f64::NAN,
            rate: [f64::NAN; 2],
        }
    }

    /// Takes a smoothed change at `t_s`; refits when a new point is due.
    pub(crate) fn observe(&mut self, t_s: f64, change_deg: [f64; 2]) {
        if self.last_t_s.is_finite() && t_s - self.last_t_s < self.step_s {
            return;
        }
        self.last_t_s = t_s;
        let cap = self.points.len();
        self.points[self.next] = (t_s, change_deg[0], change_deg[1]);
        self.next = (self.next + 1) % cap;
        self.len = (self.len + 1).min(cap);
        self.refit();
    }

    fn refit(&mut self) {
        let cap = self.points.len();
        let start = (self.next + cap - self.len) % cap;
        let at = |k: usize| self.points[(start + k) % cap];
        let newest = at(self.len - 1).0;
        // Points older than the window are left out (after a gap the ring holds them).
        let first = (0..self.len)
            .find(|&k| newest - at(k).0 <= self.window_s)
            .unwrap_or(self.len - 1);
        let n = (self.len - first) as f64;
        if n < 3.0 || newest - at(first).0 < self.window_s / 2.0 {
            self.rate = [f64::NAN; 2];
            return;
        }
        let t0 = at(first).0;
        let (mut st, mut stt, mut s1, mut st1, mut s2, mut st2) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        for k in first..self.len {
            let (t, a, b) = at(k);
            let t = t - t0;
            st += t;
            stt += t * t;
            s1 += a;
            st1 += t * a;
            s2 += b;
            st2 += t * b;
        }
        let denominator = n * stt - st * st;
        self.rate = if denominator > 0.0 {
            [
                (n * st1 - st * s1) / denominator,
                (n * st2 - st * s2) / denominator,
            ]
        } else {
            [f64::NAN; 2]
        };
    }

    /// The rate of the resultant change, degrees a day (NaN while unknown).
    pub(crate) fn deg_per_day(&self) -> f64 {
        self.rate[0].hypot(self.rate[1]) * 86_400.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slope_of_a_ramp() {
        // 0.001 deg a day on tilt1, -0.002 on tilt2, a point every 60 s over 6 h.
        let mut w = RateWindow::new(21_600.0, 60.0);
        for k in 0..720 {
            let t = k as f64 * 30.0;
            w.observe(t, [0.001 * t / 86_400.0, -0.002 * t / 86_400.0]);
        }
        let want = 0.001f64.hypot(0.002);
        assert!((w.deg_per_day() - want).abs() < 1e-12 * want.max(1.0));
    }

    #[test]
    fn unknown_until_half_the_window() {
        let mut w = RateWindow::new(3600.0, 60.0);
        for k in 0..20 {
            w.observe(k as f64 * 60.0, [k as f64, 0.0]);
        }
        assert!(w.deg_per_day().is_nan());
        w.observe(1900.0, [20.0, 0.0]);
        assert!(w.deg_per_day().is_finite());
    }
}
