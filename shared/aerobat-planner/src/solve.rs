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
//! equilibrated, so the entries stay of order one. Neighbouring durations that differ by
//! more than about a hundredfold still make the 8th-order conditions numerically
//! singular (they scale as the ratio to the 8th power); that is reported as
//! [`SolveFailure::Singular`], never a NaN.

use crate::band::BandMatrix;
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
