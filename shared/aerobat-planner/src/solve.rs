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
//! equilibrated, so the entries stay of order one.
//!
//! ## Speed without changing a bit
//! The plans feed reference recordings that are replayed bit for bit, so the fast path
//! performs exactly the floating-point operations of the straightforward assembly and
//! elimination, in the same order (`solve_reference`, kept as a test oracle, is compared
//! bit for bit on random missions): the powers `t^m`, `h^m` are tabulated once per node
//! (with the same `powi`), unknowns are numbered by table instead of by search, the
//! elimination and the back substitution stop at each row's last structurally non-zero
//! column (skipping `x - l * 0`), the four axes share one factorisation and are
//! substituted together, the structural zeros of the Hermite matrix `H` are skipped, and
//! the band storage is reused between solves on a thread. The factors are kept
//! ([`System`]) so that the sensitivities of the node values to the segment times come
//! from further substitutions ([`System::value_sensitivity`], implicit differentiation). Neighbouring durations that differ by
//! more than about a hundredfold still make the 8th-order conditions numerically
//! singular (they scale as the ratio to the 8th power); that is reported as
//! [`SolveFailure::Singular`], never a NaN.

use crate::band::{BandMatrix, BandStorage};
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

thread_local! {
    /// Band storage kept between solves on this thread (see [`BandMatrix::zeros_in`]).
    static BAND_STORAGE: std::cell::RefCell<BandStorage> = std::cell::RefCell::new(BandStorage::default());
}

/// The assembled and factored system of one group of axes, with the solved node values:
/// what [`solve_axes`] computes, kept for further right-hand sides (sensitivities).
pub struct System {
    nrhs: usize,
    times: Vec<f64>,
    /// `times[s].powi(m)`, `m` in 0..=4, at `tpow[s * 5 + m]`.
    tpow: Vec<f64>,
    /// Node time scale `h_j` (s) to the powers 0..=4, at `spow[j * 5 + m]`.
    spow: Vec<f64>,
    /// Unknown (column) of derivative `m` (1..=4) of node `j`, at `col[j * 5 + m]`.
    col: Vec<Option<usize>>,
    /// Per node, the first unknown (and row) of the node.
    col_start: Vec<usize>,
    /// Node values (SI), `values[(node * 5 + m) * nrhs + axis]`, solved where unknown.
    values: Vec<f64>,
    /// Factors of the equilibrated system; `None` when there is no unknown.
    band: Option<BandMatrix>,
    /// Per row: the equilibration factor (the row's weight relative to the physical
    /// continuity residual is this times `h^k`).
    row_weight: Vec<f64>,
    /// Per row: (node, continuity order `k`).
    row_of: Vec<(usize, usize)>,
}

impl System {
    /// Assembles, factors and solves (see [`solve_axes`] for the arguments).
    pub fn new(times: &[f64], mask: &[FixedMask], known: &[f64], nrhs: usize) -> Result<Self, SolveFailure> {
        let nseg = times.len();
        let nnode = nseg + 1;
        debug_assert_eq!(mask.len(), nnode);
        debug_assert_eq!(known.len(), nnode * 5 * nrhs);
        let b = basis();

        // Unknown numbering and node time scales (and their powers: `powi` as before, so
        // that the results are bit for bit those of the straightforward assembly).
        let mut col_start = vec![0usize; nnode + 1];
        let mut spow = vec![1.0f64; nnode * 5];
        let mut col = vec![None; nnode * 5];
        for j in 0..nnode {
            let interior = j > 0 && j < nnode - 1;
            let free = if interior {
                4 - (mask[j] & ALL_FIXED).count_ones() as usize
            } else {
                0
            };
            col_start[j + 1] = col_start[j] + free;
            let h = if interior {
                0.5 * (times[j - 1] + times[j])
            } else {
                1.0
            };
            for m in 1..=4 {
                spow[j * 5 + m] = h.powi(m as i32);
                if interior && mask[j] & (1 << (m - 1)) == 0 {
                    let below = (mask[j] & ((1u8 << (m - 1)) - 1)).count_ones() as usize;
                    col[j * 5 + m] = Some(col_start[j] + (m - 1) - below);
                }
            }
            spow[j * 5] = h; // the scale itself (m = 0 is never a power used below)
        }
        let mut tpow = vec![1.0f64; nseg * 5];
        for (s, t) in times.iter().enumerate() {
            for m in 1..5 {
                tpow[s * 5 + m] = t.powi(m as i32);
            }
        }
        let nunk = col_start[nnode];
        let mut values = known.to_vec();
        let mut sys = Self {
            nrhs,
            times: times.to_vec(),
            tpow,
            spow,
            col,
            col_start,
            values: Vec::new(),
            band: None,
            row_weight: Vec::new(),
            row_of: Vec::new(),
        };
        if nunk > 0 {
            let cs = &sys.col_start;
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
            let storage = BAND_STORAGE.with(|b| std::mem::take(&mut *b.borrow_mut()));
            let mut a = BandMatrix::zeros_in(nunk, kl, ku, storage);
            let mut rhs = vec![0.0; nunk * nrhs];
            let mut row_of = vec![(0, 0); nunk];
            for j in 1..nnode - 1 {
                let (orders, nkeep) = kept_orders(mask[j]);
                debug_assert_eq!(nkeep, cs[j + 1] - cs[j]);
                let (tl, tr, h) = (times[j - 1], times[j], sys.spow[j * 5]);
                for (row_in_node, &k) in orders[..nkeep].iter().enumerate() {
                    let row = cs[j] + row_in_node;
                    let (gl, gr) = (&b.g1[k - 5], &b.g0[k - 5]);
                    let wl = (h / tl).powi(k as i32);
                    let wr = -(h / tr).powi(k as i32);
                    row_of[row] = (j, k);
                    // contributions: (segment weight, G row, segment, left node, right node)
                    for (w, g, seg, nl, nr) in [(wl, gl, j - 1, j - 1, j), (wr, gr, j, j, j + 1)] {
                        let tp = &sys.tpow[seg * 5..seg * 5 + 5];
                        let mut last = row;
                        for v in 0..NCOEF {
                            let (node, m) = if v < 5 { (nl, v) } else { (nr, v - 5) };
                            let coef = w * g[v] * tp[m];
                            if coef == 0.0 {
                                continue;
                            }
                            match sys.col[node * 5 + m] {
                                Some(c) => {
                                    // within the band by construction of kl, ku above
                                    a.add_in_band(row, c, coef / sys.spow[node * 5 + m]);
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
            let row_weight = a.equilibrate_rows(&mut rhs, nrhs);
            a.solve_in_place(&mut rhs, nrhs).map_err(|e| {
                let node = (1..nnode).find(|&j| cs[j + 1] > e.0).unwrap_or(1);
                SolveFailure::Singular { node }
            })?;
            for j in 1..nnode - 1 {
                for m in 1..=4 {
                    if let Some(c) = sys.col[j * 5 + m] {
                        for ax in 0..nrhs {
                            values[(j * 5 + m) * nrhs + ax] = rhs[c * nrhs + ax] / sys.spow[j * 5 + m];
                        }
                    }
                }
            }
            sys.band = Some(a);
            sys.row_weight = row_weight;
            sys.row_of = row_of;
        }
        sys.values = values;
        Ok(sys)
    }

    /// Returns the band storage to this thread's pool for the next solve.
    pub fn recycle(self) {
        if let Some(band) = self.band {
            let storage = band.into_storage();
            BAND_STORAGE.with(|b| *b.borrow_mut() = storage);
        }
    }

    /// Node values (SI), `[(node * 5 + m) * nrhs + axis]`: position and derivatives 1-4.
    pub fn values(&self) -> &[f64] {
        &self.values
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
        let nnode = self.times.len() + 1;
        out.clear();
        out.resize(nnode * 5 * nrhs, 0.0);
        let Some(band) = &self.band else { return };
        let b = basis();
        let nunk = self.col_start[nnode];
        let mut rhs = vec![0.0; nunk * nrhs];
        let t = self.times[seg];
        // rows of node `seg` (segment on its right: G0 forms, sign -) and of node `seg + 1`
        // (segment on its left: G1 forms, sign +)
        for (node, sign, g) in [(seg, -1.0, &b.g0), (seg + 1, 1.0, &b.g1)] {
            for row in self.col_start[node]..self.col_start[node + 1] {
                let k = self.row_of[row].1;
                let tk = t.powi(k as i32);
                let weight = self.row_weight[row] * self.spow[node * 5].powi(k as i32);
                let gk = &g[k - 5];
                for ax in 0..nrhs {
                    // d/dln t of sum_v G[v] t^(m_v - k) value_v = sum_v G[v] (m_v - k) t^(m_v - k) value_v
                    let mut acc = 0.0;
                    for v in 0..NCOEF {
                        let (nd, m) = if v < 5 { (seg, v) } else { (seg + 1, v - 5) };
                        let val = self.values[(nd * 5 + m) * nrhs + ax];
                        acc += gk[v] * (m as f64 - k as f64) * self.tpow[seg * 5 + m] / tk * val;
                    }
                    rhs[row * nrhs + ax] = -weight * sign * acc;
                }
            }
        }
        band.solve_factored(&mut rhs, nrhs);
        for j in 1..nnode - 1 {
            for m in 1..=4 {
                if let Some(c) = self.col[j * 5 + m] {
                    for ax in 0..nrhs {
                        out[(j * 5 + m) * nrhs + ax] = rhs[c * nrhs + ax] / self.spow[j * 5 + m];
                    }
                }
            }
        }
    }

    /// Per segment, per axis, the 10 monomial coefficients in normalised time.
    pub fn coefficients(&self) -> Result<Vec<[f64; NCOEF]>, SolveFailure> {
        let nrhs = self.nrhs;
        let nseg = self.times.len();
        let b = basis();
        let sparse = sparse_h();
        let mut out = vec![[0.0; NCOEF]; nseg * nrhs];
        for s in 0..nseg {
            let t = self.times[s];
            for ax in 0..nrhs {
                let mut nu = [0.0; NCOEF];
                let mut tp = 1.0;
                for m in 0..5 {
                    nu[m] = tp * self.values[(s * 5 + m) * nrhs + ax];
                    nu[5 + m] = tp * self.values[((s + 1) * 5 + m) * nrhs + ax];
                    tp *= t;
                }
                let c = &mut out[s * nrhs + ax];
                for r in 0..NCOEF {
                    // the structural zeros of H skipped: `acc + 0 * nu` is `acc`
                    let mut acc = 0.0;
                    for &v in sparse.rows[r].iter().take(sparse.len[r]) {
                        acc += b.h[r][v] * nu[v];
                    }
                    if !acc.is_finite() {
                        return Err(SolveFailure::NotFinite);
                    }
                    c[r] = acc;
                }
            }
        }
        Ok(out)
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
