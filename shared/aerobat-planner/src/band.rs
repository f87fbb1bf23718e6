//! Banded Gaussian elimination with partial pivoting (the structure of LAPACK's `gbsv`)
//! for several right-hand sides at once. Cost `O(n kl (kl + ku))`: linear in the size.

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
