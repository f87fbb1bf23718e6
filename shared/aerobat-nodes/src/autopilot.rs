//! The pure core shared by every attitude-level autopilot backend (MAVLink to PX4 or
//! ArduPilot, Betaflight over MSP): a real autopilot runs its own attitude loop and mixer,
//! so the bridge hands it the position loop's attitude command (Eqs. 9-13: `q_d`, the
//! body rates of Eqs. 17-19 and the collective thrust) instead of the motor thrusts of
//! Eq. 4, and keeps streaming on its own deadline when the commands stop.
//!
//! * [`AttitudeStream`]: one setpoint per stream period from the newest attitude command.
//!   Freshness is judged on the **receive** time (the bridge's monotonic clock, handed in
//!   as `now_ns`: the core reads no clock), never on the sender's stamp. A command older
//!   than `bridge.command_timeout_s` while flying gives level-descent setpoints (level
//!   attitude at the last commanded yaw, zero rates, the descent thrust law of
//!   [`crate::bridge::BridgeNode::descent_thrust`] when a vertical velocity is known);
//!   after `bridge.land_after_s` of descent it asks for the autopilot's own Land.
//! * [`ThrustMap`]: collective newtons to the autopilot's normalised thrust, piecewise
//!   linear, strictly increasing, clamped to its ends; `reversible = false` keeps it at or
//!   above 0 (what a multirotor mixer that clips at 0 can give).
//! * [`Capabilities`]: what a backend can fly; a mission that needs a negative collective
//!   (sigma = -1 segments, free fall with a flip) on a backend without it is refused
//!   before take-off ([`Capabilities::check_mission`]), as is (by the planner) a flight
//!   that tilts beyond what the backend can be asked (Betaflight's ANGLE mode,
//!   [`Capabilities::max_tilt_deg`]) and, on a mixer that reverses all motors together
//!   (Betaflight's 3D mode), one that asks a motor for thrust against the collective
//!   ([`Capabilities::check_motor_directions`]). A vertical dive faster than gravity
//!   needs a negative collective with sigma = +1 (upright; the planner's and the
//!   controller's attitude where the force points straight down).
//!
//! * [`StackClock`]: the stack's clock (the sim's, or the sensors') as the bridge sees it
//!   from the stamps it receives, for stamping what the autopilot sends: its IMU
//!   samples are an estimator's input, so their stamps must sit on the same clock as
//!   the motion-capture frames they are fused with.
//!
//! Engagement is explicit: the stream says [`AttitudeSetpoint::engage`] only after it saw
//! an idle command and then a fly command (a take-off seen by this process). A bridge
//! restarted mid-flight first sees fly commands and never engages by itself, nor after
//! the autopilot took control back ([`AttitudeStream::release`]).

use crate::bridge::{BackendKind, BridgeConfig, DESCENT_ACCEL_LIMIT, DESCENT_GAIN_PER_S};
use crate::error::NodeError;
use aerobat_math::Quat;
use aerobat_messages::{
    AttitudeCommand, ATTITUDE_MODE_FLY, FAILSAFE_LANDED, FAILSAFE_NONE, FAILSAFE_STALE_COMMAND,
};
use serde::{Deserialize, Serialize};

/// What a setpoint asks of the autopilot.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum SetpointKind {
    /// Nothing to fly (no command yet, or the controller idles): stream the attitude with
    /// zero collective; the backend does not arm for it.
    Idle,
    /// Fly the controller's fresh command.
    Fly,
    /// The command went stale while flying: level attitude, descent thrust.
    LevelDescent,
    /// Descended for `bridge.land_after_s`: the backend asks the autopilot to land (and
    /// keeps streaming the level descent until it is acknowledged).
    Land,
}

/// One setpoint for an attitude-level backend, in Aerobat's frames (inertial z up,
/// body z up, the quaternion of Eq. 1); the backend converts to its wire frame and units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AttitudeSetpoint {
    /// When it was made, ns on the caller's clock (`now_ns`).
    pub stamp_ns: u64,
    /// Desired attitude `[q0 q1 q2 q3]`, inertial to body (Eq. 1), unit norm.
    pub q: [f64; 4],
    /// Desired body rates, rad/s.
    pub omega: [f64; 3],
    /// Signed collective thrust along body z, N.
    pub f_total: f64,
    /// What it asks.
    pub kind: SetpointKind,
    /// `FAILSAFE_*` code (stale command while descending, landed after it).
    pub failsafe: u8,
    /// True once this process saw a take-off (an idle command, then a fly command):
    /// only then may the backend take control (mode switch, arm).
    pub engage: bool,
}

/// What a backend can fly.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Capabilities {
    /// True when the backend takes attitude commands (the autopilot runs the attitude
    /// loop and mixer); false for motor-level backends (the bridge's own inner loop).
    pub attitude_level: bool,
    /// True when it can give a negative collective thrust (reversible thrust map,
    /// variable-pitch or 3D motors).
    pub negative_collective: bool,
    /// The largest tilt (body z from vertical) it can be asked for, deg: 180 for
    /// attitude setpoints of any tilt, Betaflight's `angle_limit` in ANGLE mode (the
    /// planner refuses a flight that tilts further).
    pub max_tilt_deg: f64,
    /// True when every motor runs in the collective's direction: a mixer that reverses
    /// the motors all together (Betaflight's 3D mode clips a motor that the mix would
    /// turn the other way at its deadband). A plan that asks one motor for thrust
    /// against the collective's sign is refused.
    pub motors_follow_collective: bool,
    /// The fraction of full thrust next to zero that a motor cannot be set to, in
    /// either direction (Betaflight's 3D motor deadband, `deadband_3d_us / 500`; 0
    /// elsewhere): within it every request is off by up to that much whatever its sign,
    /// so a motor against the collective by less is not refused.
    pub motor_deadband: f64,
    /// Setpoint rate it streams at, Hz (0: one per estimate, motor level).
    pub stream_rate_hz: f64,
}

impl Capabilities {
    /// What backend `cfg.backend` can fly, from the config alone (the backends report
    /// this, and the planner checks missions against it before take-off). `f_min` is the
    /// vehicle's lowest motor thrust, N: a negative collective needs motors that give
    /// negative thrust as well as a backend that passes it on.
    pub fn of(cfg: &BridgeConfig, f_min: f64) -> Self {
        let motors_reverse = f_min < 0.0;
        match cfg.backend {
            BackendKind::Sim => Self {
                attitude_level: false,
                negative_collective: motors_reverse,
                max_tilt_deg: 180.0,
                motors_follow_collective: false,
                motor_deadband: 0.0,
                stream_rate_hz: 0.0,
            },
            BackendKind::Mavlink => Self {
                attitude_level: true,
                negative_collective: motors_reverse && cfg.mavlink.thrust_map.negative_collective(),
                max_tilt_deg: 180.0,
                motors_follow_collective: false,
                motor_deadband: 0.0,
                stream_rate_hz: cfg.mavlink.stream_rate_hz,
            },
            // sticks for ANGLE mode (tilts up to angle_limit); without 3D mode the
            // mixer clips each motor at idle, with it all motors reverse together
            BackendKind::Betaflight => {
                let p = &cfg.betaflight.profile;
                Self {
                    attitude_level: true,
                    negative_collective: motors_reverse && p.three_d,
                    max_tilt_deg: f64::from(p.angle_limit_deg),
                    motors_follow_collective: p.three_d,
                    motor_deadband: if p.three_d {
                        f64::from(p.deadband_3d_us) / 500.0
                    } else {
                        0.0
                    },
                    stream_rate_hz: cfg.betaflight.rc_rate_hz,
                }
            }
        }
    }

    /// Refuses a mission that needs a negative collective (inverted or free-fall-flip
    /// segments: `sigma = -1`) on a backend that cannot give it; the error says why.
    pub fn check_mission(&self, backend: &str, needs_negative: bool) -> Result<(), String> {
        if needs_negative && !self.negative_collective {
            // short: it must fit PlanStatus's reason after the segment's name
            return Err(format!(
                "inverted (sigma -1) needs a negative collective, which backend `{backend}` cannot give"
            ));
        }
        Ok(())
    }

    /// With [`Capabilities::motors_follow_collective`], refuses predicted motor thrusts
    /// `(t, [f_1..f_4])` (s, N) where a motor pushes against the collective's sign by more
    /// than `tolerance_n` (N); the error names the time, the motor and both thrusts.
    pub fn check_motor_directions(&self, motors: &[(f64, [f64; 4])], tolerance_n: f64) -> Result<(), String> {
        if !self.motors_follow_collective {
            return Ok(());
        }
        for (t, f) in motors {
            let total: f64 = f.iter().sum();
            let sign = if total >= 0.0 { 1.0 } else { -1.0 };
            if let Some(k) = (0..4).find(|&k| sign * f[k] < -tolerance_n) {
                return Err(format!(
                    "at {t:.3} s motor {} asks {:+.2} N against a collective of {total:+.2} N: \
                     the mixer runs every motor in the collective's direction",
                    k + 1,
                    f[k]
                ));
            }
        }
        Ok(())
    }
}

/// Collective newtons to normalised thrust, `[bridge.mavlink.thrust_map]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ThrustMap {
    /// Collective thrust breakpoints, N, strictly increasing.
    pub newtons: Vec<f64>,
    /// Normalised thrust at each breakpoint, strictly increasing, within [-1, 1]
    /// ([0, 1] unless `reversible`).
    pub normalised: Vec<f64>,
    /// True when the autopilot gives negative thrust for negative values (PX4 `CA_R_REV`
    /// motors, ArduPilot HeliQuad); false: the map is clamped at or above 0.
    pub reversible: bool,
}

impl Default for ThrustMap {
    /// Linear 0..12 N (four 3 N motors) to 0..1, not reversible.
    fn default() -> Self {
        Self {
            newtons: vec![0.0, 12.0],
            normalised: vec![0.0, 1.0],
            reversible: false,
        }
    }
}

impl ThrustMap {
    /// Checks the map; the error names `{prefix}.thrust_map.FIELD`.
    pub fn validate(&self, prefix: &str) -> Result<(), (String, String)> {
        let field = |f: &str| format!("{prefix}.thrust_map.{f}");
        let (n, u) = (&self.newtons, &self.normalised);
        if n.len() < 2 || n.len() != u.len() {
            return Err((
                field("newtons"),
                format!(
                    "needs >= 2 breakpoints and as many as normalised ({} vs {})",
                    n.len(),
                    u.len()
                ),
            ));
        }
        for (name, v) in [("newtons", n), ("normalised", u)] {
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err((field(name), format!("entry {i} is {}: must be finite", v[i])));
            }
            if let Some(i) = (1..v.len()).find(|&i| v[i] <= v[i - 1]) {
                return Err((
                    field(name),
                    format!(
                        "must be strictly increasing (monotonic): entry {i} is {} after {}",
                        v[i],
                        v[i - 1]
                    ),
                ));
            }
        }
        let lo = if self.reversible { -1.0 } else { 0.0 };
        if u[0] < lo || u[u.len() - 1] > 1.0 {
            return Err((
                field("normalised"),
                format!(
                    "must lie within [{lo}, 1] (reversible = {}), got {}..{}",
                    self.reversible,
                    u[0],
                    u[u.len() - 1]
                ),
            ));
        }
        Ok(())
    }

    /// True when a negative collective reaches the wire (reversible, and the map spans
    /// negative newtons to negative values).
    pub fn negative_collective(&self) -> bool {
        self.reversible && self.newtons[0] < 0.0 && self.normalised[0] < 0.0
    }

    /// The normalised thrust of `f` newtons (piecewise linear, clamped to the map's ends;
    /// NaN gives the value at 0 N, clamped). Always finite and within the map.
    pub fn normalise(&self, f: f64) -> f64 {
        let (n, u) = (&self.newtons, &self.normalised);
        let f = if f.is_nan() { 0.0 } else { f };
        let last = n.len() - 1;
        if f <= n[0] {
            return u[0];
        }
        if f >= n[last] {
            return u[last];
        }
        let i = (1..=last).find(|&i| f <= n[i]).unwrap_or(last);
        let t = (f - n[i - 1]) / (n[i] - n[i - 1]);
        (u[i - 1] + t * (u[i] - u[i - 1])).clamp(u[0], u[last])
    }

    /// The collective, N, of a normalised thrust (inverse of [`ThrustMap::normalise`]
    /// within the map).
    pub fn newtons_of(&self, x: f64) -> f64 {
        let (n, u) = (&self.newtons, &self.normalised);
        let last = n.len() - 1;
        let x = x.clamp(u[0], u[last]);
        let i = (1..=last).find(|&i| x <= u[i]).unwrap_or(last);
        let t = (x - u[i - 1]) / (u[i] - u[i - 1]);
        n[i - 1] + t * (n[i] - n[i - 1])
    }
}

/// Parameters of an [`AttitudeStream`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StreamParams {
    /// Vehicle mass, kg.
    pub mass: f64,
    /// Gravity, m/s^2.
    pub gravity: f64,
    /// A command received longer ago than this is stale, s (`bridge.command_timeout_s`).
    pub command_timeout_s: f64,
    /// Descent speed of the level descent, m/s (`bridge.descent_speed_mps`).
    pub descent_speed_mps: f64,
    /// Level descent this long, then Land, s (`bridge.land_after_s`).
    pub land_after_s: f64,
}

impl StreamParams {
    /// From the vehicle and `[bridge]`.
    pub fn new(vehicle: &aerobat_model::VehicleParams, cfg: &BridgeConfig) -> Self {
        Self {
            mass: vehicle.mass,
            gravity: vehicle.gravity,
            command_timeout_s: cfg.command_timeout_s,
            descent_speed_mps: cfg.descent_speed_mps,
            land_after_s: cfg.land_after_s,
        }
    }
}

#[derive(Clone, Copy, Debug)]
struct Received {
    cmd: AttitudeCommand,
    at_ns: u64,
}

/// The setpoint stream of an attitude-level backend (see the module docs).
#[derive(Clone, Debug)]
pub struct AttitudeStream {
    p: StreamParams,
    newest: Option<Received>,
    /// The newest command was seen while flying (a stale command then descends).
    airborne: bool,
    /// Stale since this receive-clock time, ns.
    stale_since: Option<u64>,
    landing: bool,
    seen_idle: bool,
    engage: bool,
    rejected: u64,
}

impl AttitudeStream {
    /// A stream with these parameters (checked: finite and > 0).
    pub fn new(p: StreamParams) -> Result<Self, NodeError> {
        for (name, v) in [
            ("vehicle.mass", p.mass),
            ("vehicle.gravity", p.gravity),
            ("bridge.command_timeout_s", p.command_timeout_s),
            ("bridge.descent_speed_mps", p.descent_speed_mps),
            ("bridge.land_after_s", p.land_after_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(NodeError::config(
                    name,
                    format!("must be finite and > 0, got {v}"),
                ));
            }
        }
        Ok(Self {
            p,
            newest: None,
            airborne: false,
            stale_since: None,
            landing: false,
            seen_idle: false,
            engage: false,
            rejected: 0,
        })
    }

    /// Takes a command received at `now_ns` (receive clock). Refused (counted, the
    /// previous one kept) when `validate()` fails.
    pub fn on_command(&mut self, c: &AttitudeCommand, now_ns: u64) -> Result<(), NodeError> {
        if let Err(e) = c.validate() {
            self.rejected += 1;
            return Err(e.into());
        }
        if c.mode == ATTITUDE_MODE_FLY {
            // a take-off this process saw: idle first, then fly (never mid-flight by itself)
            if self.seen_idle && !self.landing {
                self.engage = true;
            }
        } else {
            self.seen_idle = true;
            self.landing = false;
        }
        self.newest = Some(Received {
            cmd: *c,
            at_ns: now_ns,
        });
        Ok(())
    }

    /// The autopilot took control away (left the mode, disarmed, failsafe): stop asking
    /// to engage until the next take-off (idle, then fly).
    pub fn release(&mut self) {
        self.engage = false;
        self.seen_idle = false;
    }

    /// When the newest command turns stale, ns on the receive clock: the first instant
    /// `update` no longer flies it (`command_timeout_s` after its receipt). A shell that
    /// streams on a period sends a setpoint as soon as this passes, so the failsafe does
    /// not wait for the next period. `None` before the first command.
    pub fn stale_after_ns(&self) -> Option<u64> {
        let timeout_ns = (self.p.command_timeout_s * 1e9) as u64;
        self.newest.map(|r| r.at_ns.saturating_add(timeout_ns))
    }

    /// Commands refused so far, count.
    pub fn rejected_count(&self) -> u64 {
        self.rejected
    }

    /// The setpoint at `now_ns` (receive clock); `v_z` is the vertical velocity (m/s, up)
    /// when one is known (the estimate or the autopilot's), for the descent thrust.
    pub fn update(&mut self, now_ns: u64, v_z: Option<f64>) -> AttitudeSetpoint {
        let Some(r) = self.newest else {
            return self.setpoint(now_ns, Quat::IDENTITY, [0.0; 3], 0.0, SetpointKind::Idle);
        };
        let age_s = now_ns.saturating_sub(r.at_ns) as f64 * 1e-9;
        let c = r.cmd;
        if age_s <= self.p.command_timeout_s && !self.landing {
            self.stale_since = None;
            if c.mode == ATTITUDE_MODE_FLY {
                self.airborne = true;
                return self.setpoint(
                    now_ns,
                    Quat::from_array(c.q_d),
                    c.omega_d,
                    c.f_total,
                    SetpointKind::Fly,
                );
            }
            self.airborne = false;
            return self.setpoint(now_ns, Quat::from_array(c.q_d), [0.0; 3], 0.0, SetpointKind::Idle);
        }
        if !self.airborne {
            return self.setpoint(now_ns, Quat::from_array(c.q_d), [0.0; 3], 0.0, SetpointKind::Idle);
        }
        let since = *self.stale_since.get_or_insert(now_ns);
        let (_, _, yaw) = Quat::from_array(c.q_d).normalized().to_euler();
        let f = self.descent_thrust(v_z);
        let descending_s = now_ns.saturating_sub(since) as f64 * 1e-9;
        let kind = if self.landing || descending_s >= self.p.land_after_s {
            self.landing = true;
            self.engage = false;
            SetpointKind::Land
        } else {
            SetpointKind::LevelDescent
        };
        self.setpoint(now_ns, Quat::from_yaw(yaw), [0.0; 3], f, kind)
    }

    /// The descent collective, N: `m (g + k (-v_d - v_z))` within `g (1 +- limit)` with a
    /// vertical velocity, else `m g (1 - limit / 10)` (a slow sink, about 0.5 m/s^2).
    pub fn descent_thrust(&self, v_z: Option<f64>) -> f64 {
        let g = self.p.gravity;
        let a = match v_z.filter(|v| v.is_finite()) {
            Some(v) => (g + DESCENT_GAIN_PER_S * (-self.p.descent_speed_mps - v))
                .clamp(g * (1.0 - DESCENT_ACCEL_LIMIT), g * (1.0 + DESCENT_ACCEL_LIMIT)),
            None => g * (1.0 - DESCENT_ACCEL_LIMIT / 10.0),
        };
        self.p.mass * a
    }

    fn setpoint(
        &self,
        now_ns: u64,
        q: Quat,
        omega: [f64; 3],
        f: f64,
        kind: SetpointKind,
    ) -> AttitudeSetpoint {
        let failsafe = match kind {
            SetpointKind::LevelDescent | SetpointKind::Land => FAILSAFE_STALE_COMMAND,
            SetpointKind::Idle if self.landing => FAILSAFE_LANDED,
            _ => FAILSAFE_NONE,
        };
        AttitudeSetpoint {
            stamp_ns: now_ns,
            q: q.normalized().to_array(),
            omega,
            f_total: f,
            kind,
            failsafe,
            engage: self.engage,
        }
    }
}

/// The stack's clock read through one process's monotonic clock: each stack stamp
/// received (a motion-capture frame's delivery stamp, an estimate's) at a local time
/// gives an offset `stamp - local`, short of the true one by the delivery delay; the
/// largest offset over the last one to two windows is the least delayed, and follows a
/// stack clock that runs faster or slower than the local one within a window (a
/// lock-step sim, a sim that fell behind).
#[derive(Clone, Debug, PartialEq)]
pub struct StackClock {
    window_ns: u64,
    window_start_ns: u64,
    current: Option<i128>,
    previous: Option<i128>,
}

impl StackClock {
    /// A clock that forgets offsets older than two windows of `window_ns` (local ns).
    pub fn new(window_ns: u64) -> Self {
        Self {
            window_ns: window_ns.max(1),
            window_start_ns: 0,
            current: None,
            previous: None,
        }
    }

    /// A stack stamp `stack_ns` received at local time `local_ns` (monotonic ns, not
    /// decreasing from one call to the next).
    pub fn observe(&mut self, stack_ns: u64, local_ns: u64) {
        if local_ns.saturating_sub(self.window_start_ns) >= self.window_ns {
            self.previous = self.current.take();
            self.window_start_ns = local_ns;
        }
        let offset = i128::from(stack_ns) - i128::from(local_ns);
        self.current = Some(self.current.map_or(offset, |o| o.max(offset)));
    }

    /// The offset in use, ns (stack minus local); None before the first stamp.
    pub fn offset_ns(&self) -> Option<i128> {
        // None orders below every Some: the larger of the windows that have one
        self.current.max(self.previous)
    }

    /// The stack's time at local time `local_ns`, ns (0 for a time before the stack's
    /// clock began); None before the first stamp.
    pub fn at(&self, local_ns: u64) -> Option<u64> {
        self.offset_ns()
            .map(|o| (i128::from(local_ns) + o).clamp(0, i128::from(u64::MAX)) as u64)
    }
}
