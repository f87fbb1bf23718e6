//! The banded elimination of [`crate::band`] specialised to the system of a path whose
//! interior nodes fix none of the derivatives 1-4: four unknowns and four equations per
//! interior node, each equation touching its own node and the two neighbours (4 x 12
//! blocks; `kl = ku = 7`).
//!
//! It performs, on every entry that is not a structural zero, the floating-point
//! operations of [`crate::band::BandMatrix`] (row equilibration, partial pivoting over the
//! same candidate rows with the same tie rule, the same multipliers, the same update
//! order), so the results are bit for bit those of the generic band solve. What it saves:
//! the rows are assembled just in time and eliminated in an 8 x 12 window with
//! compile-time sizes (the window holds every row and column that can be non-zero at that
//! node: the 4 rows carried from the previous node and the 4 rows of the next one), the
//! right-hand sides are eliminated alongside, and only the `U` rows, the multipliers and
//! the row exchanges are stored.
//!
//! Extra operations on structural zeros (`x - l * 0`) leave `x` unchanged: the entries
//! and the eliminated right-hand sides are never `-0` (they start at `+0` and only ever
//! have non-zero products subtracted, and `a - a` is `+0`). Where that argument does not
//! hold (the back substitution of further right-hand sides, [`BlockLu::solve_factored`],
//! whose right-hand sides may be `-0`) the row ends are tracked exactly as the band solve
//! tracks them ([`NodeRows::end`]).

/// Unknowns (and equations) per interior node.
pub(crate) const NB: usize = 4;
/// Rows of the elimination window: the node's and the next node's.
const WR: usize = 2 * NB;
/// Columns of the elimination window: the node and the next two.
pub(crate) const WC: usize = 3 * NB;

/// The factors of the system, kept for further right-hand sides.
#[derive(Clone, Debug, Default)]
pub(crate) struct BlockLu {
    /// Number of unknowns (`4 x` interior nodes).
    n: usize,
    /// Row `k = 4 b + c` of `U`, columns `4 b .. 4 b + 12` (relative).
    u: Vec<[f64; WC]>,
    /// Per row of `U`: the last (relative) column that the band solve would visit.
    uend: Vec<u8>,
    /// Per column `k = 4 b + c`: the window row exchanged with row `c`.
    piv: Vec<u8>,
    /// Per column `k = 4 b + c`: the multipliers of window rows `c + 1 .. 8`.
    lower: Vec<[f64; WR - 1]>,
    /// Per column: the largest candidate pivot (absolute), for the deferred singularity
    /// test (the tolerance needs the largest entry of the whole system).
    best: Vec<f64>,
    /// The eliminated right-hand sides, then the solution: `x[k * R + r]`.
    x: Vec<f64>,
}

/// The elimination met a pivot that is zero relative to the matrix scale (same test and
/// row as [`crate::band::SingularAt`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct SingularAt(pub usize);

/// The four rows of one node as the assembly gives them (zeroed before the call).
pub(crate) struct NodeRows<const R: usize> {
    /// Entries, at columns relative to the previous node's first unknown.
    pub a: [[f64; WC]; NB],
    /// Right-hand sides.
    pub b: [[f64; R]; NB],
    /// Per row, the row end the band assembly declares (relative, as `a`): the largest
    /// column given a non-zero coefficient, at least the row's own diagonal `NB + row`.
    pub end: [usize; NB],
}

/// The working window: 8 rows, their right-hand sides and (relative) row ends.
struct Window<const R: usize> {
    /// Entries, columns relative to the current node's first unknown.
    a: [[f64; WC]; WR],
    /// Right-hand sides, eliminated with the rows.
    b: [[f64; R]; WR],
    /// Row ends as the band solve tracks them (relative, as `a`).
    end: [usize; WR],
}

impl<const R: usize> Window<R> {
    /// An all-zero window.
    fn zeros() -> Self {
        Self {
            a: [[0.0; WC]; WR],
            b: [[0.0; R]; WR],
            end: std::array::from_fn(|c| c),
        }
    }

    /// Moves the next node's rows up (shifted by one node: their columns of the
    /// eliminated node are zero) and clears the lower half.
    fn shift(&mut self) {
        for c in 0..NB {
            let mut row = [0.0; WC];
            row[..WC - NB].copy_from_slice(&self.a[NB + c][NB..]);
            self.a[c] = row;
            self.b[c] = self.b[NB + c];
            // a row exchanged below its own diagonal may end before the shift (the band
            // solve's end is then left of the row: an empty range either way)
            self.end[c] = self.end[NB + c].saturating_sub(NB);
            self.a[NB + c] = [0.0; WC];
            self.b[NB + c] = [0.0; R];
            self.end[NB + c] = NB + c;
        }
    }
}

/// The node-by-node assembly, with the row equilibration of
/// [`crate::band::BandMatrix::equilibrate_rows`] and the largest equilibrated entry
/// (the scale of the pivot test).
struct Feed<'a, F> {
    /// Fills the rows of a node.
    assemble: F,
    /// Largest absolute entry so far.
    scale: f64,
    /// Per row so far: the equilibration factor.
    row_weight: &'a mut Vec<f64>,
}

/// The largest absolute entry of `row` (0 for an all-NaN row), as a fold of `f64::max`
/// from 0 gives it: the maximum is exact and does not depend on the order, so it is
/// taken in four independent lanes (`if v > m` ignores a NaN as `f64::max` does).
#[inline(always)]
fn max_abs(row: &[f64; WC]) -> f64 {
    let mut lanes = [0.0f64; 4];
    for chunk in row.chunks_exact(4) {
        for (l, v) in lanes.iter_mut().zip(chunk) {
            let v = v.abs();
            *l = if v > *l { v } else { *l };
        }
    }
    lanes[0].max(lanes[1]).max(lanes[2].max(lanes[3]))
}

impl<F> Feed<'_, F> {
    /// Assembles and equilibrates node `blk` into window rows `top .. top + 4`, its
    /// columns moved left by `shift` (`NB` for the first node, whose previous node has
    /// no unknowns).
    #[inline(always)]
    fn load<const R: usize>(&mut self, blk: usize, w: &mut Window<R>, top: usize, shift: usize)
    where
        F: FnMut(usize, &mut NodeRows<R>),
    {
        let mut nr = NodeRows {
            a: [[0.0; WC]; NB],
            b: [[0.0; R]; NB],
            end: [0; NB],
        };
        (self.assemble)(blk, &mut nr);
        for c in 0..NB {
            let (row, b) = (&mut nr.a[c], &mut nr.b[c]);
            let m = max_abs(row);
            let (mut weight, mut scaled_max) = (1.0, m);
            if m > 0.0 && m.is_finite() {
                let inv = 1.0 / m;
                row.iter_mut().for_each(|v| *v *= inv);
                b.iter_mut().for_each(|v| *v *= inv);
                // rounding is monotone: the largest scaled entry is the scaled largest
                (weight, scaled_max) = (inv, m * inv);
            }
            self.scale = self.scale.max(scaled_max);
            self.row_weight.push(weight);
            let mut shifted = [0.0; WC];
            shifted[..WC - shift].copy_from_slice(&row[shift..]);
            w.a[top + c] = shifted;
            w.b[top + c] = *b;
            w.end[top + c] = nr.end[c] - shift;
        }
    }
}

impl BlockLu {
    /// Assembles (through `assemble`, called once per node in order with the node index
    /// `0 .. nblk` and a zeroed [`NodeRows`]), equilibrates, factors and solves for `R`
    /// right-hand sides; the solution (the scaled unknowns) is then
    /// [`BlockLu::solution`] and the row equilibration factors are left in `row_weight`.
    pub(crate) fn factor_solve<const R: usize>(
        &mut self,
        nblk: usize,
        assemble: impl FnMut(usize, &mut NodeRows<R>),
        row_weight: &mut Vec<f64>,
    ) -> Result<(), SingularAt> {
        self.reset(nblk * NB);
        // two nodes of zero padding: the back substitution reads the columns of the next
        // two nodes (zero entries there) without a bound test
        self.x.reserve((self.n + 2 * NB) * R);
        row_weight.clear();
        row_weight.reserve(self.n);
        let mut feed = Feed {
            assemble,
            scale: 0.0,
            row_weight,
        };
        let mut w = Window::<R>::zeros();
        if nblk > 0 {
            feed.load(0, &mut w, 0, NB);
        }
        if nblk > 1 {
            feed.load(1, &mut w, NB, 0);
        }
        for blk in 0..nblk {
            self.eliminate(&mut w);
            w.shift();
            if blk + 2 < nblk {
                feed.load(blk + 2, &mut w, NB, 0);
            }
        }
        self.check(feed.scale)?;
        self.back_substitute::<R>();
        Ok(())
    }

    /// The solution of [`BlockLu::factor_solve`] (which must have succeeded): unknown
    /// `k`, right-hand side `r` at `[k * R + r]`.
    pub(crate) fn solution(&self) -> &[f64] {
        &self.x
    }

    /// Empties the factors for a system of `n` unknowns.
    fn reset(&mut self, n: usize) {
        self.n = n;
        self.u.clear();
        self.u.reserve(n);
        self.uend.clear();
        self.uend.reserve(n);
        self.piv.clear();
        self.piv.reserve(n);
        self.lower.clear();
        self.lower.reserve(n);
        self.best.clear();
        self.best.reserve(n);
        self.x.clear();
    }

    /// Eliminates the four columns of the window's node and stores its `U` rows and
    /// eliminated right-hand sides.
    fn eliminate<const R: usize>(&mut self, w: &mut Window<R>) {
        step::<0, R>(w, self);
        step::<1, R>(w, self);
        step::<2, R>(w, self);
        step::<3, R>(w, self);
        for c in 0..NB {
            self.u.push(w.a[c]);
            self.uend.push(w.end[c] as u8);
            self.x.extend_from_slice(&w.b[c]);
        }
    }

    /// The band solve's pivot test, deferred: the first column whose largest candidate
    /// is not above `1e-13` of the largest entry `scale` (all columns before it were
    /// eliminated exactly as the band solve eliminates them).
    fn check(&self, scale: f64) -> Result<(), SingularAt> {
        if !(scale > 0.0 && scale.is_finite()) {
            return Err(SingularAt(0));
        }
        let tol = scale * 1e-13;
        match self.best.iter().position(|&b| !(b > tol)) {
            Some(k) => Err(SingularAt(k)),
            None => Ok(()),
        }
    }

    /// Back substitution of the eliminated right-hand sides (in place; the columns past
    /// the last node read a zero padding, removed at the end).
    fn back_substitute<const R: usize>(&mut self) {
        let n = self.n;
        let x = &mut self.x;
        x.resize((n + 2 * NB) * R, 0.0);
        for base in (0..n).step_by(NB).rev() {
            let (u, xs) = (&self.u[base..base + NB], &mut x[base * R..(base + WC) * R]);
            back_row::<3, R>(&u[3], xs);
            back_row::<2, R>(&u[2], xs);
            back_row::<1, R>(&u[1], xs);
            back_row::<0, R>(&u[0], xs);
        }
        x.truncate(n * R);
    }

    /// Solves with the factors of [`BlockLu::factor_solve`] (which must have succeeded)
    /// for `nrhs` further right-hand sides, row-major in `b` (`b[k * nrhs + r]`).
    pub(crate) fn solve_factored(&self, b: &mut [f64], nrhs: usize) {
        assert_eq!(b.len(), self.n * nrhs);
        self.forward_factored(b, nrhs);
        self.backward_factored(b, nrhs);
    }

    /// The row exchanges and multipliers of the factorisation applied to `b`.
    fn forward_factored(&self, b: &mut [f64], nrhs: usize) {
        let n = self.n;
        for k in 0..n {
            let base = k - k % NB;
            let p = base + self.piv[k] as usize;
            if p != k {
                for r in 0..nrhs {
                    b.swap(k * nrhs + r, p * nrhs + r);
                }
            }
            let lower = &self.lower[k];
            // the band solve's further candidate rows have zero multipliers (skipped)
            for i in k + 1..(base + WR).min(n) {
                let l = lower[i - k - 1];
                if l == 0.0 {
                    continue;
                }
                for r in 0..nrhs {
                    b[i * nrhs + r] -= l * b[k * nrhs + r];
                }
            }
        }
    }

    /// Back substitution of `b` through `U`, each row to the band solve's row end.
    fn backward_factored(&self, b: &mut [f64], nrhs: usize) {
        for k in (0..self.n).rev() {
            let (base, c) = (k - k % NB, k % NB);
            let row = &self.u[k];
            let end = self.uend[k] as usize;
            let piv = row[c];
            for r in 0..nrhs {
                let mut s = b[k * nrhs + r];
                for jj in c + 1..=end {
                    s -= row[jj] * b[(base + jj) * nrhs + r];
                }
                b[k * nrhs + r] = s / piv;
            }
        }
    }
}

/// Back substitution of row `C` of a node's `U` rows `row`: `xs` holds the values of
/// the node's unknowns and those of the next two nodes (`xs[j * R + r]`, `12 R`).
#[inline(always)]
fn back_row<const C: usize, const R: usize>(row: &[f64; WC], xs: &mut [f64]) {
    assert_eq!(xs.len(), WC * R);
    let mut s: [f64; R] = std::array::from_fn(|r| xs[C * R + r]);
    for (jj, a) in row.iter().enumerate().skip(C + 1) {
        for r in 0..R {
            s[r] -= a * xs[jj * R + r];
        }
    }
    for r in 0..R {
        xs[C * R + r] = s[r] / row[C];
    }
}

/// Elimination of window column `C` (the band solve's column `k = 4 b + C`): pivot
/// search over the window rows `C..8` (the band solve's candidates below them hold
/// structural zeros in this column), exchange, and the update of the rows below.
#[inline(always)]
fn step<const C: usize, const R: usize>(w: &mut Window<R>, lu: &mut BlockLu) {
    let mut p = C;
    let mut best = w.a[C][C].abs();
    for i in C + 1..WR {
        let v = w.a[i][C].abs();
        if v > best {
            best = v;
            p = i;
        }
    }
    lu.best.push(best);
    lu.piv.push(p as u8);
    if p != C {
        w.a.swap(C, p);
        w.b.swap(C, p);
        w.end.swap(C, p);
    }
    let piv = w.a[C][C];
    let (pivot_row, pivot_b, pend) = (w.a[C], w.b[C], w.end[C]);
    let mut lower = [0.0; WR - 1];
    for i in C + 1..WR {
        let l = w.a[i][C] / piv;
        lower[i - C - 1] = l;
        if l == 0.0 {
            continue;
        }
        let row = &mut w.a[i];
        row[C] = 0.0;
        for j in C + 1..WC {
            row[j] -= l * pivot_row[j];
        }
        for r in 0..R {
            w.b[i][r] -= l * pivot_b[r];
        }
        w.end[i] = w.end[i].max(pend);
    }
    lu.lower.push(lower);
}
