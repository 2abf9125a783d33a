//! The rate estimator: the least-squares slope of tilt1 and tilt2 against the samples' own
//! time over the last N accepted samples, held in a ring buffer allocated once.
//!
//! The slope is `(n S_ty - S_t S_y) / (n S_tt - S_t^2)` from running sums, so a sample costs
//! O(1) whatever N is. The sums are taken relative to an origin (a time and two tilts of an
//! early sample of the window), so neither an epoch time of 1.7e9 s nor a tilt of 10 deg
//! cancels away the few arc-seconds the slope is made of; and every time the ring wraps the
//! origin moves to the oldest sample and the sums are formed again from the ring, so the
//! rounding of the adds and subtracts never accumulates beyond one window (amortised O(1)).

/// One accepted sample: time s, tilt1 deg, tilt2 deg.
type Point = [f64; 3];

/// Sums over the window, relative to the origin.
#[derive(Debug, Clone, Copy, Default)]
struct Sums {
    t: f64,
    tt: f64,
    y: [f64; 2],
    ty: [f64; 2],
}

/// The last `capacity` samples of one channel and their least-squares slopes.
#[derive(Debug, Clone)]
pub struct SlopeWindow {
    ring: Box<[Point]>,
    /// Where the next point goes; once full, also the oldest point.
    head: usize,
    len: usize,
    origin: Point,
    sums: Sums,
}

impl SlopeWindow {
    /// A window of `capacity` samples (at least 2), allocated here and never again.
    pub fn new(capacity: usize) -> Self {
        Self {
            ring: vec![[f64::NAN; 3]; capacity.max(2)].into_boxed_slice(),
            head: 0,
            len: 0,
            origin: [0.0; 3],
            sums: Sums::default(),
        }
    }

    /// How many samples the window spans.
    pub fn capacity(&self) -> usize {
        self.ring.len()
    }

    /// How many samples it holds (up to `capacity`).
    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Whether it holds `capacity` samples (the slope is only given then).
    pub fn is_full(&self) -> bool {
        self.len == self.ring.len()
    }

    /// Time of the newest sample.
    pub fn last_t(&self) -> Option<f64> {
        let cap = self.ring.len();
        (self.len > 0).then(|| self.ring[(self.head + cap - 1) % cap][0])
    }

    /// Adds a sample (time s, tilts deg); when full, the oldest leaves. A sample with a
    /// non-finite value, or whose time does not come after the newest, is refused: `false`,
    /// and nothing changes.
    pub fn push(&mut self, t_s: f64, tilt1: f64, tilt2: f64) -> bool {
        if !(t_s.is_finite() && tilt1.is_finite() && tilt2.is_finite()) {
            return false;
        }
        if self.last_t().is_some_and(|last| t_s <= last) {
            return false;
        }
        let p = [t_s, tilt1, tilt2];
        if self.len == 0 {
            self.origin = p;
        }
        let cap = self.ring.len();
        if self.len == cap {
            let oldest = self.ring[self.head];
            self.accumulate(oldest, -1.0);
        } else {
            self.len += 1;
        }
        self.ring[self.head] = p;
        self.accumulate(p, 1.0);
        self.head = (self.head + 1) % cap;
        if self.head == 0 && self.len == cap {
            self.rebase();
        }
        true
    }

    /// The least-squares slopes of tilt1 and tilt2, deg/s, once the window is full.
    pub fn slope(&self) -> Option<[f64; 2]> {
        if !self.is_full() {
            return None;
        }
        let n = self.len as f64;
        let s = &self.sums;
        let d = n * s.tt - s.t * s.t;
        // Times strictly increase, so d > 0; the check keeps a NaN or 0 out regardless.
        if d.is_nan() || d <= 0.0 {
            return None;
        }
        Some([
            (n * s.ty[0] - s.t * s.y[0]) / d,
            (n * s.ty[1] - s.t * s.y[1]) / d,
        ])
    }

    fn accumulate(&mut self, p: Point, sign: f64) {
        let dt = p[0] - self.origin[0];
        let s = &mut self.sums;
        s.t += sign * dt;
        s.tt += sign * dt * dt;
        for k in 0..2 {
            let dy = p[k + 1] - self.origin[k + 1];
            s.y[k] += sign * dy;
            s.ty[k] += sign * dt * dy;
        }
    }

    /// Moves the origin to the oldest sample (at index 0 when this is called: the ring has
    /// just wrapped) and forms the sums again.
    fn rebase(&mut self) {
        self.origin = self.ring[0];
        self.sums = Sums::default();
        for i in 0..self.len {
            let p = self.ring[i];
            self.accumulate(p, 1.0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The textbook two-pass least-squares slope, for comparison.
    fn two_pass_slope(points: &[Point], k: usize) -> f64 {
        let n = points.len() as f64;
        let tm = points.iter().map(|p| p[0]).sum::<f64>() / n;
        let ym = points.iter().map(|p| p[k]).sum::<f64>() / n;
        let sxy: f64 = points.iter().map(|p| (p[0] - tm) * (p[k] - ym)).sum();
        let sxx: f64 = points.iter().map(|p| (p[0] - tm).powi(2)).sum();
        sxy / sxx
    }

    #[test]
    fn no_slope_until_full() {
        let mut w = SlopeWindow::new(4);
        for i in 0..3 {
            assert!(w.push(i as f64, 0.0, 0.0));
            assert_eq!(w.slope(), None);
        }
        assert!(w.push(3.0, 0.0, 0.0));
        assert_eq!(w.slope(), Some([0.0, 0.0]));
    }

    #[test]
    fn refuses_non_finite_and_non_increasing_time() {
        let mut w = SlopeWindow::new(3);
        assert!(w.push(10.0, 1.0, 2.0));
        assert!(!w.push(10.0, 1.0, 2.0));
        assert!(!w.push(9.0, 1.0, 2.0));
        assert!(!w.push(11.0, f64::NAN, 2.0));
        assert!(!w.push(11.0, 1.0, f64::INFINITY));
        assert!(!w.push(f64::NAN, 1.0, 2.0));
        assert_eq!(w.len(), 1);
        assert_eq!(w.last_t(), Some(10.0));
    }

    /// A straight line in time, sampled at uneven steps at an epoch-sized time origin and a
    /// tilt of several degrees, for many wraps of the ring: the slope is the line's.
    #[test]
    fn exact_line_at_epoch_time() {
        let (r1, r2) = (1.0 / 3600.0, -2.5 / 3600.0); // deg/s
        let t0 = 1.7e9;
        let mut w = SlopeWindow::new(50);
        let mut t = t0;
        for i in 0..5000 {
            // Steps of 0.05 .. 0.15 s.
            t += 0.1 + 0.05 * ((i * 7919 % 13) as f64 / 6.0 - 1.0);
            assert!(w.push(t, 5.0 + r1 * (t - t0), -3.0 + r2 * (t - t0)));
            if let Some([s1, s2]) = w.slope() {
                assert!((s1 - r1).abs() < 1e-9 * r1.abs(), "{i}: {s1} vs {r1}");
                assert!((s2 - r2).abs() < 1e-9 * r2.abs(), "{i}: {s2} vs {r2}");
            }
        }
    }

    /// Running sums with rebasing agree with the two-pass formula on arbitrary data.
    #[test]
    fn running_sums_match_two_pass() {
        let cap = 37;
        let mut w = SlopeWindow::new(cap);
        let mut all = Vec::new();
        let mut x = 12345u64;
        let mut t = 3.0e8;
        for _ in 0..2000 {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let u = (x >> 11) as f64 / (1u64 << 53) as f64;
            t += 0.5 + u;
            let p = [t, 10.0 + (u - 0.5) * 1e-3, -20.0 + t * 1e-9 + u * 1e-4];
            assert!(w.push(p[0], p[1], p[2]));
            all.push(p);
            if all.len() >= cap {
                let window = &all[all.len() - cap..];
                let [s1, s2] = w.slope().unwrap();
                let (e1, e2) = (two_pass_slope(window, 1), two_pass_slope(window, 2));
                assert!(
                    (s1 - e1).abs() <= 1e-9 * e1.abs().max(1e-12),
                    "{s1} vs {e1}"
                );
                assert!(
                    (s2 - e2).abs() <= 1e-9 * e2.abs().max(1e-12),
                    "{s2} vs {e2}"
                );
            }
        }
    }
}
