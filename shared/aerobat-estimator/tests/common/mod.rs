//! Shared test fixture: the 360-degree backflip of vehicle.md flown open loop by the
//! plant (truth), the seeded sensors, and a 1 kHz estimator loop that logs errors
//! against the truth.
//!
//! Truth is kinematic (see [`fly_backflip`]): the planned reference itself, with attitude
//! and body rates from `flatness::invert`. (Flown open loop, the plant with its 15 ms
//! motor lag drifts 17 deg off the reference during the flip and tumbles afterwards, so
//! it would not fly the manoeuvre the targets are about.) The IMU sees the truth's body
//! rate and specific force at each 1 ms step, the motion capture its pose.

#![allow(dead_code)]

use aerobat_estimator::{so3, Estimate, Estimator, EstimatorHealth, EstimatorParams, MocapOutcome};
use aerobat_math::{Quat, Vec3};
use aerobat_model::{flatness, ActuatorKind, ActuatorParams, VehicleParams};
use aerobat_planner::{AttitudeConstraint, PathSpec, Trajectory, Waypoint};
use aerobat_sensors::{Imu, ImuParams, MocapParams, MocapSample, MotionCapture};

/// IMU and simulation step, s.
pub const DT: f64 = 1e-3;
/// Hover before the flip starts, s (lets the filter settle and learn the gyro bias).
pub const PRE_HOVER: f64 = 1.0;

/// The reference variable-pitch vehicle (config/vehicles/acl-variable-pitch.toml).
pub fn vehicle() -> VehicleParams {
    VehicleParams {
        name: "acl-variable-pitch".into(),
        mass: 0.58,
        inertia: [0.006, 0.006, 0.011],
        arm: 0.175,
        yaw_coefficient: 0.010,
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

fn wp(x: f64, z: f64) -> Waypoint {
    Waypoint {
        position: [x, 0.0, z],
        yaw_deg: Some(90.0),
        ..Waypoint::default()
    }
}

/// The translating backflip in the x-z plane (heading 90 deg, so the flip is a roll).
pub fn backflip() -> Trajectory {
    let att = |roll: f64| {
        Some(AttitudeConstraint {
            roll_deg: roll,
            pitch_deg: 0.0,
            specific_thrust: 9.0,
        })
    };
    let wps = [
        wp(0.0, 1.0),
        Waypoint {
            attitude: att(-90.0),
            ..wp(1.7, 1.45)
        },
        Waypoint {
            free_fall: true,
            sigma: Some(-1),
            ..wp(1.95, 1.55)
        },
        Waypoint {
            free_fall: true,
            sigma: Some(1),
            ..wp(2.25, 1.55)
        },
        Waypoint {
            attitude: att(90.0),
            ..wp(2.5, 1.45)
        },
        wp(4.2, 1.0),
    ];
    let times: Vec<f64> = [0.75, 0.15, 0.3, 0.15, 0.75].iter().map(|t| t * 1.6).collect();
    PathSpec::from_waypoints(&wps, 9.81)
        .unwrap()
        .solve(&times)
        .unwrap()
}

/// One truth sample.
#[derive(Clone, Copy, Debug)]
pub struct Truth {
    /// Time, s.
    pub t: f64,
    /// Position, m.
    pub pos: Vec3,
    /// Velocity, m/s.
    pub vel: Vec3,
    /// Attitude.
    pub q: Quat,
    /// Body rate, rad/s.
    pub omega: Vec3,
    /// Specific force, body frame, m/s^2.
    pub specific_force: Vec3,
}

/// `PRE_HOVER` s of hover, the backflip, then `post` s of hover at its end; one truth
/// sample per 1 ms step, the first at t = 0. Kinematic truth: position, velocity and
/// acceleration from the planned polynomials, attitude and body rate from
/// `flatness::invert` (the body rate is the exact derivative of that attitude), specific
/// force `q (x) (acc + g^i) (x) q*` (thrust / m along body z).
pub fn fly_backflip(post: f64) -> Vec<Truth> {
    let v = vehicle();
    let traj = backflip();
    let n = ((PRE_HOVER + traj.duration() + post) / DT).round() as usize;
    let mut out: Vec<Truth> = Vec::with_capacity(n + 1);
    let mut turned = 0.0;
    for k in 0..=n {
        let t = k as f64 * DT;
        let tr = (t - PRE_HOVER).clamp(0.0, traj.duration());
        let r = traj.sample(tr);
        // Exactly at a free-fall node the attitude is undefined (zero thrust) but
        // continuous: take it 0.1 us later.
        let f = flatness::invert(&r, &v, 1e-9)
            .or_else(|_| flatness::invert(&traj.sample(tr + 1e-7), &v, 1e-9))
            .expect("the backflip is invertible");
        let q = match out.last() {
            Some(prev) => f.q.same_hemisphere_as(&prev.q),
            None => f.q,
        };
        let specific_force = q.inertial_to_body(&(r.acc + v.gravity_vector()));
        out.push(Truth {
            t,
            pos: r.pos,
            vel: r.vel,
            q,
            omega: f.omega,
            specific_force,
        });
        turned += f.omega.x * DT;
    }
    assert!(
        (turned.abs() - 2.0 * std::f64::consts::PI).abs() < 0.01,
        "the backflip turned {} deg",
        turned.to_degrees()
    );
    out
}

/// `duration` s of exact hover (the plant at its equilibrium).
pub fn hover(duration: f64) -> Vec<Truth> {
    let v = vehicle();
    let q = Quat::from_yaw(0.7);
    let n = (duration / DT).round() as usize;
    (0..=n)
        .map(|k| Truth {
            t: k as f64 * DT,
            pos: Vec3::new(0.5, -0.2, 1.0),
            vel: Vec3::zeros(),
            q,
            omega: Vec3::zeros(),
            specific_force: Vec3::new(0.0, 0.0, v.gravity),
        })
        .collect()
}

/// What to simulate.
#[derive(Clone, Debug)]
pub struct Setup {
    pub imu: ImuParams,
    pub mocap: MocapParams,
    pub estimator: EstimatorParams,
    pub seed: u64,
    /// Motion-capture dropouts `(start, duration)`, s.
    pub dropouts: Vec<(f64, f64)>,
    /// Frames (by measurement time, s) whose position is moved by the offset, m.
    pub outliers: Vec<(f64, Vec3)>,
    /// Accelerometer turn-on bias set explicitly, m/s^2.
    pub accel_bias: Vec3,
}

impl Setup {
    /// The conservative vehicle.md sensors (10 deg/s vibration, 1 mm, 0.5 deg, 10 ms) with
    /// a matched filter and a 0.05 m/s^2 accelerometer bias.
    pub fn conservative(seed: u64) -> Self {
        let imu = ImuParams::conservative();
        let mocap = MocapParams::conservative();
        let estimator = EstimatorParams::matched(&imu, &mocap);
        Self {
            imu,
            mocap,
            estimator,
            seed,
            dropouts: vec![],
            outliers: vec![],
            accel_bias: Vec3::new(0.05, -0.03, 0.04),
        }
    }
}

/// One logged step (after the predict and any frame of that step).
#[derive(Clone, Copy, Debug)]
pub struct Row {
    pub truth: Truth,
    pub est: Option<Estimate>,
    pub health: EstimatorHealth,
    /// Error state `[dp, dv, dtheta]` (estimate vs truth, the filter's definitions).
    pub err: [f64; 9],
    /// NEES of `err` with the filter's 9 x 9 covariance block.
    pub nees: f64,
}

/// Log of one run, with the outcomes of all frames.
pub struct Run {
    pub rows: Vec<Row>,
    pub outcomes: Vec<(MocapSample, MocapOutcome)>,
    pub final_bits: Vec<u64>,
}

/// The sensors and the filter of one simulated flight.
#[derive(Clone)]
pub struct Sim {
    pub imu: Imu,
    pub mocap: MotionCapture,
    pub est: Estimator,
    pub outliers: Vec<(f64, Vec3)>,
    pub outcomes: Vec<(MocapSample, MocapOutcome)>,
}

impl Sim {
    pub fn new(setup: &Setup) -> Self {
        let imu = Imu::new(setup.imu.clone(), setup.seed).unwrap();
        let gb = imu.gyro_bias();
        let imu = imu.with_biases(gb, setup.accel_bias);
        let mut mocap = MotionCapture::new(setup.mocap.clone(), setup.seed.wrapping_add(1_000_003)).unwrap();
        for &(a, d) in &setup.dropouts {
            mocap.schedule_dropout(a, d).unwrap();
        }
        let est = Estimator::new(setup.estimator.clone()).unwrap();
        Self {
            imu,
            mocap,
            est,
            outliers: setup.outliers.clone(),
            outcomes: Vec::new(),
        }
    }

    /// One 1 ms step: IMU sample and predict, motion capture offered the truth, every
    /// delivered frame fused (after applying any outlier offset).
    pub fn step(&mut self, s: &Truth) -> Row {
        let sample = self.imu.measure(s.t, &s.omega, &s.specific_force);
        self.est.predict(&sample, DT).unwrap();
        self.mocap.observe(s.t, &s.pos, &s.q);
        while let Some(mut m) = self.mocap.poll(s.t) {
            for &(t, off) in &self.outliers {
                if (m.t - t).abs() < 1e-6 {
                    m.pos += off;
                }
            }
            let o = self.est.update_mocap(&m).unwrap();
            self.outcomes.push((m, o));
        }
        row(&self.est, s)
    }
}

/// Runs the filter over `truth` with the sensors of `setup`.
pub fn run(truth: &[Truth], setup: &Setup) -> Run {
    let mut sim = Sim::new(setup);
    let rows = truth.iter().map(|s| sim.step(s)).collect();
    Run {
        rows,
        final_bits: bits(&sim.est),
        outcomes: sim.outcomes,
    }
}

/// Error state and NEES of the estimator against the truth sample.
pub fn row(est: &Estimator, s: &Truth) -> Row {
    let e = est.estimate();
    let mut err = [0.0; 9];
    let mut nees = f64::NAN;
    if let Some(e) = &e {
        let dp = s.pos - e.pos;
        let dv = s.vel - e.vel;
        let dth = so3::log(&(s.q * e.q.conj()));
        for j in 0..3 {
            err[j] = dp[j];
            err[3 + j] = dv[j];
            err[6 + j] = dth[j];
        }
        let p = est.covariance().fixed_view::<9, 9>(0, 0).into_owned();
        let x = nalgebra::SVector::<f64, 9>::from_column_slice(&err);
        nees = x.dot(&p.cholesky().expect("covariance positive definite").solve(&x));
    }
    Row {
        truth: *s,
        est: e,
        health: est.health(),
        err,
        nees,
    }
}

/// Every number of the estimator's saved state, as bits.
pub fn bits(est: &Estimator) -> Vec<u64> {
    let s = est.state();
    let mut v: Vec<u64> = Vec::new();
    let n = s.nominal;
    for x in [n.pos, n.vel, n.gyro_bias, n.accel_bias] {
        v.extend(x.iter().map(|f| f.to_bits()));
    }
    v.extend(n.q.to_array().map(f64::to_bits));
    v.extend(s.covariance.iter().map(|f| f.to_bits()));
    v
}

/// Root mean square of `f(row)` over the rows from `t0` on.
pub fn rms(rows: &[Row], t0: f64, f: impl Fn(&Row) -> f64) -> f64 {
    let sel: Vec<f64> = rows.iter().filter(|r| r.truth.t >= t0).map(f).collect();
    (sel.iter().map(|v| v * v).sum::<f64>() / sel.len() as f64).sqrt()
}

/// Position error norm, m.
pub fn pos_err(r: &Row) -> f64 {
    Vec3::new(r.err[0], r.err[1], r.err[2]).norm()
}

/// Velocity error norm, m/s.
pub fn vel_err(r: &Row) -> f64 {
    Vec3::new(r.err[3], r.err[4], r.err[5]).norm()
}

/// Attitude error angle, rad.
pub fn att_err(r: &Row) -> f64 {
    Vec3::new(r.err[6], r.err[7], r.err[8]).norm()
}
