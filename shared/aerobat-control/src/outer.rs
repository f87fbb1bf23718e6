//! The position loop of Sec. III: Eqs. 6-7, the attitude map (Eqs. 9-13), the body rates
//! (Eqs. 16-19) and the free-fall hold.

use crate::{
    check_reference, diag, finite, finite1, unit, AttitudeCommand, ControlError, PositionGains, StateEstimate,
};
use aerobat_math::{FlatOutput, Quat, Vec3};
use aerobat_model::flatness::{attitude_from_force, body_rates};
use aerobat_model::VehicleParams;
use serde::{Deserialize, Serialize};

/// Everything the position loop remembers between steps (serde, for replays that start
/// mid-flight).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
pub struct OuterState {
    /// Integral of the position error `e_i = int e_p dt` (Eq. 6), m s, per axis; always
    /// within `+-integral_limit`.
    pub integral: Vec3,
    /// Feedback acceleration `r_ddot_fb` of the previous step (Eq. 6), m/s^2; `None`
    /// before the first step.
    pub prev_feedback: Option<Vec3>,
    /// Low-passed backward difference of `r_ddot_fb`, m/s^3 (enters `F_dot`, Eq. 19).
    pub feedback_rate: Vec3,
    /// Attitude command of the previous step (sign continuity and the free-fall hold);
    /// `None` before the first step.
    pub prev_q_d: Option<Quat>,
    /// Body-rate command of the previous step, rad/s (the free-fall hold).
    pub prev_omega_d: Vec3,
    /// The sigma the loop flies with (Eq. 11): it follows the reference's sigma, but
    /// switches only where that keeps the thrust axis continuous; 0 before the first step.
    #[serde(default)]
    pub sigma: f64,
    /// How long a planned sigma switch of the reference has waited to be taken, s.
    #[serde(default)]
    pub switch_wait: f64,
    /// The reference's sigma at the previous step (0 before the first step).
    #[serde(default)]
    pub ref_sigma: f64,
}

/// The 100 Hz position loop of Sec. III (see the crate docs for the equations).
///
/// **Anti-windup.** Each component of `e_i` is clamped to `+-integral_limit`. In
/// addition, on a step whose command is *saturated* (`||F||` above what the four motors
/// can give with the commanded sigma, `4 f_max` upright or `4 |f_min|` inverted) or
/// *held* (free fall or singular attitude map), an axis integrates only when that
/// shrinks `|e_i|` on that axis (conditional integration): the integral never grows while
/// its growth cannot act.
///
/// **Derivative of the feedback.** `d/dt r_ddot_fb` is the backward difference of the
/// feedback acceleration over the step's `dt`, passed through a first-order low-pass of
/// time constant `feedback_rate_filter` (`alpha = dt / (tau + dt)`); zero on the first
/// step. It only shapes the feed-forward body rates `Omega_d`.
///
/// **Hold.** While `||F|| < free_fall_force`, or when the attitude map has no answer
/// (`F` straight down relative to sigma), `q_d` and `Omega_d` keep their previous values
/// and [`AttitudeCommand::held`] is set; on a first step with nothing to hold, the
/// estimated attitude and zero rates are used. The thrust is then the component of `F`
/// along the held body z axis, `f_total = F . b3(q_d)`.
///
/// **Sign of Eq. 11 (sigma).** The commanded body z axis is `b3 = sigma F / ||F||` and the
/// thrust `f_total = sigma ||F||`. The loop flies with the reference's `sigma_d` whenever
/// that keeps the commanded axis within 90 deg of the previous command (it always does
/// away from `F = 0`: a real turn of more than 90 deg in one 10 ms step never happens).
/// Otherwise the force demand has reversed, which happens only where `F` passes through
/// or near zero:
/// * at a **planned switch** (the reference changed sigma at a free-fall node,
///   Sec. IV.B), the commanded force, with feedback, reverses a little earlier or later
///   than the reference's: the loop keeps the old sign, holding the command, until the
///   new one keeps the axis (the force has reversed), or after `max_sigma_switch_wait`;
/// * **without a planned switch** (braking harder than gravity, Fig. 5: `F` points down
///   while the vehicle stays upright), a vehicle that can reverse its thrust (variable
///   pitch) flies with the opposite sign, negative thrust, instead of turning over; a
///   fixed-pitch vehicle holds its attitude.
///
/// While the command is held near free fall the attitude follows the reference's own
/// force with the sign that keeps the axis. This gives the paper's "small corner" in the
/// commanded attitude (Fig. 2).
///
/// Known limit: when the demand turns from up to down *through the horizontal* with a
/// sizeable magnitude (braking harder than g while accelerating sideways by more than
/// about `free_fall_force / m`), each step turns less than 90 deg and the commanded axis
/// follows it over, as the planner's own attitude map (Eqs. 9-13 with a fixed sigma)
/// does; an upright vehicle cannot make a horizontal force without tilting 90 deg.
#[derive(Clone, Debug)]
pub struct OuterLoop {
    gains: PositionGains,
    mass: f64,
    gravity: Vec3,
    /// Largest `||F||` the motors can give upright (`4 f_max`), N.
    capacity_up: f64,
    /// Largest `||F||` the motors can give with reversed thrust (`4 max(-f_min, 0)`), N.
    capacity_down: f64,
    state: OuterState,
}

impl OuterLoop {
    /// New position loop for `vehicle` with `gains`; both are validated first.
    pub fn new(vehicle: &VehicleParams, gains: &PositionGains) -> Result<Self, ControlError> {
        vehicle.validate()?;
        gains.validate()?;
        Ok(Self {
            gains: *gains,
            mass: vehicle.mass,
            gravity: vehicle.gravity_vector(),
            capacity_up: 4.0 * vehicle.actuator.f_max,
            capacity_down: 4.0 * (-vehicle.actuator.f_min).max(0.0),
            state: OuterState::default(),
        })
    }

    /// The gains in use.
    pub fn gains(&self) -> &PositionGains {
        &self.gains
    }

    /// A copy of the loop's memory (for replays).
    pub fn state(&self) -> OuterState {
        self.state
    }

    /// Restores a saved memory. Refused, leaving the loop untouched, when a value is not
    /// finite, a saved attitude is no quaternion, or the integral exceeds its limit.
    pub fn restore(&mut self, s: &OuterState) -> Result<(), ControlError> {
        finite(&s.integral, "state.integral")?;
        for k in 0..3 {
            if s.integral[k].abs() > self.gains.integral_limit[k] {
                return Err(ControlError::InvalidState(
                    "state.integral exceeds integral_limit",
                ));
            }
        }
        if let Some(fb) = &s.prev_feedback {
            finite(fb, "state.prev_feedback")?;
        }
        finite(&s.feedback_rate, "state.feedback_rate")?;
        let prev_q_d = match &s.prev_q_d {
            Some(q) => Some(unit(q, "state.prev_q_d")?),
            None => None,
        };
        finite(&s.prev_omega_d, "state.prev_omega_d")?;
        if !(s.sigma == 0.0 || s.sigma == 1.0 || s.sigma == -1.0) {
            return Err(ControlError::InvalidState("state.sigma"));
        }
        if !(s.ref_sigma == 0.0 || s.ref_sigma == 1.0 || s.ref_sigma == -1.0) {
            return Err(ControlError::InvalidState("state.ref_sigma"));
        }
        if !(s.switch_wait >= 0.0 && s.switch_wait.is_finite()) {
            return Err(ControlError::InvalidState("state.switch_wait"));
        }
        self.state = OuterState { prev_q_d, ..*s };
        Ok(())
    }

    /// Forgets all memory (integral, derivative, previous command).
    pub fn reset(&mut self) {
        self.state = OuterState::default();
    }

    /// Feedback acceleration of Eq. 6 for the errors and the integral `e_i`, m/s^2.
    #[inline]
    fn feedback(&self, e_p: &Vec3, e_i: &Vec3, e_d: &Vec3) -> Vec3 {
        let g = &self.gains;
        -diag(&g.kp, e_p) - diag(&g.ki, e_i) - diag(&g.kd, e_d) + self.gravity
    }

    /// One step of the position loop: `estimate` now, the reference sample `reference`
    /// for now, and `dt` (s) since the previous step (the integration and differentiation
    /// step). On `Err` the state is untouched.
    pub fn update(
        &mut self,
        estimate: &StateEstimate,
        reference: &FlatOutput,
        dt: f64,
    ) -> Result<AttitudeCommand, ControlError> {
        if !(dt > 0.0 && dt.is_finite()) {
            return Err(ControlError::InvalidDt(dt));
        }
        finite(&estimate.pos, "estimate.pos")?;
        finite(&estimate.vel, "estimate.vel")?;
        let q_est = unit(&estimate.q, "estimate.q")?;
        finite(&estimate.omega, "estimate.omega")?;
        check_reference(reference)?;
        let gains = &self.gains;
        let st = &self.state;
        // The sign to fly with (see the type docs), from the previous command's axis and
        // the force demand without the new integral step.
        let reversible = self.capacity_down > 0.0;
        let prev_sigma = if st.sigma == 0.0 {
            reference.sigma
        } else {
            st.sigma
        };
        let prev_ref = if st.ref_sigma == 0.0 {
            reference.sigma
        } else {
            st.ref_sigma
        };
        let f0 = self.mass
            * (reference.acc
                + self.feedback(
                    &(estimate.pos - reference.pos),
                    &st.integral,
                    &(estimate.vel - reference.vel),
                ));
        let b3_prev = st.prev_q_d.map(|q| q.body_z());
        // does flying with sign `s` keep the thrust axis within 90 deg of the last command?
        let keeps = |s: f64| b3_prev.is_none_or(|b| s * f0.dot(&b) >= 0.0);
        // a planned switch (the reference changed its sigma) not yet taken
        let pending = reference.sigma != prev_sigma && (reference.sigma != prev_ref || st.switch_wait > 0.0);
        let (sigma, switch_wait, waiting) = if keeps(reference.sigma) {
            (reference.sigma, 0.0, false)
        } else if pending {
            if st.switch_wait + dt > gains.max_sigma_switch_wait {
                (reference.sigma, 0.0, false)
            } else {
                (prev_sigma, st.switch_wait + dt, true)
            }
        } else if reversible && keeps(-reference.sigma) {
            // the demand reversed without a planned switch (braking harder than g):
            // reverse the thrust, keep the axis
            (-reference.sigma, 0.0, false)
        } else {
            // fixed pitch cannot reverse: hold rather than turn over
            (prev_sigma, 0.0, !keeps(prev_sigma))
        };

        // Eq. 6 errors, and the integral advanced by one (rectangular) step, clamped.
        let e_p = estimate.pos - reference.pos;
        let e_d = estimate.vel - reference.vel;
        let mut e_i = st.integral + e_p * dt;
        for k in 0..3 {
            let lim = gains.integral_limit[k];
            e_i[k] = e_i[k].clamp(-lim, lim);
        }
        // Eq. 7 with the tentative integral, to decide saturation / hold.
        let f_try = self.mass * (reference.acc + self.feedback(&e_p, &e_i, &e_d));
        let capacity = if sigma > 0.0 {
            self.capacity_up
        } else {
            self.capacity_down
        };
        let n_try = f_try.norm();
        if n_try > capacity
            || n_try < gains.free_fall_force
            || attitude(&f_try, sigma, reference.sigma, reference.yaw).is_none()
        {
            // Conditional integration: keep an axis' new integral only if it shrank.
            for k in 0..3 {
                if e_i[k].abs() > st.integral[k].abs() {
                    e_i[k] = st.integral[k];
                }
            }
        }
        let fb = self.feedback(&e_p, &e_i, &e_d);
        let f = self.mass * (reference.acc + fb);
        finite(&f, "force demand")?;

        // d/dt r_ddot_fb: backward difference, first-order low-pass.
        let fb_rate = match &st.prev_feedback {
            Some(prev) => {
                let raw = (fb - prev) / dt;
                let alpha = dt / (gains.feedback_rate_filter + dt);
                st.feedback_rate + alpha * (raw - st.feedback_rate)
            }
            None => Vec3::zeros(),
        };
        finite(&fb_rate, "feedback rate")?;
        // F_dot = m (jerk_d + d/dt r_ddot_fb), the input of Eq. 19.
        let f_dot = self.mass * (reference.jerk + fb_rate);

        let prev_q = st.prev_q_d.unwrap_or(q_est);
        let computed = if !waiting && f.norm() >= gains.free_fall_force {
            attitude(&f, sigma, reference.sigma, reference.yaw)
        } else {
            None
        };
        let (q_d, omega_d, held) = match computed {
            Some(q) => {
                // Renormalised: near the singular direction Eq. 12 loses digits to
                // cancellation in 1 + n_z.
                let q = q.normalized().same_hemisphere_as(&prev_q);
                // with the reference's family of attitudes (see `attitude`)
                let w = if sigma == reference.sigma {
                    body_rates(&q, &f, &f_dot, reference.yaw_rate)
                } else {
                    body_rates(&q, &-f, &-f_dot, reference.yaw_rate)
                };
                (q, w, false)
            }
            // Held: near free fall the direction of F is set by the feedback alone, so the
            // attitude follows the reference's own force m (a_d + g) (smooth through its
            // zero crossing, with the reference's sigma); at the crossing itself, or if
            // that has no attitude either, the previous command is kept (Sec. III).
            None => {
                let f_ref = self.mass * (reference.acc + self.gravity);
                // the sign that keeps the axis continuous, as for the demand itself
                let s_ref = match b3_prev {
                    Some(b3) if reversible && f_ref.dot(&b3) < 0.0 => -1.0,
                    Some(_) if reversible => 1.0,
                    _ => reference.sigma,
                };
                match (f_ref.norm() > 1e-6 && b3_prev.is_none_or(|b| s_ref * f_ref.dot(&b) >= 0.0))
                    .then(|| attitude(&f_ref, s_ref, reference.sigma, reference.yaw))
                    .flatten()
                {
                    Some(q) => {
                        let q = q.normalized().same_hemisphere_as(&prev_q);
                        let j = self.mass * reference.jerk;
                        let w = if s_ref == reference.sigma {
                            body_rates(&q, &f_ref, &j, reference.yaw_rate)
                        } else {
                            body_rates(&q, &-f_ref, &-j, reference.yaw_rate)
                        };
                        (q, w, true)
                    }
                    None => (prev_q, st.prev_omega_d, true),
                }
            }
        };
        finite(&omega_d, "body-rate demand")?;
        let f_total = f.dot(&q_d.body_z());
        finite1(f_total, "thrust demand")?;

        self.state = OuterState {
            integral: e_i,
            prev_feedback: Some(fb),
            feedback_rate: fb_rate,
            prev_q_d: Some(q_d),
            prev_omega_d: omega_d,
            sigma,
            switch_wait,
            ref_sigma: reference.sigma,
        };
        Ok(AttitudeCommand {
            q_d,
            omega_d,
            f_total,
            sigma,
            held,
        })
    }
}

/// The desired attitude for force `f` flown with sign `sigma` (body z = `sigma F/|F|`),
/// in the family of attitudes of the reference's sign `ref_sigma`. With the reference's
/// own sign it is Eqs. 9-13 ([`attitude_from_force`]). Flying the opposite sign (an
/// unplanned reversal, negative thrust while braking harder than g) it is the
/// reference's map applied to `-F`: the same body axis, but the heading convention of the
/// attitude the vehicle already has, so nothing jumps when the thrust reverses, and the
/// map is regular exactly where the reversal happens (`F` straight down for an upright
/// reference, where the inverted map of `F` itself is singular and would take its heading
/// from the noise in the horizontal components of `F`).
fn attitude(f: &Vec3, sigma: f64, ref_sigma: f64, yaw: f64) -> Option<aerobat_math::Quat> {
    if sigma == ref_sigma {
        attitude_from_force(f, sigma, yaw)
    } else {
        attitude_from_force(&-f, ref_sigma, yaw)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::common::{position_gains, vehicle};
    use nalgebra::UnitQuaternion;

    fn vp() -> VehicleParams {
        vehicle()
    }

    fn gains() -> PositionGains {
        position_gains()
    }

    fn at(pos: Vec3, q: Quat) -> StateEstimate {
        StateEstimate {
            pos,
            vel: Vec3::zeros(),
            q,
            omega: Vec3::zeros(),
        }
    }

    #[test]
    fn hover_gives_weight_and_yaw_attitude() {
        // GIVEN the vehicle exactly on a hover reference with heading psi
        // WHEN the position loop runs THEN F = (0, 0, m g) so f_total = m g (Eq. 7 note),
        // q_d is the pure heading attitude (body x at psi in the horizontal plane, body z
        // up: built with nalgebra as the oracle), Omega_d = 0 and nothing is held.
        let p = vp();
        let mg = p.mass * p.gravity;
        for yaw in [0.0, 0.7, -2.5, 3.1] {
            let mut ol = OuterLoop::new(&p, &gains()).unwrap();
            let r = FlatOutput::hover(Vec3::new(1.0, -2.0, 1.5), yaw);
            for _ in 0..5 {
                let c = ol.update(&at(r.pos, Quat::from_yaw(yaw)), &r, 0.01).unwrap();
                assert!((c.f_total - mg).abs() < 1e-12);
                let oracle = Quat::from_nalgebra(&UnitQuaternion::from_euler_angles(0.0, 0.0, yaw));
                assert!(c.q_d.angle_to(&oracle) < 1e-7, "yaw {yaw}: {:?}", c.q_d);
                assert!(c.omega_d.norm() < 1e-12 && !c.held && c.sigma == 1.0);
            }
        }
    }

    #[test]
    fn feedback_follows_eq6_and_eq7() {
        // GIVEN position, velocity errors and a feed-forward acceleration WHEN one step
        // runs THEN f_total equals m ||a_d - kp e_p - ki e_p dt - kd e_d + g|| computed by
        // hand, and the body z axis of q_d points along that force.
        let p = vp();
        let mut ol = OuterLoop::new(&p, &gains()).unwrap();
        let mut r = FlatOutput::hover(Vec3::zeros(), 0.0);
        r.acc = Vec3::new(1.0, 0.0, 0.5);
        let est = StateEstimate {
            pos: Vec3::new(0.1, -0.05, 0.0),
            vel: Vec3::new(0.0, 0.2, -0.1),
            q: Quat::IDENTITY,
            omega: Vec3::zeros(),
        };
        let dt = 0.01;
        let c = ol.update(&est, &r, dt).unwrap();
        let e_p = est.pos;
        // the shipped gains are equal on all axes: scalars suffice for the hand formula
        let g = gains();
        let (kp, ki, kd) = (g.kp[0], g.ki[0], g.kd[0]);
        assert!(g.kp == [kp; 3] && g.ki == [ki; 3] && g.kd == [kd; 3]);
        let by_hand = p.mass * (r.acc - kp * e_p - ki * e_p * dt - kd * est.vel + Vec3::new(0.0, 0.0, 9.81));
        assert!((c.f_total - by_hand.norm()).abs() < 1e-12);
        assert!((c.q_d.body_z() - by_hand.normalize()).norm() < 1e-12);
        assert!((ol.state().integral - e_p * dt).norm() < 1e-15);
    }

    #[test]
    fn inverted_hover_gives_negative_thrust_and_body_z_down() {
        // GIVEN an inverted hover reference (sigma = -1) WHEN the loop runs
        // THEN f_total = -m g and the desired body z axis points down.
        let p = vp();
        let mut ol = OuterLoop::new(&p, &gains()).unwrap();
        let mut r = FlatOutput::hover(Vec3::zeros(), 0.4);
        r.sigma = -1.0;
        let c = ol.update(&at(Vec3::zeros(), Quat::IDENTITY), &r, 0.01).unwrap();
        assert!((c.f_total + p.mass * p.gravity).abs() < 1e-12);
        assert!((c.q_d.body_z() + Vec3::z()).norm() < 1e-12);
        assert_eq!(c.sigma, -1.0);
    }

    #[test]
    fn free_fall_holds_the_previous_attitude_and_rates() {
        // GIVEN a step that tilts the command with a yaw rate, THEN a free-fall sample
        // (a_d = -g, no error: ||F|| = 0) WHEN the loop runs THEN q_d and Omega_d are the
        // previous ones exactly, the command is flagged held and the thrust is ~0.
        let p = vp();
        let mut ol = OuterLoop::new(&p, &gains()).unwrap();
        let mut r = FlatOutput::hover(Vec3::zeros(), 0.0);
        r.acc = Vec3::new(3.0, 0.0, 0.0);
        r.jerk = Vec3::new(0.0, 2.0, 0.0);
        r.yaw_rate = 0.5;
        let first = ol.update(&at(Vec3::zeros(), Quat::IDENTITY), &r, 0.01).unwrap();
        assert!(!first.held && first.omega_d.norm() > 0.1);
        let mut ff = FlatOutput::hover(Vec3::zeros(), 1.0);
        ff.acc = Vec3::new(0.0, 0.0, -9.81);
        ff.t = 0.01;
        let integral = ol.state().integral;
        for _ in 0..3 {
            let c = ol.update(&at(Vec3::zeros(), Quat::IDENTITY), &ff, 0.01).unwrap();
            assert!(c.held);
            assert_eq!(c.q_d, first.q_d);
            assert_eq!(c.omega_d, first.omega_d);
            assert!(c.f_total.abs() < 1e-12);
        }
        // and the integral did not grow while held (the errors are zero here: it stays)
        assert_eq!(ol.state().integral, integral);
        // a force straight down with sigma = +1 (braking harder than g): the variable-pitch
        // vehicle reverses its thrust and stays upright at the reference's heading, the
        // thrust is m (a_z + g) < 0 along body z (regular: not held)
        let mut down = ff;
        down.acc = Vec3::new(0.0, 0.0, -20.0);
        let c = ol
            .update(&at(Vec3::zeros(), Quat::IDENTITY), &down, 0.01)
            .unwrap();
        assert!(!c.held && c.sigma == -1.0);
        assert!((c.q_d.body_z() - Vec3::z()).norm() < 1e-9);
        assert!(
            (c.q_d.to_euler().2 - 1.0).abs() < 1e-9,
            "heading {:?}",
            c.q_d.to_euler()
        );
        let expect = p.mass * (-20.0 + 9.81);
        assert!((c.f_total - expect).abs() < 1e-9);
    }

    #[test]
    fn attitude_commands_are_sign_continuous() {
        // GIVEN a force direction that sweeps once around a cone and a yaw that winds
        // through +-pi several times WHEN the loop runs along it THEN consecutive
        // commands never flip hemisphere (q_d(t_k) . q_d(t_k-1) >= 0; the dot product of
        // a smooth path is near 1), although the raw map wraps its sign.
        let p = vp();
        let mut ol = OuterLoop::new(&p, &gains()).unwrap();
        let mut prev: Option<Quat> = None;
        let mut raw_flips = 0;
        let mut raw_prev: Option<Quat> = None;
        for k in 0..2000 {
            let t = k as f64 * 0.01;
            let yaw = (1.9 * t).sin().atan2((1.9 * t).cos()); // wrapped to (-pi, pi]
            let mut r = FlatOutput::hover(Vec3::zeros(), yaw);
            r.yaw_rate = 1.9;
            r.acc = Vec3::new(4.0 * (0.5 * t).cos(), 4.0 * (0.5 * t).sin(), 0.0);
            r.t = t;
            let c = ol.update(&at(Vec3::zeros(), Quat::IDENTITY), &r, 0.01).unwrap();
            if let Some(pq) = prev {
                assert!(c.q_d.dot(&pq) > 0.99, "k = {k}");
            }
            prev = Some(c.q_d);
            let raw = attitude_from_force(&(p.mass * (r.acc + p.gravity_vector())), 1.0, r.yaw).unwrap();
            if let Some(rp) = raw_prev {
                if raw.dot(&rp) < 0.0 {
                    raw_flips += 1;
                }
            }
            raw_prev = Some(raw);
        }
        assert!(raw_flips > 0, "the test must exercise the double cover");
    }

    #[test]
    fn integral_is_bounded_and_does_not_wind_up_while_saturated() {
        // GIVEN a constant 0.3 m error in z for 100 s WHEN the loop runs THEN |e_i| never
        // exceeds integral_limit (the shipped file's), although 0.3 * 100 = 30 m s would
        // accumulate, and it ends pinned at the limit.
        let p = vp();
        let g = gains();
        let lim = g.integral_limit[2];
        assert!(lim < 30.0, "the test needs a limit below what would accumulate");
        let mut ol = OuterLoop::new(&p, &g).unwrap();
        let r = FlatOutput::hover(Vec3::zeros(), 0.0);
        for _ in 0..10_000 {
            ol.update(&at(Vec3::new(0.0, 0.0, -0.3), Quat::IDENTITY), &r, 0.01)
                .unwrap();
            assert!(ol.state().integral.z.abs() <= lim);
        }
        assert_eq!(ol.state().integral.z, -lim); // e_p = z - z_d = -0.3 < 0
                                                 // GIVEN an error so large that ||F|| exceeds 4 f_max (12 N) WHEN it persists
                                                 // THEN the integral does not move at all (it would only grow).
        let mut ol = OuterLoop::new(&p, &gains()).unwrap();
        for _ in 0..100 {
            let c = ol
                .update(&at(Vec3::new(0.0, 0.0, -5.0), Quat::IDENTITY), &r, 0.01)
                .unwrap();
            assert!(c.f_total > 12.0, "beyond 4 f_max");
            assert_eq!(ol.state().integral, Vec3::zeros());
        }
        // but it may shrink while saturated (F points straight down beyond 4 |f_min|)
        let mut s = ol.state();
        s.integral = Vec3::new(0.0, 0.0, -0.8 * lim);
        ol.restore(&s).unwrap();
        let c = ol
            .update(&at(Vec3::new(0.0, 0.0, 5.0), Quat::IDENTITY), &r, 0.01)
            .unwrap();
        assert!(c.f_total < -12.0, "saturated: {}", c.f_total);
        // e_p * dt = 5 * 0.01 = 0.05 m s towards zero, clamped at the limit
        let expect = (-0.8 * lim + 0.05).clamp(-lim, lim);
        assert!((ol.state().integral.z - expect).abs() < 1e-12);
    }

    #[test]
    fn invalid_inputs_are_named_and_leave_the_state_untouched() {
        // GIVEN a loop with some memory WHEN a step gets an invalid input THEN the error
        // names it and the state equals the one before.
        let p = vp();
        let mut ol = OuterLoop::new(&p, &gains()).unwrap();
        let r = FlatOutput::hover(Vec3::zeros(), 0.0);
        let est = at(Vec3::new(0.1, 0.0, 0.0), Quat::IDENTITY);
        ol.update(&est, &r, 0.01).unwrap();
        let before = ol.state();
        let nan = f64::NAN;
        let mut e = est;
        e.vel.y = nan;
        assert_eq!(
            ol.update(&e, &r, 0.01),
            Err(ControlError::NotFinite("estimate.vel"))
        );
        let mut e = est;
        e.q = Quat::new(0.0, 0.0, 0.0, 0.0);
        assert_eq!(
            ol.update(&e, &r, 0.01),
            Err(ControlError::NotAQuaternion("estimate.q"))
        );
        let mut rr = r;
        rr.jerk.z = f64::INFINITY;
        assert_eq!(
            ol.update(&est, &rr, 0.01),
            Err(ControlError::NotFinite("reference.jerk"))
        );
        let mut rr = r;
        rr.sigma = 0.0;
        assert_eq!(
            ol.update(&est, &rr, 0.01),
            Err(ControlError::InvalidSigma {
                what: "reference.sigma",
                value: 0.0
            })
        );
        for dt in [0.0, -0.01, nan, f64::INFINITY] {
            assert!(matches!(ol.update(&est, &r, dt), Err(ControlError::InvalidDt(_))));
        }
        let mut e = est;
        e.pos.x = 1e308; // finite, but k_p e_p overflows
        assert_eq!(
            ol.update(&e, &r, 0.01),
            Err(ControlError::NotFinite("force demand"))
        );
        assert_eq!(ol.state(), before);
        let msg = ControlError::NotFinite("reference.jerk").to_string();
        assert!(msg.contains("reference.jerk"), "{msg}");
    }

    #[test]
    fn state_round_trips_through_serde_and_restores_a_replay() {
        // GIVEN a loop mid-flight WHEN its state is saved (JSON), restored into a fresh
        // loop and both are stepped with the same inputs THEN the outputs are identical.
        let p = vp();
        let mut a = OuterLoop::new(&p, &gains()).unwrap();
        let mut r = FlatOutput::hover(Vec3::zeros(), 0.3);
        for k in 0..50 {
            r.acc = Vec3::new((k as f64 * 0.1).sin(), 0.0, 0.2);
            a.update(
                &at(Vec3::new(0.01 * k as f64, 0.0, 0.0), Quat::IDENTITY),
                &r,
                0.01,
            )
            .unwrap();
        }
        let json = serde_json::to_string(&a.state()).unwrap();
        let mut b = OuterLoop::new(&p, &gains()).unwrap();
        b.restore(&serde_json::from_str(&json).unwrap()).unwrap();
        let est = at(Vec3::new(0.3, 0.1, 0.0), Quat::IDENTITY);
        assert_eq!(
            a.update(&est, &r, 0.01).unwrap(),
            b.update(&est, &r, 0.01).unwrap()
        );
        // a corrupt state is refused
        let mut bad = a.state();
        bad.integral.x = 7.0;
        assert!(b.restore(&bad).is_err());
        let mut bad = a.state();
        bad.prev_q_d = Some(Quat::new(0.0, 0.0, 0.0, 0.0));
        assert!(b.restore(&bad).is_err());
    }

    #[test]
    fn body_rates_follow_a_rotating_force() {
        // GIVEN a force that turns at a known rate about the inertial y axis (acc_d along
        // x grows linearly, jerk given, no error) WHEN the loop runs THEN Omega_d's y
        // component is the rate of the thrust direction, d/dt atan(a_x / g) =
        // j g / (g^2 + a_x^2) (analytic oracle), and Omega_z equals the yaw rate.
        let p = vp();
        let mut ol = OuterLoop::new(&p, &gains()).unwrap();
        let (j, g) = (2.0, 9.81);
        for k in 0..20 {
            let t = 0.01 * k as f64;
            let mut r = FlatOutput::hover(Vec3::zeros(), 0.0);
            r.acc = Vec3::new(j * t, 0.0, 0.0);
            r.jerk = Vec3::new(j, 0.0, 0.0);
            r.t = t;
            let c = ol.update(&at(Vec3::zeros(), Quat::IDENTITY), &r, 0.01).unwrap();
            let ax = j * t;
            assert!(
                (c.omega_d.y - j * g / (g * g + ax * ax)).abs() < 1e-9,
                "{}",
                c.omega_d
            );
            assert!(c.omega_d.x.abs() < 1e-12 && c.omega_d.z.abs() < 1e-12);
        }
    }
}
