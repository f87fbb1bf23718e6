//! Feasibility boundary along the common time scale: given base durations `b_j`, the
//! durations are `b_j e^mu` and `phi(mu)` is the largest normalised violation
//! (`> 0` infeasible). Brackets are found by steps in `mu`, the boundary by the Illinois
//! variant of regula falsi; the feasible end of the final bracket is returned, so the
//! result is always feasible under the sampled check.

use super::{MinTimeOptions, Point, Problem};
use crate::PlanError;

/// Bracket width in `mu` (relative time) at which the boundary is accepted (at least).
const SCALE_TOL: f64 = 1e-10;
/// Bracket width (relative time) of the feasible start.
const START_TOL: f64 = 1e-9;
/// Normalised violation at which a feasible point counts as on the boundary.
const PHI_TOL: f64 = 1e-12;

fn scaled(base: &[f64], mu: f64) -> Vec<f64> {
    let c = mu.exp();
    base.iter().map(|b| b * c).collect()
}

/// Range of `mu` allowed by the minimum segment time and the largest total time.
fn mu_range(base: &[f64], o: &MinTimeOptions) -> (f64, f64) {
    let lo = base
        .iter()
        .map(|b| (o.min_segment_time / b).ln())
        .fold(f64::NEG_INFINITY, f64::max);
    let hi = (o.max_total_time / base.iter().sum::<f64>()).ln();
    (lo, hi)
}

/// Step 1 of the module docs of `mintime`: the smallest feasible common scale of `base`.
pub(super) fn initial_point(
    prob: &mut Problem,
    base: &[f64],
    o: &MinTimeOptions,
) -> Result<Point, PlanError> {
    let (lo, hi) = mu_range(base, o);
    if lo > hi || lo.is_nan() || hi.is_nan() {
        return Err(PlanError::Infeasible(format!(
            "the start ratios {base:?} cannot keep every segment above min_segment_time = {} s within max_total_time = {} s",
            o.min_segment_time, o.max_total_time
        )));
    }
    // Fixed interior derivatives break the self-similarity of the scaled path and the
    // feasible scales can form narrow windows (the Fig. 2 flip is feasible only for
    // segment times within about 20 %): scan upwards in steps of 2^(1/8) from 1/16 of the
    // start. Otherwise feasibility is monotone: steps of 2 from the start.
    let nn = prob.spec.nodes.len();
    let fine = prob.spec.nodes[1..nn - 1]
        .iter()
        .any(|nd| nd.fixed.iter().any(|f| f.is_some()));
    let ln2 = std::f64::consts::LN_2;
    let (step, mu0) = if fine {
        (ln2 / 8.0, (-4.0 * ln2).clamp(lo, hi))
    } else {
        (ln2, 0.0f64.clamp(lo, hi))
    };
    let p0 = prob.eval(scaled(base, mu0))?;
    let mut least = p0.clone();
    let keep_least = |least: &mut Point, p: &Point| {
        if p.an.phi < least.an.phi {
            *least = p.clone();
        }
    };
    // find some feasible mu: first at and above the start, then below it
    let mut feas = None;
    if p0.feasible() {
        feas = Some((mu0, p0));
    } else {
        let mut mu = mu0;
        while mu < hi {
            mu = (mu + step).min(hi);
            let p = prob.eval(scaled(base, mu))?;
            keep_least(&mut least, &p);
            if p.feasible() {
                feas = Some((mu, p));
                break;
            }
        }
        if feas.is_none() && !fine {
            // below the start (not expected when feasibility is monotone)
            let mut mu = mu0;
            while mu > lo {
                mu = (mu - step).max(lo);
                let p = prob.eval(scaled(base, mu))?;
                keep_least(&mut least, &p);
                if p.feasible() {
                    feas = Some((mu, p));
                    break;
                }
            }
        }
    }
    let Some((mut mf, mut pf)) = feas else {
        return Err(PlanError::Infeasible(format!(
            "no common time scale of the segment durations between {:.3e} s and max_total_time = {} s satisfies the motor bounds; least violation {}",
            base.iter().sum::<f64>() * lo.exp(),
            o.max_total_time,
            prob.describe(&least)
        )));
    };
    // descend to the first infeasible scale
    loop {
        if mf <= lo {
            return Ok(pf);
        }
        let mu = (mf - step).max(lo);
        let p = prob.eval(scaled(base, mu))?;
        if p.feasible() {
            (mf, pf) = (mu, p);
        } else {
            return illinois(prob, base, (mu, p), (mf, pf), START_TOL);
        }
    }
}

/// Step 3 of the module docs of `mintime`: moves `trial` along the common scale to the
/// nearest feasibility boundary within a factor `e` (up) of it. `None` when the trial
/// cannot be made feasible that way.
/// `tol` is the bracket width (relative time) at which the boundary is accepted.
pub(super) fn restore(
    prob: &mut Problem,
    trial: Vec<f64>,
    o: &MinTimeOptions,
    tol: f64,
) -> Result<Option<Point>, PlanError> {
    let (lo, hi) = mu_range(&trial, o);
    let hi = hi.min(1.0);
    let p0 = prob.eval(trial.clone())?;
    let base = trial;
    // linear prediction of phi(mu): thrust deviations from hover scale like e^(-2 mu)
    let slope = match (p0.an.worst, p0.an.phi.is_finite()) {
        (Some(w), true) => {
            let hover = prob.veh.hover_thrust_per_motor();
            -(2.0 * (w.thrust - hover).abs() / prob.bounds.range()).max(1e-3)
        }
        _ => -1.0,
    };
    if p0.feasible() {
        if p0.an.phi >= -PHI_TOL || lo >= 0.0 {
            return Ok(Some(p0));
        }
        // scale down until infeasible
        let mut step = (1.1 * p0.an.phi / -slope).min(-1e-9);
        let (mut mf, mut pf) = (0.0, p0);
        loop {
            let mu = (mf + step).max(lo);
            let p = prob.eval(scaled(&base, mu))?;
            if !p.feasible() {
                return illinois(prob, &base, (mu, p), (mf, pf), tol).map(Some);
            }
            (mf, pf) = (mu, p);
            if mu <= lo {
                return Ok(Some(pf));
            }
            step *= 2.0;
        }
    } else {
        let mut step = if p0.an.phi.is_finite() {
            (1.1 * p0.an.phi / -slope).max(1e-9)
        } else {
            0.1
        };
        let (mut mi, mut pi) = (0.0, p0);
        loop {
            if mi >= hi {
                return Ok(None);
            }
            let mu = (mi + step).min(hi);
            let p = prob.eval(scaled(&base, mu))?;
            if p.feasible() {
                return illinois(prob, &base, (mi, pi), (mu, p), tol).map(Some);
            }
            (mi, pi) = (mu, p);
            step *= 2.0;
        }
    }
}

/// Illinois iteration between an infeasible `(mi, pi)` and a feasible `(mf, pf)`.
fn illinois(
    prob: &mut Problem,
    base: &[f64],
    (mut mi, pi): (f64, Point),
    (mut mf, mut pf): (f64, Point),
    tol: f64,
) -> Result<Point, PlanError> {
    // weighted end values (Illinois halves the one that is kept twice) and true ones
    let mut fi = pi.an.phi;
    let mut ff = pf.an.phi;
    let mut fi_true = fi;
    let mut side = 0i8; // which end was kept last: +1 infeasible end moved, -1 feasible
    let tol = tol.max(SCALE_TOL);
    for _ in 0..100 {
        // the secant through the true end values predicts how far the feasible end is
        // from the boundary; stop when that (or the bracket) is below the tolerance
        let predicted = if fi_true.is_finite() {
            pf.an.phi * (mi - mf) / (fi_true - pf.an.phi)
        } else {
            f64::INFINITY
        };
        if (mi - mf).abs() < tol || pf.an.phi >= -PHI_TOL || predicted.abs() < 0.5 * tol {
            break;
        }
        let mut mu = if fi.is_finite() && fi > ff {
            mf + (mi - mf) * ff / (ff - fi)
        } else {
            0.5 * (mi + mf)
        };
        let (a, b) = if mi < mf { (mi, mf) } else { (mf, mi) };
        if !(mu > a && mu < b) {
            mu = 0.5 * (mi + mf);
        }
        let p = prob.eval(scaled(base, mu))?;
        let f = p.an.phi;
        if p.feasible() {
            (mf, ff, pf) = (mu, f, p);
            if side == -1 {
                fi *= 0.5;
            }
            side = -1;
        } else {
            (mi, fi, fi_true) = (mu, f, f);
            if side == 1 {
                ff *= 0.5;
            }
            side = 1;
        }
    }
    Ok(pf)
}
