//! Extraction, step 2 helpers: plottable series (lines with breaks) and the signal
//! processing the figures need (angle unwrapping, finite-difference derivatives).

/// What a line shows; the drawing picks its colour and dash from this.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum LineKind {
    /// The planned reference (dashed black).
    Reference,
    /// Nominal motor thrusts from the plan through differential flatness (dashed black).
    Nominal,
    /// Simulator truth (blue).
    Truth,
    /// State estimate (orange, thinner).
    Estimate,
    /// A command of the stack, e.g. the attitude command (red).
    Command,
    /// A high-rate command with its noise, e.g. the 1 kHz motor commands (light red,
    /// thin: a band under the other lines).
    RawCommand,
    /// Component `0`, `1` or `2` (x, y, z) of a vector (red, green, blue).
    Axis(u8),
}

/// One line of a figure: `(x, y)` points in drawing order, split into pieces where the
/// line must not be joined (missing data, a gap in the stamps, a non-finite value).
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// Legend text (says where the data come from).
    pub label: String,
    /// Style role.
    pub kind: LineKind,
    /// The pieces; each is drawn as one polyline. Every value is finite.
    pub segments: Vec<Vec<(f64, f64)>>,
    /// Points refused because a coordinate was NaN or infinite.
    pub non_finite: usize,
    last_x: Option<f64>,
    max_gap: f64,
}

impl Series {
    /// An empty series. Consecutive points whose x differs by more than `max_gap` (x
    /// units; infinity: never) are not joined.
    pub fn new(label: impl Into<String>, kind: LineKind, max_gap: f64) -> Self {
        Self {
            label: label.into(),
            kind,
            segments: Vec::new(),
            non_finite: 0,
            last_x: None,
            max_gap,
        }
    }

    /// Adds a point; a non-finite one is counted in [`Series::non_finite`], not drawn,
    /// and breaks the line.
    pub fn push(&mut self, x: f64, y: f64) {
        if !(x.is_finite() && y.is_finite()) {
            self.non_finite += 1;
            self.break_line();
            return;
        }
        let gap = self.last_x.is_some_and(|l| (x - l).abs() > self.max_gap);
        if gap {
            self.break_line();
        }
        match self.segments.last_mut() {
            Some(seg) if self.last_x.is_some() => seg.push((x, y)),
            _ => self.segments.push(vec![(x, y)]),
        }
        self.last_x = Some(x);
    }

    /// Ends the current piece: the next point starts a new one.
    pub fn break_line(&mut self) {
        self.last_x = None;
    }

    /// Adds a point whose gap test uses `t` (for a path whose x is not time): the line
    /// breaks when `t` jumps by more than the series' `max_gap` since the previous point.
    pub fn push_timed(&mut self, t: f64, x: f64, y: f64) {
        if !(t.is_finite() && x.is_finite() && y.is_finite()) {
            self.non_finite += 1;
            self.break_line();
            return;
        }
        let gap = self.last_x.is_some_and(|l| (t - l).abs() > self.max_gap);
        if gap || self.last_x.is_none() {
            self.segments.push(vec![(x, y)]);
        } else if let Some(seg) = self.segments.last_mut() {
            seg.push((x, y));
        }
        self.last_x = Some(t);
    }

    /// Every point, piece after piece.
    pub fn points(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.segments.iter().flatten().copied()
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.segments.iter().map(Vec::len).sum()
    }

    /// True when the series has no point.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Smallest and largest x, `None` when empty.
    pub fn x_range(&self) -> Option<(f64, f64)> {
        range(self.points().map(|p| p.0))
    }

    /// Smallest and largest y, `None` when empty.
    pub fn y_range(&self) -> Option<(f64, f64)> {
        range(self.points().map(|p| p.1))
    }
}

/// Smallest and largest value, `None` when there is none.
pub fn range(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values.fold(None, |acc, v| match acc {
        None => Some((v, v)),
        Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
    })
}

/// Unwraps angles in degrees: adds multiples of 360 so that no step between consecutive
/// values exceeds 180 (a roll through +-180 reads as a continuous curve), then shifts the
/// whole curve by a multiple of 360 so that it starts in (-180, 180]. Non-finite values
/// are passed through and do not affect the following ones.
pub fn unwrap_deg(values: &[f64]) -> Vec<f64> {
    let mut out = Vec::with_capacity(values.len());
    let mut offset = 0.0;
    let mut prev: Option<f64> = None;
    for &v in values {
        if !v.is_finite() {
            out.push(v);
            continue;
        }
        if let Some(p) = prev {
            let d = v + offset - p;
            offset -= 360.0 * (d / 360.0).round();
        }
        let u = v + offset;
        out.push(u);
        prev = Some(u);
    }
    if let Some(first) = out.iter().copied().find(|v| v.is_finite()) {
        let shift = 360.0 * ((first - 180.0) / 360.0).ceil();
        for v in out.iter_mut() {
            *v -= shift;
        }
    }
    out
}

/// Median spacing of sorted times (s), `None` with fewer than two.
pub fn median_spacing(t: &[f64]) -> Option<f64> {
    let mut d: Vec<f64> = t
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|d| d.is_finite())
        .collect();
    if d.is_empty() {
        return None;
    }
    d.sort_by(f64::total_cmp);
    Some(d[d.len() / 2])
}

/// Derivative of `v(t)` (sorted `t`, s) by central differences over `+-h` (s) on a grid of
/// spacing `step` (s): `(v(t + h) - v(t - h)) / (2 h)`, with `v` linearly interpolated
/// between samples. A grid point is left out where either end is outside the data or
/// falls between two samples more than `max_gap` (s) apart. Exact for a `v` linear in
/// `t` (the derivative of a quadratic position is its constant acceleration).
pub fn central_difference(t: &[f64], v: &[f64], h: f64, step: f64, max_gap: f64) -> Vec<(f64, f64)> {
    let n = t.len().min(v.len());
    if n < 2 || !(h > 0.0 && step > 0.0) {
        return Vec::new();
    }
    let at = |x: f64| -> Option<f64> {
        let j = t[..n].partition_point(|&s| s < x);
        if j < n && t[j] == x {
            return Some(v[j]);
        }
        if j == 0 || j >= n {
            return None;
        }
        let (t0, t1) = (t[j - 1], t[j]);
        if t1 - t0 > max_gap {
            return None;
        }
        let w = (x - t0) / (t1 - t0);
        Some(v[j - 1] * (1.0 - w) + v[j] * w)
    };
    let (first, last) = (t[0] + h, t[n - 1] - h);
    let mut out = Vec::new();
    let mut k = (first / step).ceil() as i64;
    loop {
        let x = k as f64 * step;
        if x > last {
            break;
        }
        if let (Some(a), Some(b)) = (at(x - h), at(x + h)) {
            out.push((x, (b - a) / (2.0 * h)));
        }
        k += 1;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_rate_roll_unwraps_to_a_straight_line() {
        // GIVEN a roll at 720 deg/s sampled at 1 kHz and wrapped to (-180, 180]
        let rate = 720.0;
        let t: Vec<f64> = (0..1000).map(|k| k as f64 * 1e-3).collect();
        let wrapped: Vec<f64> = t
            .iter()
            .map(|t| {
                let a = (rate * t) % 360.0;
                if a > 180.0 {
                    a - 360.0
                } else {
                    a
                }
            })
            .collect();
        // WHEN it is unwrapped
        let u = unwrap_deg(&wrapped);
        // THEN it is the straight line rate * t (two whole turns, 0 .. 720 deg)
        for (t, u) in t.iter().zip(&u) {
            assert!((u - rate * t).abs() < 1e-9, "{t}: {u}");
        }
    }

    #[test]
    fn unwrap_starts_within_one_turn() {
        // GIVEN angles starting at 350 deg WHEN unwrapped THEN they start at -10
        let u = unwrap_deg(&[350.0, 355.0, f64::NAN, 5.0]);
        assert!((u[0] + 10.0).abs() < 1e-12 && (u[1] + 5.0).abs() < 1e-12);
        assert!(u[2].is_nan());
        assert!((u[3] - 5.0).abs() < 1e-12);
    }

    #[test]
    fn central_difference_of_a_quadratic_is_its_constant_acceleration() {
        // GIVEN z = 1 + 0.5 t - 1.5 t^2, its velocity v = 0.5 - 3 t sampled at 100 Hz
        // with a hole from 0.5 s to 0.8 s
        let a = -3.0;
        let t: Vec<f64> = (0..200)
            .map(|k| k as f64 * 0.01)
            .filter(|t| !(0.5 < *t && *t < 0.8))
            .collect();
        let v: Vec<f64> = t.iter().map(|t| 0.5 + a * t).collect();
        // WHEN differentiated over +-10 ms every 10 ms
        let d = central_difference(&t, &v, 0.01, 0.01, 0.05);
        // THEN every value is the acceleration, none is made up inside the hole
        assert!(d.len() > 150, "{}", d.len());
        for (x, y) in &d {
            assert!((y - a).abs() < 1e-9, "{x}: {y}");
            assert!(!(0.5 < *x && *x < 0.8), "{x} inside the hole");
        }
    }

    #[test]
    fn series_skips_non_finite_points_and_breaks_at_gaps() {
        // GIVEN a series that joins points at most 0.1 apart
        let mut s = Series::new("s", LineKind::Truth, 0.1);
        // WHEN points come with a NaN and a gap
        s.push(0.0, 1.0);
        s.push(0.05, 2.0);
        s.push(0.1, f64::NAN);
        s.push(0.15, 3.0);
        s.push(0.5, 4.0);
        // THEN the NaN is counted, not drawn, and splits the line, as does the gap
        assert_eq!(s.non_finite, 1);
        assert_eq!(
            s.segments,
            vec![vec![(0.0, 1.0), (0.05, 2.0)], vec![(0.15, 3.0)], vec![(0.5, 4.0)]]
        );
        assert_eq!(s.y_range(), Some((1.0, 4.0)));
    }
}
