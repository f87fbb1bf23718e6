//! The error-state filter: strapdown propagation, delayed motion-capture fusion, health.

use crate::so3::{exp, log, skew};
use crate::{EstimatorError, EstimatorParams};
use aerobat_math::{finite3, Mat3, Quat, Vec3};
use aerobat_sensors::{ImuSample, MocapSample};
use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

/// Error-state covariance, 15 x 15, in the order of the `IDX_*` constants.
pub type Covariance = SMatrix<f64, 15, 15>;
type Mat6 = SMatrix<f64, 6, 6>;
type Mat6x15 = SMatrix<f64, 6, 15>;
type Mat15x6 = SMatrix<f64, 15, 6>;
type Vec6 = SVector<f64, 6>;
type Vec15 = SVector<f64, 15>;

/// First row/column of the position error `dp` (m, inertial) in [`Covariance`].
pub const IDX_POS: usize = 0;
/// First row/column of the velocity error `dv` (m/s, inertial).
pub const IDX_VEL: usize = 3;
/// First row/column of the attitude error `dtheta` (rad, body axes; see `so3`).
pub const IDX_ATT: usize = 6;
/// First row/column of the gyro bias error (rad/s).
pub const IDX_GYRO_BIAS: usize = 9;
/// First row/column of the accelerometer bias error (m/s^2).
pub const IDX_ACCEL_BIAS: usize = 12;

/// Tolerance on time stamps, s.
const TIME_EPS: f64 = 1e-9;

/// The nominal (full) state of the filter.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Nominal {
    /// Position `r^i`, m (inertial, z up).
    pub pos: Vec3,
    /// Velocity, m/s (inertial).
    pub vel: Vec3,
    /// Attitude (Eq. 1 convention: maps inertial to body).
    pub q: Quat,
    /// Gyro bias estimate, rad/s (body).
    pub gyro_bias: Vec3,
    /// Accelerometer bias estimate, m/s^2 (body).
    pub accel_bias: Vec3,
}

impl Default for Nominal {
    fn default() -> Self {
        Self {
            pos: Vec3::zeros(),
            vel: Vec3::zeros(),
            q: Quat::IDENTITY,
            gyro_bias: Vec3::zeros(),
            accel_bias: Vec3::zeros(),
        }
    }
}

impl Nominal {
    fn is_finite(&self) -> bool {
        finite3(&self.pos)
            && finite3(&self.vel)
            && self.q.is_finite()
            && finite3(&self.gyro_bias)
            && finite3(&self.accel_bias)
    }
}

/// One IMU step of the history: the state after propagating with `imu` over `dt`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct HistoryEntry {
    /// Filter time after this step (the stamp of `imu`), s.
    pub t: f64,
    /// Integration interval of this step, s.
    pub dt: f64,
    /// The IMU sample that ended this step.
    pub imu: ImuSample,
    /// Nominal state at `t` (meaningless before initialisation).
    pub nominal: Nominal,
    /// Error-state covariance at `t`.
    pub covariance: Covariance,
}

impl Default for HistoryEntry {
    fn default() -> Self {
        Self {
            t: 0.0,
            dt: 0.0,
            imu: ImuSample {
                t: 0.0,
                gyro: Vec3::zeros(),
                accel: Vec3::zeros(),
            },
            nominal: Nominal::default(),
            covariance: Covariance::zeros(),
        }
    }
}

/// Everything the filter remembers, for saving and [`Estimator::restore`] (serde). A
/// replay restored from it continues bit for bit as the original run would have
/// (through JSON, parse floats exactly: serde_json's `float_roundtrip` feature).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EstimatorState {
    /// Filter time (stamp of the newest IMU sample), s; `None` before the first one.
    pub t: Option<f64>,
    /// Whether a motion-capture frame has initialised the filter.
    pub initialised: bool,
    /// Nominal state at `t`.
    pub nominal: Nominal,
    /// Error-state covariance at `t`.
    pub covariance: Covariance,
    /// Newest IMU sample.
    pub last_imu: Option<ImuSample>,
    /// Stamp (time taken) of the newest fused frame, s.
    pub last_mocap_t: Option<f64>,
    /// Frames fused, count.
    pub fused: u64,
    /// Frames rejected by the gate, count.
    pub rejected: u64,
    /// Frames rejected in a row, count.
    pub consecutive_rejected: u32,
    /// The IMU history, oldest first (at most `history_len` entries).
    pub history: Vec<HistoryEntry>,
}

/// [`EstimatorState`]'s fields in its order, borrowed ([`Estimator::state_view`]).
#[derive(Serialize)]
struct EstimatorStateView<'a> {
    t: Option<f64>,
    initialised: bool,
    nominal: &'a Nominal,
    covariance: &'a Covariance,
    last_imu: Option<ImuSample>,
    last_mocap_t: Option<f64>,
    fused: u64,
    rejected: u64,
    consecutive_rejected: u32,
    history: HistoryView<'a>,
}

/// The history ring, oldest first, serialised as a sequence (as `Vec<HistoryEntry>`).
struct HistoryView<'a>(&'a Estimator);

impl Serialize for HistoryView<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeSeq;
        let mut seq = s.serialize_seq(Some(self.0.len))?;
        for i in 0..self.0.len {
            seq.serialize_element(self.0.entry(i))?;
        }
        seq.end()
    }
}

/// What the filter thinks of itself.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Status {
    /// No motion-capture frame has initialised the filter yet.
    Uninitialised,
    /// Fusing motion capture normally.
    Ok,
    /// No frame fused for longer than `coasting_after`: IMU dead reckoning, the
    /// covariance grows.
    Coasting,
    /// The state is not finite, a position standard deviation exceeds
    /// `max_position_std`, or `max_consecutive_rejections` frames were rejected in a row.
    /// Call [`Estimator::reset`] to re-initialise from the next frame.
    Diverged,
}

/// Health summary ([`Estimator::health`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EstimatorHealth {
    /// Overall status.
    pub status: Status,
    /// Filter time minus the stamp of the newest fused frame, s (`None`: none yet).
    pub time_since_mocap: Option<f64>,
    /// Frames fused, count.
    pub fused: u64,
    /// Frames rejected by the Mahalanobis gate, count.
    pub rejected: u64,
    /// Frames rejected in a row, count.
    pub consecutive_rejected: u32,
    /// Position standard deviation per inertial axis, m.
    pub position_std: Vec3,
    /// Attitude standard deviation per body axis, rad.
    pub attitude_std: Vec3,
}

/// The state estimate at the filter time ([`Estimator::estimate`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    /// Filter time, s.
    pub t: f64,
    /// Position, m (inertial, z up).
    pub pos: Vec3,
    /// Velocity, m/s (inertial).
    pub vel: Vec3,
    /// Attitude (Eq. 1 convention).
    pub q: Quat,
    /// Body rate: newest gyro sample minus the bias estimate, rad/s (body; unfiltered).
    pub omega: Vec3,
    /// Gyro bias estimate, rad/s.
    pub gyro_bias: Vec3,
    /// Accelerometer bias estimate, m/s^2.
    pub accel_bias: Vec3,
    /// Position variance per axis (covariance diagonal), m^2.
    pub pos_var: Vec3,
    /// Velocity variance per axis, (m/s)^2.
    pub vel_var: Vec3,
    /// Attitude error variance per body axis, rad^2.
    pub att_var: Vec3,
    /// Gyro bias variance per axis, (rad/s)^2.
    pub gyro_bias_var: Vec3,
    /// Accelerometer bias variance per axis, (m/s^2)^2.
    pub accel_bias_var: Vec3,
}

/// Result of one [`Estimator::update_mocap`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum MocapOutcome {
    /// The frame initialised the filter (position and attitude from it, at rest).
    Initialised,
    /// The frame was fused; `mahalanobis2` is its squared Mahalanobis distance.
    Fused {
        /// Squared Mahalanobis distance of the innovation (6 dof).
        mahalanobis2: f64,
    },
    /// The gate rejected the frame (counted in the health); nothing changed.
    Rejected {
        /// Squared Mahalanobis distance of the innovation (6 dof).
        mahalanobis2: f64,
    },
}

/// Continuous-time noise intensities turned into per-second variances.
#[derive(Clone, Copy, Debug)]
struct Noise {
    gravity: Vec3,
    gyro: f64,
    accel: f64,
    gyro_walk: f64,
    accel_walk: f64,
}

/// The multiplicative error-state Kalman filter (see the crate docs).
#[derive(Clone, Debug)]
pub struct Estimator {
    params: EstimatorParams,
    noise: Noise,
    meas_cov: Mat6,
    t: Option<f64>,
    initialised: bool,
    x: Nominal,
    p: Covariance,
    last_imu: Option<ImuSample>,
    last_mocap_t: Option<f64>,
    fused: u64,
    rejected: u64,
    consecutive_rejected: u32,
    /// Ring buffer of `params.history_len` slots, allocated once.
    ring: Vec<HistoryEntry>,
    head: usize,
    len: usize,
}

impl Estimator {
    /// A new, uninitialised filter. All memory it will use is allocated here.
    pub fn new(params: EstimatorParams) -> Result<Self, EstimatorError> {
        params.validate()?;
        let noise = Noise {
            gravity: Vec3::new(0.0, 0.0, params.gravity),
            gyro: params.gyro_noise_density.powi(2),
            accel: params.accel_noise_density.powi(2),
            gyro_walk: params.gyro_bias_random_walk.powi(2),
            accel_walk: params.accel_bias_random_walk.powi(2),
        };
        let (sp, sa) = (
            params.mocap_position_sigma.powi(2),
            params.mocap_attitude_sigma.powi(2),
        );
        let meas_cov = Mat6::from_diagonal(&Vec6::new(sp, sp, sp, sa, sa, sa));
        let ring = vec![HistoryEntry::default(); params.history_len];
        Ok(Self {
            params,
            noise,
            meas_cov,
            t: None,
            initialised: false,
            x: Nominal::default(),
            p: Covariance::zeros(),
            last_imu: None,
            last_mocap_t: None,
            fused: 0,
            rejected: 0,
            consecutive_rejected: 0,
            ring,
            head: 0,
            len: 0,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &EstimatorParams {
        &self.params
    }

    /// The full error-state covariance at the filter time (layout: the `IDX_*` constants).
    pub fn covariance(&self) -> &Covariance {
        &self.p
    }

    /// The nominal state at the filter time.
    pub fn nominal(&self) -> &Nominal {
        &self.x
    }

    /// Filter time (stamp of the newest IMU sample), s.
    pub fn time(&self) -> Option<f64> {
        self.t
    }

    fn slot(&self, i: usize) -> usize {
        (self.head + i) % self.ring.len()
    }

    fn entry(&self, i: usize) -> &HistoryEntry {
        &self.ring[self.slot(i)]
    }

    fn push(&mut self, e: HistoryEntry) {
        let cap = self.ring.len();
        if self.len < cap {
            let s = self.slot(self.len);
            self.ring[s] = e;
            self.len += 1;
        } else {
            self.ring[self.head] = e;
            self.head = (self.head + 1) % cap;
        }
    }

    /// Strapdown propagation over `dt` (s) with the IMU sample `imu` taken at the end of
    /// the interval (stamp `imu.t`, which becomes the filter time). The readings are
    /// integrated as a first-order hold between the previous sample and this one
    /// (trapezoid), so the sample period adds no lag. Before initialisation the sample is
    /// only stored (a delayed first frame re-propagates through it). Refuses non-finite
    /// samples, `dt <= 0` and stamps not after the filter time, leaving the state
    /// untouched. Never allocates.
    pub fn predict(&mut self, imu: &ImuSample, dt: f64) -> Result<(), EstimatorError> {
        if !imu.is_finite() {
            return Err(EstimatorError::InvalidImu);
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(EstimatorError::InvalidDt(dt));
        }
        if let Some(t) = self.t {
            if !(imu.t > t) {
                return Err(EstimatorError::NonMonotonic { t: imu.t, last: t });
            }
        }
        let prev = self.last_imu.unwrap_or(*imu);
        if self.initialised {
            propagate(&mut self.x, &mut self.p, &prev, imu, dt, &self.noise);
        }
        self.t = Some(imu.t);
        self.last_imu = Some(*imu);
        self.push(HistoryEntry {
            t: imu.t,
            dt,
            imu: *imu,
            nominal: self.x,
            covariance: self.p,
        });
        Ok(())
    }

    /// Fuses a motion-capture frame taken at `m.t` (s), in the past by up to the history
    /// length: the filter rewinds to the stored step at `m.t` (splitting an IMU step when
    /// the stamp falls inside one), gates and fuses the frame there, and re-propagates the
    /// stored IMU samples up to the filter time. The first frame initialises the filter.
    /// Refuses non-finite frames, frames older than the history or newer than the filter
    /// time, and frames not after the newest fused one, leaving the state untouched.
    /// Never allocates.
    pub fn update_mocap(&mut self, m: &MocapSample) -> Result<MocapOutcome, EstimatorError> {
        let qn = m.q.norm();
        if !m.is_finite() || !(0.5..2.0).contains(&qn) {
            return Err(EstimatorError::InvalidMocap);
        }
        let q_meas = m.q.normalized();
        let window = |s: &Self| EstimatorError::MocapOutsideHistory {
            t: m.t,
            oldest: if s.len > 0 { s.entry(0).t } else { f64::NAN },
            newest: s.t.unwrap_or(f64::NAN),
        };
        if self.len == 0 || m.t < self.entry(0).t - TIME_EPS || m.t > self.entry(self.len - 1).t + TIME_EPS {
            return Err(window(self));
        }
        // the newest stored step at or before the stamp
        let mut k = self.len - 1;
        while self.entry(k).t > m.t + TIME_EPS {
            k -= 1;
        }
        let base = *self.entry(k);
        if let Some(last) = self.last_mocap_t {
            // Not after the newest fused frame, or in the same IMU step after it (whose
            // corrected mid-step state is not stored).
            if m.t <= last + TIME_EPS || base.t < last - TIME_EPS {
                return Err(EstimatorError::MocapOutOfOrder { t: m.t, last });
            }
        }
        let (mut x, mut p) = (base.nominal, base.covariance);
        // split the step after k at the stamp
        let split = if k + 1 < self.len && m.t - base.t > TIME_EPS {
            let next = *self.entry(k + 1);
            let tau = ((m.t - base.t) / (next.t - base.t)).clamp(0.0, 1.0);
            let mid = ImuSample {
                t: m.t,
                gyro: base.imu.gyro + (next.imu.gyro - base.imu.gyro) * tau,
                accel: base.imu.accel + (next.imu.accel - base.imu.accel) * tau,
            };
            if self.initialised {
                propagate(&mut x, &mut p, &base.imu, &mid, tau * next.dt, &self.noise);
            }
            Some((mid, (1.0 - tau) * next.dt))
        } else {
            None
        };
        let outcome = if self.initialised {
            match self.correct(&mut x, &mut p, &m.pos, &q_meas) {
                Ok(d2) => MocapOutcome::Fused { mahalanobis2: d2 },
                Err(d2) => {
                    self.rejected += 1;
                    self.consecutive_rejected = self.consecutive_rejected.saturating_add(1);
                    return Ok(MocapOutcome::Rejected { mahalanobis2: d2 });
                }
            }
        } else {
            x = Nominal {
                pos: m.pos,
                vel: Vec3::zeros(),
                q: q_meas,
                ..self.x
            };
            p = self.initial_covariance();
            MocapOutcome::Initialised
        };
        // re-propagate to the filter time, rewriting the history
        let mut prev = base.imu;
        let mut start = k + 1;
        if let Some((mid, rest)) = split {
            let s = self.slot(k + 1);
            let e = &mut self.ring[s];
            propagate(&mut x, &mut p, &mid, &e.imu, rest, &self.noise);
            e.nominal = x;
            e.covariance = p;
            prev = e.imu;
            start = k + 2;
        } else {
            let s = self.slot(k);
            self.ring[s].nominal = x;
            self.ring[s].covariance = p;
        }
        for i in start..self.len {
            let s = self.slot(i);
            let e = &mut self.ring[s];
            propagate(&mut x, &mut p, &prev, &e.imu, e.dt, &self.noise);
            e.nominal = x;
            e.covariance = p;
            prev = e.imu;
        }
        self.x = x;
        self.p = p;
        self.initialised = true;
        self.last_mocap_t = Some(m.t);
        self.fused += 1;
        self.consecutive_rejected = 0;
        Ok(outcome)
    }

    fn initial_covariance(&self) -> Covariance {
        let pr = &self.params;
        let mut d = Vec15::zeros();
        let blocks = [
            (IDX_POS, pr.mocap_position_sigma),
            (IDX_VEL, pr.initial_velocity_sigma),
            (IDX_ATT, pr.mocap_attitude_sigma),
            (IDX_GYRO_BIAS, pr.initial_gyro_bias_sigma),
            (IDX_ACCEL_BIAS, pr.initial_accel_bias_sigma),
        ];
        for (i, s) in blocks {
            for j in 0..3 {
                d[i + j] = s * s;
            }
        }
        Covariance::from_diagonal(&d)
    }

    /// Gated EKF update with position and attitude. `Ok(d2)` when fused, `Err(d2)` when
    /// the gate (or a non-positive-definite innovation covariance) refused it.
    fn correct(&self, x: &mut Nominal, p: &mut Covariance, pos: &Vec3, q_meas: &Quat) -> Result<f64, f64> {
        let mut h = Mat6x15::zeros();
        h.fixed_view_mut::<3, 3>(0, IDX_POS).fill_with_identity();
        h.fixed_view_mut::<3, 3>(3, IDX_ATT).fill_with_identity();
        let r_pos = pos - x.pos;
        let r_att = log(&(*q_meas * x.q.conj()));
        let r = Vec6::new(r_pos.x, r_pos.y, r_pos.z, r_att.x, r_att.y, r_att.z);
        let pht: Mat15x6 = *p * h.transpose();
        let s = h * pht + self.meas_cov;
        let Some(chol) = s.cholesky() else {
            return Err(f64::INFINITY);
        };
        let s_inv_r = chol.solve(&r);
        let d2 = r.dot(&s_inv_r);
        if !(d2 <= self.params.gate_chi2) {
            return Err(d2);
        }
        // K = P H^T S^-1 (S symmetric: K^T = S^-1 H P)
        let k: Mat15x6 = chol.solve(&pht.transpose()).transpose();
        let dx = k * r;
        // Joseph form
        let ikh = Covariance::identity() - k * h;
        let mut pn = ikh * *p * ikh.transpose() + k * self.meas_cov * k.transpose();
        // inject the error state into the nominal state
        let dtheta = Vec3::new(dx[IDX_ATT], dx[IDX_ATT + 1], dx[IDX_ATT + 2]);
        x.pos += dx.fixed_rows::<3>(IDX_POS);
        x.vel += dx.fixed_rows::<3>(IDX_VEL);
        x.q = (exp(&dtheta) * x.q).normalized();
        x.gyro_bias += dx.fixed_rows::<3>(IDX_GYRO_BIAS);
        x.accel_bias += dx.fixed_rows::<3>(IDX_ACCEL_BIAS);
        // ESKF reset: the attitude error is now relative to the corrected attitude,
        // G = I - [dtheta/2]x on the attitude block (Sola 2017, Sec. 7.2)
        let mut g = Covariance::identity();
        g.fixed_view_mut::<3, 3>(IDX_ATT, IDX_ATT)
            .copy_from(&(Mat3::identity() - skew(&(0.5 * dtheta))));
        pn = g * pn * g.transpose();
        *p = 0.5 * (pn + pn.transpose());
        Ok(d2)
    }

    /// Forgets the initialisation (keeps the IMU history and the bias estimates): the next
    /// frame re-initialises position and attitude. Use it after `Status::Diverged`.
    pub fn reset(&mut self) {
        self.initialised = false;
        self.consecutive_rejected = 0;
        self.last_mocap_t = None;
        self.x.vel = Vec3::zeros();
    }

    /// Health summary at the filter time.
    pub fn health(&self) -> EstimatorHealth {
        let sd = |i: usize| {
            Vec3::new(
                self.p[(i, i)].sqrt(),
                self.p[(i + 1, i + 1)].sqrt(),
                self.p[(i + 2, i + 2)].sqrt(),
            )
        };
        let position_std = sd(IDX_POS);
        let attitude_std = sd(IDX_ATT);
        let time_since_mocap = match (self.t, self.last_mocap_t) {
            (Some(t), Some(m)) => Some(t - m),
            _ => None,
        };
        let status = if !self.initialised {
            Status::Uninitialised
        } else if !self.x.is_finite()
            || !(position_std.amax() <= self.params.max_position_std)
            || self.consecutive_rejected >= self.params.max_consecutive_rejections
        {
            Status::Diverged
        } else if time_since_mocap.is_some_and(|s| s > self.params.coasting_after) {
            Status::Coasting
        } else {
            Status::Ok
        };
        EstimatorHealth {
            status,
            time_since_mocap,
            fused: self.fused,
            rejected: self.rejected,
            consecutive_rejected: self.consecutive_rejected,
            position_std,
            attitude_std,
        }
    }

    /// The estimate at the filter time; `None` before initialisation.
    pub fn estimate(&self) -> Option<Estimate> {
        if !self.initialised {
            return None;
        }
        let t = self.t?;
        let var = |i: usize| Vec3::new(self.p[(i, i)], self.p[(i + 1, i + 1)], self.p[(i + 2, i + 2)]);
        let gyro = self.last_imu.map_or(Vec3::zeros(), |s| s.gyro);
        Some(Estimate {
            t,
            pos: self.x.pos,
            vel: self.x.vel,
            q: self.x.q,
            omega: gyro - self.x.gyro_bias,
            gyro_bias: self.x.gyro_bias,
            accel_bias: self.x.accel_bias,
            pos_var: var(IDX_POS),
            vel_var: var(IDX_VEL),
            att_var: var(IDX_ATT),
            gyro_bias_var: var(IDX_GYRO_BIAS),
            accel_bias_var: var(IDX_ACCEL_BIAS),
        })
    }

    /// The same as [`Estimator::state`] for a serialiser, without allocating: a view that
    /// serialises as [`EstimatorState`] does (the history straight from the ring), for
    /// checkpoints saved every step.
    pub fn state_view(&self) -> impl Serialize + '_ {
        EstimatorStateView {
            t: self.t,
            initialised: self.initialised,
            nominal: &self.x,
            covariance: &self.p,
            last_imu: self.last_imu,
            last_mocap_t: self.last_mocap_t,
            fused: self.fused,
            rejected: self.rejected,
            consecutive_rejected: self.consecutive_rejected,
            history: HistoryView(self),
        }
    }

    /// A snapshot of everything the filter remembers (allocates the history copy).
    pub fn state(&self) -> EstimatorState {
        EstimatorState {
            t: self.t,
            initialised: self.initialised,
            nominal: self.x,
            covariance: self.p,
            last_imu: self.last_imu,
            last_mocap_t: self.last_mocap_t,
            fused: self.fused,
            rejected: self.rejected,
            consecutive_rejected: self.consecutive_rejected,
            history: (0..self.len).map(|i| *self.entry(i)).collect(),
        }
    }

    /// Continues from a snapshot taken by [`Estimator::state`] (possibly of another
    /// estimator with the same parameters). A history longer than `history_len` keeps its
    /// newest entries. Refuses a snapshot with non-finite values or history stamps that do
    /// not increase, leaving this filter untouched.
    pub fn restore(&mut self, s: &EstimatorState) -> Result<(), EstimatorError> {
        let bad = |why: &str| Err(EstimatorError::InvalidState(why.to_string()));
        let finite_cov = |c: &Covariance| c.iter().all(|v| v.is_finite());
        if !(s.nominal.is_finite() && finite_cov(&s.covariance)) {
            return bad("the nominal state or covariance is not finite");
        }
        if s.t.is_some_and(|t| !t.is_finite()) || s.last_mocap_t.is_some_and(|t| !t.is_finite()) {
            return bad("a time stamp is not finite");
        }
        if s.last_imu.is_some_and(|i| !i.is_finite()) {
            return bad("the last IMU sample is not finite");
        }
        for (i, e) in s.history.iter().enumerate() {
            if !(e.t.is_finite()
                && e.dt.is_finite()
                && e.dt > 0.0
                && e.imu.is_finite()
                && e.nominal.is_finite()
                && finite_cov(&e.covariance))
            {
                return bad(&format!("history entry {i} is not finite or has dt <= 0"));
            }
            if i > 0 && !(e.t > s.history[i - 1].t) {
                return bad(&format!("history entry {i} is not after entry {}", i - 1));
            }
        }
        let cap = self.ring.len();
        let skip = s.history.len().saturating_sub(cap);
        self.head = 0;
        self.len = 0;
        for e in &s.history[skip..] {
            self.push(*e);
        }
        self.t = s.t;
        self.initialised = s.initialised;
        self.x = s.nominal;
        self.p = s.covariance;
        self.last_imu = s.last_imu;
        self.last_mocap_t = s.last_mocap_t;
        self.fused = s.fused;
        self.rejected = s.rejected;
        self.consecutive_rejected = s.consecutive_rejected;
        Ok(())
    }
}

/// One strapdown step from the sample `prev` to the sample `cur` over `dt` (s): nominal
/// state by the trapezoid rule on the bias-corrected readings, covariance by the
/// first-order error dynamics `P <- F P F^T + Q` (Sola 2017, Sec. 5.3.3 / 7.1, local
/// attitude error):
///
/// * `dp' = dv`
/// * `dv' = -R [a]x dtheta - R dba - R n_a`
/// * `dtheta' = -[w]x dtheta - dbg - n_g`
/// * `dbg' = w_g`, `dba' = w_a`
fn propagate(x: &mut Nominal, p: &mut Covariance, prev: &ImuSample, cur: &ImuSample, dt: f64, n: &Noise) {
    let w0 = prev.gyro - x.gyro_bias;
    let w1 = cur.gyro - x.gyro_bias;
    let a0 = prev.accel - x.accel_bias;
    let a1 = cur.accel - x.accel_bias;
    let w = 0.5 * (w0 + w1);
    let a = 0.5 * (a0 + a1);
    let r0 = x.q.rotation_matrix();
    let q1 = x.q.integrate(&w, dt);
    let r1 = q1.rotation_matrix();
    let acc = 0.5 * (r0 * a0 + r1 * a1) - n.gravity;
    x.pos += x.vel * dt + 0.5 * dt * dt * acc;
    x.vel += acc * dt;
    x.q = q1;

    // F = I + A dt, with the exact rotation for the attitude block.
    let mut f = Covariance::identity();
    let i3 = Mat3::identity();
    f.fixed_view_mut::<3, 3>(IDX_POS, IDX_VEL).copy_from(&(i3 * dt));
    f.fixed_view_mut::<3, 3>(IDX_VEL, IDX_ATT)
        .copy_from(&(-r0 * skew(&a) * dt));
    f.fixed_view_mut::<3, 3>(IDX_VEL, IDX_ACCEL_BIAS)
        .copy_from(&(-r0 * dt));
    f.fixed_view_mut::<3, 3>(IDX_ATT, IDX_ATT)
        .copy_from(&exp(&(w * dt)).rotation_matrix().transpose());
    f.fixed_view_mut::<3, 3>(IDX_ATT, IDX_GYRO_BIAS)
        .copy_from(&(-i3 * dt));
    let mut pn = f * *p * f.transpose();
    for j in 0..3 {
        pn[(IDX_VEL + j, IDX_VEL + j)] += n.accel * dt;
        pn[(IDX_ATT + j, IDX_ATT + j)] += n.gyro * dt;
        pn[(IDX_GYRO_BIAS + j, IDX_GYRO_BIAS + j)] += n.gyro_walk * dt;
        pn[(IDX_ACCEL_BIAS + j, IDX_ACCEL_BIAS + j)] += n.accel_walk * dt;
    }
    *p = 0.5 * (pn + pn.transpose());
}
