//! Controller gains: the `[control]` section of a vehicle file.

use serde::{Deserialize, Serialize};

/// An invalid gain; the message names the field as written in the vehicle file
/// (e.g. `control.position.kp[2]`) and says what is wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("control gain `{field}`: {reason}")]
pub struct GainsError {
    /// Dotted name of the offending field, e.g. `control.attitude.kd[0]`.
    pub field: String,
    /// What is wrong with it.
    pub reason: String,
}

impl GainsError {
    fn new(field: String, reason: impl Into<String>) -> Self {
        Self {
            field,
            reason: reason.into(),
        }
    }
}

/// Default of [`PositionGains::feedback_rate_filter`], s.
pub const DEFAULT_FEEDBACK_RATE_FILTER: f64 = 0.02;

fn default_feedback_rate_filter() -> f64 {
    DEFAULT_FEEDBACK_RATE_FILTER
}

/// Default [`PositionGains::max_sigma_switch_wait`], s.
pub const DEFAULT_MAX_SIGMA_SWITCH_WAIT: f64 = 0.2;

fn default_max_sigma_switch_wait() -> f64 {
    DEFAULT_MAX_SIGMA_SWITCH_WAIT
}

/// Gains of the position loop (Eq. 6), the `[control.position]` table. Per axis
/// `[x, y, z]` in the inertial frame; they are acceleration gains (independent of mass).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PositionGains {
    /// Proportional gain `k_p` on the position error `e_p`, 1/s^2 (> 0).
    pub kp: [f64; 3],
    /// Derivative gain `k_d` on the velocity error `e_d`, 1/s (> 0).
    pub kd: [f64; 3],
    /// Integral gain `k_i` on `e_i = int e_p dt`, 1/s^3 (>= 0; 0 turns integral action off).
    pub ki: [f64; 3],
    /// Anti-windup bound on each component of `e_i`, m s (>= 0).
    pub integral_limit: [f64; 3],
    /// Free-fall threshold on `||F||` (Eq. 7), N (> 0): below it the desired attitude and
    /// body rates are held at their previous values (Sec. III).
    pub free_fall_force: f64,
    /// Time constant of the first-order low-pass applied to the backward difference of
    /// the feedback acceleration `d/dt r_ddot_fb` (which enters `F_dot`, Eq. 19), s
    /// (>= 0; 0 = no filter). Optional in the file, default
    /// [`DEFAULT_FEEDBACK_RATE_FILTER`].
    #[serde(default = "default_feedback_rate_filter")]
    pub feedback_rate_filter: f64,
    /// Longest wait for the commanded force to reverse after the reference switches
    /// sigma, s (>= 0): the switch is taken where it keeps the thrust axis continuous
    /// (see `OuterLoop`), and after this wait in any case. Optional, default
    /// [`DEFAULT_MAX_SIGMA_SWITCH_WAIT`].
    #[serde(default = "default_max_sigma_switch_wait")]
    pub max_sigma_switch_wait: f64,
}

/// Gains of the attitude loop (Eq. 22), the `[control.attitude]` table. Per body axis
/// `[x, y, z]`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AttitudeGains {
    /// `K_p` (diagonal), N m per unit of the error-quaternion vector part (> 0). For a
    /// small error angle `theta` the moment is about `K_p theta / 2`.
    pub kp: [f64; 3],
    /// `K_d` (diagonal) on the body-rate error `Omega - Omega_d`, N m s (> 0).
    pub kd: [f64; 3],
}

/// The `[control]` section of a vehicle file: both loops' gains.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlGains {
    /// `[control.position]`: Eq. 6 and the free-fall hold.
    pub position: PositionGains,
    /// `[control.attitude]`: Eq. 22.
    pub attitude: AttitudeGains,
    /// `[control.rate_filter]` (optional, defaults of [`crate::RateFilterParams`]): the
    /// body-rate observer of the stack's attitude loop.
    #[serde(default)]
    pub rate_filter: crate::RateFilterParams,
}

fn check(field: impl FnOnce() -> String, x: f64, allow_zero: bool) -> Result<(), GainsError> {
    if x.is_finite() && (x > 0.0 || (allow_zero && x == 0.0)) {
        return Ok(());
    }
    let need = if allow_zero { ">= 0" } else { "> 0" };
    Err(GainsError::new(
        field(),
        format!("must be a finite number {need}, got {x}"),
    ))
}

fn check3(table: &str, name: &str, v: &[f64; 3], allow_zero: bool) -> Result<(), GainsError> {
    for (i, x) in v.iter().enumerate() {
        check(|| format!("control.{table}.{name}[{i}]"), *x, allow_zero)?;
    }
    Ok(())
}

fn check1(table: &str, name: &str, x: f64, allow_zero: bool) -> Result<(), GainsError> {
    check(|| format!("control.{table}.{name}"), x, allow_zero)
}

impl PositionGains {
    /// Checks every field; the error names the first bad one (`control.position.*`).
    pub fn validate(&self) -> Result<(), GainsError> {
        const T: &str = "position";
        check3(T, "kp", &self.kp, false)?;
        check3(T, "kd", &self.kd, false)?;
        check3(T, "ki", &self.ki, true)?;
        check3(T, "integral_limit", &self.integral_limit, true)?;
        check1(T, "free_fall_force", self.free_fall_force, false)?;
        check1(T, "feedback_rate_filter", self.feedback_rate_filter, true)?;
        check1(T, "max_sigma_switch_wait", self.max_sigma_switch_wait, true)
    }
}

impl AttitudeGains {
    /// Checks every field; the error names the first bad one (`control.attitude.*`).
    pub fn validate(&self) -> Result<(), GainsError> {
        check3("attitude", "kp", &self.kp, false)?;
        check3("attitude", "kd", &self.kd, false)
    }
}

impl ControlGains {
    /// Checks both tables; the error names the first bad field.
    pub fn validate(&self) -> Result<(), GainsError> {
        self.position.validate()?;
        self.attitude.validate()?;
        self.rate_filter.validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TEXT: &str = "[position]\nkp = [16.0, 16.0, 16.0]\nkd = [7.0, 7.0, 7.0]\nki = [3.0, 3.0, 3.0]\n\
        integral_limit = [0.5, 0.5, 0.5]\nfree_fall_force = 0.3\n[attitude]\nkp = [10.8, 10.8, 2.0]\nkd = [0.25, 0.25, 0.15]\n";

    #[test]
    fn parses_the_control_tables_with_the_default_filter() {
        // GIVEN the [control] tables of the shipped vehicle files WHEN parsed
        // THEN the values are those written and the optional filter takes its default.
        let g: ControlGains = toml::from_str(TEXT).unwrap();
        assert_eq!(g.position.kp, [16.0; 3]);
        assert_eq!(g.attitude.kd, [0.25, 0.25, 0.15]);
        assert_eq!(g.position.feedback_rate_filter, DEFAULT_FEEDBACK_RATE_FILTER);
        assert!(g.validate().is_ok());
        // and an unknown key is refused with its name in the message
        let e = toml::from_str::<ControlGains>(&TEXT.replace("free_fall_force", "freefall"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("freefall"), "{e}");
    }

    #[test]
    fn errors_name_the_field() {
        // GIVEN valid gains WHEN one field at a time is broken THEN the error names it.
        let g: ControlGains = toml::from_str(TEXT).unwrap();
        type Breaks = fn(&mut ControlGains);
        let cases: [(&str, Breaks); 7] = [
            ("control.position.kp[2]", |g| g.position.kp[2] = 0.0),
            ("control.position.kd[0]", |g| g.position.kd[0] = f64::NAN),
            ("control.position.ki[1]", |g| g.position.ki[1] = -1.0),
            ("control.position.integral_limit[2]", |g| {
                g.position.integral_limit[2] = f64::INFINITY
            }),
            ("control.position.free_fall_force", |g| {
                g.position.free_fall_force = 0.0
            }),
            ("control.attitude.kp[1]", |g| g.attitude.kp[1] = -10.8),
            ("control.attitude.kd[2]", |g| g.attitude.kd[2] = 0.0),
        ];
        for (field, breaks) in cases {
            let mut b = g;
            breaks(&mut b);
            let e = b.validate().unwrap_err();
            assert_eq!(e.field, field);
            assert!(e.to_string().contains(field));
        }
        // zero integral gain and zero filter are allowed (integral action / filter off)
        let mut z = g;
        z.position.ki = [0.0; 3];
        z.position.feedback_rate_filter = 0.0;
        assert!(z.validate().is_ok());
    }
}
