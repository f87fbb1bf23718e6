//! Validation and conversion errors that name the message and the field.

use core::fmt;

/// What is wrong with a field.
#[derive(Clone, Debug, PartialEq)]
pub enum Problem {
    /// NaN or infinite.
    NotFinite(f64),
    /// A number outside its allowed range (`allowed` says which).
    OutOfRange {
        /// The value found, as text.
        value: String,
        /// The allowed values or range.
        allowed: &'static str,
    },
    /// More entries than the fixed array holds.
    TooMany {
        /// Entries requested.
        count: usize,
        /// Capacity of the array.
        max: usize,
    },
    /// Anything else (the text says what).
    Invalid(String),
}

/// A message that failed `validate()` or a conversion: the message type, the field
/// (with indices, e.g. `segments[3].coeffs[2][5]`) and the problem.
#[derive(Clone, Debug, PartialEq)]
pub struct MessageError {
    /// Message type (`"Imu"`, `"Trajectory"`, ...).
    pub message: &'static str,
    /// Field path inside the message.
    pub field: String,
    /// What is wrong.
    pub problem: Problem,
}

impl fmt::Display for MessageError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{}: ", self.message, self.field)?;
        match &self.problem {
            Problem::NotFinite(v) => write!(f, "not finite ({v})"),
            Problem::OutOfRange { value, allowed } => {
                write!(f, "{value} is out of range (allowed: {allowed})")
            }
            Problem::TooMany { count, max } => {
                write!(f, "{count} entries, more than the maximum of {max}")
            }
            Problem::Invalid(s) => f.write_str(s),
        }
    }
}

impl std::error::Error for MessageError {}

impl MessageError {
    /// A field that is not finite.
    pub fn not_finite(message: &'static str, field: impl Into<String>, value: f64) -> Self {
        Self {
            message,
            field: field.into(),
            problem: Problem::NotFinite(value),
        }
    }

    /// A value out of range.
    pub fn out_of_range(
        message: &'static str,
        field: impl Into<String>,
        value: impl fmt::Display,
        allowed: &'static str,
    ) -> Self {
        Self {
            message,
            field: field.into(),
            problem: Problem::OutOfRange {
                value: value.to_string(),
                allowed,
            },
        }
    }

    /// Too many entries for a fixed array.
    pub fn too_many(message: &'static str, field: impl Into<String>, count: usize, max: usize) -> Self {
        Self {
            message,
            field: field.into(),
            problem: Problem::TooMany { count, max },
        }
    }

    /// Any other problem.
    pub fn invalid(message: &'static str, field: impl Into<String>, why: impl Into<String>) -> Self {
        Self {
            message,
            field: field.into(),
            problem: Problem::Invalid(why.into()),
        }
    }
}

/// Small helpers for `validate()`: they build the field path only on failure.
pub(crate) struct Check(pub &'static str);

impl Check {
    /// A finite scalar.
    #[inline]
    pub fn finite(&self, field: &'static str, v: f64) -> Result<(), MessageError> {
        if v.is_finite() {
            Ok(())
        } else {
            Err(MessageError::not_finite(self.0, field, v))
        }
    }

    /// Every entry finite.
    #[inline]
    pub fn finite_n(&self, field: &'static str, v: &[f64]) -> Result<(), MessageError> {
        for (i, x) in v.iter().enumerate() {
            if !x.is_finite() {
                return Err(MessageError::not_finite(self.0, format!("{field}[{i}]"), *x));
            }
        }
        Ok(())
    }

    /// Every entry finite and >= 0 (variances).
    #[inline]
    pub fn nonneg_n(&self, field: &'static str, v: &[f64]) -> Result<(), MessageError> {
        self.finite_n(field, v)?;
        for (i, x) in v.iter().enumerate() {
            if *x < 0.0 {
                return Err(MessageError::out_of_range(
                    self.0,
                    format!("{field}[{i}]"),
                    x,
                    ">= 0",
                ));
            }
        }
        Ok(())
    }

    /// A finite quaternion of unit norm (within `QUAT_NORM_TOLERANCE`).
    #[inline]
    pub fn quat(&self, field: &'static str, q: &[f64; 4]) -> Result<(), MessageError> {
        self.finite_n(field, q)?;
        let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
        if (n - 1.0).abs() <= crate::QUAT_NORM_TOLERANCE {
            Ok(())
        } else {
            Err(MessageError::out_of_range(
                self.0,
                field,
                format_args!("norm {n}"),
                "unit norm within 1e-3",
            ))
        }
    }

    /// A 0/1 flag.
    #[inline]
    pub fn flag(&self, field: &'static str, v: u8) -> Result<(), MessageError> {
        if v <= 1 {
            Ok(())
        } else {
            Err(MessageError::out_of_range(self.0, field, v, "0 or 1"))
        }
    }

    /// Sigma: exactly +1 or -1.
    #[inline]
    pub fn sigma(&self, field: &'static str, v: f64) -> Result<(), MessageError> {
        if v == 1.0 || v == -1.0 {
            Ok(())
        } else {
            Err(MessageError::out_of_range(self.0, field, v, "+1 or -1"))
        }
    }

    /// A code `<= max`.
    #[inline]
    pub fn code(
        &self,
        field: &'static str,
        v: u64,
        max: u64,
        allowed: &'static str,
    ) -> Result<(), MessageError> {
        if v <= max {
            Ok(())
        } else {
            Err(MessageError::out_of_range(self.0, field, v, allowed))
        }
    }

    /// Padding bytes must be zero (so that equal messages have equal bytes).
    #[inline]
    pub fn pad(&self, field: &'static str, v: &[u8]) -> Result<(), MessageError> {
        if v.iter().all(|b| *b == 0) {
            Ok(())
        } else {
            Err(MessageError::invalid(self.0, field, "padding bytes must be zero"))
        }
    }

    /// NUL-padded UTF-8 text.
    #[inline]
    pub fn text(&self, field: &'static str, v: &[u8]) -> Result<(), MessageError> {
        let end = v.iter().position(|b| *b == 0).unwrap_or(v.len());
        if v[end..].iter().any(|b| *b != 0) {
            return Err(MessageError::invalid(
                self.0,
                field,
                "text must be NUL-padded (no bytes after the first NUL)",
            ));
        }
        match core::str::from_utf8(&v[..end]) {
            Ok(_) => Ok(()),
            Err(e) => Err(MessageError::invalid(self.0, field, format!("not UTF-8 ({e})"))),
        }
    }
}
