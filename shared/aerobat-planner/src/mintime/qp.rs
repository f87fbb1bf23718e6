//! The convex subproblem of one SQP iteration, solved by clarabel:
//!
//! ```text
//! minimise    g^T d + 1/2 d^T H d
//! subject to  a_k^T d <= b_k      (linearised motor bounds)
//!             lo_j <= d_j <= hi_j (trust region and the minimum segment time)
//! ```
//!
//! `H` must be symmetric positive definite (the damped BFGS matrix is).

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};

/// Solution of the subproblem.
pub struct QpStep {
    /// Primal step `d`.
    pub d: Vec<f64>,
    /// Multipliers of the rows `a_k^T d <= b_k` (>= 0).
    pub z: Vec<f64>,
}

/// Solves the subproblem. `h` is row-major `n x n`. The error is the clarabel status.
pub fn solve(
    h: &[f64],
    g: &[f64],
    rows: &[(Vec<f64>, f64)],
    lo: &[f64],
    hi: &[f64],
) -> Result<QpStep, String> {
    let n = g.len();
    let k = rows.len();
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    if !(finite(h)
        && finite(g)
        && finite(lo)
        && finite(hi)
        && rows.iter().all(|(a, b)| finite(a) && b.is_finite()))
    {
        return Err("non-finite QP data".into());
    }
    let m = k + 2 * n;
    // P: upper triangle, column by column
    let mut pc = Vec::with_capacity(n + 1);
    let mut pr = Vec::new();
    let mut pv = Vec::new();
    pc.push(0);
    for j in 0..n {
        for i in 0..=j {
            let v = 0.5 * (h[i * n + j] + h[j * n + i]);
            if v != 0.0 {
                pr.push(i);
                pv.push(v);
            }
        }
        pc.push(pr.len());
    }
    let p = CscMatrix::new(n, n, pc, pr, pv);
    // A: thrust rows, then d_j <= hi_j, then -d_j <= -lo_j
    let mut ac = Vec::with_capacity(n + 1);
    let mut ar = Vec::new();
    let mut av = Vec::new();
    ac.push(0);
    for j in 0..n {
        for (r, (a, _)) in rows.iter().enumerate() {
            if a[j] != 0.0 {
                ar.push(r);
                av.push(a[j]);
            }
        }
        ar.push(k + j);
        av.push(1.0);
        ar.push(k + n + j);
        av.push(-1.0);
        ac.push(ar.len());
    }
    let a = CscMatrix::new(m, n, ac, ar, av);
    let mut b = Vec::with_capacity(m);
    b.extend(rows.iter().map(|(_, b)| *b));
    b.extend_from_slice(hi);
    b.extend(lo.iter().map(|l| -l));
    let cones = [SupportedConeT::NonnegativeConeT(m)];
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(100)
        .presolve_enable(false)
        .build()
        .map_err(|e| format!("settings: {e:?}"))?;
    let mut solver =
        DefaultSolver::new(&p, g, &a, &b, &cones, settings).map_err(|e| format!("setup: {e}"))?;
    solver.solve();
    let sol = &solver.solution;
    match sol.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => {}
        s => return Err(format!("{s:?}")),
    }
    if !sol.x.iter().all(|v| v.is_finite()) {
        return Err("non-finite step".into());
    }
    Ok(QpStep {
        d: sol.x.clone(),
        z: sol.z[..k].iter().map(|z| z.max(0.0)).collect(),
    })
}
