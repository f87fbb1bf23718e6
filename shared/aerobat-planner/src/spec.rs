//! Waypoints and their constraints (Sec. IV, IV.B), validated into a [`PathSpec`].

use crate::poly::NCOEF;
use crate::solve::{solve_axes, solve_axes_each, FixedMask, SolveFailure, ALL_FIXED};
use crate::trajectory::{Segment, Trajectory};
use crate::PlanError;
use aerobat_math::{Quat, Vec3};
use serde::{Deserialize, Serialize};

/// A desired attitude at a node (Sec. IV.B, Eq. 28).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AttitudeConstraint {
    /// Roll, deg (Z-Y-X Euler angles, with the waypoint's yaw).
    #[serde(default)]
    pub roll_deg: f64,
    /// Pitch, deg.
    #[serde(default)]
    pub pitch_deg: f64,
    /// Signed thrust per unit mass `f_total / m` at the node, m/s^2: the scale factor of
    /// Eq. 28 (`||F^b|| / m`), negative for thrust along the body -z axis (inverted
    /// flight with variable pitch). Its sign must agree with sigma at the node.
    pub specific_thrust: f64,
}

/// A waypoint as written in a mission file. SI units, angles in degrees.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Waypoint {
    /// Position, m (inertial, z up).
    pub position: [f64; 3],
    /// Heading, deg. Default: the previous waypoint's (0 at the first).
    #[serde(default)]
    pub yaw_deg: Option<f64>,
    /// Fixed velocity, m/s (default: free inside, 0 at the ends).
    #[serde(default)]
    pub velocity: Option<[f64; 3]>,
    /// Fixed acceleration, m/s^2.
    #[serde(default)]
    pub acceleration: Option<[f64; 3]>,
    /// Fixed jerk, m/s^3.
    #[serde(default)]
    pub jerk: Option<[f64; 3]>,
    /// Fixed snap, m/s^4.
    #[serde(default)]
    pub snap: Option<[f64; 3]>,
    /// Attitude constraint (Eq. 28): fixes the acceleration.
    #[serde(default)]
    pub attitude: Option<AttitudeConstraint>,
    /// Instantaneous free fall: acceleration `-g^i`, zero thrust (Sec. IV.B).
    #[serde(default)]
    pub free_fall: bool,
    /// Upright (+1) or inverted (-1) from this waypoint on. Default: unchanged (+1 at the
    /// start). A change is only allowed at a free-fall waypoint, where the thrust passes
    /// through zero and the body axis stays continuous.
    #[serde(default)]
    pub sigma: Option<i8>,
}

/// One node of a validated problem, SI units and radians.
#[derive(Clone, Debug, PartialEq)]
pub struct Node {
    /// Position, m.
    pub pos: Vec3,
    /// Yaw, rad.
    pub yaw: f64,
    /// Fixed derivatives 1..=4 (velocity, acceleration, jerk, snap), SI.
    pub fixed: [Option<Vec3>; 4],
}

/// A validated path problem: nodes and sigma per segment. Solve it for given segment
/// times with [`PathSpec::solve`], or for minimum time with `crate::mintime`.
#[derive(Clone, Debug, PartialEq)]
pub struct PathSpec {
    /// Nodes (at least two).
    pub nodes: Vec<Node>,
    /// Sigma on each segment (`nodes.len() - 1` entries).
    pub sigma: Vec<f64>,
}

fn finite3(a: &[f64; 3]) -> bool {
    a.iter().all(|v| v.is_finite())
}

impl PathSpec {
    /// Validates waypoints (see [`Waypoint`]) for a vehicle with gravity `gravity` (m/s^2).
    /// End waypoints have derivatives 1-4 fixed (zero unless given: hover).
    pub fn from_waypoints(wps: &[Waypoint], gravity: f64) -> Result<Self, PlanError> {
        if wps.len() < 2 {
            return Err(PlanError::TooFewWaypoints(wps.len()));
        }
        let n = wps.len();
        let mut nodes = Vec::with_capacity(n);
        let mut sigma = Vec::with_capacity(n - 1);
        let mut yaw = 0.0;
        let mut cur_sigma = 1.0;
        let bad = |i: usize, field: &str, why: &str| PlanError::BadWaypoint {
            index: i,
            field: field.to_string(),
            reason: why.to_string(),
        };
        for (i, w) in wps.iter().enumerate() {
            if !finite3(&w.position) {
                return Err(bad(i, "position", "must be three finite numbers"));
            }
            for (name, v) in [
                ("velocity", &w.velocity),
                ("acceleration", &w.acceleration),
                ("jerk", &w.jerk),
                ("snap", &w.snap),
            ] {
                if let Some(v) = v {
                    if !finite3(v) {
                        return Err(bad(i, name, "must be three finite numbers"));
                    }
                }
            }
            if let Some(y) = w.yaw_deg {
                if !y.is_finite() {
                    return Err(bad(i, "yaw_deg", "must be finite"));
                }
                yaw = y.to_radians();
            }
            let end = i == 0 || i == n - 1;
            // sigma in effect before and after this node
            let before = cur_sigma;
            if let Some(s) = w.sigma {
                if s != 1 && s != -1 {
                    return Err(bad(i, "sigma", "must be +1 (upright) or -1 (inverted)"));
                }
                cur_sigma = s as f64;
            }
            if i > 0 && cur_sigma != before && !w.free_fall {
                return Err(bad(i, "sigma", "changes here without `free_fall = true`: the attitude would jump by 180 deg; switch sigma only where the thrust passes through zero"));
            }
            let mut acc = w.acceleration.map(Vec3::from);
            if let Some(att) = &w.attitude {
                if acc.is_some() {
                    return Err(bad(i, "attitude", "conflicts with `acceleration`: an attitude constraint fixes the acceleration (Eq. 28)"));
                }
                if w.free_fall {
                    return Err(bad(
                        i,
                        "attitude",
                        "conflicts with `free_fall`: the attitude is undefined in free fall",
                    ));
                }
                if !(att.roll_deg.is_finite() && att.pitch_deg.is_finite() && att.specific_thrust.is_finite())
                {
                    return Err(bad(
                        i,
                        "attitude",
                        "roll_deg, pitch_deg and specific_thrust must be finite",
                    ));
                }
                if att.specific_thrust == 0.0 {
                    return Err(bad(
                        i,
                        "attitude.specific_thrust",
                        "is zero: that is free fall (use `free_fall = true`)",
                    ));
                }
                let sides = [(i > 0).then_some(before), (i < n - 1).then_some(cur_sigma)];
                for s in sides.into_iter().flatten() {
                    if att.specific_thrust.signum() != s {
                        return Err(bad(
                            i,
                            "attitude.specific_thrust",
                            &format!(
                                "has sign {} but sigma is {} here: thrust is sigma * ||F||",
                                att.specific_thrust.signum(),
                                s
                            ),
                        ));
                    }
                }
                // Eq. 28: r_ddot = (f_total / m) q* e_z q - g^i
                let q = Quat::from_euler(att.roll_deg.to_radians(), att.pitch_deg.to_radians(), yaw);
                acc = Some(q.body_z() * att.specific_thrust - Vec3::new(0.0, 0.0, gravity));
            }
            if w.free_fall {
                if acc.is_some() {
                    return Err(bad(i, "free_fall", "conflicts with `acceleration`"));
                }
                acc = Some(Vec3::new(0.0, 0.0, -gravity));
            }
            let mut fixed = [
                w.velocity.map(Vec3::from),
                acc,
                w.jerk.map(Vec3::from),
                w.snap.map(Vec3::from),
            ];
            if end {
                for f in fixed.iter_mut() {
                    f.get_or_insert_with(Vec3::zeros);
                }
            }
            nodes.push(Node {
                pos: Vec3::from(w.position),
                yaw,
                fixed,
            });
            if i < n - 1 {
                // segment i starts here and flies with the sigma now in effect
                sigma.push(cur_sigma);
            }
        }
        for i in 1..n {
            let user_fixed = |w: &Waypoint| {
                w.velocity.is_some()
                    || w.acceleration.is_some()
                    || w.jerk.is_some()
                    || w.snap.is_some()
                    || w.attitude.is_some()
                    || w.free_fall
            };
            if (nodes[i].pos - nodes[i - 1].pos).norm() < 1e-9
                && nodes[i].yaw == nodes[i - 1].yaw
                && !user_fixed(&wps[i])
                && !user_fixed(&wps[i - 1])
            {
                return Err(PlanError::BadWaypoint {
                    index: i,
                    field: "position".into(),
                    reason: format!("repeats waypoint {} (same position and yaw, no derivative constraint): the segment between them is empty", i - 1),
                });
            }
        }
        Ok(Self { nodes, sigma })
    }

    /// Number of segments.
    pub fn segments(&self) -> usize {
        self.nodes.len() - 1
    }

    /// The closed-form trajectory for segment durations `times` (s), one per segment.
    pub fn solve(&self, times: &[f64]) -> Result<Trajectory, PlanError> {
        let nseg = self.segments();
        if times.len() != nseg {
            return Err(PlanError::BadTimes(format!(
                "{} segment times for {} segments",
                times.len(),
                nseg
            )));
        }
        for (i, t) in times.iter().enumerate() {
            if !(t.is_finite() && *t > 0.0) {
                return Err(PlanError::BadTimes(format!(
                    "segment {i} has duration {t} s; durations must be finite and > 0"
                )));
            }
        }
        let nnode = nseg + 1;
        let mut mask: Vec<FixedMask> = Vec::with_capacity(nnode);
        let mut known = vec![0.0; nnode * 5 * 4];
        for (j, node) in self.nodes.iter().enumerate() {
            let mut m = 0u8;
            for k in 0..4 {
                if let Some(v) = node.fixed[k] {
                    m |= 1 << k;
                    for ax in 0..3 {
                        known[(j * 5 + k + 1) * 4 + ax] = v[ax];
                    }
                }
            }
            if j == 0 || j == nnode - 1 {
                m = ALL_FIXED;
            }
            mask.push(m);
            for ax in 0..3 {
                known[(j * 5) * 4 + ax] = node.pos[ax];
            }
            known[(j * 5) * 4 + 3] = node.yaw;
        }
        let map_err = |e: SolveFailure| match e {
            SolveFailure::Singular { node } => PlanError::Singular { waypoint: node },
            SolveFailure::NotFinite => PlanError::NotFinite,
        };
        let interior_free = mask[1..nnode - 1].iter().all(|&m| m == 0);
        let mut segments = Vec::with_capacity(nseg);
        let mut start = 0.0;
        let mut push = |s: usize, coeffs: [[f64; NCOEF]; 4]| {
            segments.push(Segment {
                start,
                duration: times[s],
                coeffs,
                sigma: self.sigma[s],
            });
            start += times[s];
        };
        if interior_free {
            // one elimination for x, y, z and yaw, straight into the segments
            solve_axes_each(times, &mask, &known, 4, |s, c| push(s, [c[0], c[1], c[2], c[3]]))
                .map_err(map_err)?;
        } else {
            // x, y, z share the fixed structure; yaw is free at interior nodes
            let mut k3 = vec![0.0; nnode * 5 * 3];
            let mut ky = vec![0.0; nnode * 5];
            for r in 0..nnode * 5 {
                k3[r * 3..r * 3 + 3].copy_from_slice(&known[r * 4..r * 4 + 3]);
                ky[r] = known[r * 4 + 3];
            }
            let mut ymask = vec![0u8; nnode];
            ymask[0] = ALL_FIXED;
            ymask[nnode - 1] = ALL_FIXED;
            let c3 = solve_axes(times, &mask, &k3, 3).map_err(map_err)?;
            let cy = solve_axes(times, &ymask, &ky, 1).map_err(map_err)?;
            for s in 0..nseg {
                push(s, [c3[s * 3], c3[s * 3 + 1], c3[s * 3 + 2], cy[s]]);
            }
        }
        let tr = Trajectory { segments };
        self.check_sigma_switches(&tr)?;
        Ok(tr)
    }

    /// At a sigma switch the force passes through zero and reverses; the commanded
    /// attitude (`aerobat_model::flatness`) stays continuous only if it passes zero
    /// linearly (non-zero jerk) and perpendicular to the body x axis, the axis of the half
    /// roll that sigma = -1 adds: the flip is a roll. Refuse anything else, naming the node.
    fn check_sigma_switches(&self, tr: &Trajectory) -> Result<(), PlanError> {
        for j in 1..self.segments() {
            if self.sigma[j] == self.sigma[j - 1] {
                continue;
            }
            let s = tr.sample_segment(j, tr.segments[j].start);
            let jerk = s.jerk;
            let heading = Vec3::new(s.yaw.cos(), s.yaw.sin(), 0.0);
            let jn = jerk.norm();
            let bad = |reason: String| PlanError::BadWaypoint {
                index: j,
                field: "sigma".into(),
                reason,
            };
            if !(jn > 1e-6) {
                return Err(bad("switches where the jerk is zero: the thrust must pass through zero linearly, or the body axis flips by 180 deg".into()));
            }
            let along = jerk.dot(&heading) / jn;
            if along.abs() > 0.2 {
                return Err(bad(format!(
                    "switches where the thrust passes zero {:.0} deg off the plane perpendicular to the heading: flips are rolls about the body x axis, so set yaw_deg to put the body x axis across the direction of motion (e.g. yaw 90 deg for a flip along x)",
                    along.abs().asin().to_degrees()
                )));
            }
        }
        Ok(())
    }
}
