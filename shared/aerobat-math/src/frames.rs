//! Frames: Aerobat's bus (inertial ENU: x east, y north, z up; body FLU: x forward, y
//! left, z up; attitude the quaternion of Eq. 1, which maps inertial coordinates to
//! body coordinates, `[0, v^i] = q* (x) [0, v^b] (x) q`) to and from MAVLink's (local
//! NED: x north, y east, z down; body FRD: x forward, y right, z down; attitude the
//! Hamilton quaternion that rotates FRD vectors into NED, `w, x, y, z`).
//!
//! The Aerobat quaternion is the conjugate of the Hamilton body-to-inertial rotation
//! `p_ENU<-FLU`, so the wire attitude is
//! `q_NED<-FRD = q_NED<-ENU (x) q_a* (x) q_FLU<-FRD` with `q_NED<-ENU = (0, sqrt(1/2),
//! sqrt(1/2), 0)` (pi about the bisector of x and y) and `q_FLU<-FRD = (0, 1, 0, 0)` (pi
//! about x). In Euler angles (Z-Y-X): roll stays, pitch changes sign, NED yaw is
//! `pi/2 - ENU yaw` (east is NED yaw 90 deg). Vectors: ENU `(x, y, z)` is NED `(y, x,
//! -z)`; FLU `(x, y, z)` is FRD `(x, -y, -z)`. Each map is its own inverse.
//!
//! Pure functions, no state; property-tested (round trip is the identity) and checked
//! against a table of hand-derived attitudes (`tests/frames.rs`). Used by the bridge's MAVLink backend and the sim's ArduPilot
//! JSON interface.

const H: f64 = std::f64::consts::FRAC_1_SQRT_2;
/// `q_NED<-ENU`, Hamilton `[w, x, y, z]`.
const NED_FROM_ENU: [f64; 4] = [0.0, H, H, 0.0];
/// `q_FLU<-FRD`, Hamilton `[w, x, y, z]`.
const FLU_FROM_FRD: [f64; 4] = [0.0, 1.0, 0.0, 0.0];

/// Hamilton product `a (x) b` of `[w, x, y, z]` quaternions.
pub fn hamilton(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

fn conj(q: [f64; 4]) -> [f64; 4] {
    [q[0], -q[1], -q[2], -q[3]]
}

/// Scalar part made non-negative (`q` and `-q` are the same attitude).
fn canonical(q: [f64; 4]) -> [f64; 4] {
    if q[0] < 0.0 {
        [-q[0], -q[1], -q[2], -q[3]]
    } else {
        q
    }
}

/// Aerobat attitude (Eq. 1, ENU/FLU) to the wire's `q_NED<-FRD` (`w, x, y, z`), scalar
/// part >= 0.
pub fn quat_to_ned_frd(q_aerobat: [f64; 4]) -> [f64; 4] {
    canonical(hamilton(hamilton(NED_FROM_ENU, conj(q_aerobat)), FLU_FROM_FRD))
}

/// The wire's `q_NED<-FRD` to Aerobat's attitude (Eq. 1, ENU/FLU), scalar part >= 0.
pub fn quat_from_ned_frd(q_ned_frd: [f64; 4]) -> [f64; 4] {
    let p = hamilton(hamilton(conj(NED_FROM_ENU), q_ned_frd), conj(FLU_FROM_FRD));
    canonical(conj(p))
}

/// An inertial vector (position m, velocity m/s) ENU to NED: `(y, x, -z)`.
pub fn enu_to_ned(v: [f64; 3]) -> [f64; 3] {
    [v[1], v[0], -v[2]]
}

/// NED to ENU (the same swap).
pub fn ned_to_enu(v: [f64; 3]) -> [f64; 3] {
    enu_to_ned(v)
}

/// A body vector (rates rad/s, specific force m/s^2) FLU to FRD: `(x, -y, -z)`.
pub fn flu_to_frd(v: [f64; 3]) -> [f64; 3] {
    [v[0], -v[1], -v[2]]
}

/// FRD to FLU (the same flip).
pub fn frd_to_flu(v: [f64; 3]) -> [f64; 3] {
    flu_to_frd(v)
}
