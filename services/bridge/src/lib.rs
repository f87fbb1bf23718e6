//! The bridge service: the 1 kHz attitude loop with its failsafes
//! ([`aerobat_nodes::bridge::BridgeNode`]) between the estimator and the autopilot
//! backend ([`backend`]). On each state estimate it takes the attitude commands received
//! so far (in lock-step, on an outer-step stamp, it first waits, at most
//! `lockstep.step_timeout_ms`, for the command stamped like the estimate; on timeout the
//! node's stale-command logic decides), steps the node and sends the motor command.
//!
//! Without estimates for `bridge.estimate_timeout_s`: in real time, the node's
//! no-estimate failsafe on the IMU (`BridgeNode::on_imu`: the attitude loop on the
//! attitude reckoned from the newest estimate, rolling an inverted vehicle upright, then
//! descending), one motor command per millisecond stamped like the newest IMU sample (on
//! the sim's step grid, so the sim applies it); without IMU samples either, the
//! open-loop failsafe on each deadline, stamped on the stack's clock rounded down to the
//! 1 ms step grid (the newest estimate's stamp plus the wall time since; before the first
//! estimate nothing is sent: the motors were never commanded and stay idle). In
//! lock-step nothing (no estimate means the sim holds too: simulated time does not pass,
//! and the sim keeps the last motor command until its motor-link timeout). Health status
//! FAILSAFE while a failsafe is active.

#![warn(missing_docs)]

pub mod attitude;
pub mod backend;
pub mod betaflight;
/// ENU/FLU <-> NED/FRD, shared with the sim's ArduPilot JSON interface (one place:
/// `aerobat_math::frames`).
pub use aerobat_math::frames;
pub mod mavlink;

use aerobat_bus::{BusError, Control, EventLoop, Subscriber, Wake};
use aerobat_messages::{AttitudeCommand, Imu, StateEstimate, FAILSAFE_NONE, HEALTH_FAILSAFE, HEALTH_OK};
use aerobat_nodes::bridge::BridgeNode;
use aerobat_nodes::Node;
use aerobat_runtime::{wait_for, Health, HotPath, RuntimeError, ServiceArgs, HEALTH_PERIOD};
use backend::AutopilotBackend;
use std::time::Duration;

struct Shell<'a> {
    node: BridgeNode,
    backend: Box<dyn AutopilotBackend>,
    health: &'a mut Health,
    commands: &'a Subscriber<AttitudeCommand>,
    warnings: aerobat_runtime::Warnings,
    waiting_failed: bool,
    last_code: u8,
    /// Stamp of the newest estimate and when it came (wall clock): the stack's clock for
    /// the estimate-timeout failsafe.
    last_estimate: Option<(u64, std::time::Instant)>,
    /// The IMU (real time): the no-estimate failsafe's attitude source.
    imu: Option<&'a Subscriber<Imu>>,
    /// Real time, estimates overdue: the loop runs every millisecond on the IMU.
    on_imu: bool,
    /// When the newest IMU sample was drained (wall clock): the IMU is alive.
    imu_seen: Option<std::time::Instant>,
    /// `bridge.estimate_timeout_s`.
    estimate_timeout: Duration,
    /// The node's checkpoint, saved with every motor command sent.
    warm: aerobat_runtime::checkpoint::Warm,
}

impl Shell<'_> {
    fn warn(&mut self, what: std::fmt::Arguments) {
        self.warnings.warn(what);
    }

    fn take_command(&mut self, c: &AttitudeCommand) {
        match self.node.on_message(c.into(), &mut |_| {}) {
            Ok(()) => self.health.received(c.header.stamp_ns),
            Err(e) => {
                self.health.received_refused();
                self.warn(format_args!("attitude command refused: {e}"));
            }
        }
    }

    fn drain_commands(&mut self) {
        let commands = self.commands;
        if let Err(e) = commands.drain(|c| self.take_command(c)) {
            self.health.error();
            self.warn(format_args!("attitude commands: {e}"));
        }
    }

    /// Feeds the IMU samples received to the node and sends the newest command it made
    /// (ride-through or failsafe); `true` when any sample came (the IMU is alive).
    fn drain_imu(&mut self) -> bool {
        let Some(imu) = self.imu else { return false };
        let mut out = None;
        let node = &mut self.node;
        let got = match imu.drain(|s| {
            // the IMU path refuses nothing: it flies on what it has
            if let Ok(Some(m)) = aerobat_nodes::answer::<_, aerobat_messages::MotorCommand>(node, s.into()) {
                out = Some(m);
            }
        }) {
            Ok(n) => n > 0,
            Err(e) => {
                self.health.error();
                self.warn(format_args!("imu: {e}"));
                false
            }
        };
        if let Some(m) = &out {
            self.send(m);
        }
        if got {
            self.imu_seen = Some(std::time::Instant::now());
        }
        got
    }

    /// An IMU sample came within `window` of wall time (drained just now or by the
    /// millisecond loop on the IMU).
    fn imu_alive(&mut self, window: Duration) -> bool {
        self.drain_imu() || self.imu_seen.is_some_and(|t| t.elapsed() < window)
    }

    fn on_estimate(&mut self, e: &StateEstimate, lockstep: bool, step_timeout: Duration) {
        let stamp = e.header.stamp_ns;
        self.on_imu = false;
        self.last_estimate = Some((stamp, std::time::Instant::now()));
        self.health.received(stamp);
        self.drain_commands();
        if lockstep && self.node.needs_command(stamp) {
            let commands = self.commands;
            let got = wait_for(commands, step_timeout, |c| {
                self.take_command(c);
                (!self.node.needs_command(stamp)).then_some(())
            });
            match got {
                Ok(Some(())) => self.waiting_failed = false,
                Ok(None) if !self.waiting_failed => {
                    self.waiting_failed = true;
                    tracing::warn!(stamp_ns = stamp, timeout = ?step_timeout,
                        "no attitude command for this step: going on (stale-command failsafe decides)");
                }
                Ok(None) => {}
                // a stop request: the event loop ends at its next check
                Err(BusError::Interrupted { .. }) => {}
                Err(err) => {
                    self.health.error();
                    self.warn(format_args!("waiting for the attitude command: {err}"));
                }
            }
        }
        let rejected = self.node.rejected_count();
        let out = aerobat_nodes::answer::<_, aerobat_messages::MotorCommand>(&mut self.node, e.into());
        self.drain_imu();
        if self.node.rejected_count() > rejected {
            self.health.rejected();
        }
        match out {
            Ok(Some(out)) => self.send(&out),
            // the bridge answers every estimate; kept for a node that one day would not
            Ok(None) => {}
            Err(e) => self.warn(format_args!("estimate refused: {e}")),
        }
    }

    /// No estimate within `bridge.estimate_timeout_s`: first whatever is queued (a
    /// wake-up can be late or, rarely, lost); only with no estimate at all is it a stale
    /// estimate, flown on the IMU ([`Control::Stop`]: the loop polls it every
    /// millisecond) or, without one either, open loop.
    fn estimate_missed(
        &mut self,
        estimates: &Subscriber<StateEstimate>,
        lockstep: bool,
        step_timeout: Duration,
    ) -> Control {
        let r = estimates.drain(|e| self.on_estimate(e, lockstep, step_timeout));
        match r {
            Ok(0) if !lockstep => {
                self.drain_commands();
                // (the samples drained may all be short of the estimate timeout by their
                // stamps, or the millisecond loop on the IMU drained them already: the
                // IMU is alive either way)
                if self.imu_alive(self.estimate_timeout) {
                    self.on_imu = true;
                    return Control::Stop;
                }
                // No IMU either: open loop on the stack's clock (the sim's, with the sim
                // backend): the newest estimate's stamp plus the wall time since, rounded
                // down to the sim's 1 ms step grid (the sim applies a command at the first
                // step at or after its stamp). Before the first estimate there is no stack
                // clock to stamp with and nothing was ever commanded: the motors stay idle
                // (disarmed), and nothing is sent (a wall-clock stamp would not be the
                // stack's time).
                if let Some((t, at)) = self.last_estimate {
                    let now = t + at.elapsed().as_nanos() as u64;
                    let out = self.node.on_estimate_timeout(now - now % aerobat_nodes::STEP_NS);
                    self.send(&out);
                }
            }
            Ok(_) => {}
            Err(e) => {
                self.health.error();
                self.warn(format_args!("estimates: {e}"));
            }
        }
        Control::Continue
    }

    fn send(&mut self, out: &aerobat_messages::MotorCommand) {
        self.warm.save(out.header.stamp_ns, &self.node);
        match self.backend.send(out) {
            Ok(()) => self.health.published(),
            Err(e) => {
                self.health.error();
                self.warn(format_args!("{e}"));
            }
        }
        if out.failsafe != self.last_code {
            if out.failsafe == FAILSAFE_NONE {
                tracing::info!(stamp_ns = out.header.stamp_ns, "failsafe over: normal flight");
            } else {
                tracing::warn!(stamp_ns = out.header.stamp_ns, failsafe = out.failsafe,
                    armed = out.armed, phase = ?self.node.phase(), "failsafe");
            }
            self.last_code = out.failsafe;
        }
        let failsafe = self.node.failsafe() != FAILSAFE_NONE;
        self.health
            .set_status(if failsafe { HEALTH_FAILSAFE } else { HEALTH_OK });
    }
}

/// The loop of an attitude-level backend ([`attitude`]): the inner loop of
/// [`BridgeNode`] is not run (the autopilot runs its own).
fn run_attitude_level(
    service: &mut aerobat_runtime::Service,
    backend: Box<dyn AutopilotBackend>,
) -> Result<(), RuntimeError> {
    let cfg = &service.config().bridge;
    let params = aerobat_nodes::autopilot::StreamParams::new(&service.stack.vehicle.vehicle, cfg);
    let stream =
        aerobat_nodes::autopilot::AttitudeStream::new(params).map_err(|source| RuntimeError::Node {
            service: "bridge",
            source,
        })?;
    let ports = attitude::Ports::open(&service.bus)?;
    service.ready();
    attitude::run(stream, backend, &ports, &mut service.health, &service.bus)
}

/// Runs the service until SIGINT or SIGTERM (mid-flight with `AEROBAT_RESTORE`; a
/// restart resumes the node from its checkpoint, saved with every motor command).
pub fn run(args: &ServiceArgs) -> Result<(), RuntimeError> {
    let mut service = aerobat_runtime::start("bridge", args)?;
    // iceoryx2 installs its SIGINT/SIGTERM handler lazily, at the first check: do it now,
    // before the ports show, so that an early SIGTERM is a clean stop (not a kill).
    if !service.bus.wait(Duration::ZERO) {
        return Ok(());
    }
    let cfg = service.config().bridge.clone();
    let mut node = BridgeNode::from_stack(&service.stack).map_err(|source| RuntimeError::Node {
        service: "bridge",
        source,
    })?;
    aerobat_runtime::restore_saved_state("bridge", |snap| snap.bridge.as_ref().map(|st| node.restore(st)))?;
    let (warm, _) = aerobat_runtime::checkpoint::Warm::start("bridge", service.bus.prefix(), &mut node);
    let backend = backend::open(&cfg, &service.bus, &service.stack.vehicle.vehicle)
        .map_err(|e| RuntimeError::Other(e.to_string()))?;
    let caps = backend.capabilities();
    tracing::info!(backend = backend.name(), ?caps, "autopilot backend open");
    if caps.attitude_level {
        return run_attitude_level(&mut service, backend);
    }
    let estimates = service.bus.subscriber::<StateEstimate>()?;
    let commands = service.bus.subscriber::<AttitudeCommand>()?;
    let (lockstep, step_timeout) = (service.lockstep(), service.step_timeout());
    let imu = if lockstep {
        None
    } else {
        Some(service.bus.polled_subscriber::<Imu>()?)
    };
    let waitset = service.bus.waitset()?;
    let mut lp = EventLoop::new(&waitset);
    let estimate_timeout = Duration::from_secs_f64(cfg.estimate_timeout_s);
    let on_estimate = lp.on_message_with_deadline(&estimates, estimate_timeout)?;
    // wakes the loop for the health heartbeat when no estimate comes
    let _heartbeat = lp.every(HEALTH_PERIOD)?;
    service.ready();
    let mut shell = Shell {
        node,
        backend,
        health: &mut service.health,
        commands: &commands,
        warnings: aerobat_runtime::Warnings::default(),
        waiting_failed: false,
        last_code: FAILSAFE_NONE,
        last_estimate: None,
        imu: imu.as_ref(),
        on_imu: false,
        imu_seen: None,
        estimate_timeout,
        warm,
    };
    let mut hot = HotPath::one_khz("bridge");
    // on the IMU every millisecond while the estimates are missing (Shell::on_imu)
    let polling = aerobat_runtime::Polling {
        period: |sh: &Shell| sh.on_imu.then_some(Duration::from_millis(1)),
        idle: |sh: &mut Shell| {
            if sh.on_imu {
                sh.drain_commands();
                sh.drain_imu();
            }
        },
    };
    let result = aerobat_runtime::serve_polling(
        &lp,
        &mut shell,
        |sh| &mut *sh.health,
        polling,
        |sh, wake| {
            Ok(match wake {
                Wake::Message(t) if t == on_estimate => {
                    let r = hot.step(|| estimates.drain(|e| sh.on_estimate(e, lockstep, step_timeout)));
                    if let Err(e) = r {
                        sh.health.error();
                        sh.warn(format_args!("estimates: {e}"));
                    }
                    Control::Continue
                }
                Wake::DeadlineMissed(t) if t == on_estimate => {
                    sh.estimate_missed(&estimates, lockstep, step_timeout)
                }
                // Lock-step without estimates: the sim holds; nothing to do.
                _ => Control::Continue,
            })
        },
    );
    hot.report();
    tracing::info!(
        failsafes = shell.node.failsafe_count(),
        rejected = shell.node.rejected_count(),
        "stopping"
    );
    result
}
