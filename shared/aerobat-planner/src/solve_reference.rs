//! The straightforward assembly and banded elimination that `solve` replaced, kept (test
//! only) as a second implementation: the fast path must reproduce it bit for bit.

#![allow(dead_code)]

use crate::poly::{basis, NCOEF};
use crate::solve::{kept_orders, FixedMask, SolveFailure, ALL_FIXED};

/// A square band matrix with `kl` sub- and `ku` super-diagonals, with room for the
/// `kl` extra super-diagonals that row exchanges create.
#[derive(Clone, Debug)]
pub struct BandMatrix {
    n: usize,
    kl: usize,
    ku: usize,
    width: usize,
    data: Vec<f64>,
}

/// The elimination met a pivot that is zero relative to the matrix scale.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SingularAt(pub usize);

impl BandMatrix {
    /// Zero `n x n` matrix with bandwidths `kl`, `ku`.
    pub fn zeros(n: usize, kl: usize, ku: usize) -> Self {
        let width = 2 * kl + ku + 1;
        Self {
            n,
            kl,
            ku,
            width,
            data: vec![0.0; n * width],
        }
    }

    /// Size `n`.
    pub fn n(&self) -> usize {
        self.n
    }

    #[inline]
    fn idx(&self, i: usize, j: usize) -> usize {
        debug_assert!(
            j + self.kl >= i && j <= i + self.kl + self.ku,
            "({i},{j}) outside the band"
        );
        i * self.width + (j + self.kl - i)
    }

    /// Adds `v` to element `(i, j)`, which must lie within the declared band.
    #[inline]
    pub fn add(&mut self, i: usize, j: usize, v: f64) {
        assert!(
            j + self.kl >= i && j <= i + self.ku,
            "({i},{j}) outside kl={} ku={}",
            self.kl,
            self.ku
        );
        let k = self.idx(i, j);
        self.data[k] += v;
    }

    /// Element `(i, j)` (zero outside the band).
    #[inline]
    pub fn get(&self, i: usize, j: usize) -> f64 {
        if j + self.kl < i || j > i + self.kl + self.ku {
            0.0
        } else {
            self.data[self.idx(i, j)]
        }
    }

    /// Divides every row of `A` and of `b` (`nrhs` columns, row-major) by the row's
    /// largest absolute entry (row equilibration), so that the pivot test of
    /// [`BandMatrix::solve_in_place`] is relative to each equation's own scale.
    pub fn equilibrate_rows(&mut self, b: &mut [f64], nrhs: usize) {
        for i in 0..self.n {
            let row = &mut self.data[i * self.width..(i + 1) * self.width];
            let m = row.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            if m > 0.0 && m.is_finite() {
                let inv = 1.0 / m;
                row.iter_mut().for_each(|v| *v *= inv);
                b[i * nrhs..(i + 1) * nrhs].iter_mut().for_each(|v| *v *= inv);
            }
        }
    }

    /// Solves `A X = B` in place for `nrhs` right-hand sides stored row-major in `b`
    /// (`b[i * nrhs + r]`); `A` is destroyed. Reports the row of a (relatively) zero pivot.
    pub fn solve_in_place(&mut self, b: &mut [f64], nrhs: usize) -> Result<(), SingularAt> {
        let n = self.n;
        assert_eq!(b.len(), n * nrhs);
        let scale = self.data.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        if !(scale > 0.0 && scale.is_finite()) {
            return Err(SingularAt(0));
        }
        let tol = scale * 1e-13;
        let (kl, ku) = (self.kl, self.ku);
        for k in 0..n {
            let last_row = (k + kl).min(n - 1);
            let last_col = (k + kl + ku).min(n - 1);
            // pivot search in column k
            let mut p = k;
            let mut best = self.get(k, k).abs();
            for i in k + 1..=last_row {
                let v = self.get(i, k).abs();
                if v > best {
                    best = v;
                    p = i;
                }
            }
            if !(best > tol) {
                return Err(SingularAt(k));
            }
            if p != k {
                for j in k..=last_col {
                    let (a, c) = (self.idx(k, j), self.idx(p, j));
                    self.data.swap(a, c);
                }
                for r in 0..nrhs {
                    b.swap(k * nrhs + r, p * nrhs + r);
                }
            }
            let piv = self.data[self.idx(k, k)];
            for i in k + 1..=last_row {
                let ik = self.idx(i, k);
                let l = self.data[ik] / piv;
                if l == 0.0 {
                    continue;
                }
                self.data[ik] = 0.0;
                for j in k + 1..=last_col {
                    let kj = self.idx(k, j);
                    let ij = self.idx(i, j);
                    self.data[ij] -= l * self.data[kj];
                }
                for r in 0..nrhs {
                    b[i * nrhs + r] -= l * b[k * nrhs + r];
                }
            }
        }
        // back substitution
        for k in (0..n).rev() {
            let last_col = (k + kl + ku).min(n - 1);
            let piv = self.data[self.idx(k, k)];
            for r in 0..nrhs {
                let mut s = b[k * nrhs + r];
                for j in k + 1..=last_col {
                    s -= self.data[self.idx(k, j)] * b[j * nrhs + r];
                }
                b[k * nrhs + r] = s / piv;
            }
        }
        Ok(())
    }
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
    let nseg = times.len();
    let nnode = nseg + 1;
    debug_assert_eq!(mask.len(), nnode);
    debug_assert_eq!(known.len(), nnode * 5 * nrhs);
    let b = basis();

    // Unknown numbering and node time scales.
    let mut col_start = vec![0usize; nnode + 1];
    let mut scale = vec![1.0f64; nnode];
    for j in 0..nnode {
        let free = if j == 0 || j == nnode - 1 {
            0
        } else {
            4 - (mask[j] & ALL_FIXED).count_ones() as usize
        };
        col_start[j + 1] = col_start[j] + free;
        if j > 0 && j < nnode - 1 {
            scale[j] = 0.5 * (times[j - 1] + times[j]);
        }
    }
    let nunk = col_start[nnode];
    // Column of derivative m (1..=4) of node j, if it is an unknown.
    let col_of = |j: usize, m: usize| -> Option<usize> {
        if j == 0 || j == nnode - 1 || mask[j] & (1 << (m - 1)) != 0 {
            return None;
        }
        let below = (mask[j] & ((1u8 << (m - 1)) - 1)).count_ones() as usize; // fixed ones before m
        Some(col_start[j] + (m - 1) - below)
    };

    // Node values (physical) wherever known; unknowns filled in after the solve.
    let mut values = known.to_vec();

    if nunk > 0 {
        // Bandwidths from the structure: rows of node j touch columns of nodes j-1..=j+1.
        let (mut kl, mut ku) = (0usize, 0usize);
        for j in 1..nnode - 1 {
            let (r0, r1) = (col_start[j], col_start[j + 1]);
            if r0 == r1 {
                continue;
            }
            let c0 = col_start[j - 1];
            let c1 = col_start[j + 2].max(c0 + 1) - 1;
            kl = kl.max(r1 - 1 - c0.min(r1 - 1));
            ku = ku.max(c1.saturating_sub(r0));
        }
        let mut a = BandMatrix::zeros(nunk, kl, ku);
        let mut rhs = vec![0.0; nunk * nrhs];
        for j in 1..nnode - 1 {
            let (orders, nkeep) = kept_orders(mask[j]);
            debug_assert_eq!(nkeep, col_start[j + 1] - col_start[j]);
            let (tl, tr, h) = (times[j - 1], times[j], scale[j]);
            for (row_in_node, &k) in orders[..nkeep].iter().enumerate() {
                let row = col_start[j] + row_in_node;
                let (gl, gr) = (&b.g1[k - 5], &b.g0[k - 5]);
                let wl = (h / tl).powi(k as i32);
                let wr = -(h / tr).powi(k as i32);
                // contributions: (segment weight, G row, segment duration, left node, right node)
                for (w, g, t, nl, nr) in [(wl, gl, tl, j - 1, j), (wr, gr, tr, j, j + 1)] {
                    for v in 0..NCOEF {
                        let (node, m) = if v < 5 { (nl, v) } else { (nr, v - 5) };
                        let coef = w * g[v] * t.powi(m as i32);
                        if coef == 0.0 {
                            continue;
                        }
                        match if m == 0 { None } else { col_of(node, m) } {
                            Some(c) => a.add(row, c, coef / scale[node].powi(m as i32)),
                            None => {
                                for ax in 0..nrhs {
                                    rhs[row * nrhs + ax] -= coef * known[(node * 5 + m) * nrhs + ax];
                                }
                            }
                        }
                    }
                }
            }
        }
        // Rows of nodes with very uneven neighbouring durations differ in scale by
        // (h / T)^8; equilibrate so the pivot test is relative to each row.
        a.equilibrate_rows(&mut rhs, nrhs);
        a.solve_in_place(&mut rhs, nrhs).map_err(|e| {
            let node = (1..nnode).find(|&j| col_start[j + 1] > e.0).unwrap_or(1);
            SolveFailure::Singular { node }
        })?;
        for j in 1..nnode - 1 {
            for m in 1..=4 {
                if let Some(c) = col_of(j, m) {
                    for ax in 0..nrhs {
                        values[(j * 5 + m) * nrhs + ax] = rhs[c * nrhs + ax] / scale[j].powi(m as i32);
                    }
                }
            }
        }
    }

    // Coefficients of every segment from its ten boundary values.
    let mut out = vec![[0.0; NCOEF]; nseg * nrhs];
    for s in 0..nseg {
        let t = times[s];
        for ax in 0..nrhs {
            let mut nu = [0.0; NCOEF];
            let mut tp = 1.0;
            for m in 0..5 {
                nu[m] = tp * values[(s * 5 + m) * nrhs + ax];
                nu[5 + m] = tp * values[((s + 1) * 5 + m) * nrhs + ax];
                tp *= t;
            }
            let c = &mut out[s * nrhs + ax];
            for r in 0..NCOEF {
                let mut acc = 0.0;
                for v in 0..NCOEF {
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
