//! The simulator node: the flight-core plant (Eqs. 2-3 with motor dynamics) at 1 kHz with
//! ground contact, and the seeded IMU and motion-capture models of `aerobat-sensors`.
//!
//! ## One step
//! Step `k` has stamp `t_k = k * STEP_NS` (1 ms). Per step the caller calls
//! [`SimNode::outputs`] (truth, the motion-capture frame delivered by `t_k`, the IMU
//! sample at `t_k`) and then [`SimNode::step`] with the motor command for
//! `[t_k, t_k + 1 ms]` (zero-order hold; `None` holds the last accepted one).
//!
//! ## Ground contact (a deliberate simplification)
//! The ground is the plane `z = 0`; the body origin (centre of mass) rests at `z = 0`.
//! The contact is inelastic and frictional and sets the vehicle upright: while the
//! vehicle is on the ground and the net vertical force does not lift it, it rests at
//! `z = 0` with zero velocity and zero body rates, level at the heading it touched down
//! with (no bounce, no sliding, no tipping over, no yaw on the ground). Each step the plant
//! is integrated freely; if it ends on or below the ground it is put back to rest. From
//! rest it therefore lifts off as soon as the total thrust along inertial z exceeds the
//! weight. An airborne vehicle that ends a step at `z <= 0` touches down: the contact
//! point, speed and tilt are interpolated linearly within the step
//! ([`Touchdown`]); a touchdown faster than [`SimConfig::crash_speed_mps`] or tilted more
//! than [`SimConfig::crash_tilt_deg`] counts as a crash ([`SimNode::crashes`]), and the
//! vehicle rests afterwards all the same. While resting the accelerometer measures the
//! ground reaction, `[0, 0, +g]` rotated into the body frame (not the thrust alone).
//!
//! ## Determinism and restore
//! The IMU and the motion capture are seeded from sub-seeds derived from the node's seed
//! (SplitMix64), and every step draws exactly one IMU sample and offers the motion capture
//! one pose (also a step whose outputs were not asked for), so the noise of step `k`
//! depends only on `(seed, k)`. [`SimNode::restore`] therefore rebuilds both sensors by
//! replaying their draws up to the saved step (`O(step)` work: 15 Gaussian draws per
//! step) and puts back the frames that were in flight: a restored sim continues bit for
//! bit like the original (the sensor crate does not expose its generator state).

use crate::error::NodeError;
use crate::STEP_NS;
use aerobat_convert::prelude::*;
use aerobat_math::{Quat, Vec3};
use aerobat_messages::{ns_to_s, Header, Imu as ImuMsg, MocapPose, MotorCommand, SimTruth};
use aerobat_model::{Plant, PlantState, VehicleParams};
use aerobat_sensors::{Imu, ImuParams, ImuSample, MocapParams, MocapSample, MotionCapture};
use serde::{Deserialize, Serialize};

/// The step, s (1 ms; [`STEP_NS`] in ns).
const DT: f64 = 1e-3;

/// Tolerance of the motion-capture delivery time, s (the sensor crate's own).
const MOCAP_TIME_EPS: f64 = 1e-9;

/// Whose motor commands drive the plant (`sim.hil`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum HilMode {
    /// Aerobat's bridge (`aerobat/motor_command`).
    #[default]
    Off,
    /// Betaflight SITL: the sim serves the firmware's UDP simulator interface (state out
    /// to 9003, motor outputs in from 9002; `aerobat_betaflight::sitl`) on the wall clock.
    Betaflight,
    /// ArduPilot SITL: the sim serves the firmware's JSON physics interface (servo
    /// packets in on UDP `sim.ardupilot_port`, one JSON state line back per packet),
    /// lock-step with the firmware: one packet is one physics step of `1 / frame_rate`.
    Ardupilot,
    /// PX4 SITL: the sim serves PX4's simulator MAVLink interface (the TCP server on
    /// `sim.px4_port`; `HIL_SENSOR` at 250 Hz and `HIL_GPS` at 10 Hz out,
    /// `HIL_ACTUATOR_CONTROLS` in), lock-step with the firmware on the sensors' stamps.
    Px4,
}

/// `[sim]` of `config/stack.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// IMU model (default: vehicle.md's conservative values). The sim samples it once per
    /// 1 ms step, so `imu.rate_hz` must be 1000.
    pub imu: ImuParams,
    /// Motion-capture model (default: vehicle.md's conservative values: 1 mm, 0.5 deg,
    /// 10 ms latency). `mocap.rate_hz` at most 1000 (one frame per step at most).
    pub mocap: MocapParams,
    /// Motion-capture dropouts, `[start, duration]` pairs in s of simulated time: frames
    /// taken in `[start, start + duration)` are lost.
    pub mocap_dropouts: Vec<[f64; 2]>,
    /// A touchdown faster than this counts as a crash, m/s (default 1).
    pub crash_speed_mps: f64,
    /// A touchdown tilted more than this (angle between body z and inertial z) counts as
    /// a crash, deg (default 45).
    pub crash_tilt_deg: f64,
    /// Transport delay of the motor commands in lock-step, steps of 1 ms (default 2):
    /// step `k` applies the command computed from the outputs of step
    /// `k - motor_delay_steps` (the steps before the first hold the initial command).
    /// A vehicle's link to its motors has such a delay; in lock-step it lets the chain
    /// sim -> estimator -> bridge -> sim work on `motor_delay_steps + 1` steps at once.
    /// In real time the sim applies the newest command at each tick. At most 5.
    pub motor_delay_steps: u64,
    /// The motor link's timeout, s of simulated time (default 0.3): when no motor command
    /// was accepted for longer than this, the motors go to the safe state, idle thrust
    /// (0 N for variable pitch, `f_min` for fixed pitch: the motors' own stop), until the
    /// next accepted command. Until then the last command is held. Modelled on the link
    /// loss of an ESC or autopilot, which holds its last input for a configured time and
    /// then stops (PX4 `COM_OF_LOSS_T`, ArduPilot `GUID_TIMEOUT`, 0.3 s as the bridge's
    /// autopilot backends configure them: `shared/reference/autopilot-protocols.md` 7.6).
    pub motor_link_timeout_s: f64,
    /// Hardware in the loop: `"off"` (default: Aerobat's motor commands),
    /// `"betaflight"` or `"ardupilot"` (the SITL firmware's motor outputs; needs
    /// `stack.clock = "realtime"`: the rest of the stack runs on the firmware's pace).
    pub hil: HilMode,
    /// `sim.hil = "betaflight"` with Betaflight's 3D mode (reversible motors): motor
    /// outputs in [-1, 1] give signed thrust (`aerobat_betaflight::sitl::motor_thrust`);
    /// `sim.hil = "ardupilot"`: PWM signed about 1500 us (variable pitch).
    pub hil_reversible: bool,
    /// `sim.hil = "ardupilot"`: the UDP port the firmware sends its servo packets to
    /// (default 9002, SITL instance `-I0`; +10 per instance).
    pub ardupilot_port: u16,
    /// `sim.hil = "px4"`: the TCP port PX4 SITL connects to (default 4560, instance 0;
    /// +1 per instance).
    pub px4_port: u16,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            imu: ImuParams::conservative(),
            mocap: MocapParams::conservative(),
            mocap_dropouts: Vec::new(),
            crash_speed_mps: 1.0,
            crash_tilt_deg: 45.0,
            motor_delay_steps: 2,
            motor_link_timeout_s: 0.3,
            hil: HilMode::Off,
            hil_reversible: false,
            ardupilot_port: 9002,
            px4_port: 4560,
        }
    }
}

impl SimConfig {
    /// Checks the sensor models, dropouts and crash thresholds; the error names the
    /// dotted field.
    pub fn validate(&self) -> Result<(), (String, String)> {
        self.imu
            .validate()
            .map_err(|e| (format!("sim.{}", e.field), e.reason.clone()))?;
        self.mocap
            .validate()
            .map_err(|e| (format!("sim.{}", e.field), e.reason.clone()))?;
        if self.hil == HilMode::Ardupilot && self.ardupilot_port == 0 {
            return Err((
                "sim.ardupilot_port".into(),
                "must be a UDP port 1..=65535 (SITL -I0 sends to 9002)".into(),
            ));
        }
        if self.hil == HilMode::Px4 && self.px4_port == 0 {
            return Err((
                "sim.px4_port".into(),
                "must be a TCP port 1..=65535 (PX4 SITL instance 0 connects to 4560)".into(),
            ));
        }
        if self.motor_delay_steps > 5 {
            return Err((
                "sim.motor_delay_steps".into(),
                format!("at most 5 steps (5 ms), got {}", self.motor_delay_steps),
            ));
        }
        if self.imu.rate_hz != 1000.0 {
            return Err((
                "sim.imu.rate_hz".into(),
                format!(
                    "the sim samples the IMU every 1 ms step: must be 1000 Hz, got {} Hz",
                    self.imu.rate_hz
                ),
            ));
        }
        if self.mocap.rate_hz > 1000.0 {
            return Err((
                "sim.mocap.rate_hz".into(),
                format!(
                    "at most 1000 Hz (one frame per 1 ms step), got {} Hz",
                    self.mocap.rate_hz
                ),
            ));
        }
        for (i, d) in self.mocap_dropouts.iter().enumerate() {
            if !(d[0].is_finite() && d[0] >= 0.0 && d[1].is_finite() && d[1] > 0.0) {
                return Err((
                    format!("sim.mocap_dropouts[{i}]"),
                    format!("[start >= 0 s, duration > 0 s], got {d:?}"),
                ));
            }
        }
        if !(self.crash_speed_mps.is_finite() && self.crash_speed_mps > 0.0) {
            return Err((
                "sim.crash_speed_mps".into(),
                format!("must be a finite speed > 0 m/s, got {}", self.crash_speed_mps),
            ));
        }
        if !(self.motor_link_timeout_s.is_finite() && self.motor_link_timeout_s > 0.0) {
            return Err((
                "sim.motor_link_timeout_s".into(),
                format!("must be a finite time > 0 s, got {}", self.motor_link_timeout_s),
            ));
        }
        if !(self.crash_tilt_deg > 0.0 && self.crash_tilt_deg <= 180.0) {
            return Err((
                "sim.crash_tilt_deg".into(),
                format!("must be in (0, 180] deg, got {}", self.crash_tilt_deg),
            ));
        }
        Ok(())
    }
}

/// What the sim publishes for one step, in publishing order: truth, motion capture (when
/// a frame is delivered at this step), IMU. Every header is set: stamp `t_k` (for the
/// frame: its delivery time; `measured_ns` is when it was taken) and the topic's own
/// sequence number from 0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimOutputs {
    /// The true state at `t_k` (`landed` = ground contact).
    pub truth: SimTruth,
    /// The motion-capture frame delivered at `t_k`, if any (at most one per step: at
    /// most one frame is taken per step and all have the same latency).
    pub mocap: Option<MocapPose>,
    /// The IMU sample at `t_k`, body frame.
    pub imu: ImuMsg,
}

/// One touchdown (an airborne vehicle reaching the ground), interpolated within the step.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Touchdown {
    /// Time of contact, ns of simulated time.
    pub t_ns: u64,
    /// Speed at contact `|r_dot|`, m/s.
    pub speed_mps: f64,
    /// Vertical speed at contact (downwards positive), m/s.
    pub sink_rate_mps: f64,
    /// Tilt at contact: angle between body z and inertial z, deg (0 upright, 180
    /// inverted).
    pub tilt_deg: f64,
    /// Where it touched down `[x, y]`, m (inertial).
    pub pos: [f64; 2],
    /// True when faster than `sim.crash_speed_mps` or tilted more than
    /// `sim.crash_tilt_deg`.
    pub crash: bool,
}

/// The sensor draws of the step whose outputs were taken, with the sequence numbers
/// they were given (so a repeated [`SimNode::outputs`] call returns the same messages).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepDraws {
    /// The IMU sample of the step.
    pub imu: ImuSample,
    /// The motion-capture frame delivered at the step.
    pub mocap: Option<MocapSample>,
    /// Sequence number of the truth message.
    pub seq_truth: u64,
    /// Sequence number of the IMU message.
    pub seq_imu: u64,
    /// Sequence number of the motion-capture message (meaningful when `mocap` is some).
    pub seq_mocap: u64,
}

/// Everything a [`SimNode`] needs to continue from where it was (plain serde data).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimState {
    /// Seed of the sensor noise.
    pub seed: u64,
    /// Current step `k` (`t_k = k * STEP_NS`).
    pub step: u64,
    /// The plant at `t_k`.
    pub plant: PlantState,
    /// Resting on the ground (then `plant` is at `z = 0`, at rest, level).
    pub landed: bool,
    /// The last accepted motor thrusts (armed flag applied, clamped to Eq. 5), N.
    pub command: [f64; 4],
    /// Stamp of the last accepted motor command, ns (none yet: `None`).
    pub command_stamp_ns: Option<u64>,
    /// The current step's outputs, when [`SimNode::outputs`] was already called for it.
    pub current: Option<StepDraws>,
    /// Next sequence numbers: truth, motion capture, IMU.
    pub next_seq: [u64; 3],
    /// Crashes so far.
    pub crashes: u64,
    /// The latest touchdown.
    pub last_touchdown: Option<Touchdown>,
    /// Motion-capture frames taken and not yet delivered, oldest first.
    pub mocap_in_flight: Vec<MocapSample>,
    /// The contact's effect on the next IMU sample (a touchdown in the last step).
    #[serde(default)]
    pub kick: Option<Kick>,
    /// Step time at which the last motor command was accepted (or the world resumed),
    /// ns: the motor link's timeout counts from it.
    #[serde(default)]
    pub link_since_ns: Option<u64>,
    /// The motor link timed out: the motors are at idle until the next accepted command.
    #[serde(default)]
    pub link_lost: bool,
}

/// The simulator: plant, ground contact, IMU and motion capture (see the module docs).
#[derive(Clone, Debug)]
pub struct SimNode {
    params: VehicleParams,
    cfg: SimConfig,
    seed: u64,
    plant: Plant,
    imu: Imu,
    mocap: MotionCapture,
    /// Frames in flight at a restore, delivered before the sensor's own (`carry_next..`).
    carry: Vec<MocapSample>,
    carry_next: usize,
    step: u64,
    landed: bool,
    rest_q: Quat,
    command: [f64; 4],
    command_stamp_ns: Option<u64>,
    current: Option<StepDraws>,
    next_seq: [u64; 3],
    crashes: u64,
    last_touchdown: Option<Touchdown>,
    refused: u64,
    /// What the contact did in the last step, as the IMU of the next sample sees it.
    kick: Option<Kick>,
    link_since_ns: Option<u64>,
    link_lost: bool,
    link_losses: u64,
}

/// The ground contact stops the vehicle within one step: the IMU sample after a
/// touchdown carries that step's mean contact acceleration and the rotation that set the
/// vehicle level (an IMU feels the impact), so a filter integrating it stays consistent
/// with the motion capture.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Kick {
    /// Mean specific force the contact added over the step, body frame (at rest), m/s^2.
    pub accel_body: [f64; 3],
    /// Mean body rate of the levelling rotation over the step, rad/s.
    pub gyro_body: [f64; 3],
}

/// SplitMix64 finaliser: well-mixed, distinct sub-seeds from one seed.
fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Sub-seeds `(imu, mocap)` of a sim seed.
fn sub_seeds(seed: u64) -> (u64, u64) {
    let base = splitmix64(seed);
    (splitmix64(base ^ 1), splitmix64(base ^ 2))
}

/// Heading (rad) of an attitude: of the body x axis projected on the ground, or of the
/// body y axis when x points (nearly) straight up or down.
fn heading(q: &Quat) -> f64 {
    let x = q.body_to_inertial(&Vec3::x());
    if x.x.hypot(x.y) > 1e-6 {
        x.y.atan2(x.x)
    } else {
        let y = q.body_to_inertial(&Vec3::y());
        (-y.x).atan2(y.y)
    }
}

/// Angle between body z and inertial z, deg.
fn tilt_deg(q: &Quat) -> f64 {
    q.body_z().z.clamp(-1.0, 1.0).acos().to_degrees()
}

fn finite_q(q: &Quat) -> bool {
    q.is_finite() && (q.norm() - 1.0).abs() < 1e-6
}

impl SimNode {
    /// A sim with the vehicle `vehicle`, the sensor models `cfg`, standing landed at
    /// `home = [x, y]` (m, inertial, `z = 0`) with heading `home_yaw_deg` (deg), at rest,
    /// motors at zero thrust (clamped to the vehicle's bounds: a fixed-pitch vehicle idles
    /// at `f_min`), sensor noise from `seed`. Refuses invalid parameters (the error names
    /// the dotted field).
    pub fn new(
        vehicle: &aerobat_vehicle::VehicleConfig,
        cfg: &SimConfig,
        home: [f64; 2],
        home_yaw_deg: f64,
        seed: u64,
    ) -> Result<Self, NodeError> {
        vehicle
            .validate()
            .map_err(|(field, reason)| NodeError::config(field, reason))?;
        cfg.validate()
            .map_err(|(field, reason)| NodeError::config(field, reason))?;
        if !(home[0].is_finite() && home[1].is_finite()) {
            return Err(NodeError::config(
                "stack.home",
                format!("must be finite, got {home:?}"),
            ));
        }
        if !home_yaw_deg.is_finite() {
            return Err(NodeError::config(
                "stack.home_yaw_deg",
                format!("must be finite, got {home_yaw_deg}"),
            ));
        }
        let params = vehicle.vehicle.clone();
        let idle = [params.clamp_thrust(0.0); 4];
        let rest_q = Quat::from_yaw(home_yaw_deg.to_radians());
        let state = PlantState {
            t: 0.0,
            pos: Vec3::new(home[0], home[1], 0.0),
            vel: Vec3::zeros(),
            q: rest_q,
            omega: Vec3::zeros(),
            thrust: idle,
        };
        let plant = Plant::new(params.clone(), state).with_max_step(DT);
        let (imu, mocap) = Self::sensors(cfg, seed)?;
        Ok(Self {
            params,
            cfg: cfg.clone(),
            seed,
            plant,
            imu,
            mocap,
            carry: Vec::new(),
            carry_next: 0,
            step: 0,
            landed: true,
            rest_q,
            command: idle,
            command_stamp_ns: None,
            current: None,
            next_seq: [0; 3],
            crashes: 0,
            last_touchdown: None,
            refused: 0,
            kick: None,
            link_since_ns: None,
            link_lost: false,
            link_losses: 0,
        })
    }

    /// Fresh sensors for `seed`, dropouts scheduled.
    fn sensors(cfg: &SimConfig, seed: u64) -> Result<(Imu, MotionCapture), NodeError> {
        let (imu_seed, mocap_seed) = sub_seeds(seed);
        let imu = Imu::new(cfg.imu.clone(), imu_seed)
            .map_err(|e| NodeError::config(format!("sim.{}", e.field), e.reason))?;
        let mut mocap = MotionCapture::new(cfg.mocap.clone(), mocap_seed)
            .map_err(|e| NodeError::config(format!("sim.{}", e.field), e.reason))?;
        for (i, d) in cfg.mocap_dropouts.iter().enumerate() {
            mocap
                .schedule_dropout(d[0], d[1])
                .map_err(|e| NodeError::config(format!("sim.mocap_dropouts[{i}]"), e.reason))?;
        }
        Ok((imu, mocap))
    }

    /// Stamp of the current step `t_k = k * STEP_NS`, ns of simulated time.
    pub fn time_ns(&self) -> u64 {
        self.step * STEP_NS
    }

    /// The current step `k`.
    pub fn step_index(&self) -> u64 {
        self.step
    }

    /// True while the vehicle rests on the ground.
    pub fn landed(&self) -> bool {
        self.landed
    }

    /// The true plant state at `t_k`.
    pub fn plant_state(&self) -> &aerobat_model::PlantState {
        self.plant.state()
    }

    /// The vehicle parameters.
    pub fn vehicle(&self) -> &VehicleParams {
        &self.params
    }

    /// The sensor models.
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    /// The motor thrusts applied now (last accepted command, armed flag applied, clamped
    /// to Eq. 5), N.
    pub fn command(&self) -> [f64; 4] {
        self.command
    }

    /// Touchdowns that counted as crashes so far.
    pub fn crashes(&self) -> u64 {
        self.crashes
    }

    /// The latest touchdown, if any.
    pub fn last_touchdown(&self) -> Option<&Touchdown> {
        self.last_touchdown.as_ref()
    }

    /// Motor commands refused so far.
    pub fn refused(&self) -> u64 {
        self.refused
    }

    /// True while the motor link is timed out (motors at idle, `sim.motor_link_timeout_s`).
    pub fn link_lost(&self) -> bool {
        self.link_lost
    }

    /// Motor-link timeouts so far, count.
    pub fn link_losses(&self) -> u64 {
        self.link_losses
    }

    /// The true specific force at `t_k`, body frame, m/s^2: thrust / m along body z in
    /// the air (`Plant::specific_force_body`), the ground reaction `[0, 0, g]` rotated
    /// into the body frame while resting.
    pub fn specific_force_body(&self) -> Vec3 {
        if self.landed {
            self.plant
                .state()
                .q
                .inertial_to_body(&Vec3::new(0.0, 0.0, self.params.gravity))
        } else {
            self.plant.specific_force_body()
        }
    }

    /// The oldest frame due at `now` (s): first the frames carried over a restore, then
    /// the sensor's own (which are all newer).
    fn poll_mocap(&mut self, now: f64) -> Option<MocapSample> {
        if let Some(s) = self.carry.get(self.carry_next) {
            if s.t + self.cfg.mocap.latency <= now + MOCAP_TIME_EPS {
                self.carry_next += 1;
                return Some(*s);
            }
            return None;
        }
        self.mocap.poll(now)
    }

    /// The sensor draws of the current step: one IMU sample, one pose offered to the
    /// motion capture, at most one frame delivered.
    fn draw(&mut self) -> (ImuSample, Option<MocapSample>) {
        let t = ns_to_s(self.time_ns());
        let s = *self.plant.state();
        let mut f_b = self.specific_force_body();
        let mut omega = s.omega;
        if let Some(k) = self.kick.take() {
            f_b += Vec3::from(k.accel_body);
            omega += Vec3::from(k.gyro_body);
        }
        let imu = self.imu.measure(t, &omega, &f_b);
        self.mocap.observe(t, &s.pos, &s.q);
        (imu, self.poll_mocap(t))
    }

    /// The outputs of the current step (see [`SimOutputs`]). Call it once per step, before
    /// [`SimNode::step`]; a repeated call in the same step returns the same messages.
    pub fn outputs(&mut self) -> SimOutputs {
        let d = match self.current {
            Some(d) => d,
            None => {
                let (imu, mocap) = self.draw();
                let [truth, mocap_seq, imu_seq] = self.next_seq;
                let d = StepDraws {
                    imu,
                    mocap,
                    seq_truth: truth,
                    seq_imu: imu_seq,
                    seq_mocap: mocap_seq,
                };
                self.next_seq[0] += 1;
                self.next_seq[2] += 1;
                if mocap.is_some() {
                    self.next_seq[1] += 1;
                }
                self.current = Some(d);
                d
            }
        };
        let t = self.time_ns();
        SimOutputs {
            truth: SimTruth::from_plant(Header::new(t, d.seq_truth), self.plant.state(), self.landed),
            mocap: d.mocap.map(|m| {
                // Frames are taken at step times: round to the step grid (exact ns).
                let measured_ns = (m.t * 1e3).round().max(0.0) as u64 * STEP_NS;
                MocapPose::new(Header::new(t, d.seq_mocap), measured_ns.min(t), &m.pos, &m.q)
            }),
            imu: ImuMsg::from_sample(Header::new(t, d.seq_imu), &d.imu),
        }
    }

    /// Checks a motor command against the step; the thrusts it commands (armed applied,
    /// clamped to Eq. 5).
    fn accept(&self, c: &MotorCommand) -> Result<[f64; 4], NodeError> {
        let stamp = c.header.stamp_ns;
        let refuse = |why: String| {
            NodeError::Input(format!(
                "motor command stamped {stamp} ns refused at step {} ({} ns): {why}; holding the last one",
                self.step,
                self.time_ns()
            ))
        };
        c.validate().map_err(|e| refuse(e.to_string()))?;
        if stamp > self.time_ns() {
            return Err(refuse("stamped after the current step".into()));
        }
        if let Some(last) = self.command_stamp_ns {
            if stamp < last {
                return Err(refuse(format!(
                    "out of order: older than the last accepted one ({last} ns)"
                )));
            }
        }
        Ok(if c.armed == 0 {
            [self.params.clamp_thrust(0.0); 4]
        } else {
            c.thrust.map(|f| self.params.clamp_thrust(f))
        })
    }

    /// Applies `cmd` for `[t_k, t_k + 1 ms]` (zero-order hold; `None`: no command arrived,
    /// the last accepted one is held, for at most `sim.motor_link_timeout_s` since it was
    /// accepted: then the motors idle until the next accepted one) and goes to step
    /// `k + 1`. A command that fails
    /// `validate()` (non-finite thrust, bad flags), is stamped after `t_k` or older than
    /// the last accepted one is refused with an error naming it and the last accepted one
    /// is held; the step happens all the same (time always advances). `armed == 0`
    /// commands zero thrust (clamped to the vehicle's minimum). When the outputs of the
    /// step were not taken, their sensor draws are made and dropped (noise stays aligned
    /// with steps).
    pub fn step(&mut self, cmd: Option<&MotorCommand>) -> Result<(), NodeError> {
        if self.current.is_none() {
            let _ = self.draw();
        }
        let verdict = match cmd {
            None => Ok(()),
            Some(c) => match self.accept(c) {
                Ok(thrust) => {
                    self.command = thrust;
                    self.command_stamp_ns = Some(c.header.stamp_ns);
                    self.link_since_ns = Some(self.time_ns());
                    self.link_lost = false;
                    Ok(())
                }
                Err(e) => {
                    self.refused += 1;
                    Err(e)
                }
            },
        };
        self.check_link();
        self.advance();
        self.current = None;
        self.step += 1;
        verdict
    }

    /// The motor link's timeout: idle once the last accepted command is older than
    /// `sim.motor_link_timeout_s` (in steps of simulated time).
    fn check_link(&mut self) {
        let Some(since) = self.link_since_ns else { return };
        let timeout = aerobat_messages::s_to_ns(self.cfg.motor_link_timeout_s);
        if !self.link_lost && self.time_ns().saturating_sub(since) > timeout {
            self.link_lost = true;
            self.link_losses += 1;
            self.command = [self.params.clamp_thrust(0.0); 4];
        }
    }

    /// Integrates the plant over one step and applies the ground contact.
    fn advance(&mut self) {
        let s0 = *self.plant.state();
        let t1_ns = self.time_ns() + STEP_NS;
        self.plant.step(&self.command, DT);
        let mut s1 = *self.plant.state();
        if !s1.is_finite() {
            // Cannot happen with finite, clamped commands; never let a NaN out.
            s1 = s0;
        }
        s1.t = ns_to_s(t1_ns);
        if s1.pos.z > 0.0 {
            self.landed = false;
        } else if self.landed {
            // Still resting: the ground takes whatever the thrust does not lift.
            s1 = PlantState {
                pos: Vec3::new(s0.pos.x, s0.pos.y, 0.0),
                vel: Vec3::zeros(),
                q: self.rest_q,
                omega: Vec3::zeros(),
                ..s1
            };
        } else {
            // Touchdown within this step: interpolate the contact.
            let dz = s0.pos.z - s1.pos.z;
            let frac = if dz > 0.0 {
                (s0.pos.z / dz).clamp(0.0, 1.0)
            } else {
                1.0
            };
            let pos = s0.pos + (s1.pos - s0.pos) * frac;
            let vel = s0.vel + (s1.vel - s0.vel) * frac;
            let speed = vel.norm();
            let tilt = tilt_deg(&s1.q);
            let crash = speed > self.cfg.crash_speed_mps || tilt > self.cfg.crash_tilt_deg;
            if crash {
                self.crashes += 1;
            }
            self.last_touchdown = Some(Touchdown {
                t_ns: self.time_ns() + (frac * STEP_NS as f64).round() as u64,
                speed_mps: speed,
                sink_rate_mps: -vel.z,
                tilt_deg: tilt,
                pos: [pos.x, pos.y],
                crash,
            });
            self.rest_q = Quat::from_yaw(heading(&s1.q));
            self.landed = true;
            // The contact takes the velocity and rates the free step ended with and sets
            // the attitude level: q_rest = exp(w dt) (x) q1 (the composition of the
            // estimator's kinematics, aerobat_estimator::so3).
            let dv = -s1.vel / DT;
            let w = aerobat_estimator::so3::log(&(self.rest_q * s1.q.conj())) / DT;
            self.kick = Some(Kick {
                accel_body: self.rest_q.inertial_to_body(&dv).into(),
                gyro_body: w.into(),
            });
            s1 = PlantState {
                pos: Vec3::new(pos.x, pos.y, 0.0),
                vel: Vec3::zeros(),
                q: self.rest_q,
                omega: Vec3::zeros(),
                ..s1
            };
        }
        self.plant.set_state(s1);
    }

    /// The state to continue from (see [`SimNode::restore`]).
    pub fn state(&self) -> SimState {
        let mut in_flight: Vec<MocapSample> = self.carry[self.carry_next..].to_vec();
        let mut m = self.mocap.clone();
        while let Some(s) = m.poll(f64::MAX) {
            in_flight.push(s);
        }
        SimState {
            seed: self.seed,
            step: self.step,
            plant: *self.plant.state(),
            landed: self.landed,
            command: self.command,
            command_stamp_ns: self.command_stamp_ns,
            current: self.current,
            next_seq: self.next_seq,
            crashes: self.crashes,
            last_touchdown: self.last_touchdown,
            mocap_in_flight: in_flight,
            kick: self.kick,
            link_since_ns: self.link_since_ns,
            link_lost: self.link_lost,
        }
    }

    /// Continues the world from its last published truth (a restarted sim process: the
    /// supervisor hands it the newest `aerobat/sim/truth` it saw): the vehicle's state,
    /// motor thrusts and ground contact are the truth's, time goes on at the next step
    /// (`truth.header.stamp_ns + STEP_NS`), and the sensors start again from the same seed
    /// (the same turn-on biases; their noise sequence starts over, frames in flight are
    /// lost). Refuses a truth that does not validate or is not on the 1 ms grid.
    pub fn resume_from(&mut self, truth: &SimTruth) -> Result<(), NodeError> {
        truth.validate()?;
        if !truth.header.stamp_ns.is_multiple_of(STEP_NS) {
            return Err(NodeError::Input(format!(
                "SimTruth: stamp {} ns is not on the 1 ms step grid",
                truth.header.stamp_ns
            )));
        }
        let step = truth.header.stamp_ns / STEP_NS + 1;
        let mut state = truth.to_plant();
        state.t = ns_to_s(step * STEP_NS);
        state.q = state.q.normalized();
        self.plant.set_state(state);
        self.landed = truth.landed == 1;
        self.rest_q = if self.landed {
            state.q
        } else {
            Quat::from_yaw(heading(&state.q))
        };
        self.command = state.thrust.map(|f| self.params.clamp_thrust(f));
        self.command_stamp_ns = None;
        self.current = None;
        self.kick = None;
        self.step = step;
        // the truth's thrusts are held like a command accepted now
        self.link_since_ns = Some(step * STEP_NS);
        self.link_lost = false;
        Ok(())
    }

    /// Continues from `s` (same vehicle and sensor models; the seed is the state's). The
    /// sensors are rebuilt from the seed and their draws replayed up to the saved step,
    /// so the noise continues bit for bit. Refuses (and keeps its own state) a state that
    /// is not finite, not a unit quaternion, landed but not at rest on the ground, or
    /// whose frames in flight are not finite.
    pub fn restore(&mut self, s: &SimState) -> Result<(), NodeError> {
        let bad = |why: &str| Err(NodeError::Input(format!("sim state refused: {why}")));
        let p = &s.plant;
        if !(p.is_finite() && finite_q(&p.q)) {
            return bad("plant state not finite or attitude not a unit quaternion");
        }
        if s.landed && !(p.pos.z == 0.0 && p.vel == Vec3::zeros() && p.omega == Vec3::zeros()) {
            return bad("landed, but not at rest at z = 0");
        }
        if !s.command.iter().all(|f| f.is_finite()) {
            return bad("command not finite");
        }
        if !s.mocap_in_flight.iter().all(|m| m.is_finite()) {
            return bad("a motion-capture frame in flight is not finite");
        }
        if let Some(c) = &s.current {
            if !(c.imu.is_finite() && c.mocap.is_none_or(|m| m.is_finite())) {
                return bad("current outputs not finite");
            }
        }
        let (mut imu, mut mocap) = Self::sensors(&self.cfg, s.seed)?;
        let replay = s.step + u64::from(s.current.is_some());
        let zero = Vec3::zeros();
        for j in 0..replay {
            let t = ns_to_s(j * STEP_NS);
            let _ = imu.measure(t, &zero, &zero);
            mocap.observe(t, &zero, &Quat::IDENTITY);
            let _ = mocap.poll(t);
        }
        while mocap.poll(f64::MAX).is_some() {}
        let mut state = s.plant;
        state.t = ns_to_s(s.step * STEP_NS);
        state.q = state.q.normalized();
        self.plant.set_state(state);
        self.imu = imu;
        self.mocap = mocap;
        self.carry = s.mocap_in_flight.clone();
        self.carry_next = 0;
        self.seed = s.seed;
        self.step = s.step;
        self.landed = s.landed;
        self.rest_q = if s.landed {
            state.q
        } else {
            Quat::from_yaw(heading(&state.q))
        };
        self.command = s.command.map(|f| self.params.clamp_thrust(f));
        self.command_stamp_ns = s.command_stamp_ns;
        self.current = s.current;
        self.next_seq = s.next_seq;
        self.crashes = s.crashes;
        self.last_touchdown = s.last_touchdown;
        self.kick = s.kick;
        self.link_since_ns = s.link_since_ns;
        self.link_lost = s.link_lost;
        Ok(())
    }
}
