//! Closed-form coefficients for given segment times (Sec. IV), in time linear in the
//! number of segments.
//!
//! ## Formulation
//! Every segment is written in its Hermite form (see [`crate::poly`]): ten boundary values
//! (position and derivatives 1-4 at both ends) in the segment's own normalised time. Shared
//! node values make position and derivatives 1-4 continuous by construction, so the only
//! unknowns are the derivatives 1-4 that are not fixed at interior nodes, and the only
//! equations are the continuity of derivatives 5-8 there. With `n - 2` interior nodes and
//! nothing fixed this is the paper's `8 (n - 2)` continuity conditions (4 of them are met
//! by construction, 4 solved), plus the 5 + 5 end conditions met by construction.
//!
//! ## Fixed derivatives at an interior node
//! Fixing `k` of the derivatives 1-4 at a node removes `k` unknowns there and, as Sec. IV
//! says, drops `k` continuity conditions. Which ones matters: for fixed derivative `m` we
//! drop the highest remaining continuity order `p` in 5..=8 with `p + m` odd (so 8 for a
//! fixed velocity or jerk, 7 for a fixed acceleration or snap). The parity rule is not a
//! taste: with equal segment times on both sides, continuity of order `p` involves only
//! the node unknowns `m'` with `p + m'` odd, so dropping the plain highest order (8) when
//! the acceleration is fixed leaves orders 5 and 7 both acting on the snap alone, and the
//! system is singular (and ill-conditioned for nearly equal times). Among the admissible
//! orders the highest is dropped, which keeps the low derivatives the vehicle feels
//! continuous: attitude follows the acceleration, body rates the jerk, motor moments the
//! snap. With one fixed derivative the path stays C^6 or C^7 at that node.
//!
//! ## Linear cost
//! Unknowns are ordered node by node (at most 4 per node) and each equation involves only
//! its own node and the two neighbours, so the system is banded with `kl, ku <= 7`. It is
//! solved by banded elimination with partial pivoting ([`crate::band`]) for all axes at
//! once; each unknown is scaled by the node's local time scale and each row is
//! equilibrated, so the entries stay of order one. When no interior node fixes any of
//! derivatives 1-4 (the common case) the same elimination runs specialised to that
//! structure, 4 x 12 blocks node by node (the private module `block`), with the same
//! results bit for bit.
//!
//! ## Speed without changing a bit
//! The plans feed reference recordings that are replayed bit for bit, so the fast path
//! performs exactly the floating-point operations of the straightforward assembly and
//! elimination, in the same order (`solve_reference`, kept as a test oracle, is compared
//! bit for bit on random missions): the powers `t^m`, `h^m` are tabulated once per node
//! (multiplied out as `powi` computes them), unknowns are numbered by table instead of by
//! search, the elimination and the back substitution stop at each row's last
//! structurally non-zero column (skipping `x - l * 0`), the four axes share one
//! factorisation and are substituted together, the structural zeros of the Hermite
//! matrix `H` are skipped, and the factor storage is reused between solves on a thread.
//! The specialised elimination for free interior nodes (`block`) is compared bit for bit
//! with the generic band elimination, on the node values, the coefficients and the
//! sensitivities. The factors are kept ([`System`]) so that the sensitivities of the
//! node values to the segment times come from further substitutions
//! ([`System::value_sensitivity`], implicit differentiation). Neighbouring durations that
//! differ by more than about a hundredfold still make the 8th-order conditions
//! numerically singular (they scale as the ratio to the 8th power); that is reported as
//! [`SolveFailure::Singular`], never a NaN.

use crate::band::{BandMatrix, BandStorage};
use crate::block::{BlockLu, NodeRows, SingularAt, NB, WC};
use crate::poly::{basis, NCOEF};

/// Fixed-derivative bits of one node: bit `m - 1` set when derivative `m` (1..=4) is fixed.
pub type FixedMask = u8;
/// All four derivatives fixed (the end nodes).
pub const ALL_FIXED: FixedMask = 0b1111;

/// Why [`solve_axes`] failed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SolveFailure {
    /// The elimination met a zero pivot at the equations of this interior node.
    Singular {
        /// Node index.
        node: usize,
    },
    /// A coefficient came out NaN or infinite (overflow of extreme inputs).
    NotFinite,
}

/// Continuity orders (5..=8) kept at a node with fixed-derivative bits `mask`, in
/// increasing order (see the module docs for the rule). Returns (orders, count).
pub fn kept_orders(mask: FixedMask) -> ([usize; 4], usize) {
    let mut keep = [true; 4]; // orders 5, 6, 7, 8
    for m in 1..=4usize {
        if mask & (1 << (m - 1)) != 0 {
            if let Some(p) = (5..=8usize).rev().find(|&p| keep[p - 5] && (p + m) % 2 == 1) {
                keep[p - 5] = false;
            } else if let Some(p) = (5..=8usize).rev().find(|&p| keep[p - 5]) {
                keep[p - 5] = false;
            }
        }
    }
    let mut out = [0usize; 4];
    let mut n = 0;
    for p in 5..=8 {
        if keep[p - 5] {
            out[n] = p;
            n += 1;
        }
    }
    (out, n)
}

/// Solves one group of axes that share a fixed-derivative structure.
///
/// * `times`: segment durations, s (all > 0, checked by the caller);
/// * `mask`: per node, which derivatives 1-4 are fixed (end nodes must be [`ALL_FIXED`]);
/// * `known`: per node, per derivative 0..=4, per axis: `known[(node * 5 + m) * nrhs + axis]`,
///   the value (SI) wherever fixed (position always);
/// * `nrhs`: number of axes.
///
/// Returns per segment, per axis, the 10 monomial coefficients in normalised time:
/// `out[(seg * nrhs + axis)]`.
pub fn solve_axes(
    times: &[f64],
    mask: &[FixedMask],
    known: &[f64],
    nrhs: usize,
) -> Result<Vec<[f64; NCOEF]>, SolveFailure> {
    let sys = System::new(times, mask, known, nrhs)?;
    let out = sys.coefficients();
    sys.recycle();
    out
}

/// [`solve_axes`] with each segment's coefficients handed to `each` (as
/// [`System::coefficients_each`]) instead of collected.
pub fn solve_axes_each(
    times: &[f64],
    mask: &[FixedMask],
    known: &[f64],
    nrhs: usize,
    each: impl FnMut(usize, &[[f64; NCOEF]]),
) -> Result<(), SolveFailure> {
    let sys = System::new(times, mask, known, nrhs)?;
    let out = sys.coefficients_each(each);
    sys.recycle();
    out
}

thread_local! {
    /// Factor storage kept between solves on this thread (see [`BandMatrix::zeros_in`]).
    static STORAGE: std::cell::RefCell<Storage> = std::cell::RefCell::new(Storage::default());
}

/// The reusable heap storage of both eliminations.
#[derive(Default)]
struct Storage {
    /// Of the generic band elimination.
    band: BandStorage,
    /// Of the specialised elimination.
    block: BlockLu,
    /// The arrays of the last [`System`] recycled.
    arrays: Arrays,
}

/// The heap arrays of a [`System`], kept between solves:
/// a solve then allocates nothing but its result, so large paths do not fault fresh
/// pages in on every call.
#[derive(Default)]
struct Arrays {
    /// Segment durations, s.
    times: Vec<f64>,
    /// Fixed-derivative bits per node, as given.
    mask: Vec<FixedMask>,
    /// `times[s]` to the powers 0..=4 (as `powi` computes them), at `tpow[s * 5 + m]`.
    tpow: Vec<f64>,
    /// Node time scale `h_j` (s) to the powers 0..=4, at `spow[j * 5 + m]`.
    spow: Vec<f64>,
    /// Per node, the first unknown (and row) of the node.
    col_start: Vec<usize>,
    /// Node values (SI), `values[(node * 5 + m) * nrhs + axis]`, solved where unknown.
    values: Vec<f64>,
    /// Per row: the equilibration factor (the row's weight relative to the physical
    /// continuity residual is this times `h^k`).
    row_weight: Vec<f64>,
}

/// `x^1 .. x^4` as `powi` computes them (binary powering: `x^3 = x * x^2`,
/// `x^4 = (x^2)^2`), at `[1..5]`; `[0]` is 1.
#[inline(always)]
fn powers4(x: f64) -> [f64; 5] {
    let x2 = x * x;
    [1.0, x, x2, x * x2, x2 * x2]
}

/// `x^5 .. x^8` as `powi` computes them (binary powering), at `[0..4]`.
#[inline(always)]
fn powers5to8(x: f64) -> [f64; 4] {
    let x2 = x * x;
    let x4 = x2 * x2;
    [x * x4, x2 * x4, (x * x2) * x4, x4 * x4]
}

/// The factors of a [`System`].
enum Factors {
    /// No unknown.
    None,
    /// Generic band elimination (some interior derivative fixed).
    Band(BandMatrix),
    /// Four unknowns at every interior node ([`crate::block`]).
    Block(BlockLu),
}

/// The assembled and factored system of one group of axes, with the solved node values:
/// what [`solve_axes`] computes, kept for further right-hand sides (sensitivities).
pub struct System {
    /// Number of axes (right-hand sides).
    nrhs: usize,
    /// The durations, scales, values and row weights (heap storage kept between solves).
    a: Arrays,
    /// Factors of the equilibrated system.
    factors: Factors,
}

impl System {
    /// Assembles, factors and solves (see [`solve_axes`] for the arguments).
    pub fn new(times: &[f64], mask: &[FixedMask], known: &[f64], nrhs: usize) -> Result<Self, SolveFailure> {
        Self::solved(times, mask, known, nrhs, true)
    }

    /// [`System::new`] through the generic band elimination whatever the structure: the
    /// oracle of the specialised one.
    #[cfg(test)]
    pub(crate) fn new_band(
        times: &[f64],
        mask: &[FixedMask],
        known: &[f64],
        nrhs: usize,
    ) -> Result<Self, SolveFailure> {
        Self::solved(times, mask, known, nrhs, false)
    }

    /// [`System::new`], with the specialised elimination where it applies if `block`.
    fn solved(
        times: &[f64],
        mask: &[FixedMask],
        known: &[f64],
        nrhs: usize,
        block: bool,
    ) -> Result<Self, SolveFailure> {
        let mut sys = Self::unsolved(times, mask, known, nrhs);
        let nnode = times.len() + 1;
        if sys.a.col_start[nnode] == 0 {
            return Ok(sys);
        }
        let all_free = mask[1..nnode - 1].iter().all(|&m| m & ALL_FIXED == 0);
        let res = match nrhs {
            1 if block && all_free => sys.solve_block::<1>(known),
            3 if block && all_free => sys.solve_block::<3>(known),
            4 if block && all_free => sys.solve_block::<4>(known),
            _ => sys.solve_band(known),
        };
        res.map_err(|k| {
            let cs = &sys.a.col_start;
            let node = (1..nnode).find(|&j| cs[j + 1] > k).unwrap_or(1);
            SolveFailure::Singular { node }
        })?;
        Ok(sys)
    }

    /// The system before the elimination: the unknown numbering, the node time scales
    /// and the powers of scales and durations (as `powi` gives them: the results are bit
    /// for bit those of the straightforward assembly), the known values.
    fn unsolved(times: &[f64], mask: &[FixedMask], known: &[f64], nrhs: usize) -> Self {
        let nseg = times.len();
        let nnode = nseg + 1;
        debug_assert_eq!(mask.len(), nnode);
        debug_assert_eq!(known.len(), nnode * 5 * nrhs);
        let mut a = STORAGE.with(|s| std::mem::take(&mut s.borrow_mut().arrays));
        a.col_start.clear();
        a.col_start.push(0usize);
        a.spow.clear();
        for j in 0..nnode {
            let interior = j > 0 && j < nnode - 1;
            let free = if interior {
                4 - (mask[j] & ALL_FIXED).count_ones() as usize
            } else {
                0
            };
            a.col_start.push(a.col_start[j] + free);
            let h = if interior {
                0.5 * (times[j - 1] + times[j])
            } else {
                1.0
            };
            let mut p = powers4(h);
            p[0] = h; // the scale itself (m = 0 is never a power used below)
            a.spow.extend_from_slice(&p);
        }
        a.tpow.clear();
        for &t in times {
            a.tpow.extend_from_slice(&powers4(t));
        }
        let refill = |v: &mut Vec<_>, from: &[_]| {
            v.clear();
            v.extend_from_slice(from);
        };
        refill(&mut a.times, times);
        a.mask.clear();
        a.mask.extend_from_slice(mask);
        refill(&mut a.values, known);
        a.row_weight.clear();
        Self {
            nrhs,
            a,
            factors: Factors::None,
        }
    }

    /// Column of derivative `m` (1..=4) of node `j`, if it is an unknown.
    #[inline]
    fn col(&self, j: usize, m: usize) -> Option<usize> {
        let nnode = self.a.times.len() + 1;
        if j == 0 || j + 1 == nnode || self.a.mask[j] & (1 << (m - 1)) != 0 {
            return None;
        }
        let below = (self.a.mask[j] & ((1u8 << (m - 1)) - 1)).count_ones() as usize;
        Some(self.a.col_start[j] + (m - 1) - below)
    }

    /// Every interior node has four unknowns: the specialised elimination
    /// ([`crate::block`]) on the rows of [`BlockAssembly`]. Returns the singular row.
    fn solve_block<const R: usize>(&mut self, known: &[f64]) -> Result<(), usize> {
        debug_assert_eq!(self.nrhs, R);
        let nnode = self.a.times.len() + 1;
        let asm = BlockAssembly {
            times: &self.a.times,
            tpow: &self.a.tpow,
            spow: &self.a.spow,
            known,
        };
        let mut lu = STORAGE.with(|s| std::mem::take(&mut s.borrow_mut().block));
        let assemble = |blk: usize, rows: &mut NodeRows<R>| asm.node(blk + 1, rows);
        let res = lu.factor_solve::<R>(nnode - 2, assemble, &mut self.a.row_weight);
        if let Err(SingularAt(k)) = res {
            STORAGE.with(|s| s.borrow_mut().block = lu);
            return Err(k);
        }
        let x = lu.solution();
        for j in 1..nnode - 1 {
            for m in 1..=4 {
                let k = (j - 1) * NB + m - 1;
                let xs = &x[k * R..(k + 1) * R];
                let v = &mut self.a.values[(j * 5 + m) * R..(j * 5 + m + 1) * R];
                for (v, x) in v.iter_mut().zip(xs) {
                    *v = x / self.a.spow[j * 5 + m];
                }
            }
        }
        self.factors = Factors::Block(lu);
        Ok(())
    }

    /// Some interior derivative fixed: the generic band elimination ([`crate::band`]).
    /// Returns the singular row.
    fn solve_band(&mut self, known: &[f64]) -> Result<(), usize> {
        let nrhs = self.nrhs;
        let nnode = self.a.times.len() + 1;
        let b = basis();
        let cs = &self.a.col_start;
        let nunk = cs[nnode];
        // Bandwidths from the structure: rows of node j touch columns of nodes j-1..=j+1.
        let (mut kl, mut ku) = (0usize, 0usize);
        for j in 1..nnode - 1 {
            let (r0, r1) = (cs[j], cs[j + 1]);
            if r0 == r1 {
                continue;
            }
            let c0 = cs[j - 1];
            let c1 = cs[j + 2].max(c0 + 1) - 1;
            kl = kl.max(r1 - 1 - c0.min(r1 - 1));
            ku = ku.max(c1.saturating_sub(r0));
        }
        let storage = STORAGE.with(|s| std::mem::take(&mut s.borrow_mut().band));
        let mut a = BandMatrix::zeros_in(nunk, kl, ku, storage);
        let mut rhs = vec![0.0; nunk * nrhs];
        let times = &self.a.times;
        for j in 1..nnode - 1 {
            let (orders, nkeep) = kept_orders(self.a.mask[j]);
            debug_assert_eq!(nkeep, cs[j + 1] - cs[j]);
            let (tl, tr, h) = (times[j - 1], times[j], self.a.spow[j * 5]);
            for (row_in_node, &k) in orders[..nkeep].iter().enumerate() {
                let row = cs[j] + row_in_node;
                let (gl, gr) = (&b.g1[k - 5], &b.g0[k - 5]);
                let wl = powers5to8(h / tl)[k - 5];
                let wr = -powers5to8(h / tr)[k - 5];
                // contributions: (segment weight, G row, segment, left node, right node)
                for (w, g, seg, nl, nr) in [(wl, gl, j - 1, j - 1, j), (wr, gr, j, j, j + 1)] {
                    let tp = &self.a.tpow[seg * 5..seg * 5 + 5];
                    let mut last = row;
                    for v in 0..NCOEF {
                        let (node, m) = if v < 5 { (nl, v) } else { (nr, v - 5) };
                        let coef = w * g[v] * tp[m];
                        if coef == 0.0 {
                            continue;
                        }
                        match if m == 0 { None } else { self.col(node, m) } {
                            Some(c) => {
                                // within the band by construction of kl, ku above
                                a.add_in_band(row, c, coef / self.a.spow[node * 5 + m]);
                                last = last.max(c);
                            }
                            None => {
                                let kn = &known[(node * 5 + m) * nrhs..(node * 5 + m + 1) * nrhs];
                                for (r, k) in rhs[row * nrhs..(row + 1) * nrhs].iter_mut().zip(kn) {
                                    *r -= coef * k;
                                }
                            }
                        }
                    }
                    a.extend_row_end(row, last);
                }
            }
        }
        // Rows of nodes with very uneven neighbouring durations differ in scale by
        // (h / T)^8; equilibrate so the pivot test is relative to each row.
        self.a.row_weight = a.equilibrate_rows(&mut rhs, nrhs);
        if let Err(e) = a.solve_in_place(&mut rhs, nrhs) {
            STORAGE.with(|s| s.borrow_mut().band = a.into_storage());
            return Err(e.0);
        }
        for j in 1..nnode - 1 {
            for m in 1..=4 {
                if let Some(c) = self.col(j, m) {
                    for ax in 0..nrhs {
                        self.a.values[(j * 5 + m) * nrhs + ax] = rhs[c * nrhs + ax] / self.a.spow[j * 5 + m];
                    }
                }
            }
        }
        self.factors = Factors::Band(a);
        Ok(())
    }

    /// Whether the specialised elimination ([`crate::block`]) solved the system.
    #[cfg(test)]
    pub(crate) fn is_block(&self) -> bool {
        matches!(self.factors, Factors::Block(_))
    }

    /// Returns the factor storage to this thread's pool for the next solve.
    pub fn recycle(self) {
        STORAGE.with(|s| {
            let mut s = s.borrow_mut();
            s.arrays = self.a;
            match self.factors {
                Factors::None => {}
                Factors::Band(band) => s.band = band.into_storage(),
                Factors::Block(lu) => s.block = lu,
            }
        });
    }

    /// Node values (SI), `[(node * 5 + m) * nrhs + axis]`: position and derivatives 1-4.
    pub fn values(&self) -> &[f64] {
        &self.a.values
    }

    /// Number of axes (right-hand sides).
    pub fn axes(&self) -> usize {
        self.nrhs
    }

    /// Sensitivity of the node values to the log-duration of segment `seg`:
    /// `out[(node * 5 + m) * nrhs + axis] = d value / d ln t_seg` (SI per unit of
    /// `ln t`; zero where the value is fixed), by implicit differentiation of the
    /// continuity conditions `R(v, t) = 0`: `dR/dv dv = -dR/dln t_seg`, solved with the
    /// factors already computed (no new elimination, `O(n)`). Only the rows of the two
    /// nodes of `seg` depend on `t_seg`.
    pub fn value_sensitivity(&self, seg: usize, out: &mut Vec<f64>) {
        let nrhs = self.nrhs;
        let nnode = self.a.times.len() + 1;
        out.clear();
        out.resize(nnode * 5 * nrhs, 0.0);
        if let Factors::None = self.factors {
            return;
        }
        let b = basis();
        let nunk = self.a.col_start[nnode];
        let mut rhs = vec![0.0; nunk * nrhs];
        let t = self.a.times[seg];
        // rows of node `seg` (segment on its right: G0 forms, sign -) and of node `seg + 1`
        // (segment on its left: G1 forms, sign +)
        for (node, sign, g) in [(seg, -1.0, &b.g0), (seg + 1, 1.0, &b.g1)] {
            let (orders, _) = kept_orders(self.a.mask[node]);
            for row in self.a.col_start[node]..self.a.col_start[node + 1] {
                let k = orders[row - self.a.col_start[node]];
                let tk = t.powi(k as i32);
                let weight = self.a.row_weight[row] * self.a.spow[node * 5].powi(k as i32);
                let gk = &g[k - 5];
                for ax in 0..nrhs {
                    // d/dln t of sum_v G[v] t^(m_v - k) value_v = sum_v G[v] (m_v - k) t^(m_v - k) value_v
                    let mut acc = 0.0;
                    for v in 0..NCOEF {
                        let (nd, m) = if v < 5 { (seg, v) } else { (seg + 1, v - 5) };
                        let val = self.a.values[(nd * 5 + m) * nrhs + ax];
                        acc += gk[v] * (m as f64 - k as f64) * self.a.tpow[seg * 5 + m] / tk * val;
                    }
                    rhs[row * nrhs + ax] = -weight * sign * acc;
                }
            }
        }
        match &self.factors {
            Factors::None => {}
            Factors::Band(band) => band.solve_factored(&mut rhs, nrhs),
            Factors::Block(lu) => lu.solve_factored(&mut rhs, nrhs),
        }
        for j in 1..nnode - 1 {
            for m in 1..=4 {
                if let Some(c) = self.col(j, m) {
                    for ax in 0..nrhs {
                        out[(j * 5 + m) * nrhs + ax] = rhs[c * nrhs + ax] / self.a.spow[j * 5 + m];
                    }
                }
            }
        }
    }

    /// Per segment, per axis, the 10 monomial coefficients in normalised time.
    pub fn coefficients(&self) -> Result<Vec<[f64; NCOEF]>, SolveFailure> {
        let mut out = Vec::with_capacity(self.a.times.len() * self.nrhs);
        self.coefficients_each(|_, c| out.extend_from_slice(c))?;
        Ok(out)
    }

    /// [`System::coefficients`] handed to `each` one segment at a time, in order: the
    /// segment's index and its axes' coefficients (`NotFinite` is known only at the end).
    pub fn coefficients_each(
        &self,
        mut each: impl FnMut(usize, &[[f64; NCOEF]]),
    ) -> Result<(), SolveFailure> {
        let nrhs = self.nrhs;
        let mut c = [[0.0; NCOEF]; 4];
        let mut wide = vec![[0.0; NCOEF]; if nrhs > 4 { nrhs } else { 0 }];
        let mut finite = true;
        for (s, &t) in self.a.times.iter().enumerate() {
            let v = &self.a.values[s * 5 * nrhs..(s + 2) * 5 * nrhs];
            let c = if nrhs > 4 { &mut wide[..] } else { &mut c[..nrhs] };
            finite &= match nrhs {
                1 => segment_coefficients::<1>(t, v, 0, nrhs, c),
                3 => segment_coefficients::<3>(t, v, 0, nrhs, c),
                4 => segment_coefficients::<4>(t, v, 0, nrhs, c),
                _ => (0..nrhs).fold(true, |f, ax| {
                    f & segment_coefficients::<1>(t, v, ax, nrhs, &mut c[ax..])
                }),
            };
            each(s, c);
        }
        if finite {
            Ok(())
        } else {
            Err(SolveFailure::NotFinite)
        }
    }
}

/// The coefficients of one segment of duration `t` for axes `ax0 .. ax0 + R` (at
/// `out[0 .. R]`) from the values of its two nodes, `v[(node * 5 + m) * nrhs + axis]`
/// (`node` 0 and 1); whether all came out finite. The axes are computed side by side,
/// each with the operations of one axis alone.
#[inline(always)]
fn segment_coefficients<const R: usize>(
    t: f64,
    v: &[f64],
    ax0: usize,
    nrhs: usize,
    out: &mut [[f64; NCOEF]],
) -> bool {
    let (b, sparse) = (basis(), sparse_h());
    let mut nu = [[0.0; R]; NCOEF];
    let mut tp = 1.0;
    for m in 0..5 {
        for ax in 0..R {
            nu[m][ax] = tp * v[m * nrhs + ax0 + ax];
            nu[5 + m][ax] = tp * v[(5 + m) * nrhs + ax0 + ax];
        }
        tp *= t;
    }
    let mut finite = true;
    for r in 0..NCOEF {
        // the structural zeros of H skipped: `acc + 0 * nu` is `acc`
        let mut acc = [0.0; R];
        for &vi in &sparse.rows[r][..sparse.len[r]] {
            let h = b.h[r][vi];
            for ax in 0..R {
                acc[ax] += h * nu[vi][ax];
            }
        }
        for ax in 0..R {
            out[ax][r] = acc[ax];
            finite &= acc[ax].is_finite();
        }
    }
    finite
}

/// The rows of the interior nodes for [`BlockLu`] (every interior node with four
/// unknowns): the assembly of [`System::solve_band`] for that structure, with the same
/// products, the same skipped zero coefficients and the same order of accumulation.
struct BlockAssembly<'a> {
    /// Segment durations, s.
    times: &'a [f64],
    /// Powers of the durations, as `System::tpow`.
    tpow: &'a [f64],
    /// Node time scales and their powers, as `System::spow`.
    spow: &'a [f64],
    /// Known values, as for [`solve_axes`].
    known: &'a [f64],
}

impl BlockAssembly<'_> {
    /// The four rows (continuity of derivatives 5..=8) of interior node `j`.
    fn node<const R: usize>(&self, j: usize, rows: &mut NodeRows<R>) {
        let b = basis();
        let h = self.spow[j * 5];
        let (wl, wr) = (powers5to8(h / self.times[j - 1]), powers5to8(h / self.times[j]));
        let tpl = &self.tpow[(j - 1) * 5..j * 5];
        let tpr = &self.tpow[j * 5..(j + 1) * 5];
        let kn = |node: usize, m: usize| &self.known[(node * 5 + m) * R..(node * 5 + m + 1) * R];
        let sp = |node: usize| &self.spow[node * 5..node * 5 + 5];
        let (first, last) = (j == 1, j + 1 == self.times.len());
        for r in 0..NB {
            // the coefficients of the left and the right segment's ten boundary values
            let cl: [f64; NCOEF] = std::array::from_fn(|v| wl[r] * b.g1[r][v] * tpl[v % 5]);
            let cr: [f64; NCOEF] = std::array::from_fn(|v| -wr[r] * b.g0[r][v] * tpr[v % 5]);
            // known values, in the order of the band assembly
            let rhs = &mut rows.b[r];
            sub(rhs, cl[0], kn(j - 1, 0));
            if first {
                (1..5).for_each(|m| sub(rhs, cl[m], kn(j - 1, m)));
            }
            sub(rhs, cl[5], kn(j, 0));
            sub(rhs, cr[0], kn(j, 0));
            sub(rhs, cr[5], kn(j + 1, 0));
            if last {
                (1..5).for_each(|m| sub(rhs, cr[5 + m], kn(j + 1, m)));
            }
            // unknowns: node j - 1 (columns 0..4), j (4..8), j + 1 (8..12)
            let (row, end) = (&mut rows.a[r], &mut rows.end[r]);
            *end = NB + r;
            if !first {
                add_columns(row, end, 0, &cl[1..5], sp(j - 1));
            }
            add_columns(row, end, NB, &cl[6..], sp(j));
            add_columns(row, end, NB, &cr[1..5], sp(j));
            if !last {
                add_columns(row, end, 2 * NB, &cr[6..], sp(j + 1));
            }
        }
    }
}

/// Subtracts `coef` times the known values `k` from the right-hand sides (nothing for a
/// zero coefficient, as the band assembly).
#[inline(always)]
fn sub<const R: usize>(rhs: &mut [f64; R], coef: f64, k: &[f64]) {
    if coef != 0.0 {
        for (r, k) in rhs.iter_mut().zip(k) {
            *r -= coef * k;
        }
    }
}

/// Adds the coefficients `coef` of derivatives 1..=4 of a node (divided by the node's
/// scale powers `sp[1..5]`) to columns `c0 .. c0 + 4`, and extends the row end `end`
/// to the last column given a non-zero coefficient. A zero coefficient adds `+0` where
/// the band assembly adds nothing: the same, as no entry is `-0`.
#[inline(always)]
fn add_columns(row: &mut [f64; WC], end: &mut usize, c0: usize, coef: &[f64], sp: &[f64]) {
    for i in 0..NB {
        let nz = coef[i] != 0.0;
        row[c0 + i] += if nz { coef[i] / sp[1 + i] } else { 0.0 };
        if nz {
            *end = (*end).max(c0 + i);
        }
    }
}

/// The non-zero columns of each row of `H`, in increasing order.
struct SparseH {
    rows: [[usize; NCOEF]; NCOEF],
    len: [usize; NCOEF],
}

fn sparse_h() -> &'static SparseH {
    static S: std::sync::OnceLock<SparseH> = std::sync::OnceLock::new();
    S.get_or_init(|| {
        let b = basis();
        let mut rows = [[0; NCOEF]; NCOEF];
        let mut len = [0; NCOEF];
        for r in 0..NCOEF {
            for v in 0..NCOEF {
                if b.h[r][v] != 0.0 {
                    rows[r][len[r]] = v;
                    len[r] += 1;
                }
            }
        }
        SparseH { rows, len }
    })
}
