//! Steps 2-5 of the module docs of `mintime`: trust-region SQP in log-durations with
//! restoration by scaling.
//!
//! ## The QP model
//! The constraints are the refined local extremes `c_k(x) = max_tau (+-f_k(tau, x))` near
//! a bound (`eval`), linearised with the gradient at the fixed refined `tau*` (envelope
//! theorem); a hump that appears between iterations is caught by the restoration. The
//! Hessian of the Lagrangian has three parts:
//! * the envelope curvature of each interior extreme, `f_xtau f_xtau^T / (-g_tautau)`
//!   (`g = +-f`): the maximum slides along `tau` as the times change, which a fixed-`tau`
//!   linearisation does not see. On a time-optimal path the thrust saturates over wide,
//!   flat humps (small `g_tautau`), so this term dominates; it is computed from two more
//!   sites at `tau* +- 1e-3`;
//! * the curvature at fixed `tau` of `sum_k z_k c_k`, by second differences of closed-form
//!   re-solves (`n (n + 1) / 2` of them; the `n` first differences are the gradient's),
//!   reused after an accepted step below `NEAR_STEP` (the final, fast phase);
//! * the objective's own Hessian, `diag(t) / T_ref` (`T = sum e^x`).
//!
//! The multipliers `z_k` are the previous QP's at the same extremes (or, when there are
//! none, those of a first QP with the objective's Hessian alone). The sum is made positive
//! definite by clipping its eigenvalues. (A damped BFGS approximation was tried first: it
//! needed two to four times more iterations, because the active extremes change between
//! iterations and the secant pairs mix their curvatures.)

use super::eval::{Motors, Site, Tables};
use super::{qp, search, MinTimeOptions, Point, Problem};
use crate::PlanError;

/// Forward-difference step in log-duration, for the gradients and the Hessian. The
/// gradients' O(FD_STEP) error moves the stationary point by about as much and the total
/// time by its square; the Hessian's rounding error is about 1e-15 / FD_STEP^2.
const FD_STEP: f64 = 1e-4;
/// Normalised-time offset of the sites that measure the envelope curvature.
const TAU_STEP: f64 = 1e-3;
/// Initial, largest and smallest trust-region radius, in log-duration.
const DELTA0: f64 = 0.3;
const DELTA_MAX: f64 = 2.0;
const DELTA_MIN: f64 = 1e-12;
/// Largest accepted step (log-duration) after which the fixed-`tau` Hessian is reused.
const NEAR_STEP: f64 = 0.02;
/// Restoration precision as a fraction of the predicted decrease: the boundary along the
/// scale is found only as precisely as it matters for this step (every restored point is
/// feasible either way; near the optimum the prediction, and so the tolerance, vanish).
const RESTORE_TOL: f64 = 0.3;
/// Consecutive QP failures tolerated (each shrinks the trust region).
const QP_RETRIES: usize = 3;

/// Gradients of the four motor thrusts at `sites` w.r.t. the log-durations of `p`:
/// `out[site][motor][segment]`, N per unit of `ln t`.
fn gradients(
    prob: &mut Problem,
    p: &Point,
    sites: &[Site],
) -> Result<(Grads, Vec<Option<Tables>>), PlanError> {
    let n = p.times.len();
    let mut grads = vec![std::array::from_fn(|_| vec![0.0; n]); sites.len()];
    let mut tables = Vec::with_capacity(n);
    for j in 0..n {
        // forward difference; backward if the closed form refuses the forward point
        let mut found = None;
        for h in [FD_STEP, -FD_STEP] {
            let mut t = p.times.clone();
            t[j] *= h.exp();
            if let Some(tr) = prob.solve(&t)? {
                found = Some((h, prob.tables(&tr)));
                break;
            }
        }
        let Some((h, tab)) = found else {
            return Err(PlanError::NotFinite);
        };
        for (k, s) in sites.iter().enumerate() {
            if let Motors::Ok(f, _) = tab.motors(s.seg, s.tau, prob.veh) {
                for m in 0..4 {
                    grads[k][m][j] = (f[m] - s.thrust[m]) / h;
                }
            }
        }
        // the curvature's second differences need the forward points
        tables.push((h > 0.0).then_some(tab));
    }
    Ok((grads, tables))
}

/// One QP row `a^T d <= b` from `motor` at `site`, with its envelope curvature.
#[derive(Clone, Debug)]
struct Row {
    a: Vec<f64>,
    b: f64,
    site: usize,
    motor: usize,
    upper: bool,
    /// `(v, w)`: envelope Hessian `w v v^T` of the normalised constraint, if any.
    env: Option<(Vec<f64>, f64)>,
}

/// The linearisation at one point.
struct Model {
    sites: Vec<Site>,
    rows: Vec<Row>,
    /// The path with `ln t_j` moved by `FD_STEP`, one per segment (reused by [`hessian`]);
    /// `None` where only the backward point could be solved.
    perturbed: Vec<Option<Tables>>,
}

/// Gradients of the four motors at each site, `[site][motor][segment]`.
type Grads = Vec<[Vec<f64>; 4]>;

/// The model at `p`: one row per refined extreme (sites at the extreme and, for an interior
/// one, at `tau* +- TAU_STEP` for the envelope curvature).
fn model(prob: &mut Problem, p: &Point) -> Result<Model, PlanError> {
    let tab = p.tab.as_ref().expect("a feasible point has tables");
    let mut sites: Vec<Site> = Vec::new();
    let site_at = |seg: usize, tau: f64| match tab.motors(seg, tau, prob.veh) {
        Motors::Ok(thrust, used) => Some(Site {
            seg,
            tau: used,
            thrust,
        }),
        _ => None,
    };
    // (centre site, (minus site, plus site), motor, upper) per extreme
    let mut ext = Vec::new();
    for e in &p.an.extremes {
        let Some(c) = site_at(e.seg, e.tau) else {
            continue;
        };
        sites.push(c);
        let centre = sites.len() - 1;
        let mut pm = None;
        if e.interior && e.tau - TAU_STEP >= 0.0 && e.tau + TAU_STEP <= 1.0 {
            if let (Some(lo), Some(hi)) = (site_at(e.seg, e.tau - TAU_STEP), site_at(e.seg, e.tau + TAU_STEP))
            {
                sites.push(lo);
                sites.push(hi);
                pm = Some((centre + 1, centre + 2));
            }
        }
        ext.push((centre, pm, e.motor, e.upper));
    }
    let (grads, perturbed) = gradients(prob, p, &sites)?;
    let b = prob.bounds;
    let range = b.range();
    let mut rows: Vec<Row> = Vec::new();
    for &(c, pm, motor, upper) in &ext {
        let sg = if upper { 1.0 } else { -1.0 };
        let a: Vec<f64> = grads[c][motor].iter().map(|g| sg * g / range).collect();
        let slack = b.slack(sites[c].thrust[motor], upper).max(0.0);
        // equal motors of a symmetric manoeuvre give the same row twice
        let tol = 1e-12 * (1.0 + a.iter().map(|v| v.abs()).fold(0.0, f64::max));
        if rows
            .iter()
            .any(|r| (r.b - slack).abs() <= 1e-12 && r.a.iter().zip(&a).all(|(u, v)| (u - v).abs() <= tol))
        {
            continue;
        }
        let env = pm.and_then(|(lo, hi)| {
            let f = |k: usize| sites[k].thrust[motor];
            let g_tt = sg * (f(hi) - 2.0 * f(c) + f(lo)) / (TAU_STEP * TAU_STEP);
            (g_tt < 0.0).then(|| {
                let v: Vec<f64> = grads[hi][motor]
                    .iter()
                    .zip(&grads[lo][motor])
                    .map(|(h, l)| (h - l) / (2.0 * TAU_STEP))
                    .collect();
                (v, 1.0 / (-g_tt * range))
            })
        });
        rows.push(Row {
            a,
            b: slack,
            site: c,
            motor,
            upper,
            env,
        });
    }
    Ok(Model {
        sites,
        rows,
        perturbed,
    })
}

/// Multiplier of the previous QP for a row at the same extreme, if any.
fn lagged(prev: &[(Site, usize, bool, f64)], site: &Site, motor: usize, upper: bool, tol: f64) -> f64 {
    prev.iter()
        .filter(|(s, m, u, _)| {
            s.seg == site.seg && *m == motor && *u == upper && (s.tau - site.tau).abs() <= tol
        })
        .map(|x| x.3)
        .fold(0.0, f64::max)
}

/// `b + sum_k z_k w_k v_k v_k^T` (row-major).
fn with_envelope(b: &[f64], rows: &[Row], z: &dyn Fn(usize) -> f64) -> Vec<f64> {
    let n = (b.len() as f64).sqrt() as usize;
    let mut h = b.to_vec();
    for (r, row) in rows.iter().enumerate() {
        let Some((v, w)) = &row.env else { continue };
        let zw = z(r) * w;
        if zw > 0.0 {
            for i in 0..n {
                for j in 0..n {
                    h[i * n + j] += zw * v[i] * v[j];
                }
            }
        }
    }
    h
}

/// Hessian of the QP at `p`: the objective's `diag(t) / T_ref`, the fixed-`tau` curvature
/// of `sum_r z_r c_r` by second differences of closed-form re-solves, and the envelope
/// terms; eigenvalues clipped so that it is positive definite.
///
/// `cache` holds the fixed-`tau` part of the previous point; it is reused when `near` (the
/// last accepted step was below `NEAR_STEP`), which saves the `n (n + 1) / 2` solves in
/// the final phase, where a slightly stale curvature still gives fast convergence.
fn hessian(
    prob: &mut Problem,
    p: &Point,
    md: &Model,
    z: &[f64],
    t_ref: f64,
    cache: &mut Option<Vec<f64>>,
    near: bool,
) -> Result<Vec<f64>, PlanError> {
    let n = p.times.len();
    let range = prob.bounds.range();
    let zmax = z.iter().fold(0.0f64, |m, v| m.max(*v));
    let live: Vec<usize> = (0..md.rows.len())
        .filter(|&r| z[r] > 1e-9 * zmax && zmax > 0.0)
        .collect();
    let mut h = vec![0.0; n * n];
    if let Some(old) = cache.as_ref().filter(|_| near) {
        h.clone_from(old);
    } else if !live.is_empty() {
        let psi_tab = |prob: &Problem, tab: &Tables| -> f64 {
            let mut v = 0.0;
            for &r in &live {
                let row = &md.rows[r];
                let st = &md.sites[row.site];
                let sg = if row.upper { 1.0 } else { -1.0 };
                let f = match tab.motors(st.seg, st.tau, prob.veh) {
                    Motors::Ok(f, _) => f[row.motor],
                    _ => st.thrust[row.motor],
                };
                v += z[r] * sg * f / range;
            }
            v
        };
        let psi_at = |prob: &mut Problem, t: &[f64]| -> Result<Option<f64>, PlanError> {
            Ok(prob.solve(t)?.map(|tr| psi_tab(prob, &prob.tables(&tr))))
        };
        let shifted = |d: &[(usize, f64)]| {
            let mut t = p.times.clone();
            for &(j, v) in d {
                t[j] *= v.exp();
            }
            t
        };
        let psi0 = psi_tab(prob, p.tab.as_ref().expect("a feasible point has tables"));
        let psi1: Vec<Option<f64>> = md
            .perturbed
            .iter()
            .map(|t| t.as_ref().map(|t| psi_tab(prob, t)))
            .collect();
        for i in 0..n {
            for j in i..n {
                // an entry whose points the closed form refuses stays zero
                let (Some(pi), Some(pj)) = (psi1[i], psi1[j]) else {
                    continue;
                };
                let Some(pij) = psi_at(prob, &shifted(&[(i, FD_STEP), (j, FD_STEP)]))? else {
                    continue;
                };
                let v = (pij - pi - pj + psi0) / (FD_STEP * FD_STEP);
                h[i * n + j] = v;
                h[j * n + i] = v;
            }
        }
    }
    *cache = Some(h.clone());
    for j in 0..n {
        h[j * n + j] += p.times[j] / t_ref;
    }
    let h = with_envelope(&h, &md.rows, &|r| z[r]);
    // positive definite: clip the eigenvalues
    let m = nalgebra::DMatrix::from_row_slice(n, n, &h);
    let eig = m.symmetric_eigen();
    let floor = 1e-3 * p.times.iter().fold(f64::INFINITY, |a, t| a.min(*t)) / t_ref;
    let lam = eig.eigenvalues.map(|l| l.max(floor));
    let q = &eig.eigenvectors;
    let hp = q * nalgebra::DMatrix::from_diagonal(&lam) * q.transpose();
    Ok((0..n * n)
        .map(|k| 0.5 * (hp[(k / n, k % n)] + hp[(k % n, k / n)]))
        .collect())
}

/// Runs the SQP from the feasible `start`; returns the optimum and the iteration count.
pub(super) fn optimise(
    prob: &mut Problem,
    start: Point,
    o: &MinTimeOptions,
) -> Result<(Point, usize), PlanError> {
    let n = start.times.len();
    let t_ref = start.total;
    let tau_match = 2.0 / (prob.n - 1) as f64;
    let mut p = start;
    let mut md = model(prob, &p)?;
    let mut prev: Vec<(Site, usize, bool, f64)> = Vec::new();
    let mut h_at_p: Option<Vec<f64>> = None;
    let mut cache = None;
    let mut near = false;
    let mut delta = DELTA0;
    let mut failures = 0;
    let ln_min = o.min_segment_time.ln();
    for iter in 1..=o.max_iterations {
        let x: Vec<f64> = p.times.iter().map(|t| t.ln()).collect();
        let g: Vec<f64> = p.times.iter().map(|t| t / t_ref).collect();
        let qrows: Vec<(Vec<f64>, f64)> = md.rows.iter().map(|r| (r.a.clone(), r.b)).collect();
        let lo: Vec<f64> = x.iter().map(|xj| (ln_min - xj).min(0.0).max(-delta)).collect();
        let hi = vec![delta; n];
        let solve = |h: &[f64]| qp::solve(h, &g, &qrows, &lo, &hi);
        if h_at_p.is_none() {
            // multipliers: the previous QP's at the same extremes, else a first QP
            let mut z: Vec<f64> = md
                .rows
                .iter()
                .map(|r| lagged(&prev, &md.sites[r.site], r.motor, r.upper, tau_match))
                .collect();
            if z.iter().all(|v| *v == 0.0) && !md.rows.is_empty() {
                let diag: Vec<f64> = (0..n * n)
                    .map(|k| {
                        if k / n == k % n {
                            p.times[k / n] / t_ref
                        } else {
                            0.0
                        }
                    })
                    .collect();
                if let Ok(s0) = solve(&diag) {
                    z = s0.z;
                }
            }
            h_at_p = Some(hessian(prob, &p, &md, &z, t_ref, &mut cache, near)?);
        }
        let h = h_at_p.as_ref().expect("set above");
        let step = match solve(h) {
            Ok(s) => {
                failures = 0;
                s
            }
            Err(status) => {
                failures += 1;
                delta *= 0.25;
                if failures > QP_RETRIES || delta < DELTA_MIN {
                    return Err(PlanError::NoConvergence(format!(
                        "the QP solver (clarabel) failed at iteration {iter} with status {status}; last feasible total time {:.6} s",
                        p.total
                    )));
                }
                continue;
            }
        };
        let d = &step.d;
        let hd: Vec<f64> = (0..n)
            .map(|i| (0..n).map(|j| h[i * n + j] * d[j]).sum())
            .collect();
        let pred = -(dot(&g, d) + 0.5 * dot(d, &hd));
        let j_now = p.total / t_ref;
        prev = md
            .rows
            .iter()
            .zip(&step.z)
            .map(|(r, z)| (md.sites[r.site], r.motor, r.upper, *z))
            .collect();
        if pred <= o.tolerance * j_now {
            return Ok((p, iter));
        }
        let dmax = d.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let trial: Vec<f64> = p.times.iter().zip(d).map(|(t, dj)| t * dj.exp()).collect();
        let restored = search::restore(prob, trial, o, RESTORE_TOL * pred)?;
        let accepted = match restored {
            Some(q) if (p.total - q.total) / t_ref > 1e-4 * pred => Some(q),
            _ => None,
        };
        let Some(q) = accepted else {
            delta = 0.5 * dmax.min(delta);
            if delta < DELTA_MIN {
                return Ok((p, iter));
            }
            continue;
        };
        let actual = (p.total - q.total) / t_ref;
        let ratio = actual / pred;
        if ratio > 0.75 && dmax > 0.8 * delta {
            delta = (2.0 * delta).min(DELTA_MAX);
        } else if ratio < 0.25 {
            delta *= 0.5;
        }
        md = model(prob, &q)?;
        h_at_p = None;
        near = q
            .times
            .iter()
            .zip(&p.times)
            .all(|(a, b)| (a / b).ln().abs() < NEAR_STEP);
        p = q;
    }
    Err(PlanError::NoConvergence(format!(
        "{} SQP iterations without meeting tolerance {}; last feasible total time {:.6} s (segment times {:?} s)",
        o.max_iterations, o.tolerance, p.total, p.times
    )))
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}
