//! The attitude loop of Sec. III: Eq. 14 (thrust projection), Eqs. 20-22 (quaternion
//! error feedback) and the inverse of Eq. 4 within the bounds of Eq. 5.

use crate::{check_sigma, diag, finite, finite1, unit, AttitudeCommand, AttitudeGains, ControlError};
use aerobat_math::{Quat, Vec3};
use aerobat_model::{Mixer, VehicleParams};
use serde::{Deserialize, Serialize};

/// Thrust commands of the four motors (Eq. 4 order: 1 on +y, 2 on -x, 3 on -y, 4 on +x).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MotorCommand {
    /// Thrust of each motor, N; always finite and within `[f_min, f_max]` (Eq. 5).
    pub thrust: [f64; 4],
    /// True when the bounds forced the allocation to give up part of the demand (roll /
    /// pitch scaled, collective thrust shifted, or yaw scaled; see [`InnerLoop`]).
    pub saturated: bool,
}

/// The 1 kHz attitude loop of Sec. III (see the crate docs for the equations and the
/// product order of Eq. 21).
///
/// **Allocation within Eq. 5.** The inverse of Eq. 4 is linear, so the motor thrusts split
/// into a collective part `f/4`, a roll/pitch part (from `M_x, M_y`) and a yaw part (from
/// `M_z`). When the plain inverse leaves `[f_min, f_max]`, the demand is given up in
/// priority order, keeping the direction of each part:
/// 1. the roll/pitch part is scaled down until its spread fits in `f_max - f_min`;
/// 2. the collective thrust is shifted (clamped) until the roll/pitch part fits around it;
/// 3. the yaw part is scaled by the largest factor in `[0, 1]` that keeps every motor in
///    bounds.
///
/// So attitude (roll/pitch) has priority over the total thrust, and both over yaw, which
/// is the slowest and least important axis for the manoeuvres of Secs. IV-V. The result
/// is clamped once more only against rounding.
///
/// The loop has no memory: Eq. 22 uses only the present error, so nothing needs saving
/// for a replay.
#[derive(Clone, Debug)]
pub struct InnerLoop {
    gains: AttitudeGains,
    mixer: Mixer,
    f_min: f64,
    f_max: f64,
}

impl InnerLoop {
    /// New attitude loop for `vehicle` with `gains`; both are validated first.
    pub fn new(vehicle: &VehicleParams, gains: &AttitudeGains) -> Result<Self, ControlError> {
        vehicle.validate()?;
        gains.validate()?;
        Ok(Self {
            gains: *gains,
            mixer: vehicle.mixer(),
            f_min: vehicle.actuator.f_min,
            f_max: vehicle.actuator.f_max,
        })
    }

    /// The gains in use.
    pub fn gains(&self) -> &AttitudeGains {
        &self.gains
    }

    /// Eq. 14 and Eq. 22 for the command `cmd` and the measured attitude `q` and body
    /// rates `omega` (rad/s): the thrust (N) and body moments (N m) before allocation.
    pub fn demand(&self, cmd: &AttitudeCommand, q: &Quat, omega: &Vec3) -> Result<(f64, Vec3), ControlError> {
        let q_d = unit(&cmd.q_d, "command.q_d")?;
        finite(&cmd.omega_d, "command.omega_d")?;
        finite1(cmd.f_total, "command.f_total")?;
        check_sigma(cmd.sigma, "command.sigma")?;
        let q = unit(q, "attitude")?;
        finite(omega, "body rates")?;
        // Eq. 14: F^i = f_total b3(q_d); f = body z component of q (x) F^i (x) q*.
        let f = cmd.f_total * q_d.body_z().dot(&q.body_z());
        // Eq. 21 in the Eq. 1 convention (crate docs): q_e = q_d (x) q*.
        let q_e = q_d * q.conj();
        // Eq. 22.
        let m = -q_e.w * diag(&self.gains.kp, &q_e.vec()) - diag(&self.gains.kd, &(omega - cmd.omega_d));
        finite(&m, "moment demand")?;
        Ok((f, m))
    }

    /// One step of the attitude loop: [`Self::demand`], then the inverse of Eq. 4 within
    /// `[f_min, f_max]` by the priority scheme above.
    pub fn update(
        &mut self,
        cmd: &AttitudeCommand,
        q: &Quat,
        omega: &Vec3,
    ) -> Result<MotorCommand, ControlError> {
        let (f, m) = self.demand(cmd, q, omega)?;
        self.allocate(f, &m)
    }

    /// The inverse of Eq. 4 for thrust `f_total` (N) and moments `m` (N m), kept within
    /// `[f_min, f_max]` by the priority scheme of [`InnerLoop`].
    pub fn allocate(&self, f_total: f64, m: &Vec3) -> Result<MotorCommand, ControlError> {
        finite1(f_total, "thrust demand")?;
        finite(m, "moment demand")?;
        let (lo, hi) = (self.f_min, self.f_max);
        let plain = self.mixer.inverse(f_total, m);
        if plain.iter().all(|f| (lo..=hi).contains(f)) {
            return Ok(MotorCommand {
                thrust: plain,
                saturated: false,
            });
        }
        let mut rp = self.mixer.inverse(0.0, &Vec3::new(m.x, m.y, 0.0));
        let yaw = self.mixer.inverse(0.0, &Vec3::new(0.0, 0.0, m.z));
        let (rp_min, rp_max) = min_max(&rp);
        if !(rp_max - rp_min).is_finite() || !yaw.iter().all(|y| y.is_finite()) {
            // the moments overflow once divided by the arm or the yaw coefficient
            return Err(ControlError::NotFinite("moment demand"));
        }
        // 1. roll/pitch spread within the thrust window
        let span = hi - lo;
        if rp_max - rp_min > span {
            let s = span / (rp_max - rp_min);
            rp.iter_mut().for_each(|x| *x *= s);
        }
        let (rp_min, rp_max) = min_max(&rp);
        // 2. collective thrust per motor, clamped so that the roll/pitch part fits
        let c_lo = lo - rp_min;
        let c_hi = (hi - rp_max).max(c_lo);
        let c = (0.25 * f_total).clamp(c_lo, c_hi);
        // 3. the largest yaw fraction in [0, 1] that keeps every motor in bounds
        let mut lambda: f64 = 1.0;
        for i in 0..4 {
            let base = c + rp[i];
            if yaw[i] > 0.0 {
                lambda = lambda.min((hi - base) / yaw[i]);
            } else if yaw[i] < 0.0 {
                lambda = lambda.min((lo - base) / yaw[i]);
            }
        }
        let lambda = lambda.max(0.0);
        let mut thrust = [0.0; 4];
        for i in 0..4 {
            thrust[i] = (c + rp[i] + lambda * yaw[i]).clamp(lo, hi);
        }
        if thrust.iter().any(|f| f.is_nan()) {
            return Err(ControlError::NotFinite("motor command"));
        }
        Ok(MotorCommand {
            thrust,
            saturated: true,
        })
    }
}

fn min_max(v: &[f64; 4]) -> (f64, f64) {
    v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
        (a.min(x), b.max(x))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::common::{attitude_gains, shipped};
    use nalgebra::{Unit, UnitQuaternion, Vector3};
    use proptest::prelude::*;
    use std::f64::consts::PI;

    /// The shipped variable-pitch (`fixed = false`) or fixed-pitch vehicle's loop.
    fn inner(fixed: bool) -> InnerLoop {
        let (v, g) = shipped(fixed);
        InnerLoop::new(&v, &g.attitude).unwrap()
    }

    fn cmd(q_d: Quat, f_total: f64) -> AttitudeCommand {
        AttitudeCommand {
            q_d,
            omega_d: Vec3::zeros(),
            f_total,
            sigma: 1.0,
            held: false,
        }
    }

    /// The attitude whose body frame is that of `q` turned by `angle` about the body axis
    /// `axis`, built with nalgebra (body-to-inertial `R_d = R Rot(axis, angle)`), an
    /// oracle independent of this crate's quaternion algebra.
    fn turned_in_body(q: &Quat, axis: &Vec3, angle: f64) -> Quat {
        let r = q.to_nalgebra() * UnitQuaternion::from_axis_angle(&Unit::new_normalize(*axis), angle);
        Quat::from_nalgebra(&r)
    }

    #[test]
    fn eq22_turns_towards_the_desired_attitude_for_any_actual_attitude() {
        // GIVEN an actual attitude (upright, yawed, inverted, tilted) and a desired one
        // turned by +theta about body axis a WHEN Eq. 22 is evaluated at zero rate error
        // THEN M = K_p sin(theta)/2 along a exactly (q_e0 q_e_vec = cos sin a), i.e. a
        // positive moment about the axis the vehicle must turn about, and nothing about
        // the other axes; negating q_d (double cover) changes nothing.
        let il = inner(false);
        let kp = attitude_gains().kp;
        let actual = [
            Quat::IDENTITY,
            Quat::from_yaw(1.2),
            Quat::from_yaw(-2.8),
            Quat::from_euler(PI, 0.0, 0.0), // inverted (rolled over)
            Quat::from_euler(0.0, PI, 0.7), // inverted (pitched over) and yawed
            Quat::from_euler(0.4, -0.3, 2.0),
        ];
        for q in actual {
            for (k, axis) in [Vec3::x(), Vec3::y(), Vec3::z()].iter().enumerate() {
                for theta in [0.05, 0.5, 1.5, -0.8] {
                    let q_d = turned_in_body(&q, axis, theta);
                    for sign in [1.0, -1.0] {
                        let qd = Quat::new(sign * q_d.w, sign * q_d.x, sign * q_d.y, sign * q_d.z);
                        let (_, m) = il.demand(&cmd(qd, 5.0), &q, &Vec3::zeros()).unwrap();
                        let expect = kp[k] * theta.sin() / 2.0;
                        assert!(
                            (m[k] - expect).abs() < 1e-12,
                            "q {q:?} axis {k} theta {theta}: {m}"
                        );
                        assert!((m.norm() - expect.abs()).abs() < 1e-12);
                        if theta > 0.0 {
                            assert!(m[k] > 0.0);
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn eq22_damps_the_rate_error() {
        // GIVEN q = q_d and a rate error WHEN Eq. 22 is evaluated THEN M = -K_d (Omega - Omega_d).
        let il = inner(false);
        let q = Quat::from_euler(0.3, 0.2, -1.0);
        let mut c = cmd(q, 5.0);
        c.omega_d = Vec3::new(1.0, -2.0, 0.5);
        let omega = Vec3::new(3.0, 1.0, 0.0);
        let (_, m) = il.demand(&c, &q, &omega).unwrap();
        let e = omega - c.omega_d;
        let kd = attitude_gains().kd;
        assert!((m - Vec3::new(-kd[0] * e.x, -kd[1] * e.y, -kd[2] * e.z)).norm() < 1e-12);
    }

    #[test]
    fn eq14_projects_the_thrust_on_the_actual_body_z() {
        // GIVEN a desired attitude and an actual one tilted by alpha from it (about any
        // body axis, in any heading) WHEN Eq. 14 is evaluated THEN f = f_total cos(alpha),
        // upright and inverted (negative f_total with body z down).
        let il = inner(false);
        for q_d in [
            Quat::IDENTITY,
            Quat::from_euler(0.2, -0.4, 1.0),
            Quat::from_euler(PI, 0.0, 0.5),
        ] {
            for f_total in [5.69, -5.69] {
                for alpha in [0.0, 0.3, 1.0, 2.0, PI] {
                    for axis in [Vec3::x(), Vec3::new(1.0, 1.0, 0.0), Vec3::new(0.3, -1.0, 0.2)] {
                        let q = turned_in_body(&q_d, &axis, alpha);
                        let (f, _) = il.demand(&cmd(q_d, f_total), &q, &Vec3::zeros()).unwrap();
                        // cos of the angle between the body z axes, second method: nalgebra
                        let zd = q_d.to_nalgebra() * Vector3::z();
                        let z = q.to_nalgebra() * Vector3::z();
                        assert!((f - f_total * zd.dot(&z)).abs() < 1e-12);
                        if axis.z == 0.0 {
                            assert!((f - f_total * alpha.cos()).abs() < 1e-12, "alpha {alpha}");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn hover_command_gives_equal_motor_thrusts() {
        // GIVEN the hover command at the hover attitude WHEN the loop runs THEN each motor
        // gives m g / 4 (Eq. 4 with zero moments), upright and inverted (-m g / 4).
        let mut il = inner(false);
        let mg = 0.58 * 9.81;
        let q = Quat::from_yaw(0.9);
        let m = il.update(&cmd(q, mg), &q, &Vec3::zeros()).unwrap();
        assert!(m.thrust.iter().all(|f| (f - mg / 4.0).abs() < 1e-12) && !m.saturated);
        let qi = Quat::from_euler(PI, 0.0, 0.9);
        let mut c = cmd(qi, -mg);
        c.sigma = -1.0;
        let m = il.update(&c, &qi, &Vec3::zeros()).unwrap();
        assert!(m.thrust.iter().all(|f| (f + mg / 4.0).abs() < 1e-12));
    }

    #[test]
    fn allocation_keeps_roll_pitch_over_thrust_over_yaw() {
        let il = inner(true);
        let mix = shipped(true).0.mixer();
        // GIVEN a demand the motors can meet THEN it is met exactly (mixer round trip).
        let m = il.allocate(6.0, &Vec3::new(0.1, -0.05, 0.01)).unwrap();
        let (f, mm) = mix.forward(&m.thrust);
        assert!((f - 6.0).abs() < 1e-12 && (mm - Vec3::new(0.1, -0.05, 0.01)).norm() < 1e-12 && !m.saturated);
        // GIVEN full thrust with a roll moment THEN the roll moment is kept whole and the
        // thrust gives way (4 f_max = 12 N cannot be kept with a motor difference).
        let m = il.allocate(12.0, &Vec3::new(0.2, 0.0, 0.0)).unwrap();
        let (f, mm) = mix.forward(&m.thrust);
        assert!((mm.x - 0.2).abs() < 1e-12 && f < 12.0 && m.saturated);
        // GIVEN a roll moment beyond the window THEN the roll/pitch direction is kept
        // (scaled) and the spread uses the whole window.
        let m = il.allocate(6.0, &Vec3::new(2.0, 1.0, 0.0)).unwrap();
        let (_, mm) = mix.forward(&m.thrust);
        assert!((mm.x / mm.y - 2.0).abs() < 1e-9, "{mm}");
        assert!((m.thrust[0] - m.thrust[2] - (3.0 - 0.15)).abs() < 1e-12);
        // GIVEN a yaw moment that cannot be met at low thrust THEN roll is kept, thrust is
        // kept and yaw is reduced, not reversed.
        let m = il.allocate(1.0, &Vec3::new(0.02, 0.0, 0.05)).unwrap();
        let (f, mm) = mix.forward(&m.thrust);
        assert!((mm.x - 0.02).abs() < 1e-12 && (f - 1.0).abs() < 1e-12);
        assert!(mm.z > 0.0 && mm.z < 0.05);
        assert!(m.thrust.iter().all(|f| (0.15..=3.0).contains(f)));
    }

    #[test]
    fn invalid_inputs_are_named() {
        let mut il = inner(false);
        let q = Quat::IDENTITY;
        let mut c = cmd(q, 5.0);
        c.omega_d.x = f64::NAN;
        assert_eq!(
            il.update(&c, &q, &Vec3::zeros()),
            Err(ControlError::NotFinite("command.omega_d"))
        );
        let c = cmd(Quat::new(0.0, 0.0, 0.0, 0.0), 5.0);
        assert_eq!(
            il.update(&c, &q, &Vec3::zeros()),
            Err(ControlError::NotAQuaternion("command.q_d"))
        );
        let mut c = cmd(q, 5.0);
        c.sigma = 2.0;
        assert!(matches!(
            il.update(&c, &q, &Vec3::zeros()),
            Err(ControlError::InvalidSigma {
                what: "command.sigma",
                ..
            })
        ));
        let c = cmd(q, f64::INFINITY);
        assert_eq!(
            il.update(&c, &q, &Vec3::zeros()),
            Err(ControlError::NotFinite("command.f_total"))
        );
        assert_eq!(
            il.update(&cmd(q, 5.0), &Quat::new(f64::NAN, 0.0, 0.0, 0.0), &Vec3::zeros()),
            Err(ControlError::NotFinite("attitude"))
        );
        assert_eq!(
            il.update(&cmd(q, 5.0), &q, &Vec3::new(0.0, f64::INFINITY, 0.0)),
            Err(ControlError::NotFinite("body rates"))
        );
        assert_eq!(
            il.update(&cmd(q, 5.0), &q, &Vec3::new(0.0, 1e308, 0.0))
                .map(|m| m.saturated),
            Ok(true)
        );
        let mut c = cmd(q, 5.0);
        c.omega_d.y = -1e308; // the rate error overflows
        assert_eq!(
            il.update(&c, &q, &Vec3::new(0.0, 1e308, 0.0)),
            Err(ControlError::NotFinite("moment demand"))
        );
    }

    fn any_quat() -> impl Strategy<Value = Quat> {
        prop_oneof![
            prop::array::uniform4(-1.0f64..1.0).prop_map(Quat::from_array),
            prop::array::uniform4(prop::num::f64::NORMAL | prop::num::f64::ZERO).prop_map(Quat::from_array),
        ]
    }

    fn any_f64() -> impl Strategy<Value = f64> {
        prop_oneof![
            -1e3f64..1e3,
            prop::num::f64::NORMAL | prop::num::f64::SUBNORMAL | prop::num::f64::ZERO
        ]
    }

    fn any_vec() -> impl Strategy<Value = Vec3> {
        prop::array::uniform3(any_f64()).prop_map(Vec3::from)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]
        // GIVEN any finite inputs (any magnitude, any quaternion including zero and
        // huge ones, both vehicles) WHEN the attitude loop runs THEN it either refuses
        // with an error or gives four finite thrusts within [f_min, f_max].
        #[test]
        fn never_nan_never_out_of_bounds(q_d in any_quat(), q in any_quat(), omega in any_vec(), omega_d in any_vec(),
                                         f_total in any_f64(), inverted in any::<bool>(), fixed in any::<bool>()) {
            let mut il = inner(fixed);
            let f_min = shipped(fixed).0.actuator.f_min;
            let c = AttitudeCommand { q_d, omega_d, f_total, sigma: if inverted { -1.0 } else { 1.0 }, held: false };
            if let Ok(m) = il.update(&c, &q, &omega) {
                for f in m.thrust {
                    prop_assert!(f.is_finite() && (f_min..=3.0).contains(&f), "{:?}", m);
                }
            }
        }
    }
}
