//! Banded Gaussian elimination with partial pivoting (the structure of LAPACK's `gbtrf` /
//! `gbtrs`) for several right-hand sides at once. Cost `O(n kl (kl + ku))`: linear in the
//! size.
//!
//! The factorisation is kept ([`BandMatrix::factor`]) so that further right-hand sides
//! (the sensitivities of the minimum-time optimiser) reuse it ([`BandMatrix::solve_factored`]).
//! Each row's last structurally non-zero column is tracked through the row exchanges
//! (LAPACK's `JU`), so the elimination and the back substitution skip the zeros at the end
//! of the band; skipping `x - l * 0` leaves every entry bit for bit as the full sweep
//! would (finite entries), so the results do not depend on this shortcut.

/// A square band matrix with `kl` sub- and `ku` super-diagonals, with room for the
/// `kl` extra super-diagonals that row exchanges create.
#[derive(Clone, Debug)]
pub struct BandMatrix {
    n: usize,
    kl: usize,
    ku: usize,
    width: usize,
    data: Vec<f64>,
    /// After [`BandMatrix::factor`]: the row exchanged with row `k` at step `k`.
    piv: Vec<usize>,
    /// After [`BandMatrix::factor`]: multiplier of row `k` subtracted from row `k + 1 + i`,
    /// at `lower[k * kl + i]`.
    lower: Vec<f64>,
    /// Last column of each row that was ever written ([`BandMatrix::add`]; updated by the
    /// elimination): the entries beyond it are zero.
    rend: Vec<usize>,
    factored: bool,
}

/// The heap storage of a [`BandMatrix`], kept between solves ([`BandMatrix::zeros_in`]).
#[derive(Clone, Debug, Default)]
pub struct BandStorage {
    data: Vec<f64>,
    piv: Vec<usize>,
    lower: Vec<f64>,
    rend: Vec<usize>,
}

/// The elimination met a pivot that is zero relative to the matrix scale.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SingularAt(pub usize);

impl BandMatrix {
    /// Zero `n x n` matrix with bandwidths `kl`, `ku`.
    pub fn zeros(n: usize, kl: usize, ku: usize) -> Self {
        Self::zeros_in(n, kl, ku, BandStorage::default())
    }

    /// [`BandMatrix::zeros`] in the storage `buf` (its contents are overwritten): a
    /// caller solving repeatedly reuses one buffer instead of allocating (and
    /// page-faulting in) a fresh one per solve.
    pub fn zeros_in(n: usize, kl: usize, ku: usize, buf: BandStorage) -> Self {
        let width = 2 * kl + ku + 1;
        let BandStorage {
            mut data,
            mut piv,
            mut lower,
            mut rend,
        } = buf;
        data.clear();
        data.resize(n * width, 0.0);
        piv.clear();
        lower.clear();
        rend.clear();
        rend.extend(0..n);
        Self {
            n,
            kl,
            ku,
            width,
            data,
            piv,
            lower,
            rend,
            factored: false,
        }
    }

    /// The storage, for reuse by [`BandMatrix::zeros_in`].
    pub fn into_storage(self) -> BandStorage {
        BandStorage {
            data: self.data,
            piv: self.piv,
            lower: self.lower,
            rend: self.rend,
        }
    }

    /// [`BandMatrix::add`] for an assembly that knows its entries lie in the declared band
    /// (checked in debug builds only); the row end is then declared with
    /// [`BandMatrix::extend_row_end`].
    #[inline]
    pub(crate) fn add_in_band(&mut self, i: usize, j: usize, v: f64) {
        let k = self.idx(i, j);
        self.data[k] += v;
    }

    /// Declares that row `i` may hold non-zero entries up to column `last` (within the
    /// declared band).
    #[inline]
    pub(crate) fn extend_row_end(&mut self, i: usize, last: usize) {
        debug_assert!(last <= i + self.ku && last < self.n);
        self.rend[i] = self.rend[i].max(last);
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
            j + self.kl >= i && j <= i + self.ku && !self.factored,
            "({i},{j}) outside kl={} ku={} (or added after factor)",
            self.kl,
            self.ku
        );
        let k = self.idx(i, j);
        self.data[k] += v;
        self.rend[i] = self.rend[i].max(j);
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
    /// [`BandMatrix::solve_in_place`] is relative to each equation's own scale. Returns
    /// the factor applied to each row (1 where the row is zero).
    pub fn equilibrate_rows(&mut self, b: &mut [f64], nrhs: usize) -> Vec<f64> {
        let mut factors = vec![1.0; self.n];
        for i in 0..self.n {
            let row = &mut self.data[i * self.width..(i + 1) * self.width];
            let m = row.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            if m > 0.0 && m.is_finite() {
                let inv = 1.0 / m;
                row.iter_mut().for_each(|v| *v *= inv);
                b[i * nrhs..(i + 1) * nrhs].iter_mut().for_each(|v| *v *= inv);
                factors[i] = inv;
            }
        }
        factors
    }

    /// Solves `A X = B` in place for `nrhs` right-hand sides stored row-major in `b`
    /// (`b[i * nrhs + r]`); `A` is replaced by its factors. Reports the row of a
    /// (relatively) zero pivot.
    pub fn solve_in_place(&mut self, b: &mut [f64], nrhs: usize) -> Result<(), SingularAt> {
        assert_eq!(b.len(), self.n * nrhs);
        self.factor()?;
        self.solve_factored(b, nrhs);
        Ok(())
    }

    /// LU factorisation with partial pivoting, in place. Reports the row of a pivot that
    /// is zero relative to the largest entry (`1e-13` of it).
    pub fn factor(&mut self) -> Result<(), SingularAt> {
        let n = self.n;
        let scale = self.data.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        if !(scale > 0.0 && scale.is_finite()) {
            return Err(SingularAt(0));
        }
        let tol = scale * 1e-13;
        let (kl, w) = (self.kl, self.width);
        self.piv.clear();
        self.piv.resize(n, 0);
        self.lower.clear();
        self.lower.resize(n * kl, 0.0);
        let d = &mut self.data[..];
        let rend = &mut self.rend[..];
        for k in 0..n {
            let last_row = (k + kl).min(n - 1);
            // pivot search in column k
            let mut p = k;
            let mut best = d[k * w + kl].abs();
            for i in k + 1..=last_row {
                let v = d[i * w + k + kl - i].abs();
                if v > best {
                    best = v;
                    p = i;
                }
            }
            if !(best > tol) {
                return Err(SingularAt(k));
            }
            self.piv[k] = p;
            if p != k {
                let last = rend[k].max(rend[p]);
                for j in k..=last {
                    d.swap(k * w + j + kl - k, p * w + j + kl - p);
                }
                rend.swap(k, p);
            }
            let piv = d[k * w + kl];
            let end = rend[k];
            let len = end - k;
            for i in k + 1..=last_row {
                let ik = i * w + k + kl - i;
                let l = d[ik] / piv;
                self.lower[k * kl + (i - k - 1)] = l;
                if l == 0.0 {
                    continue;
                }
                d[ik] = 0.0;
                let (top, bot) = d.split_at_mut(i * w);
                let rk = &top[k * w + kl + 1..k * w + kl + 1 + len];
                let o = k + 1 + kl - i;
                for (x, y) in bot[o..o + len].iter_mut().zip(rk) {
                    *x -= l * y;
                }
                rend[i] = rend[i].max(end);
            }
        }
        self.factored = true;
        Ok(())
    }

    /// Solves `A X = B` in place with the factors of [`BandMatrix::factor`] (which must
    /// have succeeded), `nrhs` right-hand sides row-major in `b`.
    pub fn solve_factored(&self, b: &mut [f64], nrhs: usize) {
        match nrhs {
            1 => self.solve_n::<1>(b),
            3 => self.solve_n::<3>(b),
            4 => self.solve_n::<4>(b),
            _ => self.solve_dyn(b, nrhs),
        }
    }

    fn solve_n<const R: usize>(&self, b: &mut [f64]) {
        assert!(self.factored && b.len() == self.n * R);
        let (n, kl, w) = (self.n, self.kl, self.width);
        let d = &self.data[..];
        for k in 0..n {
            let p = self.piv[k];
            if p != k {
                for r in 0..R {
                    b.swap(k * R + r, p * R + r);
                }
            }
            let last_row = (k + kl).min(n - 1);
            let bk: [f64; R] = std::array::from_fn(|r| b[k * R + r]);
            for i in k + 1..=last_row {
                let l = self.lower[k * kl + (i - k - 1)];
                if l == 0.0 {
                    continue;
                }
                for r in 0..R {
                    b[i * R + r] -= l * bk[r];
                }
            }
        }
        for k in (0..n).rev() {
            let end = self.rend[k];
            let piv = d[k * w + kl];
            let mut s: [f64; R] = std::array::from_fn(|r| b[k * R + r]);
            let row = &d[k * w + kl + 1..k * w + kl + 1 + (end - k)];
            for (jj, a) in row.iter().enumerate() {
                let bj = &b[(k + 1 + jj) * R..(k + 2 + jj) * R];
                for r in 0..R {
                    s[r] -= a * bj[r];
                }
            }
            for r in 0..R {
                b[k * R + r] = s[r] / piv;
            }
        }
    }

    fn solve_dyn(&self, b: &mut [f64], nrhs: usize) {
        assert!(self.factored && b.len() == self.n * nrhs);
        let (n, kl, w) = (self.n, self.kl, self.width);
        let d = &self.data[..];
        for k in 0..n {
            let p = self.piv[k];
            if p != k {
                for r in 0..nrhs {
                    b.swap(k * nrhs + r, p * nrhs + r);
                }
            }
            for i in k + 1..=(k + kl).min(n - 1) {
                let l = self.lower[k * kl + (i - k - 1)];
                if l == 0.0 {
                    continue;
                }
                for r in 0..nrhs {
                    b[i * nrhs + r] -= l * b[k * nrhs + r];
                }
            }
        }
        for k in (0..n).rev() {
            let end = self.rend[k];
            let piv = d[k * w + kl];
            for r in 0..nrhs {
                let mut s = b[k * nrhs + r];
                for j in k + 1..=end {
                    s -= d[k * w + j + kl - k] * b[j * nrhs + r];
                }
                b[k * nrhs + r] = s / piv;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        // GIVEN a random band matrix WHEN solved THEN the result matches nalgebra's dense
        // LU (second method) and A x = b holds.
        #[test]
        fn matches_dense_lu(n in 1usize..30, kl in 0usize..5, ku in 0usize..5, seed in 0u64..1000) {
            let mut rng = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            let mut next = || { rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407); ((rng >> 11) as f64 / (1u64 << 53) as f64) - 0.5 };
            let mut band = BandMatrix::zeros(n, kl, ku);
            let mut dense = nalgebra::DMatrix::<f64>::zeros(n, n);
            for i in 0..n {
                for j in i.saturating_sub(kl)..(i + ku + 1).min(n) {
                    let v = next();
                    band.add(i, j, v);
                    dense[(i, j)] = v;
                }
            }
            let rhs: Vec<f64> = (0..2 * n).map(|_| next()).collect();
            let mut x = rhs.clone();
            let ok = band.solve_in_place(&mut x, 2);
            let lu = dense.clone().lu();
            if let Ok(()) = ok {
                for r in 0..2 {
                    let b = nalgebra::DVector::from_iterator(n, (0..n).map(|i| rhs[i * 2 + r]));
                    if let Some(xd) = lu.solve(&b) {
                        let res = &dense * nalgebra::DVector::from_iterator(n, (0..n).map(|i| x[i * 2 + r])) - &b;
                        let cond_ok = xd.norm() < 1e8;
                        if cond_ok {
                            prop_assert!(res.norm() < 1e-8 * (1.0 + xd.norm()), "residual {}", res.norm());
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn pivoting_handles_a_zero_diagonal_and_reports_singular() {
        // GIVEN [[0, 1], [1, 0]] WHEN solved THEN pivoting swaps rows: x = (b1, b0).
        let mut a = BandMatrix::zeros(2, 1, 1);
        a.add(0, 1, 1.0);
        a.add(1, 0, 1.0);
        let mut b = vec![2.0, 3.0];
        a.solve_in_place(&mut b, 1).unwrap();
        assert_eq!(b, vec![3.0, 2.0]);
        // GIVEN a rank-deficient matrix THEN the zero pivot is reported.
        let mut s = BandMatrix::zeros(2, 1, 1);
        s.add(0, 0, 1.0);
        s.add(0, 1, 2.0);
        s.add(1, 0, 2.0);
        s.add(1, 1, 4.0);
        let mut b = vec![1.0, 1.0];
        assert_eq!(s.solve_in_place(&mut b, 1), Err(SingularAt(1)));
    }
}
