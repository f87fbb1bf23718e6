//! Body-rate observer: the gyro filtered without the lag of a low-pass, by predicting
//! the rates from the motor commands (the model of Eqs. 3-5) and correcting slowly with
//! the gyro.
//!
//! **Why.** Eq. 22 feeds the body rates back through `K_d`. The shipped IMU has 10 deg/s
//! RMS of broadband (white, aliased) vibration on the gyro, so the raw rate gives about
//! 0.66 N of motor-command jitter per motor in hover (mostly yaw: the yaw moment per
//! newton, `c = 0.01 m`, is small, so `K_d,z` noise becomes large thrust differences).
//! The vibration is white, not a line: a notch has nothing to remove, and a plain
//! low-pass narrow enough for the 0.05 N target (about 2 Hz) would add ~80 ms of lag
//! inside a 30 rad/s loop.
//!
//! **Model.** Per step of length `dt` (from the caller's stamps), with the commands the
//! bridge sent (`motor_delay` earlier, the link to the motors), the observer runs its own
//! copy of the motor dynamics of `aerobat-model` (variable pitch
//! `f_dot = clamp((f_cmd - f) / lag, +-rate_limit)`, fixed pitch
//! `f_dot = (f_cmd - f) / time_constant`), takes the moments of Eq. 4 and predicts
//! `Omega <- Omega + dt J^-1 (M + d - Omega x J Omega)` (Eq. 3). `d` (N m) is an
//! unmodelled moment (ground contact, rotor mismatch, drag) estimated as a constant.
//!
//! **Correction.** With the gyro `y` (bias-corrected), innovation `e = y - Omega^-`:
//! `Omega = Omega^- + k1 e`, `d = d + k2 e`, per body axis. The error dynamics of this
//! two-state observer are `(I - K C) A` with `A = [[1, dt/J], [0, 1]]`, whose eigenvalues
//! are placed at `p = exp(-w_o dt)` (double) for the bandwidth `w_o` (rad/s) of the axis:
//! `det = 1 - k1 = p^2`, `trace = 2 - k1 - k2 dt / J = 2 p`, so
//! `k1 = 1 - p^2`, `k2 = J (1 - p)^2 / dt`.
//! From the gyro to the estimate this is, in continuous time,
//! `H(s) = (2 w_o s + w_o^2) / (s + w_o)^2` (the exact discrete response is
//! [`RateFilter::gyro_response`]): noise above `w_o` is removed, while what the motors do
//! reaches the estimate through the model without delay. Its noise bandwidth is
//! `5 w_o / 8` Hz (integral of `|H|^2`), against the raw gyro's 500 Hz at 1 kHz.
//!
//! A bandwidth of 0 on an axis switches the observer off there (the estimate is the gyro).
//!
//! **Attitude.** The estimator's attitude carries the vibration too (it integrates the
//! raw gyro between motion-capture frames), and Eq. 22 feeds it back through `K_p`. The
//! observer keeps its own attitude, propagated with the filtered rates and pulled towards
//! the estimator's by the fraction `1 - exp(-w_q dt)` of the body-frame error each step
//! (a complementary filter, [`RateFilterParams::attitude_bandwidth`] `w_q`): the
//! estimator's attitude below `w_q`, the model's rates above, so again no lag for what
//! the motors do.

use crate::{finite, ControlError};
use aerobat_math::{Quat, Vec3};
use aerobat_model::{ActuatorKind, ActuatorParams, Mixer, VehicleParams};
use serde::{Deserialize, Serialize};

/// Motor commands remembered for the motor delay, count (32 ms at 1 kHz).
pub const COMMAND_HISTORY: usize = 32;

/// Default [`RateFilterParams::bandwidth`], rad/s per body axis `[x, y, z]`: the yaw
/// axis is filtered hardest (its moment per newton is 17x smaller than roll's, so the
/// same rate noise moves the motors 17x more).
pub const DEFAULT_RATE_FILTER_BANDWIDTH: [f64; 3] = [10.0, 10.0, 1.5];

/// Default [`RateFilterParams::motor_delay`], s: the stack's `sim.motor_delay_steps = 2`
/// of 1 ms.
pub const DEFAULT_MOTOR_DELAY: f64 = 0.002;

/// Default [`RateFilterParams::attitude_bandwidth`], rad/s.
pub const DEFAULT_ATTITUDE_BANDWIDTH: f64 = 2.0;

/// The `[control.rate_filter]` table of a vehicle file (optional; defaults below).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RateFilterParams {
    /// Observer bandwidth `w_o` per body axis, rad/s (>= 0, <= 1000; 0 = off on that
    /// axis: the raw gyro). Default [`DEFAULT_RATE_FILTER_BANDWIDTH`].
    pub bandwidth: [f64; 3],
    /// Time from a motor command to the motors starting to act on it, s (>= 0, below
    /// [`COMMAND_HISTORY`] steps). Default [`DEFAULT_MOTOR_DELAY`].
    pub motor_delay: f64,
    /// Bandwidth `w_q` of the attitude correction towards the estimator's attitude,
    /// rad/s (>= 0, <= 1000; 0 = off: the estimator's attitude). Default
    /// [`DEFAULT_ATTITUDE_BANDWIDTH`].
    pub attitude_bandwidth: f64,
}

impl Default for RateFilterParams {
    fn default() -> Self {
        Self {
            bandwidth: DEFAULT_RATE_FILTER_BANDWIDTH,
            motor_delay: DEFAULT_MOTOR_DELAY,
            attitude_bandwidth: DEFAULT_ATTITUDE_BANDWIDTH,
        }
    }
}

impl RateFilterParams {
    /// Checks every field; the error names it (`control.rate_filter.*`).
    pub fn validate(&self) -> Result<(), crate::GainsError> {
        for (i, b) in self.bandwidth.iter().enumerate() {
            if !(b.is_finite() && (0.0..=1000.0).contains(b)) {
                return Err(crate::GainsError {
                    field: format!("control.rate_filter.bandwidth[{i}]"),
                    reason: format!("must be a finite number in [0, 1000] rad/s, got {b}"),
                });
            }
        }
        let a = self.attitude_bandwidth;
        if !(a.is_finite() && (0.0..=1000.0).contains(&a)) {
            return Err(crate::GainsError {
                field: "control.rate_filter.attitude_bandwidth".into(),
                reason: format!("must be a finite number in [0, 1000] rad/s, got {a}"),
            });
        }
        let d = self.motor_delay;
        if !(d.is_finite() && (0.0..=0.025).contains(&d)) {
            return Err(crate::GainsError {
                field: "control.rate_filter.motor_delay".into(),
                reason: format!("must be a finite number in [0, 0.025] s, got {d}"),
            });
        }
        Ok(())
    }
}

/// Everything a [`RateFilter`] remembers ([`RateFilter::state`] / [`RateFilter::restore`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RateFilterState {
    /// False until the first [`RateFilter::update`] (or after [`RateFilter::reset`]).
    pub initialised: bool,
    /// Observer time (sum of the `dt`s since initialisation), s.
    pub t: f64,
    /// Estimated body rates, rad/s.
    pub omega: [f64; 3],
    /// Estimated attitude `[q0, q1, q2, q3]` (Eq. 1 convention).
    pub q: [f64; 4],
    /// Estimated unmodelled moment, N m (body).
    pub disturbance: [f64; 3],
    /// Modelled thrust of each motor, N.
    pub thrust: [f64; 4],
    /// Commands sent, oldest first: `(observer time sent, s; thrusts, N)`.
    pub commands: [(f64, [f64; 4]); COMMAND_HISTORY],
    /// How many entries of `commands` are filled.
    pub len: usize,
}

impl Default for RateFilterState {
    fn default() -> Self {
        Self {
            initialised: false,
            t: 0.0,
            omega: [0.0; 3],
            q: [1.0, 0.0, 0.0, 0.0],
            disturbance: [0.0; 3],
            thrust: [0.0; 4],
            commands: [(0.0, [0.0; 4]); COMMAND_HISTORY],
            len: 0,
        }
    }
}

/// The body-rate observer (module docs). Call [`RateFilter::update`] with each gyro
/// sample, then [`RateFilter::command`] with the motor command sent for it.
#[derive(Clone, Debug)]
pub struct RateFilter {
    params: RateFilterParams,
    mixer: Mixer,
    actuator: ActuatorParams,
    inertia: [f64; 3],
    st: RateFilterState,
}

/// Tolerance on comparing observer times, s (far below a step).
const T_EPS: f64 = 1e-9;

impl RateFilter {
    /// A new observer for `vehicle` with `params`; both are validated.
    pub fn new(vehicle: &VehicleParams, params: &RateFilterParams) -> Result<Self, ControlError> {
        vehicle.validate()?;
        params.validate()?;
        Ok(Self {
            params: *params,
            mixer: vehicle.mixer(),
            actuator: vehicle.actuator,
            inertia: vehicle.inertia,
            st: RateFilterState::default(),
        })
    }

    /// The parameters.
    pub fn params(&self) -> &RateFilterParams {
        &self.params
    }

    /// Forgets everything: the next [`RateFilter::update`] starts again from its gyro
    /// sample, with the motors modelled at `thrust` (N).
    pub fn reset(&mut self, thrust: &[f64; 4]) {
        self.st = RateFilterState {
            thrust: *thrust,
            ..RateFilterState::default()
        };
    }

    /// Records the motor command (N) sent now (after the [`RateFilter::update`] of this
    /// step). A non-finite command is refused and not recorded.
    pub fn command(&mut self, thrust: &[f64; 4]) -> Result<(), ControlError> {
        if !thrust.iter().all(|f| f.is_finite()) {
            return Err(ControlError::NotFinite("motor command"));
        }
        let c = thrust.map(|f| f.clamp(self.actuator.f_min, self.actuator.f_max));
        if !self.st.initialised {
            // Before the first sample the motors are taken to be there already.
            self.st.thrust = c;
        }
        let s = &mut self.st;
        if s.len == COMMAND_HISTORY {
            s.commands.rotate_left(1);
            s.len -= 1;
        }
        s.commands[s.len] = (s.t, c);
        s.len += 1;
        Ok(())
    }

    /// The command acting from observer time `t`: the newest one sent at or before
    /// `t - motor_delay` (older ones are dropped), or the modelled thrust when none is.
    fn acting(&mut self, t: f64) -> [f64; 4] {
        let s = &mut self.st;
        let due = t - self.params.motor_delay + T_EPS;
        let mut k = None;
        for i in 0..s.len {
            if s.commands[i].0 <= due {
                k = Some(i);
            }
        }
        match k {
            Some(i) => {
                let c = s.commands[i].1;
                // entries before i can never act again
                s.commands.copy_within(i..s.len, 0);
                s.len -= i;
                c
            }
            None => s.thrust,
        }
    }

    /// Advances the modelled motors by `dt` (s) towards `cmd` (N): exact first-order lag,
    /// the change capped by the slew limit for variable pitch.
    fn motors(&self, f: &[f64; 4], cmd: &[f64; 4], dt: f64) -> [f64; 4] {
        let (tau, slew) = match self.actuator.kind {
            ActuatorKind::VariablePitch { rate_limit, lag } => (lag, rate_limit * dt),
            ActuatorKind::FixedPitch { time_constant } => (time_constant, f64::INFINITY),
        };
        let a = 1.0 - (-dt / tau).exp();
        std::array::from_fn(|i| f[i] + (a * (cmd[i] - f[i])).clamp(-slew, slew))
    }

    /// One step: the gyro sample `gyro` (bias-corrected body rates, rad/s) and the
    /// estimator's attitude `q_meas`, taken `dt` (s, > 0) after the previous ones.
    /// Returns the filtered attitude and body rates (rad/s). Refused (state unchanged)
    /// for a non-finite sample, a zero quaternion or a bad `dt`.
    pub fn update(&mut self, gyro: &Vec3, q_meas: &Quat, dt: f64) -> Result<(Quat, Vec3), ControlError> {
        finite(gyro, "gyro")?;
        let q_meas = crate::unit(q_meas, "attitude")?;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(ControlError::InvalidDt(dt));
        }
        if !self.st.initialised {
            self.st.initialised = true;
            self.st.t += dt;
            self.st.omega = [gyro.x, gyro.y, gyro.z];
            self.st.q = q_meas.to_array();
            self.st.disturbance = [0.0; 3];
            return Ok((q_meas, *gyro));
        }
        let t0 = self.st.t;
        let cmd = self.acting(t0);
        let f0 = self.st.thrust;
        let f1 = self.motors(&f0, &cmd, dt);
        // trapezoid of the moments over the step
        let m = (self.mixer.forward(&f0).1 + self.mixer.forward(&f1).1) * 0.5;
        let j = Vec3::from(self.inertia);
        let w = Vec3::from(self.st.omega);
        let d = Vec3::from(self.st.disturbance);
        let gyroscopic = w.cross(&j.component_mul(&w));
        let w_pred = w + (m + d - gyroscopic).component_div(&j) * dt;
        let e = gyro - w_pred;
        let mut out = w_pred;
        let mut dist = d;
        for i in 0..3 {
            let b = self.params.bandwidth[i];
            if b == 0.0 {
                out[i] = gyro[i];
                dist[i] = 0.0;
                continue;
            }
            let p = (-b * dt).exp();
            let k1 = 1.0 - p * p;
            let k2 = self.inertia[i] * (1.0 - p).powi(2) / dt;
            out[i] += k1 * e[i];
            dist[i] += k2 * e[i];
        }
        let q = self.attitude(&q_meas, &w, &out, dt);
        if !(aerobat_math::finite3(&out) && aerobat_math::finite3(&dist) && q.is_finite()) {
            return Err(ControlError::NotFinite("filtered body rates"));
        }
        self.st.t = t0 + dt;
        self.st.thrust = f1;
        self.st.omega = [out.x, out.y, out.z];
        self.st.q = q.to_array();
        self.st.disturbance = [dist.x, dist.y, dist.z];
        Ok((q, out))
    }

    /// The attitude step: propagated with the mean of the filtered rates `w0` (previous)
    /// and `w1` (now) over `dt`, then turned by the fraction `1 - exp(-w_q dt)` of the
    /// body-frame rotation to `q_meas` (`q_e = q_meas (x) q*`, rotation vector
    /// `-2 atan2(|q_e,vec|, q_e0) q_e,vec / |q_e,vec|` with `q_e0 >= 0`).
    fn attitude(&self, q_meas: &Quat, w0: &Vec3, w1: &Vec3, dt: f64) -> Quat {
        let b = self.params.attitude_bandwidth;
        if b == 0.0 {
            return *q_meas;
        }
        let q = Quat::from_array(self.st.q).integrate(&((w0 + w1) * 0.5), dt);
        let e = (*q_meas * q.conj()).same_hemisphere_as(&Quat::IDENTITY);
        let v = e.vec();
        let n = v.norm();
        if n < 1e-15 {
            return q;
        }
        let r = v * (-2.0 * n.atan2(e.w) / n);
        q.integrate(&(r * (1.0 - (-b * dt).exp())), 1.0)
    }

    /// The estimated unmodelled moment, N m (body).
    pub fn disturbance(&self) -> Vec3 {
        Vec3::from(self.st.disturbance)
    }

    /// The exact frequency response from the gyro to the estimate on `axis` (0, 1, 2) at
    /// `freq_hz` for steps of `dt` (s), motors and disturbance-free body held fixed:
    /// `C (z I - (I - K C) A)^-1 K z` at `z = exp(j 2 pi f dt)`, as `(magnitude, phase
    /// rad)`. The analytic oracle of the tests and the documented response.
    pub fn gyro_response(&self, axis: usize, freq_hz: f64, dt: f64) -> (f64, f64) {
        let b = self.params.bandwidth[axis.min(2)];
        if b == 0.0 {
            return (1.0, 0.0);
        }
        let jx = self.inertia[axis.min(2)];
        let p = (-b * dt).exp();
        let k1 = 1.0 - p * p;
        let k2 = jx * (1.0 - p).powi(2) / dt;
        // state x = [omega, d]; x_k = (I - K C) A x_{k-1} + K y_k
        let a = [[1.0, dt / jx], [0.0, 1.0]];
        let ikc = [[1.0 - k1, 0.0], [-k2, 1.0]];
        let mut f = [[0.0; 2]; 2];
        for r in 0..2 {
            for c in 0..2 {
                f[r][c] = ikc[r][0] * a[0][c] + ikc[r][1] * a[1][c];
            }
        }
        let th = 2.0 * std::f64::consts::PI * freq_hz * dt;
        let z = C64(th.cos(), th.sin());
        // M = z I - F; x = M^-1 K z
        let m00 = z - C64(f[0][0], 0.0);
        let m01 = C64(-f[0][1], 0.0);
        let m10 = C64(-f[1][0], 0.0);
        let m11 = z - C64(f[1][1], 0.0);
        let det = m00 * m11 - m01 * m10;
        // first row of M^-1 times K
        let x0 = (m11 * C64(k1, 0.0) - m01 * C64(k2, 0.0)) * z / det;
        (x0.abs(), x0.1.atan2(x0.0))
    }

    /// A copy of everything the observer remembers.
    pub fn state(&self) -> RateFilterState {
        self.st
    }

    /// Restores a saved state; refused (state unchanged) when it is not finite or its
    /// history length is out of range.
    pub fn restore(&mut self, s: &RateFilterState) -> Result<(), ControlError> {
        let finite_all = s.t.is_finite()
            && s.omega
                .iter()
                .chain(&s.disturbance)
                .chain(&s.q)
                .chain(&s.thrust)
                .all(|x| x.is_finite())
            && s.commands
                .iter()
                .all(|(t, c)| t.is_finite() && c.iter().all(|x| x.is_finite()));
        if !finite_all {
            return Err(ControlError::InvalidState("rate filter: not finite"));
        }
        if s.len > COMMAND_HISTORY {
            return Err(ControlError::InvalidState("rate filter: command history length"));
        }
        self.st = *s;
        Ok(())
    }
}

/// A minimal complex number for [`RateFilter::gyro_response`] (re, im).
#[derive(Clone, Copy, Debug)]
struct C64(f64, f64);

impl C64 {
    fn abs(self) -> f64 {
        self.0.hypot(self.1)
    }
}

impl std::ops::Mul for C64 {
    type Output = C64;
    fn mul(self, o: C64) -> C64 {
        C64(self.0 * o.0 - self.1 * o.1, self.0 * o.1 + self.1 * o.0)
    }
}

impl std::ops::Sub for C64 {
    type Output = C64;
    fn sub(self, o: C64) -> C64 {
        C64(self.0 - o.0, self.1 - o.1)
    }
}

impl std::ops::Div for C64 {
    type Output = C64;
    fn div(self, o: C64) -> C64 {
        let n = o.0 * o.0 + o.1 * o.1;
        C64(
            (self.0 * o.0 + self.1 * o.1) / n,
            (self.1 * o.0 - self.0 * o.1) / n,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::common::shipped;
    use aerobat_model::{Plant, PlantState};
    use std::f64::consts::PI;

    fn filter(bandwidth: [f64; 3]) -> RateFilter {
        let p = RateFilterParams {
            bandwidth,
            ..RateFilterParams::default()
        };
        RateFilter::new(&shipped(false).0, &p).unwrap()
    }

    #[test]
    fn frequency_response_matches_the_analytic_transfer_function() {
        // GIVEN the observer on the shipped vehicle, motors commanded to zero (no modelled
        // moment) WHEN a sinusoidal gyro signal on the x axis is fed at 1 kHz THEN the
        // measured gain and phase (least squares on the last 4 s, whole periods) are those of the exact
        // discrete transfer function C (zI - (I-KC)A)^-1 K z to 1e-3, and near the
        // continuous H(s) = (2 w s + w^2) / (s + w)^2 at low frequency.
        let w = 10.0;
        let dt = 1e-3;
        for f_hz in [0.25, 1.0, 1.5, 5.0, 20.0, 100.0] {
            let mut rf = filter([w, w, w]);
            rf.reset(&[0.0; 4]);
            let (mut sc, mut ss, mut n) = (0.0, 0.0, 0.0);
            let steps = 8000;
            for k in 0..steps {
                let t = k as f64 * dt;
                let y = Vec3::new((2.0 * PI * f_hz * t).sin() * 0.01, 0.0, 0.0);
                let (_, out) = rf.update(&y, &Quat::IDENTITY, dt).unwrap();
                rf.command(&[0.0; 4]).unwrap();
                if k >= steps / 2 {
                    sc += out.x * (2.0 * PI * f_hz * t).cos();
                    ss += out.x * (2.0 * PI * f_hz * t).sin();
                    n += 1.0;
                }
            }
            // out = A sin(wt + phi) = A cos(phi) sin + A sin(phi) cos
            let (a_sin, a_cos) = (2.0 * ss / n / 0.01, 2.0 * sc / n / 0.01);
            let gain = a_sin.hypot(a_cos);
            let phase = a_cos.atan2(a_sin);
            let (g_exact, p_exact) = rf.gyro_response(0, f_hz, dt);
            assert!(
                (gain - g_exact).abs() < 1e-3,
                "{f_hz} Hz: gain {gain} vs {g_exact}"
            );
            assert!(
                (phase - p_exact).abs() < 1e-3,
                "{f_hz} Hz: phase {phase} vs {p_exact}"
            );
            if f_hz <= 5.0 {
                let s = C64(0.0, 2.0 * PI * f_hz);
                let pole = s - C64(-w, 0.0);
                let h = (s * C64(2.0 * w, 0.0) - C64(-w * w, 0.0)) / (pole * pole);
                assert!(
                    (g_exact - h.abs()).abs() < 0.02,
                    "{f_hz} Hz: {g_exact} vs {}",
                    h.abs()
                );
            }
        }
        // and the noise is cut: -20 dB/decade above w (|H| ~ 2 w / omega)
        let rf = filter([w, w, w]);
        assert!(rf.gyro_response(0, 100.0, dt).0 < 0.04);
    }

    #[test]
    fn predicting_from_the_commands_follows_a_manoeuvre_without_lag() {
        // GIVEN the plant of aerobat-model (RK4, lag, slew limit) hovering, fed each
        // command 2 ms late, and the observer with a 1.5 rad/s bandwidth
        // WHEN a roll-then-yaw doublet is commanded and the gyro is the true rate
        // THEN the observer's error stays below 1 % of the peak rate, where a first-order
        // low-pass of the same bandwidth lags by more than half of it.
        let (v, _) = shipped(false);
        let mut rf = filter([1.5, 1.5, 1.5]);
        let hover = v.hover_thrust_per_motor();
        let mut plant = Plant::new(v.clone(), PlantState::hover(&v, Vec3::new(0.0, 0.0, 1.0), 0.0));
        let mut queue = std::collections::VecDeque::from(vec![[hover; 4]; 2]);
        rf.reset(&[hover; 4]);
        let (mut peak, mut err, mut lp_err, mut lp) = (0.0f64, 0.0f64, 0.0f64, Vec3::zeros());
        let dt = 1e-3;
        for k in 0..600 {
            let t = k as f64 * dt;
            let w_true = plant.state().omega;
            let q = plant.state().q;
            let (_, w) = rf.update(&w_true, &q, dt).unwrap();
            lp += (w_true - lp) * (1.0 - (-1.5 * dt).exp());
            peak = peak.max(w_true.amax());
            err = err.max((w - w_true).amax());
            lp_err = lp_err.max((lp - w_true).amax());
            let d = match t {
                t if t < 0.1 => [0.0, 0.0, 0.0, 0.0],
                t if t < 0.15 => [0.4, 0.0, -0.4, 0.0],
                t if t < 0.2 => [-0.4, 0.0, 0.4, 0.0],
                t if t < 0.3 => [0.3, -0.3, 0.3, -0.3],
                _ => [0.0; 4],
            };
            let cmd: [f64; 4] = std::array::from_fn(|i| hover + d[i]);
            rf.command(&cmd).unwrap();
            queue.push_back(cmd);
            plant.step(&queue.pop_front().unwrap(), dt);
        }
        assert!(peak > 0.5, "the manoeuvre turns the vehicle: {peak} rad/s");
        assert!(err < 0.01 * peak, "observer error {err} rad/s of {peak}");
        assert!(lp_err > 0.5 * peak, "low-pass error {lp_err} rad/s of {peak}");
    }

    #[test]
    fn the_attitude_follows_the_estimate_slowly_and_the_rates_fast() {
        // GIVEN the observer at rest WHEN the estimator's attitude jumps by 1 deg about
        // x (no rate) THEN after one step the observer moved by 1 - exp(-w_q dt) of it
        // and after 5 / w_q almost all of it (exp(-5) left).
        let mut rf = filter([10.0; 3]);
        rf.reset(&[0.0; 4]);
        let dt = 1e-3;
        rf.update(&Vec3::zeros(), &Quat::IDENTITY, dt).unwrap();
        rf.command(&[0.0; 4]).unwrap();
        let target = Quat::from_axis_angle(&Vec3::x(), 1f64.to_radians());
        let (q, _) = rf.update(&Vec3::zeros(), &target, dt).unwrap();
        let frac = 1.0 - (-DEFAULT_ATTITUDE_BANDWIDTH * dt).exp();
        let angle = 2.0 * q.vec().norm().asin();
        assert!((angle - frac * 1f64.to_radians()).abs() < 1e-12, "{angle}");
        let steps = (5.0 / DEFAULT_ATTITUDE_BANDWIDTH / dt) as usize;
        let mut q = q;
        for _ in 0..steps {
            rf.command(&[0.0; 4]).unwrap();
            q = rf.update(&Vec3::zeros(), &target, dt).unwrap().0;
        }
        let left = q.angle_to(&target) / 1f64.to_radians();
        assert!((left - (-5.0f64).exp()).abs() < 2e-3, "{left}");
    }

    #[test]
    fn bad_inputs_and_params_are_named_and_leave_the_state() {
        // GIVEN a running observer WHEN fed NaN, a zero quaternion or dt <= 0 THEN the
        // call is refused with the input named and the state is unchanged.
        let mut rf = filter([10.0; 3]);
        rf.update(&Vec3::zeros(), &Quat::IDENTITY, 1e-3).unwrap();
        let before = rf.state();
        let nan = Vec3::new(f64::NAN, 0.0, 0.0);
        assert_eq!(
            rf.update(&nan, &Quat::IDENTITY, 1e-3),
            Err(ControlError::NotFinite("gyro"))
        );
        assert_eq!(
            rf.update(&Vec3::zeros(), &Quat::new(0.0, 0.0, 0.0, 0.0), 1e-3),
            Err(ControlError::NotAQuaternion("attitude"))
        );
        assert_eq!(
            rf.update(&Vec3::zeros(), &Quat::IDENTITY, 0.0),
            Err(ControlError::InvalidDt(0.0))
        );
        assert!(rf.command(&[f64::INFINITY, 0.0, 0.0, 0.0]).is_err());
        assert_eq!(rf.state(), before);
        // and invalid parameters name their field
        let (v, _) = shipped(false);
        let mut p = RateFilterParams::default();
        p.bandwidth[2] = -1.0;
        let e = RateFilter::new(&v, &p).unwrap_err().to_string();
        assert!(e.contains("control.rate_filter.bandwidth[2]"), "{e}");
        let p = RateFilterParams {
            motor_delay: 0.1,
            ..RateFilterParams::default()
        };
        assert!(RateFilter::new(&v, &p)
            .unwrap_err()
            .to_string()
            .contains("motor_delay"));
        let p = RateFilterParams {
            attitude_bandwidth: f64::NAN,
            ..RateFilterParams::default()
        };
        assert!(RateFilter::new(&v, &p)
            .unwrap_err()
            .to_string()
            .contains("attitude_bandwidth"));
        // a restored state continues bit for bit
        let mut a = filter([10.0; 3]);
        a.restore(&before).unwrap();
        let mut b = filter([10.0; 3]);
        b.restore(&before).unwrap();
        let g = Vec3::new(0.1, -0.2, 0.3);
        assert_eq!(
            a.update(&g, &Quat::IDENTITY, 1e-3),
            b.update(&g, &Quat::IDENTITY, 1e-3)
        );
    }
}
