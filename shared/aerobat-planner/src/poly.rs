//! The 9th-order segment in locally normalised time and its Hermite boundary form.
//!
//! A segment of duration `T` is `p(t) = sum_i c_i tau^i`, `tau = (t - t_start) / T` in
//! [0, 1]. Its ten boundary values in normalised units are
//! `nu = [p(0), p'(0), .., p''''(0), p(1), .., p''''(1)]` (derivatives in `tau`, so the
//! physical k-th derivative is `nu_k / T^k`). The map `c -> nu` is a constant 10x10 matrix
//! `A`; its inverse `H = A^-1` turns boundary values into coefficients. Writing each
//! segment in this form makes position and derivatives 1-4 continuous by construction and
//! leaves only derivatives 5-8 to be matched at interior nodes (see `solve`).

use std::sync::OnceLock;

/// Polynomial order of every segment (Sec. IV: 10 conditions per segment).
pub const ORDER: usize = 9;
/// Coefficients per segment.
pub const NCOEF: usize = ORDER + 1;

/// Falling factorial `i (i-1) .. (i-k+1)` (the k-th derivative factor of `tau^i`).
#[inline]
pub fn falling(i: usize, k: usize) -> f64 {
    if k > i {
        return 0.0;
    }
    let mut f = 1.0;
    for j in 0..k {
        f *= (i - j) as f64;
    }
    f
}

/// Constant tables of the Hermite form.
pub struct Basis {
    /// `H = A^-1`: coefficients from normalised boundary values, row-major `[coef][value]`.
    pub h: [[f64; NCOEF]; NCOEF],
    /// Normalised derivatives 5..=8 at `tau = 0` as linear forms in `nu`: `g0[k-5][value]`.
    pub g0: [[f64; NCOEF]; 4],
    /// Normalised derivatives 5..=8 at `tau = 1` as linear forms in `nu`.
    pub g1: [[f64; NCOEF]; 4],
}

/// The shared basis tables, computed once.
pub fn basis() -> &'static Basis {
    static B: OnceLock<Basis> = OnceLock::new();
    B.get_or_init(|| {
        let mut a = nalgebra::SMatrix::<f64, NCOEF, NCOEF>::zeros();
        for k in 0..5 {
            a[(k, k)] = falling(k, k);
            for i in 0..NCOEF {
                a[(5 + k, i)] = falling(i, k);
            }
        }
        let hm = a
            .try_inverse()
            .expect("the Hermite matrix of a 9th-order segment is invertible");
        let mut h = [[0.0; NCOEF]; NCOEF];
        for r in 0..NCOEF {
            for c in 0..NCOEF {
                h[r][c] = hm[(r, c)];
            }
        }
        let mut g0 = [[0.0; NCOEF]; 4];
        let mut g1 = [[0.0; NCOEF]; 4];
        for k in 5..9 {
            for v in 0..NCOEF {
                // d^k/dtau^k at 0 is k! c_k; at 1 it is sum_i falling(i, k) c_i.
                g0[k - 5][v] = falling(k, k) * h[k][v];
                g1[k - 5][v] = (k..NCOEF).map(|i| falling(i, k) * h[i][v]).sum();
            }
        }
        Basis { h, g0, g1 }
    })
}

/// Value and derivatives `0..=4` (in `tau`) of `sum c_i tau^i` at `tau`.
#[inline]
pub fn eval_derivs(c: &[f64; NCOEF], tau: f64) -> [f64; 5] {
    let mut out = [0.0; 5];
    for (k, o) in out.iter_mut().enumerate() {
        let mut acc = 0.0;
        for i in (k..NCOEF).rev() {
            acc = acc * tau + falling(i, k) * c[i];
        }
        *o = acc;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hermite_form_reproduces_boundary_values() {
        // GIVEN arbitrary boundary values WHEN turned into coefficients THEN evaluating
        // the polynomial at tau = 0 and 1 gives them back (A H = I).
        let b = basis();
        let nu = [0.3, -1.0, 2.0, 0.5, -0.25, 1.7, 0.1, -3.0, 4.0, 0.9];
        let mut c = [0.0; NCOEF];
        for r in 0..NCOEF {
            c[r] = (0..NCOEF).map(|v| b.h[r][v] * nu[v]).sum();
        }
        let d0 = eval_derivs(&c, 0.0);
        let d1 = eval_derivs(&c, 1.0);
        for k in 0..5 {
            assert!((d0[k] - nu[k]).abs() < 1e-9, "k={k}");
            assert!((d1[k] - nu[5 + k]).abs() < 1e-9, "k={k}");
        }
        // and the derivative forms g0, g1 agree with direct differentiation
        for k in 5..9 {
            let direct0 = falling(k, k) * c[k];
            let direct1: f64 = (k..NCOEF).map(|i| falling(i, k) * c[i]).sum();
            let g0: f64 = (0..NCOEF).map(|v| b.g0[k - 5][v] * nu[v]).sum();
            let g1: f64 = (0..NCOEF).map(|v| b.g1[k - 5][v] * nu[v]).sum();
            assert!((g0 - direct0).abs() < 1e-7 * (1.0 + direct0.abs()));
            assert!((g1 - direct1).abs() < 1e-7 * (1.0 + direct1.abs()));
        }
    }

    #[test]
    fn rest_to_rest_is_the_9th_order_smoothstep() {
        // GIVEN p(0)=0, p(1)=1, derivatives 1-4 zero at both ends WHEN solved THEN the
        // coefficients are the known smoothstep 126 t^5 - 420 t^6 + 540 t^7 - 315 t^8 + 70 t^9.
        let b = basis();
        let mut nu = [0.0; NCOEF];
        nu[5] = 1.0;
        let c: Vec<f64> = (0..NCOEF).map(|r| b.h[r][5]).collect();
        let expect = [0.0, 0.0, 0.0, 0.0, 0.0, 126.0, -420.0, 540.0, -315.0, 70.0];
        for i in 0..NCOEF {
            assert!((c[i] - expect[i]).abs() < 1e-8, "c{i} = {}", c[i]);
        }
        let _ = nu;
    }
}
