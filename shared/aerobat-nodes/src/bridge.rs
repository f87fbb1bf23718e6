//! The bridge node: the 1 kHz inner loop (Eqs. 14, 21, 22 and the mixer, Eq. 4) with the
//! failsafes, producing the motor commands an autopilot backend sends on.

use crate::error::NodeError;
use aerobat_control::{InnerLoop, RateFilter, RateFilterState};
use aerobat_convert::prelude::*;
use aerobat_math::{Quat, Vec3};
use aerobat_messages::{
    quat, vec3, AttitudeCommand, Header, Imu, MotorCommand, StateEstimate, ATTITUDE_MODE_FLY,
    FAILSAFE_BAD_ESTIMATE, FAILSAFE_LANDED, FAILSAFE_NONE, FAILSAFE_STALE_COMMAND,
};
use aerobat_model::VehicleParams;
use aerobat_vehicle::VehicleConfig;
use serde::{Deserialize, Serialize};

/// Which autopilot link the bridge service drives.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BackendKind {
    /// Motor commands to the simulator over the bus (`aerobat/motor_command`).
    #[default]
    Sim,
    /// Attitude setpoints to PX4 or ArduPilot over MAVLink (`[bridge.mavlink]`): the
    /// autopilot runs the attitude loop and mixer.
    Mavlink,
    /// Betaflight over MSP (`[bridge.betaflight]`): sticks for its ANGLE mode.
    Betaflight,
}

impl BackendKind {
    /// Its name in `bridge.backend`.
    pub fn name(self) -> &'static str {
        match self {
            BackendKind::Sim => "sim",
            BackendKind::Mavlink => "mavlink",
            BackendKind::Betaflight => "betaflight",
        }
    }

    /// True for a backend that takes attitude commands (the autopilot runs its own
    /// attitude loop; [`crate::autopilot::AttitudeStream`]), false for motor commands.
    pub fn attitude_level(&self) -> bool {
        !matches!(self, BackendKind::Sim)
    }
}

/// `[bridge]` of `config/stack.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BridgeConfig {
    /// Autopilot backend (`"sim"`, `"mavlink"`, `"betaflight"`).
    pub backend: BackendKind,
    /// An attitude command older than this (estimate stamp minus command stamp) is stale:
    /// failsafe descent, s. The motor-level bridge flies a command older than one outer
    /// period on along its body rates (a controller that stopped, e.g. restarting:
    /// ride-through) and takes the larger of this and `ride_through_s`.
    pub command_timeout_s: f64,
    /// No usable estimate for this long: the bridge flies on the IMU (real time), s.
    pub estimate_timeout_s: f64,
    /// Ride-through, s: a command is flown on (along its body rates) until this old, and
    /// without estimates the newest fly command is flown on the attitude reckoned from
    /// the IMU until this long after the newest estimate (an estimator or a controller
    /// restarting mid manoeuvre); then the failsafe descent. At most
    /// `estimate_timeout_s` (and `command_timeout_s`): no ride-through.
    pub ride_through_s: f64,
    /// Vertical speed of a failsafe descent, m/s.
    pub descent_speed_mps: f64,
    /// A failsafe descent counts as landed below this height, m.
    pub landed_height_m: f64,
    /// ... and counts as landed when slower than this (speed of the estimate), m/s.
    pub landed_speed_mps: f64,
    /// Without a usable estimate the motors are disarmed after this long, s (enough to
    /// come down from the flight's height at `descent_speed_mps`).
    pub disarm_after_s: f64,
    /// Attitude-level backends: after this long of level descent on a stale command the
    /// bridge asks the autopilot to land, s.
    pub land_after_s: f64,
    /// `[bridge.mavlink]`, used when `backend = "mavlink"`.
    pub mavlink: crate::mavlink::MavlinkConfig,
    /// `[bridge.betaflight]`, used when `backend = "betaflight"`.
    pub betaflight: crate::betaflight::BetaflightConfig,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        Self {
            backend: BackendKind::Sim,
            command_timeout_s: 0.05,
            estimate_timeout_s: 0.02,
            ride_through_s: 0.15,
            descent_speed_mps: 0.3,
            landed_height_m: 0.05,
            landed_speed_mps: 0.15,
            disarm_after_s: 10.0,
            land_after_s: 2.0,
            mavlink: crate::mavlink::MavlinkConfig::default(),
            betaflight: crate::betaflight::BetaflightConfig::default(),
        }
    }
}

impl BridgeConfig {
    /// Checks every field; the error names the dotted field.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let pos = |name: &str, v: f64| {
            if v > 0.0 && v.is_finite() {
                Ok(())
            } else {
                Err((
                    format!("bridge.{name}"),
                    format!("must be finite and > 0, got {v}"),
                ))
            }
        };
        pos("command_timeout_s", self.command_timeout_s)?;
        pos("estimate_timeout_s", self.estimate_timeout_s)?;
        if !(self.ride_through_s >= 0.0 && self.ride_through_s.is_finite()) {
            return Err((
                "bridge.ride_through_s".into(),
                format!("must be finite and >= 0, got {}", self.ride_through_s),
            ));
        }
        pos("descent_speed_mps", self.descent_speed_mps)?;
        pos("landed_height_m", self.landed_height_m)?;
        pos("landed_speed_mps", self.landed_speed_mps)?;
        pos("disarm_after_s", self.disarm_after_s)?;
        pos("land_after_s", self.land_after_s)?;
        if self.backend == BackendKind::Mavlink {
            self.mavlink.validate()?;
        }
        if self.backend == BackendKind::Betaflight {
            self.betaflight.validate()?;
        }
        Ok(())
    }
}

/// Gain of the vertical velocity loop of a failsafe descent, 1/s: the commanded vertical
/// acceleration is `g + k (v_target - v_z)`. 3 1/s settles a velocity error in about 1 s
/// (time constant 0.33 s), well below the attitude loop's bandwidth (~30 rad/s), and
/// turns the 0.3 m/s descent into a touchdown at the same speed.
pub const DESCENT_GAIN_PER_S: f64 = 3.0;

/// The vertical acceleration of a failsafe descent is kept within `g (1 +- this)`: never
/// free fall, never a hard climb (a vehicle falling fast is caught at 1.5 g).
pub const DESCENT_ACCEL_LIMIT: f64 = 0.5;

/// Downward acceleration of the open-loop descent without any estimate, m/s^2: each motor
/// gives `m (g - a_d) / 4`. Without an estimate there is no attitude feedback in the sim
/// backend (the inner loop runs here, on the estimate), so the four motors are set
/// equal and the vehicle sinks, accelerating slowly, until it is disarmed after
/// `bridge.disarm_after_s`; a real autopilot keeps its own attitude loop on its IMU.
pub const OPEN_LOOP_DESCENT_ACCEL_MPS2: f64 = 0.5;

/// Tilt compensation of a failsafe descent: the collective thrust is divided by
/// `cos(tilt)` down to this cosine (60 deg); more tilted, it fades linearly to zero at
/// 90 deg while the failsafe attitude law ([`BridgeNode::upright_moment`]) rolls the
/// vehicle upright. Past 90 deg a variable-pitch vehicle (`f_min < 0`) is held up by
/// reversed thrust, the mirror image (`1 / cos(tilt)`, negative, up to 120 deg, fading to
/// zero at 90 deg); a fixed-pitch one gets zero (its `f_min`).
pub const MIN_TILT_COS: f64 = 0.5;

/// Longest IMU interval integrated in one piece by the no-estimate failsafe, s: a longer
/// gap in the samples (a stalled simulator) is not extrapolated over.
pub const MAX_RECKON_DT_S: f64 = 0.005;

/// What the bridge is doing (see [`BridgeNode`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Phase {
    /// On the ground or told to idle: motors idle, disarmed.
    Idle,
    /// Flying a fresh attitude command.
    Flying,
    /// The attitude command is stale while flying: level, slow descent
    /// (`FAILSAFE_STALE_COMMAND`).
    StaleDescent,
    /// No usable estimate while flying since `since_ns`: open-loop descent
    /// (`FAILSAFE_BAD_ESTIMATE`).
    BadEstimate {
        /// Stamp of the first bad estimate (or of the first estimate timeout), ns.
        since_ns: u64,
    },
    /// Touched down after a stale-command descent: motors idle, disarmed
    /// (`FAILSAFE_LANDED`) until a fresh command.
    Landed,
    /// Disarmed after `bridge.disarm_after_s` without a usable estimate
    /// (`FAILSAFE_BAD_ESTIMATE`, armed 0) until a fresh command.
    Disarmed,
}

impl Phase {
    /// True while the motors are armed and the vehicle may be in the air.
    pub fn airborne(&self) -> bool {
        matches!(
            self,
            Phase::Flying | Phase::StaleDescent | Phase::BadEstimate { .. }
        )
    }

    /// The `MotorCommand::failsafe` code of this phase.
    pub fn failsafe_code(&self) -> u8 {
        match self {
            Phase::Idle | Phase::Flying => FAILSAFE_NONE,
            Phase::StaleDescent => FAILSAFE_STALE_COMMAND,
            Phase::BadEstimate { .. } | Phase::Disarmed => FAILSAFE_BAD_ESTIMATE,
            Phase::Landed => FAILSAFE_LANDED,
        }
    }
}

/// Everything a [`BridgeNode`] remembers ([`BridgeNode::state`] / [`BridgeNode::restore`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BridgeState {
    /// The phase.
    pub phase: Phase,
    /// The newest accepted attitude command.
    pub command: Option<AttitudeCommand>,
    /// Stamp of the newest attitude command seen (accepted or refused), ns.
    pub seen_command_ns: Option<u64>,
    /// Sequence number of the next motor command.
    pub seq: u64,
    /// Failsafes entered so far (stale command or bad estimate), count.
    pub failsafe_count: u64,
    /// Inputs refused so far, count.
    pub rejected: u64,
    /// Accepted commands stamped after the newest estimate (the controller ran ahead):
    /// each becomes the flown command at the first estimate stamped at or after it, so
    /// which command an estimate meets never depends on the scheduling.
    #[serde(default)]
    pub ahead: [Option<AttitudeCommand>; AHEAD_LEN],
    /// Stamp of the newest estimate handled, ns.
    #[serde(default)]
    pub last_estimate_ns: Option<u64>,
    /// The attitude and vertical velocity of the newest usable estimate, carried on with
    /// the IMU samples since (the no-estimate failsafe's own attitude loop).
    #[serde(default)]
    pub reckoning: Option<Reckoning>,
    /// The body-rate observer ([`aerobat_control::RateFilter`]) the inner loop feeds
    /// back while flying.
    #[serde(default)]
    pub rate_filter: RateFilterState,
    /// Stamp of the estimate the rate observer last took, ns (`None`: not running).
    #[serde(default)]
    pub rate_stamp_ns: Option<u64>,
    /// The command flown before `command` (the rates of change a ride-through carries
    /// on, [`BridgeNode::command_at`]).
    #[serde(default)]
    pub previous: Option<AttitudeCommand>,
}

/// Dead reckoning from the newest usable estimate on the IMU alone ([`BridgeNode::on_imu`]):
/// what an autopilot's attitude loop keeps on its own IMU when the position estimate is
/// gone. The gyro (bias-corrected with the estimate's bias) propagates the attitude; the
/// accelerometer (bias-corrected, rotated to the inertial frame, minus gravity) the
/// vertical velocity. Both drift (no correction), which is why the failsafe disarms after
/// `bridge.disarm_after_s`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Reckoning {
    /// Stamp of the newest sample (or estimate) folded in, ns.
    pub stamp_ns: u64,
    /// Attitude `[q0, q1, q2, q3]` (Eq. 1 convention).
    pub q: [f64; 4],
    /// Body rates of the newest sample, bias-corrected, rad/s.
    pub omega: [f64; 3],
    /// Vertical velocity (inertial z, up), m/s.
    pub v_z: f64,
    /// Gyro bias of the estimate, rad/s (body).
    pub gyro_bias: [f64; 3],
    /// Accelerometer bias of the estimate, m/s^2 (body).
    pub accel_bias: [f64; 3],
}

impl Reckoning {
    fn from_estimate(e: &StateEstimate) -> Self {
        Self {
            stamp_ns: e.header.stamp_ns,
            q: e.q,
            omega: e.omega,
            v_z: e.vel[2],
            gyro_bias: e.gyro_bias,
            accel_bias: e.accel_bias,
        }
    }

    /// Folds in one IMU sample at `stamp` (after `self.stamp_ns`); `g` in m/s^2.
    fn propagate(&mut self, imu: &Imu, g: f64) {
        let dt = aerobat_messages::ns_to_s(imu.header.stamp_ns - self.stamp_ns).min(MAX_RECKON_DT_S);
        let omega = vec3(&imu.gyro) - vec3(&self.gyro_bias);
        let q = quat(&self.q).integrate(&omega, dt);
        let f_i = q.body_to_inertial(&(vec3(&imu.accel) - vec3(&self.accel_bias)));
        self.v_z += (f_i.z - g) * dt;
        self.q = q.to_array();
        self.omega = [omega.x, omega.y, omega.z];
        self.stamp_ns = imu.header.stamp_ns;
    }
}

/// Commands kept for estimates not handled yet (the pipeline in lock-step is at most a
/// few steps deep; the controller publishes one command per 10 ms).
pub const AHEAD_LEN: usize = 4;

/// The bridge node: the 1 kHz attitude loop of Sec. III (`aerobat_control::InnerLoop`:
/// Eq. 14, Eqs. 20-22 and the inverse of Eq. 4 within the bounds of Eq. 5, roll/pitch
/// before collective thrust before yaw) on every state estimate, with the newest attitude
/// command, plus the failsafes. One motor command per estimate (stamped like it).
///
/// **Decision per estimate** (`age` = estimate stamp minus command stamp):
/// * estimate usable (`validate()` passes and `StateEstimate::is_usable`: status OK or
///   coasting; the estimator declares a filter that coasted too long diverged) and a
///   command with `|age| <= bridge.command_timeout_s`:
///   - mode fly: the inner loop on the estimate's attitude and rates; armed,
///     `FAILSAFE_NONE`, `saturated` from the allocation;
///   - mode idle: every motor at the idle thrust (0 N clamped to `[f_min, f_max]`:
///     0 N for variable pitch, `f_min` for fixed pitch), disarmed.
/// * estimate usable, command stale or missing:
///   - while flying: `FAILSAFE_STALE_COMMAND`, level attitude (the estimate's yaw, roll =
///     pitch = 0, zero rates) by Eq. 22 and a collective thrust for a descent at
///     `bridge.descent_speed_mps`: `f = m (g + k (-v_d - v_z)) / cos(tilt)` with
///     [`DESCENT_GAIN_PER_S`], the acceleration within `g (1 +- DESCENT_ACCEL_LIMIT)` and
///     the tilt compensation limited by [`MIN_TILT_COS`]; below
///     `bridge.landed_height_m` and slower than `bridge.landed_speed_mps`:
///     `FAILSAFE_LANDED`, idle, disarmed;
///   - not flying: idle, disarmed (the phase's failsafe code is kept).
/// * estimate unusable while flying: `FAILSAFE_BAD_ESTIMATE`, the open-loop descent of
///   [`OPEN_LOOP_DESCENT_ACCEL_MPS2`] (no attitude to feed back), disarmed after
///   `bridge.disarm_after_s` of bad estimates. Not flying: idle.
///
/// A fresh fly command with a usable estimate always returns to normal flight (the
/// controller is back). Every thrust is clamped to `[f_min, f_max]` and never NaN.
#[derive(Clone, Debug)]
pub struct BridgeNode {
    inner: InnerLoop,
    rate: RateFilter,
    vehicle: VehicleParams,
    cfg: BridgeConfig,
    period_ns: u64,
    st: BridgeState,
}

impl BridgeNode {
    /// A bridge for `vehicle` with `cfg`; `controller_period_ms` is the outer-loop period
    /// (ms, > 0): the stamps it is a multiple of are the outer steps of
    /// [`BridgeNode::needs_command`].
    pub fn new(
        vehicle: &VehicleConfig,
        cfg: &BridgeConfig,
        controller_period_ms: u64,
    ) -> Result<Self, NodeError> {
        vehicle
            .validate()
            .map_err(|(field, reason)| NodeError::config(field, reason))?;
        cfg.validate()
            .map_err(|(field, reason)| NodeError::config(field, reason))?;
        if controller_period_ms == 0 {
            return Err(NodeError::config("controller.period_ms", "must be > 0"));
        }
        let inner = InnerLoop::new(&vehicle.vehicle, &vehicle.control.attitude)
            .map_err(|e| NodeError::config("control.attitude", e.to_string()))?;
        let rate = RateFilter::new(&vehicle.vehicle, &vehicle.control.rate_filter)
            .map_err(|e| NodeError::config("control.rate_filter", e.to_string()))?;
        Ok(Self {
            inner,
            rate,
            vehicle: vehicle.vehicle.clone(),
            cfg: cfg.clone(),
            period_ns: controller_period_ms * 1_000_000,
            st: BridgeState {
                phase: Phase::Idle,
                command: None,
                seen_command_ns: None,
                seq: 0,
                failsafe_count: 0,
                rejected: 0,
                ahead: [None; AHEAD_LEN],
                last_estimate_ns: None,
                reckoning: None,
                rate_filter: RateFilterState::default(),
                rate_stamp_ns: None,
                previous: None,
            },
        })
    }

    /// Takes an attitude command as the newest one. Refused (counted, the previous
    /// command kept) when `validate()` fails (NaN or infinity, non-unit quaternion, bad
    /// sigma or mode) or when it is older than the stored one by at most
    /// `bridge.command_timeout_s` (out of order; a larger step back is a clock restart and
    /// is taken).
    pub fn on_attitude_command(&mut self, c: &AttitudeCommand) -> Result<(), NodeError> {
        let stamp = c.header.stamp_ns;
        self.st.seen_command_ns = Some(stamp);
        if let Err(e) = c.validate() {
            self.st.rejected += 1;
            return Err(e.into());
        }
        if let Some(prev) = &self.st.command {
            if stamp < prev.header.stamp_ns && prev.header.stamp_ns - stamp <= self.timeout_ns() {
                self.st.rejected += 1;
                return Err(NodeError::Input(format!(
                    "AttitudeCommand stamped {stamp} ns is older than the stored one ({} ns)",
                    prev.header.stamp_ns
                )));
            }
        }
        if self.st.last_estimate_ns.is_some_and(|t| stamp > t) {
            // for a later estimate: keep it until then (the oldest makes room)
            if let Some(slot) = self.st.ahead.iter_mut().find(|s| s.is_none()) {
                *slot = Some(*c);
            } else {
                self.st.ahead.rotate_left(1);
                self.st.ahead[AHEAD_LEN - 1] = Some(*c);
            }
            return Ok(());
        }
        self.fly_next(*c);
        Ok(())
    }

    /// `c` becomes the command flown, the one before it the previous one.
    fn fly_next(&mut self, c: AttitudeCommand) {
        if let Some(old) = self.st.command.filter(|o| o.header.stamp_ns < c.header.stamp_ns) {
            self.st.previous = Some(old);
        }
        self.st.command = Some(c);
    }

    /// Makes the newest command kept for later the flown one once the estimates reach it.
    fn promote(&mut self, stamp: u64) {
        for i in 0..AHEAD_LEN {
            if let Some(c) = self.st.ahead[i] {
                if c.header.stamp_ns <= stamp {
                    if self
                        .st
                        .command
                        .is_none_or(|p| p.header.stamp_ns <= c.header.stamp_ns)
                    {
                        self.fly_next(c);
                    }
                    self.st.ahead[i] = None;
                }
            }
        }
        self.st.last_estimate_ns = Some(stamp);
    }

    /// True when `estimate_stamp_ns` is an outer step (a multiple of the controller
    /// period) and the attitude command stamped exactly that has not been seen yet: the
    /// lock-step shell waits for it (bounded) before [`BridgeNode::on_estimate`]. A seen
    /// command newer than the stamp by less than one period counts as seen (the
    /// controller is ahead); newer by more is a clock that went back (restarted sim).
    pub fn needs_command(&self, estimate_stamp_ns: u64) -> bool {
        if !estimate_stamp_ns.is_multiple_of(self.period_ns) {
            return false;
        }
        match self.st.seen_command_ns {
            None => true,
            Some(s) => s < estimate_stamp_ns || s - estimate_stamp_ns >= self.period_ns,
        }
    }

    /// One inner-loop step on estimate `e` (see [`BridgeNode`] for the decision); always a
    /// motor command, stamped `e`'s stamp, own sequence number. An estimate that fails
    /// `validate()` counts as refused and as unusable.
    pub fn on_estimate(&mut self, e: &StateEstimate) -> MotorCommand {
        let stamp = e.header.stamp_ns;
        self.promote(stamp);
        let valid = e.validate().is_ok();
        if !valid {
            self.st.rejected += 1;
        }
        if !(valid && e.is_usable()) {
            return if self.st.phase.airborne() {
                self.bad_estimate(stamp)
            } else {
                self.idle(stamp)
            };
        }
        self.st.reckoning = Some(Reckoning::from_estimate(e));
        if let Some(c) = self.fresh_command(stamp) {
            if c.mode == ATTITUDE_MODE_FLY {
                self.set_phase(Phase::Flying);
                let (q, omega) = self.filtered_state(e);
                return match self.inner.update(&self.command_at(&c, stamp), &q, &omega) {
                    Ok(m) => self.output(stamp, m.thrust, true, m.saturated),
                    // A demand that overflows (absurd but finite rates): level descent.
                    Err(_) => {
                        self.set_phase(Phase::StaleDescent);
                        self.descent(e)
                    }
                };
            }
            self.set_phase(Phase::Idle);
            return self.idle(stamp);
        }
        if !self.st.phase.airborne() {
            return self.idle(stamp);
        }
        self.set_phase(Phase::StaleDescent);
        let speed = e.vel.iter().map(|v| v * v).sum::<f64>().sqrt();
        if e.pos[2] < self.cfg.landed_height_m && speed < self.cfg.landed_speed_mps {
            self.set_phase(Phase::Landed);
            return self.idle(stamp);
        }
        self.descent(e)
    }

    /// No estimate at all for `bridge.estimate_timeout_s` (the shell calls it from a
    /// deadline, with its clock `now_ns`): while flying, `FAILSAFE_BAD_ESTIMATE` with the
    /// open-loop descent of [`OPEN_LOOP_DESCENT_ACCEL_MPS2`] (equal motor thrusts
    /// `m (g - a_d) / 4`), disarmed once `bridge.disarm_after_s` has passed since the
    /// estimate went bad; not flying: idle. Stamped `now_ns`.
    pub fn on_estimate_timeout(&mut self, now_ns: u64) -> MotorCommand {
        if self.st.phase.airborne() {
            self.bad_estimate(now_ns)
        } else {
            self.idle(now_ns)
        }
    }

    /// One IMU sample for the no-estimate failsafe (real time; the shell feeds every sample
    /// it receives). It is folded into the [`Reckoning`] from the newest usable estimate
    /// (ignored when not newer than it). Once the sample is `bridge.estimate_timeout_s`
    /// past the newest estimate while flying, the answer is `FAILSAFE_BAD_ESTIMATE` with
    /// the failsafe attitude law on the reckoned attitude (the estimate's heading, roll and
    /// pitch 0, [`BridgeNode::upright_moment`]: an inverted vehicle is rolled upright
    /// first, within the bounds, roll/pitch before collective) and the descent law of
    /// [`BridgeNode::descent_thrust`] on the reckoned vertical velocity; disarmed after
    /// `bridge.disarm_after_s`. Stamped like the sample (the simulator's step grid).
    /// `None`: nothing to send (estimates not overdue, not flying, nothing to reckon from,
    /// a sample that fails `validate()`, counted as refused). Before the failsafe, within
    /// `bridge.ride_through_s` of the newest estimate, a flying bridge flies its fresh
    /// command on the reckoned attitude instead (no failsafe code).
    pub fn on_imu(&mut self, imu: &Imu) -> Option<MotorCommand> {
        let stamp = imu.header.stamp_ns;
        let g = self.vehicle.gravity;
        let r = self.st.reckoning.as_mut()?;
        if stamp <= r.stamp_ns {
            return None;
        }
        if imu.validate().is_err() {
            self.st.rejected += 1;
            return None;
        }
        r.propagate(imu, g);
        let r = *r;
        let last = self.st.last_estimate_ns?;
        let overdue = stamp.saturating_sub(last) >= aerobat_messages::s_to_ns(self.cfg.estimate_timeout_s);
        if !(overdue && self.st.phase.airborne()) {
            return None;
        }
        let since = match self.st.phase {
            Phase::BadEstimate { since_ns } => since_ns,
            _ => stamp,
        };
        if aerobat_messages::ns_to_s(stamp.saturating_sub(since)) >= self.cfg.disarm_after_s {
            self.set_phase(Phase::Disarmed);
            return Some(self.idle(stamp));
        }
        let (q, omega) = (quat(&r.q).normalized(), vec3(&r.omega));
        if let Some(out) = self.ride_through(stamp, last, &q, &omega) {
            return Some(out);
        }
        self.set_phase(Phase::BadEstimate { since_ns: since });
        Some(self.level_descent(stamp, &q, &omega, r.v_z))
    }

    /// Within `bridge.ride_through_s` of the newest estimate (`last`), still flying a fresh
    /// fly command: that command ([`BridgeNode::command_at`]) by the inner loop on the
    /// reckoned attitude `q` and rates `omega` (no failsafe: the flight goes on blind for
    /// a moment, as through an estimator restart).
    fn ride_through(&mut self, stamp: u64, last: u64, q: &Quat, omega: &Vec3) -> Option<MotorCommand> {
        let within = stamp.saturating_sub(last) < aerobat_messages::s_to_ns(self.cfg.ride_through_s);
        let c = self
            .fresh_command(stamp)
            .filter(|c| c.mode == ATTITUDE_MODE_FLY)?;
        if !(within && self.st.phase == Phase::Flying) {
            return None;
        }
        let m = self.inner.update(&self.command_at(&c, stamp), q, omega).ok()?;
        Some(self.output(stamp, m.thrust, true, m.saturated))
    }

    /// The attitude command to fly at `stamp`: `c` itself up to one outer period after its
    /// stamp (when the controller's next one is due: in real time it often comes a
    /// fraction of a millisecond after the estimate of that stamp, and normal flight
    /// must not depend on a guess); after that (a command that
    /// stopped coming, flown on until it is stale) what the controller would have sent,
    /// carried on from `c` over `e = stamp - c`'s stamp with the rates of change since
    /// the previous command (one period before it): body rates `omega + alpha e`, the
    /// attitude turned through `omega e + alpha e^2 / 2` (a turn about a steady axis, as
    /// in a flip), collective thrust `f + f_dot e`.
    fn command_at(&self, c: &AttitudeCommand, stamp: u64) -> aerobat_control::AttitudeCommand {
        let mut m = *c;
        if stamp <= c.header.stamp_ns + self.period_ns {
            return m.to_control();
        }
        let e = aerobat_messages::ns_to_s(stamp - c.header.stamp_ns);
        let omega = vec3(&c.omega_d);
        let (alpha, f_dot) = match self.st.previous {
            Some(p)
                if p.header.stamp_ns < c.header.stamp_ns
                    && c.header.stamp_ns - p.header.stamp_ns <= 2 * self.period_ns =>
            {
                let dt = aerobat_messages::ns_to_s(c.header.stamp_ns - p.header.stamp_ns);
                ((omega - vec3(&p.omega_d)) / dt, (c.f_total - p.f_total) / dt)
            }
            _ => (Vec3::zeros(), 0.0),
        };
        let mean_rate = omega + alpha * (0.5 * e);
        m.q_d = quat(&c.q_d).integrate(&mean_rate, e).normalized().to_array();
        m.omega_d = (omega + alpha * e).into();
        m.f_total = c.f_total + f_dot * e;
        m.to_control()
    }

    /// The moment of the failsafe attitude law (N m) towards `q_d` from `q` at body rates
    /// `omega` (rad/s): Eq. 22, `M = -K_p s q_e,vec - K_d Omega` with `s = q_e0` within
    /// 90 deg of the target (`|q_e0| >= 1/sqrt(2)`) and `s = sgn(q_e0) / sqrt(2)` beyond
    /// (continuous at 90 deg). Eq. 22's `q_e0 q_e,vec` is `sin(angle) / 2` along the axis
    /// and vanishes at 180 deg, so an inverted vehicle would hardly start to roll; this
    /// one keeps growing to `K_p / sqrt(2)` there.
    pub fn upright_moment(&self, q_d: &Quat, q: &Quat, omega: &Vec3) -> Vec3 {
        let q_e = *q_d * q.conj();
        let s = q_e.w.abs().max(std::f64::consts::FRAC_1_SQRT_2) * q_e.w.signum();
        let g = self.inner.gains();
        let v = q_e.vec() * s;
        -Vec3::new(g.kp[0] * v.x, g.kp[1] * v.y, g.kp[2] * v.z)
            - Vec3::new(g.kd[0] * omega.x, g.kd[1] * omega.y, g.kd[2] * omega.z)
    }

    /// The attitude and body rates (rad/s) the inner loop feeds back for estimate `e`:
    /// the rate observer ([`aerobat_control::RateFilter`], `[control.rate_filter]`) stepped to
    /// `e`'s stamp with its attitude and bias-corrected gyro rates. The first estimate of a
    /// flight, a stamp that does not advance or a refused sample give the estimate's own
    /// (and restart the observer).
    fn filtered_state(&mut self, e: &StateEstimate) -> (Quat, Vec3) {
        let stamp = e.header.stamp_ns;
        let gyro = vec3(&e.omega);
        let q = quat(&e.q);
        let dt = match self.st.rate_stamp_ns {
            Some(prev) if stamp > prev => aerobat_messages::ns_to_s(stamp - prev),
            _ => {
                self.rate.reset(&self.rate.state().thrust);
                aerobat_messages::ns_to_s(crate::STEP_NS)
            }
        };
        self.st.rate_stamp_ns = Some(stamp);
        self.rate.update(&gyro, &q, dt).unwrap_or_else(|_| {
            self.rate.reset(&self.rate.state().thrust);
            (q, gyro)
        })
    }

    /// The current `MotorCommand::failsafe` code (`FAILSAFE_*`).
    pub fn failsafe(&self) -> u8 {
        self.st.phase.failsafe_code()
    }

    /// The current phase.
    pub fn phase(&self) -> Phase {
        self.st.phase
    }

    /// Failsafes entered so far (stale command or bad estimate; landing after one does
    /// not count again), count.
    pub fn failsafe_count(&self) -> u64 {
        self.st.failsafe_count
    }

    /// Inputs refused so far (commands and estimates), count.
    pub fn rejected_count(&self) -> u64 {
        self.st.rejected
    }

    /// The idle thrust of one motor: 0 N clamped to `[f_min, f_max]`, N.
    pub fn idle_thrust(&self) -> f64 {
        self.vehicle.clamp_thrust(0.0)
    }

    /// The thrust of each motor in the open-loop descent, `m (g - a_d) / 4` clamped, N.
    pub fn open_loop_thrust(&self) -> f64 {
        let v = &self.vehicle;
        v.clamp_thrust(0.25 * v.mass * (v.gravity - OPEN_LOOP_DESCENT_ACCEL_MPS2))
    }

    /// The collective thrust of a failsafe descent for the vertical velocity `v_z` (m/s,
    /// up positive) and `cos(tilt)` (the inertial z component of the body z axis):
    /// `m (g + k (-v_d - v_z))` with the acceleration within
    /// `g (1 +- DESCENT_ACCEL_LIMIT)`, times the tilt compensation (`1 / cos` down to
    /// [`MIN_TILT_COS`], then linear to 0 at 90 deg; past 90 deg its mirror image, negative,
    /// for a vehicle that can reverse its thrust, else 0), N (before the allocation's
    /// bounds).
    pub fn descent_thrust(&self, v_z: f64, cos_tilt: f64) -> f64 {
        let v = &self.vehicle;
        let g = v.gravity;
        let a = (g + DESCENT_GAIN_PER_S * (-self.cfg.descent_speed_mps - v_z))
            .clamp(g * (1.0 - DESCENT_ACCEL_LIMIT), g * (1.0 + DESCENT_ACCEL_LIMIT));
        let c = if cos_tilt.is_nan() {
            1.0
        } else {
            cos_tilt.clamp(-1.0, 1.0)
        };
        let reversible = v.actuator.f_min < 0.0;
        let tilt = if c.abs() >= MIN_TILT_COS {
            1.0 / c
        } else {
            c / (MIN_TILT_COS * MIN_TILT_COS)
        };
        let tilt = if reversible { tilt } else { tilt.max(0.0) };
        v.mass * a * tilt
    }

    /// A copy of everything the node remembers.
    pub fn state(&self) -> BridgeState {
        BridgeState {
            rate_filter: self.rate.state(),
            ..self.st.clone()
        }
    }

    /// Restores a saved state; refused (state unchanged) when its command does not pass
    /// `validate()`.
    pub fn restore(&mut self, s: &BridgeState) -> Result<(), NodeError> {
        if let Some(c) = &s.command {
            c.validate()?;
        }
        self.rate
            .restore(&s.rate_filter)
            .map_err(|e| NodeError::Input(format!("BridgeState: {e}")))?;
        self.st = s.clone();
        Ok(())
    }

    fn timeout_ns(&self) -> u64 {
        aerobat_messages::s_to_ns(self.cfg.command_timeout_s.max(self.cfg.ride_through_s))
    }

    /// The stored command when `|estimate stamp - command stamp|` is at most the larger
    /// of `command_timeout_s` and `ride_through_s`.
    fn fresh_command(&self, stamp: u64) -> Option<AttitudeCommand> {
        let c = self.st.command?;
        (stamp.abs_diff(c.header.stamp_ns) <= self.timeout_ns()).then_some(c)
    }

    fn set_phase(&mut self, p: Phase) {
        let entered = matches!(p, Phase::StaleDescent | Phase::BadEstimate { .. });
        let was = matches!(self.st.phase, Phase::StaleDescent | Phase::BadEstimate { .. });
        if entered && !was {
            self.st.failsafe_count += 1;
        }
        self.st.phase = p;
    }

    fn bad_estimate(&mut self, now_ns: u64) -> MotorCommand {
        let since = match self.st.phase {
            Phase::BadEstimate { since_ns } => since_ns,
            _ => now_ns,
        };
        let elapsed = aerobat_messages::ns_to_s(now_ns.saturating_sub(since));
        if elapsed >= self.cfg.disarm_after_s {
            self.set_phase(Phase::Disarmed);
            return self.idle(now_ns);
        }
        self.set_phase(Phase::BadEstimate { since_ns: since });
        let f = self.open_loop_thrust();
        self.output(now_ns, [f; 4], true, false)
    }

    /// Level attitude with the estimate's yaw, collective thrust of the descent law.
    fn descent(&mut self, e: &StateEstimate) -> MotorCommand {
        let q = quat(&e.q).normalized();
        self.level_descent(e.header.stamp_ns, &q, &vec3(&e.omega), e.vel[2])
    }

    /// The failsafe attitude law towards level at the heading of `q` (roll and pitch 0,
    /// [`BridgeNode::upright_moment`]) with the descent law's collective thrust for `v_z`
    /// (m/s), allocated within the bounds (roll/pitch first).
    fn level_descent(&mut self, stamp: u64, q: &Quat, omega: &Vec3, v_z: f64) -> MotorCommand {
        let (_, _, yaw) = q.to_euler();
        let f = self.descent_thrust(v_z, q.body_z().z);
        let moment = self.upright_moment(&Quat::from_yaw(yaw), q, omega);
        match self.inner.allocate(f, &moment) {
            Ok(m) => self.output(stamp, m.thrust, true, m.saturated),
            Err(_) => {
                let f = self.open_loop_thrust();
                self.output(stamp, [f; 4], true, true)
            }
        }
    }

    fn idle(&mut self, stamp: u64) -> MotorCommand {
        let f = self.idle_thrust();
        self.output(stamp, [f; 4], false, false)
    }

    fn output(&mut self, stamp: u64, thrust: [f64; 4], armed: bool, saturated: bool) -> MotorCommand {
        let header = Header::new(stamp, self.st.seq);
        self.st.seq += 1;
        let thrust = thrust.map(|f| self.vehicle.clamp_thrust(f));
        // The rate observer models the motors from what is sent: it runs while flying
        // on the inner loop and restarts from the motors' command otherwise.
        let recorded = self.st.phase == Phase::Flying && armed && self.rate.command(&thrust).is_ok();
        if !recorded {
            self.rate.reset(&thrust);
            self.st.rate_stamp_ns = None;
        }
        MotorCommand {
            header,
            thrust,
            armed: u8::from(armed),
            saturated: u8::from(saturated),
            failsafe: self.st.phase.failsafe_code(),
            pad: [0; 5],
        }
    }
}

impl crate::Checkpointed for BridgeNode {
    /// The state itself: a [`BridgeState`] holds nothing on the heap, so the copy
    /// allocates nothing.
    fn checkpoint(&self) -> impl Serialize + '_ {
        self.state()
    }

    fn resume(&mut self, state: BridgeState) -> Result<(), NodeError> {
        self.restore(&state)
    }
}
