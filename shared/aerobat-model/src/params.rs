//! Vehicle parameters (Sec. II, vehicle.md) with validation.

use crate::Mixer;
use aerobat_math::{Mat3, Vec3};
use serde::{Deserialize, Serialize};

/// An invalid vehicle parameter; the message names the field and says what is wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("vehicle parameter `{field}`: {reason}")]
pub struct ParamError {
    /// Dotted name of the offending field as written in the vehicle file, e.g. `actuator.f_min`.
    pub field: String,
    /// What is wrong with it.
    pub reason: String,
}

impl ParamError {
    fn new(field: &str, reason: impl Into<String>) -> Self {
        Self {
            field: field.to_string(),
            reason: reason.into(),
        }
    }
}

/// Thrust dynamics of one motor.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum ActuatorKind {
    /// Variable-pitch rotor: the pitch servo moves the thrust with a first-order lag whose
    /// slope is capped: `f_dot = clamp((f_cmd - f) / lag, -rate_limit, rate_limit)`.
    VariablePitch {
        /// Largest thrust slew, N/s (vehicle.md: about 85 N/s, a full swing in 0.07 s).
        rate_limit: f64,
        /// Small-signal lag time constant, s (vehicle.md: 10-20 ms).
        lag: f64,
    },
    /// Fixed-pitch rotor: the rotor speed follows a first-order lag,
    /// `f_dot = (f_cmd - f) / time_constant`.
    FixedPitch {
        /// Time constant, s (vehicle.md: about 0.08 s).
        time_constant: f64,
    },
}

/// The actuators: the per-motor thrust bounds of Eq. 5 and the thrust dynamics.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActuatorParams {
    /// Lowest thrust of one motor `f_min`, N (negative for variable pitch).
    pub f_min: f64,
    /// Highest thrust of one motor `f_max`, N.
    pub f_max: f64,
    /// Thrust dynamics.
    #[serde(flatten)]
    pub kind: ActuatorKind,
}

/// Physical parameters of the vehicle (Sec. II).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleParams {
    /// Human-readable name.
    pub name: String,
    /// Mass `m`, kg.
    pub mass: f64,
    /// Principal moments of inertia `J = diag(Jxx, Jyy, Jzz)`, kg m^2.
    pub inertia: [f64; 3],
    /// Arm `d`, centre of mass to motor, m (Eq. 4).
    pub arm: f64,
    /// Yaw coefficient `c`, yaw moment per newton of thrust, m (Eq. 4).
    pub yaw_coefficient: f64,
    /// Gravity `g`, m/s^2 (inertial z up, `g^i = [0, 0, g]`).
    #[serde(default = "default_gravity")]
    pub gravity: f64,
    /// Actuators (Eq. 5 bounds and dynamics).
    pub actuator: ActuatorParams,
}

fn default_gravity() -> f64 {
    9.81
}

impl VehicleParams {
    /// Checks every field; the error names the first bad one. A vehicle whose four motors
    /// cannot hold hover (`f_min < m g / 4 < f_max`) is refused here.
    pub fn validate(&self) -> Result<(), ParamError> {
        let pos = |name: &str, v: f64| -> Result<(), ParamError> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ParamError::new(
                    name,
                    format!("must be a finite number > 0, got {v}"),
                ))
            }
        };
        pos("vehicle.mass", self.mass)?;
        for (i, j) in self.inertia.iter().enumerate() {
            pos(&format!("vehicle.inertia[{i}]"), *j)?;
        }
        let [a, b, c] = self.inertia;
        if a + b < c || a + c < b || b + c < a {
            return Err(ParamError::new(
                "vehicle.inertia",
                format!(
                    "{:?} violates the triangle inequality of a rigid body",
                    self.inertia
                ),
            ));
        }
        pos("vehicle.arm", self.arm)?;
        pos("vehicle.yaw_coefficient", self.yaw_coefficient)?;
        pos("vehicle.gravity", self.gravity)?;
        let act = &self.actuator;
        if !act.f_min.is_finite() {
            return Err(ParamError::new(
                "actuator.f_min",
                format!("must be finite, got {}", act.f_min),
            ));
        }
        pos("actuator.f_max", act.f_max)?;
        if act.f_min >= act.f_max {
            return Err(ParamError::new(
                "actuator.f_min",
                format!("must be below f_max = {} N, got {} N", act.f_max, act.f_min),
            ));
        }
        match act.kind {
            ActuatorKind::VariablePitch { rate_limit, lag } => {
                pos("actuator.rate_limit", rate_limit)?;
                pos("actuator.lag", lag)?;
            }
            ActuatorKind::FixedPitch { time_constant } => {
                pos("actuator.time_constant", time_constant)?;
                if act.f_min < 0.0 {
                    return Err(ParamError::new(
                        "actuator.f_min",
                        format!(
                            "a fixed-pitch rotor cannot push backwards: f_min must be >= 0, got {} N",
                            act.f_min
                        ),
                    ));
                }
            }
        }
        let hover = self.hover_thrust_per_motor();
        if !(act.f_min < hover && hover < act.f_max) {
            return Err(ParamError::new(
                "actuator.f_max",
                format!(
                    "the vehicle cannot hover: it needs {hover:.3} N per motor (m g / 4) but the motors give {} N .. {} N",
                    act.f_min, act.f_max
                ),
            ));
        }
        Ok(())
    }

    /// Thrust per motor in hover, `m g / 4`, N.
    pub fn hover_thrust_per_motor(&self) -> f64 {
        0.25 * self.mass * self.gravity
    }

    /// The mixer of Eq. 4 for this vehicle.
    pub fn mixer(&self) -> Mixer {
        Mixer::new(self.arm, self.yaw_coefficient)
    }

    /// Inertia matrix `J`, kg m^2.
    pub fn inertia_matrix(&self) -> Mat3 {
        Mat3::from_diagonal(&Vec3::from(self.inertia))
    }

    /// Gravity vector `g^i = [0, 0, g]`, m/s^2.
    pub fn gravity_vector(&self) -> Vec3 {
        Vec3::new(0.0, 0.0, self.gravity)
    }

    /// True when a motor can produce negative thrust (variable pitch with `f_min < 0`).
    pub fn reverses_thrust(&self) -> bool {
        self.actuator.f_min < 0.0
    }

    /// Clamps one motor thrust command to the bounds of Eq. 5; a NaN becomes the hover
    /// thrust clamped to the bounds, so no NaN ever reaches a motor.
    #[inline]
    pub fn clamp_thrust(&self, f: f64) -> f64 {
        let (lo, hi) = (self.actuator.f_min, self.actuator.f_max);
        if f.is_nan() {
            self.hover_thrust_per_motor().clamp(lo, hi)
        } else {
            f.clamp(lo, hi)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vp() -> VehicleParams {
        VehicleParams {
            name: "t".into(),
            mass: 0.58,
            inertia: [0.006, 0.006, 0.011],
            arm: 0.175,
            yaw_coefficient: 0.01,
            gravity: 9.81,
            actuator: ActuatorParams {
                f_min: -3.0,
                f_max: 3.0,
                kind: ActuatorKind::VariablePitch {
                    rate_limit: 85.0,
                    lag: 0.015,
                },
            },
        }
    }

    #[test]
    fn errors_name_the_field() {
        // GIVEN a valid vehicle WHEN one field at a time is broken THEN the error names it.
        assert!(vp().validate().is_ok());
        let mut v = vp();
        v.mass = -1.0;
        assert_eq!(v.validate().unwrap_err().field, "vehicle.mass");
        let mut v = vp();
        v.inertia[1] = f64::NAN;
        assert_eq!(v.validate().unwrap_err().field, "vehicle.inertia[1]");
        let mut v = vp();
        v.actuator.f_max = 1.0; // 4 N total < 5.69 N weight
        let e = v.validate().unwrap_err();
        assert!(e.reason.contains("cannot hover"), "{e}");
        let mut v = vp();
        v.actuator.kind = ActuatorKind::FixedPitch { time_constant: 0.08 };
        assert_eq!(v.validate().unwrap_err().field, "actuator.f_min");
    }

    #[test]
    fn parses_from_toml_and_refuses_unknown_fields() {
        let text = "name = 'x'\nmass = 0.58\ninertia = [0.006, 0.006, 0.011]\narm = 0.175\nyaw_coefficient = 0.01\n[actuator]\nkind = 'fixed-pitch'\nf_min = 0.15\nf_max = 3.0\ntime_constant = 0.08\n";
        let v: VehicleParams = toml::from_str(text).unwrap();
        assert_eq!(v.actuator.kind, ActuatorKind::FixedPitch { time_constant: 0.08 });
        assert_eq!(v.gravity, 9.81);
        assert!(v.validate().is_ok());
        let bad = text.replace("arm", "arms");
        let e = toml::from_str::<VehicleParams>(&bad).unwrap_err().to_string();
        assert!(e.contains("arms"), "{e}");
    }
}
