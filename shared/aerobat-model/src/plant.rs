//! Newton-Euler dynamics (Eqs. 2-3) with per-motor thrust dynamics, fixed-step RK4.

use crate::{ActuatorKind, Mixer, VehicleParams};
use aerobat_math::{Mat3, Quat, Vec3};
use serde::{Deserialize, Serialize};

/// Full state of the simulated vehicle.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlantState {
    /// Simulated time, s.
    pub t: f64,
    /// Position of the centre of mass `r^i`, m (inertial, z up).
    pub pos: Vec3,
    /// Velocity `r_dot^i`, m/s.
    pub vel: Vec3,
    /// Attitude `q` (Eq. 1 convention, see `aerobat-math`).
    pub q: Quat,
    /// Body rates `Omega^b`, rad/s.
    pub omega: Vec3,
    /// Thrust each motor produces now, N (the state of the motor dynamics).
    pub thrust: [f64; 4],
}

impl PlantState {
    /// At rest in the air at `pos` (m) with heading `yaw` (rad), motors at hover thrust
    /// (upright) of the given vehicle.
    pub fn hover(params: &VehicleParams, pos: Vec3, yaw: f64) -> Self {
        let h = params.hover_thrust_per_motor();
        Self {
            t: 0.0,
            pos,
            vel: Vec3::zeros(),
            q: Quat::from_yaw(yaw),
            omega: Vec3::zeros(),
            thrust: [h; 4],
        }
    }

    /// True when every component is finite.
    pub fn is_finite(&self) -> bool {
        use aerobat_math::finite3;
        self.t.is_finite()
            && finite3(&self.pos)
            && finite3(&self.vel)
            && self.q.is_finite()
            && finite3(&self.omega)
            && self.thrust.iter().all(|f| f.is_finite())
    }
}

#[derive(Clone, Copy)]
struct Deriv {
    vel: Vec3,
    acc: Vec3,
    qdot: Quat,
    omega_dot: Vec3,
    thrust_dot: [f64; 4],
}

/// The simulated vehicle: Eqs. 2-3 plus motor dynamics, integrated with RK4 at a fixed
/// step no longer than `max_step` (default 1 ms, i.e. 1 kHz).
#[derive(Clone, Debug)]
pub struct Plant {
    params: VehicleParams,
    mixer: Mixer,
    j: Mat3,
    j_inv: Mat3,
    g: Vec3,
    max_step: f64,
    state: PlantState,
}

impl Plant {
    /// New plant in `state`. `params` must have passed [`VehicleParams::validate`].
    pub fn new(params: VehicleParams, state: PlantState) -> Self {
        let j = params.inertia_matrix();
        let j_inv = Mat3::from_diagonal(&Vec3::new(
            1.0 / params.inertia[0],
            1.0 / params.inertia[1],
            1.0 / params.inertia[2],
        ));
        Self {
            mixer: params.mixer(),
            g: params.gravity_vector(),
            j,
            j_inv,
            max_step: 1e-3,
            state,
            params,
        }
    }

    /// Sets the longest RK4 step, s (clamped to 1 ms at most).
    pub fn with_max_step(mut self, max_step: f64) -> Self {
        self.max_step = max_step.clamp(1e-6, 1e-3);
        self
    }

    /// The current state.
    pub fn state(&self) -> &PlantState {
        &self.state
    }

    /// Replaces the state (restart from a saved state).
    pub fn set_state(&mut self, s: PlantState) {
        self.state = s;
    }

    /// The vehicle parameters.
    pub fn params(&self) -> &VehicleParams {
        &self.params
    }

    /// Specific force the accelerometer measures, body frame, m/s^2 (thrust / m on body z).
    pub fn specific_force_body(&self) -> Vec3 {
        let ft: f64 = self.state.thrust.iter().sum();
        Vec3::new(0.0, 0.0, ft / self.params.mass)
    }

    /// Advances by `dt` (s) holding the motor commands `cmd` (N) constant (zero-order
    /// hold). Commands are saturated to Eq. 5 first; a NaN command is treated as hover
    /// thrust (the physical rotor cannot spin at NaN).
    pub fn step(&mut self, cmd: &[f64; 4], dt: f64) {
        if !(dt > 0.0 && dt.is_finite()) {
            return;
        }
        let c = cmd.map(|f| self.params.clamp_thrust(f));
        let n = (dt / self.max_step).ceil().max(1.0) as usize;
        let h = dt / n as f64;
        for _ in 0..n {
            self.rk4(&c, h);
        }
    }

    fn deriv(&self, s: &PlantState, cmd: &[f64; 4]) -> Deriv {
        let (ft, m) = self.mixer.forward(&s.thrust);
        // Eq. 2: r_ddot = q* (x) [0, F^b] (x) q / m - g^i
        let acc = s.q.body_to_inertial(&Vec3::new(0.0, 0.0, ft)) / self.params.mass - self.g;
        // Eq. 3: Omega_dot = J^-1 (M - Omega x J Omega)
        let omega_dot = self.j_inv * (m - s.omega.cross(&(self.j * s.omega)));
        let mut thrust_dot = [0.0; 4];
        for i in 0..4 {
            thrust_dot[i] = match self.params.actuator.kind {
                ActuatorKind::VariablePitch { rate_limit, lag } => {
                    ((cmd[i] - s.thrust[i]) / lag).clamp(-rate_limit, rate_limit)
                }
                ActuatorKind::FixedPitch { time_constant } => (cmd[i] - s.thrust[i]) / time_constant,
            };
        }
        Deriv {
            vel: s.vel,
            acc,
            qdot: s.q.derivative(&s.omega),
            omega_dot,
            thrust_dot,
        }
    }

    fn advance(s: &PlantState, d: &Deriv, h: f64) -> PlantState {
        let mut thrust = s.thrust;
        for i in 0..4 {
            thrust[i] += h * d.thrust_dot[i];
        }
        PlantState {
            t: s.t + h,
            pos: s.pos + d.vel * h,
            vel: s.vel + d.acc * h,
            q: Quat::new(
                s.q.w + h * d.qdot.w,
                s.q.x + h * d.qdot.x,
                s.q.y + h * d.qdot.y,
                s.q.z + h * d.qdot.z,
            ),
            omega: s.omega + d.omega_dot * h,
            thrust,
        }
    }

    fn rk4(&mut self, cmd: &[f64; 4], h: f64) {
        let s0 = self.state;
        let k1 = self.deriv(&s0, cmd);
        let k2 = self.deriv(&Self::advance(&s0, &k1, 0.5 * h), cmd);
        let k3 = self.deriv(&Self::advance(&s0, &k2, 0.5 * h), cmd);
        let k4 = self.deriv(&Self::advance(&s0, &k3, h), cmd);
        let w = |a: f64, b: f64, c: f64, d: f64| (a + 2.0 * b + 2.0 * c + d) / 6.0;
        let mut thrust_dot = [0.0; 4];
        for i in 0..4 {
            thrust_dot[i] = w(
                k1.thrust_dot[i],
                k2.thrust_dot[i],
                k3.thrust_dot[i],
                k4.thrust_dot[i],
            );
        }
        let avg = Deriv {
            vel: (k1.vel + 2.0 * k2.vel + 2.0 * k3.vel + k4.vel) / 6.0,
            acc: (k1.acc + 2.0 * k2.acc + 2.0 * k3.acc + k4.acc) / 6.0,
            qdot: Quat::new(
                w(k1.qdot.w, k2.qdot.w, k3.qdot.w, k4.qdot.w),
                w(k1.qdot.x, k2.qdot.x, k3.qdot.x, k4.qdot.x),
                w(k1.qdot.y, k2.qdot.y, k3.qdot.y, k4.qdot.y),
                w(k1.qdot.z, k2.qdot.z, k3.qdot.z, k4.qdot.z),
            ),
            omega_dot: (k1.omega_dot + 2.0 * k2.omega_dot + 2.0 * k3.omega_dot + k4.omega_dot) / 6.0,
            thrust_dot,
        };
        let mut s1 = Self::advance(&s0, &avg, h);
        s1.q = s1.q.normalized();
        self.state = s1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ActuatorParams;

    fn vehicle(kind: ActuatorKind, f_min: f64) -> VehicleParams {
        VehicleParams {
            name: "t".into(),
            mass: 0.58,
            inertia: [0.006, 0.006, 0.011],
            arm: 0.175,
            yaw_coefficient: 0.01,
            gravity: 9.81,
            actuator: ActuatorParams {
                f_min,
                f_max: 3.0,
                kind,
            },
        }
    }

    fn vp() -> VehicleParams {
        vehicle(
            ActuatorKind::VariablePitch {
                rate_limit: 85.0,
                lag: 0.015,
            },
            -3.0,
        )
    }

    #[test]
    fn hover_is_an_equilibrium() {
        // GIVEN hover thrust WHEN simulated for 2 s THEN nothing moves.
        let p = vp();
        let h = p.hover_thrust_per_motor();
        let mut plant = Plant::new(p.clone(), PlantState::hover(&p, Vec3::new(0.0, 0.0, 1.0), 0.3));
        for _ in 0..2000 {
            plant.step(&[h; 4], 1e-3);
        }
        let s = plant.state();
        assert!((s.pos - Vec3::new(0.0, 0.0, 1.0)).norm() < 1e-9 && s.omega.norm() < 1e-12);
        assert!((s.t - 2.0).abs() < 1e-9);
    }

    #[test]
    fn free_fall_matches_ballistics_and_torque_free_spin_conserves_momentum() {
        // GIVEN zero thrust (variable pitch) and an initial spin about a non-principal
        // axis WHEN simulated THEN z follows -g t^2 / 2 (analytic) and the inertial
        // angular momentum and rotational energy are conserved (conservation laws).
        let p = vp();
        let mut s = PlantState::hover(&p, Vec3::zeros(), 0.0);
        s.thrust = [0.0; 4];
        s.omega = Vec3::new(3.0, -2.0, 5.0);
        let mut plant = Plant::new(p.clone(), s);
        let j = p.inertia_matrix();
        let l0 = s.q.body_to_inertial(&(j * s.omega));
        let e0 = 0.5 * s.omega.dot(&(j * s.omega));
        for _ in 0..1000 {
            plant.step(&[0.0; 4], 1e-3);
        }
        let s1 = plant.state();
        assert!((s1.pos.z + 0.5 * 9.81).abs() < 1e-9, "z = {}", s1.pos.z);
        let l1 = s1.q.body_to_inertial(&(j * s1.omega));
        let e1 = 0.5 * s1.omega.dot(&(j * s1.omega));
        assert!((l1 - l0).norm() < 1e-8 * l0.norm(), "{l0} vs {l1}");
        assert!((e1 - e0).abs() < 1e-8 * e0);
    }

    #[test]
    fn motor_dynamics_rate_limit_and_lag() {
        // GIVEN variable pitch WHEN the command swings +3 N -> -3 N THEN the thrust slews at
        // the rate limit (85 N/s: 6 N in ~0.07 s, then a lag tail).
        let p = vp();
        let mut s = PlantState::hover(&p, Vec3::zeros(), 0.0);
        s.thrust = [3.0; 4];
        let mut plant = Plant::new(p.clone(), s);
        plant.step(&[-3.0; 4], 0.03);
        let f = plant.state().thrust[0];
        assert!((f - (3.0 - 85.0 * 0.03)).abs() < 1e-6, "f = {f}");
        // GIVEN fixed pitch WHEN a step is commanded THEN f(t) = c + (f0 - c) e^(-t/tau).
        let p = vehicle(ActuatorKind::FixedPitch { time_constant: 0.08 }, 0.15);
        let mut s = PlantState::hover(&p, Vec3::zeros(), 0.0);
        s.thrust = [0.5; 4];
        let mut plant = Plant::new(p, s);
        plant.step(&[2.5; 4], 0.08);
        let expect = 2.5 + (0.5 - 2.5) * (-1.0f64).exp();
        assert!((plant.state().thrust[0] - expect).abs() < 1e-8);
        // and commands outside Eq. 5 are saturated, NaN treated as hover
        plant.step(&[f64::NAN, -5.0, 9.0, 1.0], 2.0);
        let t = plant.state().thrust;
        assert!(t.iter().all(|f| f.is_finite()));
        assert!((t[1] - 0.15).abs() < 1e-6 && (t[2] - 3.0).abs() < 1e-6);
    }

    #[test]
    fn rk4_converges_at_fourth_order() {
        // GIVEN a tumbling, accelerating vehicle WHEN integrated at h and h/2 and h/4
        // THEN the error ratio is about 2^4 (Richardson: the integrator is RK4).
        let p = vp();
        let run = |h: f64| {
            let mut s = PlantState::hover(&p, Vec3::zeros(), 0.0);
            s.omega = Vec3::new(4.0, 1.0, -2.0);
            s.thrust = [2.0, 1.0, 0.5, 1.5];
            let mut pl = Plant::new(p.clone(), s).with_max_step(h);
            pl.step(&[2.0, 1.0, 0.5, 1.5], 0.2);
            *pl.state()
        };
        let (a, b, c) = (run(1e-3), run(5e-4), run(2.5e-4));
        let e1 = (a.pos - b.pos).norm();
        let e2 = (b.pos - c.pos).norm();
        let ratio = e1 / e2;
        assert!(ratio > 12.0 && ratio < 20.0, "ratio {ratio}");
    }
}
