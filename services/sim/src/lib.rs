//! The sim service: the plant, ground contact and sensors of
//! [`aerobat_nodes::sim::SimNode`] on the bus. Each 1 ms step it publishes the truth, the
//! motion-capture frame delivered at the step (if any) and the IMU sample, in that order
//! (the node sets the headers), then applies the motor command for the step.
//!
//! * **Lock-step**: after publishing step `k` it waits (at most `lockstep.step_timeout_ms`
//!   of wall time) for the motor command stamped `t_k`; older ones are ignored. On a
//!   timeout it warns once per outage and steps holding the last command. No sleeping:
//!   it runs as fast as the chain answers. Once the flight is over (landed, disarmed,
//!   no plan pending; [`pause`]) simulated time pauses until a new plan comes, so a
//!   lock-step `aerobat launch` does not simulate the landed vehicle for ever.
//! * **Real time**: a 1 ms timer paces the steps; each tick takes the newest motor
//!   command received stamped at or before the step (a newer one waits for its step:
//!   a bridge's clock may run a little ahead of the sim's), steps and publishes. The stamps are still the sim's simulated time
//!   `t_k`: the sim is the time source of a simulated real-time flight too, the timer
//!   only paces it (a late tick delays simulated time, it never skips a step).
//!
//! Motor link: with no motor command accepted for `sim.motor_link_timeout_s` of simulated
//! time the node idles the motors (see `SimConfig`); the shell says so once per outage.
//!
//! * **Hardware in the loop** (`sim.hil`): the firmware's outputs drive the plant instead
//!   (`betaflight`: Betaflight SITL's UDP packets on the wall clock; `ardupilot`:
//!   ArduPilot SITL's JSON physics interface, lock-step with the firmware's packets;
//!   `px4`: PX4 SITL's simulator MAVLink interface over TCP, lock-step on the sensor
//!   stamps, [`px4_hil`]).
//!
//! Health: received = motor commands, published = messages; OK, DEGRADED while motor
//! commands are missing. Runs until SIGINT/SIGTERM (the supervisor stops the stack).

mod ardupilot;
pub mod ardupilot_json;
mod betaflight;
pub mod pause;
mod px4;
pub mod px4_hil;

use pause::Pause;

use aerobat_bus::Control;
use aerobat_bus::{Bus, BusError, Publisher, Subscriber};
use aerobat_messages::{Imu, MocapPose, MotorCommand, SimTruth, Trajectory};
use aerobat_messages::{HEALTH_DEGRADED, HEALTH_OK};
use aerobat_nodes::sim::SimNode;
use aerobat_nodes::{Node, STEP_NS};
use aerobat_runtime::{serve_clocked, wait_for, Health, HotPath, RuntimeError, ServiceArgs};
use std::collections::VecDeque;
use std::time::Duration;

struct Shell<'a> {
    node: SimNode,
    truth: Publisher<SimTruth>,
    /// None when motion capture comes from the network (`gateway.mocap_in`).
    mocap: Option<Publisher<MocapPose>>,
    imu: Publisher<Imu>,
    health: &'a mut Health,
    timeout: Duration,
    missing: bool,
    refusing: bool,
    /// The newest applied motor command was armed (lock-step pause).
    armed: bool,
    warnings: aerobat_runtime::Warnings,
}

impl Shell<'_> {
    /// The shell's health, for [`serve_clocked`].
    fn health(s: &mut Self) -> &mut Health {
        s.health
    }

    fn warn(&mut self, what: std::fmt::Arguments) {
        self.warnings.warn(what);
    }

    fn sent(&mut self, r: Result<usize, BusError>) {
        match r {
            Ok(_) => self.health.published(),
            Err(e) => {
                self.health.error();
                self.warn(format_args!("publish: {e}"));
            }
        }
    }

    /// The motor command of a firmware's outputs, Aerobat's motor order, as fractions of
    /// full thrust (`None` before any: idle, disarmed), stamped at the current step with
    /// sequence number `seq` (then incremented): each through
    /// [`aerobat_betaflight::sitl::motor_thrust`] and the vehicle's bounds; armed while
    /// any output is non-zero.
    fn hil_command(&self, fractions: Option<[f64; 4]>, reversible: bool, seq: &mut u64) -> MotorCommand {
        let v = self.node.vehicle();
        let (lo, hi) = (v.actuator.f_min, v.actuator.f_max);
        let thrust = match fractions {
            Some(s) => {
                s.map(|x| v.clamp_thrust(aerobat_betaflight::sitl::motor_thrust(x, lo, hi, reversible)))
            }
            None => [v.clamp_thrust(0.0); 4],
        };
        let armed = fractions.is_some_and(|s| s.iter().any(|x| *x != 0.0));
        let cmd = MotorCommand {
            header: aerobat_messages::Header::new(self.node.time_ns(), *seq),
            thrust,
            armed: u8::from(armed),
            saturated: 0,
            failsafe: aerobat_messages::FAILSAFE_NONE,
            pad: [0; 5],
        };
        *seq += 1;
        cmd
    }

    /// Publishes the current step: truth, motion capture, IMU.
    fn publish(&mut self) {
        let o = self.node.outputs();
        let r = self.truth.publish(&o.truth);
        self.sent(r);
        if let (Some(m), Some(p)) = (&o.mocap, &self.mocap) {
            let r = p.publish(m);
            self.sent(r);
        }
        let r = self.imu.publish(&o.imu);
        self.sent(r);
    }

    /// Marks the start or the end of an outage of motor commands.
    fn commands_missing(&mut self, missing: bool) {
        let k = self.node.step_index();
        if missing && !self.missing {
            tracing::warn!(
                "no motor command for step {k} ({} ns) in {} ms: holding the last one",
                self.node.time_ns(),
                self.timeout.as_millis()
            );
            self.health.set_status(HEALTH_DEGRADED);
        } else if !missing && self.missing {
            tracing::info!("motor commands back at step {k}");
            self.health.set_status(HEALTH_OK);
        }
        self.missing = missing;
    }

    fn step(&mut self, cmd: Option<&MotorCommand>) {
        let lost = self.node.link_lost();
        let r = self.node.step(cmd);
        if self.node.link_lost() != lost {
            if lost {
                tracing::info!(step = self.node.step_index(), "motor link back");
            } else {
                tracing::warn!(
                    step = self.node.step_index(),
                    timeout_s = self.node.config().motor_link_timeout_s,
                    "motor link timed out: motors idle (safe state) until the next command"
                );
            }
        }
        match r {
            Err(e) => {
                self.health.rejected();
                if !self.refusing {
                    self.warn(format_args!("{e}"));
                }
                self.refusing = true;
            }
            Ok(()) if cmd.is_some() => self.refusing = false,
            Ok(()) => {}
        }
    }

    /// Lock-step: publish step `k`, then wait for the command computed from step
    /// `k - motor_delay_steps` (newer ones that arrive meanwhile are queued). Simulated
    /// time pauses while the flight is over ([`pause`]).
    fn lockstep(
        &mut self,
        bus: &Bus,
        commands: &Subscriber<MotorCommand>,
        plans: &Subscriber<Trajectory>,
    ) -> Result<(), RuntimeError> {
        let delay = self.node.config().motor_delay_steps;
        let mut queue: VecDeque<MotorCommand> = VecDeque::with_capacity(2 * delay as usize + 4);
        let mut hot = HotPath::one_khz("sim");
        let mut pause = Pause::default();
        let served = serve_clocked(bus, self, Shell::health, |s| {
            let _ = plans.drain(|t| pause.plan(t.start_ns, t.duration()));
            if pause.over(s.node.time_ns(), s.node.landed(), s.armed) {
                s.paused(bus, plans, &mut pause);
                return Ok(Control::Continue);
            }
            Ok(
                match hot.step(|| s.lockstep_step(bus, commands, &mut queue, delay)) {
                    true => Control::Continue,
                    false => Control::Stop,
                },
            )
        });
        hot.report();
        served
    }

    /// Holds simulated time while the flight is over: heartbeats, waits for a plan.
    fn paused(&mut self, bus: &Bus, plans: &Subscriber<Trajectory>, pause: &mut Pause) {
        let step = self.node.step_index();
        tracing::info!(
            step,
            "the flight is over (landed, disarmed, no plan pending): simulated time paused"
        );
        while !bus.termination_requested() && pause.over(self.node.time_ns(), true, false) {
            let _ = plans.drain(|t| pause.plan(t.start_ns, t.duration()));
            self.health.maybe_publish();
            std::thread::sleep(Duration::from_millis(5));
        }
        if !bus.termination_requested() {
            tracing::info!(step, "a plan is pending: simulated time goes on");
        }
    }

    /// One lock-step step; `false` when a termination request ended the wait.
    fn lockstep_step(
        &mut self,
        bus: &Bus,
        commands: &Subscriber<MotorCommand>,
        queue: &mut VecDeque<MotorCommand>,
        delay: u64,
    ) -> bool {
        self.publish();
        let Some(target) = self.node.step_index().checked_sub(delay).map(|j| j * STEP_NS) else {
            self.step(None);
            return true;
        };
        while queue.front().is_some_and(|c| c.header.stamp_ns < target) {
            queue.pop_front();
        }
        let health = &mut *self.health;
        let got = if queue.front().is_some_and(|c| c.header.stamp_ns == target) {
            Ok(Some(()))
        } else {
            wait_for(commands, self.timeout, |c| {
                health.received(c.header.stamp_ns);
                if c.header.stamp_ns >= target && queue.len() < queue.capacity() {
                    queue.push_back(*c);
                }
                (c.header.stamp_ns == target).then_some(())
            })
        };
        let got = got.map(|g| {
            g.and_then(|()| {
                while queue.front().is_some_and(|c| c.header.stamp_ns < target) {
                    queue.pop_front();
                }
                queue.pop_front()
            })
        });
        let cmd = match got {
            Ok(c) => c,
            // a termination signal interrupts the wait: leave without a warning
            Err(_) if bus.termination_requested() => return false,
            Err(e) => {
                self.health.error();
                self.warn(format_args!("motor commands: {e}"));
                None
            }
        };
        self.commands_missing(cmd.is_none());
        if let Some(c) = &cmd {
            self.armed = c.armed != 0;
        }
        self.step(cmd.as_ref());
        true
    }

    /// Real time: one step per millisecond of `CLOCK_MONOTONIC`, sleeping to absolute
    /// deadlines (no timer drift, no wake-up allocation), the newest motor command at each
    /// step. A late wake-up makes up the steps it missed (at most 5 at once; beyond that
    /// simulated time slips), so simulated time keeps to the wall clock.
    fn realtime(&mut self, bus: &Bus, commands: &Subscriber<MotorCommand>) -> Result<(), RuntimeError> {
        aerobat_runtime::tight_timer_slack();
        let stale_steps = self.timeout.as_millis() as u64;
        let mut last_command_step = 0u64;
        let mut periods = aerobat_runtime::PeriodHistogram::new();
        let t0 = aerobat_runtime::monotonic_ns();
        let mut done = 1u64; // steps published (the first one below)
        let mut hot = HotPath::one_khz("sim");
        // the newest command received, applied at the first step at or after its stamp
        let mut pending: Option<MotorCommand> = None;
        self.publish();
        let served = serve_clocked(bus, self, Shell::health, |s| {
            aerobat_runtime::sleep_until_ns(t0 + done * STEP_NS);
            periods.tick();
            hot.step(|| {
                let mut newest = None;
                let health = &mut *s.health;
                if let Err(e) = commands.drain(|c| {
                    health.received(c.header.stamp_ns);
                    newest = Some(*c);
                }) {
                    s.health.error();
                    s.warn(format_args!("motor commands: {e}"));
                }
                let k = s.node.step_index();
                if newest.is_some() {
                    last_command_step = k;
                    s.commands_missing(false);
                    pending = newest;
                } else if k.saturating_sub(last_command_step) >= stale_steps {
                    s.commands_missing(true);
                }
                let due = (aerobat_runtime::monotonic_ns() - t0) / STEP_NS + 1;
                let behind = due.saturating_sub(done);
                let n = behind.min(5);
                for _ in 0..n {
                    let now = s.node.time_ns();
                    let cmd = pending.take_if(|c| c.header.stamp_ns <= now);
                    s.step(cmd.as_ref());
                    s.publish();
                }
                done = if behind > 5 { due } else { done + n };
            });
            Ok(Control::Continue)
        });
        tracing::info!("1 kHz tick period: {}", periods.report());
        hot.report();
        served
    }
}

/// The truth a restarted sim continues from: the JSON file named by `AEROBAT_SIM_RESUME`
/// (written by the supervisor from the newest truth it saw), if set. An unreadable file
/// is an error naming it.
fn resume_truth() -> Result<Option<SimTruth>, RuntimeError> {
    let Ok(path) = std::env::var("AEROBAT_SIM_RESUME") else {
        return Ok(None);
    };
    let bad = |why: String| RuntimeError::Other(format!("sim resume file `{path}`: {why}"));
    let text = std::fs::read_to_string(&path).map_err(|e| bad(e.to_string()))?;
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
    fn arr<const N: usize>(v: &serde_json::Value, k: &str) -> Option<[f64; N]> {
        let a = v.get(k)?.as_array()?;
        let mut out = [0.0; N];
        for (i, x) in a.iter().enumerate().take(N) {
            out[i] = x.as_f64()?;
        }
        (a.len() == N).then_some(out)
    }
    let field = |k: &str| bad(format!("`{k}` missing or malformed"));
    Ok(Some(SimTruth {
        header: aerobat_messages::Header::new(
            v.get("stamp_ns")
                .and_then(|x| x.as_u64())
                .ok_or_else(|| field("stamp_ns"))?,
            0,
        ),
        pos: arr(&v, "pos").ok_or_else(|| field("pos"))?,
        vel: arr(&v, "vel").ok_or_else(|| field("vel"))?,
        q: arr(&v, "q").ok_or_else(|| field("q"))?,
        omega: arr(&v, "omega").ok_or_else(|| field("omega"))?,
        thrust: arr(&v, "thrust").ok_or_else(|| field("thrust"))?,
        landed: v
            .get("landed")
            .and_then(|x| x.as_u64())
            .ok_or_else(|| field("landed"))? as u8,
        pad: [0; 7],
    }))
}

/// `(sim.ardupilot_port, sim.hil_reversible)`.
fn shell_config(node: &SimNode) -> (u16, bool) {
    (node.config().ardupilot_port, node.config().hil_reversible)
}

/// Runs the service until SIGINT or SIGTERM.
pub fn run(args: &ServiceArgs) -> Result<(), RuntimeError> {
    let service = aerobat_runtime::start("sim", args)?;
    let lockstep = service.lockstep();
    let timeout = service.step_timeout();
    let aerobat_runtime::Service {
        stack,
        bus,
        mut health,
        ..
    } = service;
    let node_err = |source| RuntimeError::Node {
        service: "sim",
        source,
    };
    let mut node = SimNode::from_stack(&stack).map_err(node_err)?;
    if let Some(truth) = resume_truth()? {
        node.resume_from(&truth).map_err(node_err)?;
        tracing::info!(
            step = node.step_index(),
            "resuming the world from the newest truth"
        );
    }
    let hil = node.config().hil;
    let commands = match hil {
        aerobat_nodes::sim::HilMode::Off => Some(bus.subscriber::<MotorCommand>()?),
        aerobat_nodes::sim::HilMode::Betaflight
        | aerobat_nodes::sim::HilMode::Ardupilot
        | aerobat_nodes::sim::HilMode::Px4 => None,
    };
    let cfg = shell_config(&node);
    health.set_status(HEALTH_OK);
    let mut shell = Shell {
        node,
        truth: bus.publisher()?,
        mocap: if stack.config.gateway.mocap_in {
            None
        } else {
            Some(bus.publisher()?)
        },
        imu: bus.publisher()?,
        health: &mut health,
        timeout,
        missing: false,
        refusing: false,
        armed: false,
        warnings: aerobat_runtime::Warnings::default(),
    };
    match &commands {
        None if hil == aerobat_nodes::sim::HilMode::Px4 => {
            let port = shell.node.config().px4_port;
            let mut link = px4::Link::open(port, cfg.1)?;
            let motors = bus.publisher::<MotorCommand>()?;
            tracing::info!(
                "hardware in the loop: serving PX4 SITL's simulator interface on TCP {port} (lock-step)"
            );
            shell.px4(&bus, &mut link, &motors)?;
        }
        None if hil == aerobat_nodes::sim::HilMode::Ardupilot => {
            let (port, reversible) = cfg;
            let mut link = ardupilot::Link::open(port, reversible)?;
            let motors = bus.publisher::<MotorCommand>()?;
            tracing::info!(
                "hardware in the loop: serving ArduPilot SITL's JSON physics on UDP {port} (lock-step)"
            );
            shell.ardupilot(&bus, &mut link, &motors)?;
        }
        None => {
            let mut link = betaflight::Link::open()?;
            let motors = bus.publisher::<MotorCommand>()?;
            let status = bus.polled_subscriber::<aerobat_messages::AutopilotStatus>()?;
            tracing::info!(
                "hardware in the loop: serving Betaflight SITL on UDP 9003 (state) / 9002 (motors)"
            );
            shell.betaflight(&bus, &mut link, &motors, &status)?;
        }
        Some(commands) if lockstep => {
            let plans = bus.polled_subscriber::<Trajectory>()?;
            shell.lockstep(&bus, commands, &plans)?
        }
        Some(commands) => shell.realtime(&bus, commands)?,
    }
    let (k, crashes) = (shell.node.step_index(), shell.node.crashes());
    tracing::info!(step = k, crashes, "stopping");
    Ok(())
}
