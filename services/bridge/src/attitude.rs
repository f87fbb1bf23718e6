//! The bridge's loop for an attitude-level backend (the autopilot runs the attitude loop
//! and mixer): attitude commands in, one setpoint out on every command and on the
//! stream's own deadline when none comes (`aerobat_nodes::autopilot::AttitudeStream`:
//! stale command -> level descent -> the autopilot's Land), the backend's telemetry out
//! on `aerobat/autopilot/status` and `aerobat/autopilot/state`, motion capture forwarded.
//!
//! Runs on the wall clock (a real autopilot does): command freshness from the receive
//! time on `CLOCK_MONOTONIC`; telemetry stamped on the stack's clock as this process
//! sees it (`aerobat_nodes::autopilot::StackClock`, from the stamps of the motion
//! capture and estimates it receives), a state at the time it was received: the
//! stack's clock is the sim's or the sensors', not this host's `CLOCK_MONOTONIC`; a
//! telemetry stamp far from it would move the recording's log time away from every
//! other topic, and an estimator on the autopilot's IMU fuses it with motion capture
//! on that clock. Each state's stamp is after the previous one's.

use crate::backend::AutopilotBackend;
use aerobat_bus::{Bus, EventLoop, Publisher, Subscriber, Wake};
use aerobat_messages::{
    AttitudeCommand, AutopilotState, AutopilotStatus, MocapPose, StateEstimate, AP_VALID_IMU_NEW,
    AP_VALID_VELOCITY, FAILSAFE_NONE, HEALTH_FAILSAFE, HEALTH_OK,
};
use aerobat_nodes::autopilot::{AttitudeSetpoint, AttitudeStream, SetpointKind, StackClock};
use aerobat_runtime::{monotonic_ns, Health, RuntimeError, HEALTH_PERIOD};
use std::time::Duration;

/// The bus ports of the attitude loop.
pub struct Ports {
    commands: Subscriber<AttitudeCommand>,
    estimates: Subscriber<StateEstimate>,
    mocap: Subscriber<MocapPose>,
    status: Publisher<AutopilotStatus>,
    state: Publisher<AutopilotState>,
}

impl Ports {
    /// Opens the ports on `bus`.
    pub fn open(bus: &Bus) -> Result<Self, RuntimeError> {
        Ok(Self {
            commands: bus.subscriber()?,
            estimates: bus.subscriber()?,
            mocap: bus.subscriber()?,
            status: bus.publisher()?,
            state: bus.publisher()?,
        })
    }
}

struct Shell<'a> {
    stream: AttitudeStream,
    backend: Box<dyn AutopilotBackend>,
    health: &'a mut Health,
    ports: &'a Ports,
    warnings: aerobat_runtime::Warnings,
    period_ns: u64,
    last_sent_ns: u64,
    last_kind: SetpointKind,
    v_z: Option<f64>,
    ap_v_z: Option<f64>,
    clock: StackClock,
    last_state_ns: u64,
}

/// The stack clock's window (local ns): offsets older than two are forgotten.
const CLOCK_WINDOW_NS: u64 = 500_000_000;

impl Shell<'_> {
    fn drain_inputs(&mut self, now: u64) {
        let ports = self.ports;
        let r = ports.commands.drain(|c| match self.stream.on_command(c, now) {
            Ok(()) => self.health.received(c.header.stamp_ns),
            Err(e) => {
                self.health.received_refused();
                self.warnings.warn(format_args!("attitude command refused: {e}"));
            }
        });
        if let Err(e) = r {
            self.health.error();
            self.warnings.warn(format_args!("attitude commands: {e}"));
        }
        let _ = ports.estimates.drain(|e| {
            if e.validate().is_ok() {
                self.clock.observe(e.header.stamp_ns, now);
                if e.is_usable() {
                    self.v_z = Some(e.vel[2]);
                }
            }
        });
        let _ = ports.mocap.drain(|m| {
            self.clock.observe(m.header.stamp_ns, now);
            self.backend.on_mocap(m);
        });
    }

    fn send(&mut self, now: u64) {
        let sp = self.stream.update(now, self.v_z.or(self.ap_v_z));
        self.last_sent_ns = now;
        match self.backend.send_attitude(&sp) {
            Ok(()) => self.health.published(),
            Err(e) => {
                self.health.error();
                self.warnings.warn(format_args!("{e}"));
            }
        }
        self.report_kind(&sp);
    }

    fn report_kind(&mut self, sp: &AttitudeSetpoint) {
        if sp.kind != self.last_kind {
            match sp.kind {
                SetpointKind::LevelDescent => {
                    tracing::warn!("attitude command stale: level-descent setpoints")
                }
                SetpointKind::Land => {
                    tracing::warn!("still no attitude command: asking the autopilot to land")
                }
                k => tracing::info!(kind = ?k, "setpoints"),
            }
            self.last_kind = sp.kind;
        }
        let status = if sp.failsafe == FAILSAFE_NONE {
            HEALTH_OK
        } else {
            HEALTH_FAILSAFE
        };
        self.health.set_status(status);
    }

    fn publish_telemetry(&mut self, now: u64) {
        let t = self.backend.telemetry();
        if t.released {
            self.stream.release();
            tracing::warn!("the autopilot took control away: not taking it back until the next take-off");
        }
        if let Some(mut s) = t.status {
            s.header.stamp_ns = self.clock.at(now).unwrap_or(0);
            if self.ports.status.publish(&s).is_err() {
                self.health.error();
            }
        }
        if let Some(mut s) = t.state {
            if s.valid & AP_VALID_VELOCITY != 0 {
                self.ap_v_z = Some(s.vel[2]);
            }
            let at = self.clock.at(s.receive_ns.min(now));
            if at.is_none() {
                // no stamp on the stack's clock yet: not an estimator's input
                s.valid &= !AP_VALID_IMU_NEW;
            }
            let at = at.unwrap_or(0);
            s.header.stamp_ns = at.max(self.last_state_ns + 1);
            self.last_state_ns = s.header.stamp_ns;
            if self.ports.state.publish(&s).is_err() {
                self.health.error();
            }
        }
    }

    fn turn(&mut self, wake: Wake) {
        let now = monotonic_ns();
        self.drain_inputs(now);
        let command = matches!(wake, Wake::Message(_));
        // the command went stale since the last setpoint: the failsafe setpoint goes out
        // on this tick, not up to a period later
        let turned_stale = self
            .stream
            .stale_after_ns()
            .is_some_and(|t| self.last_sent_ns <= t && now > t);
        // on each command at once; else on the stream's deadline (one period after the
        // last setpoint), so the stream never stops with the commands
        if command || turned_stale || now.saturating_sub(self.last_sent_ns) >= self.period_ns {
            self.send(now);
        }
        self.publish_telemetry(now);
        self.health.maybe_publish();
    }
}

/// Runs the attitude-level loop until SIGINT or SIGTERM.
pub fn run(
    stream: AttitudeStream,
    backend: Box<dyn AutopilotBackend>,
    ports: &Ports,
    health: &mut Health,
    bus: &Bus,
) -> Result<(), RuntimeError> {
    let rate = backend.capabilities().stream_rate_hz.max(100.0);
    let period = Duration::from_secs_f64(1.0 / rate);
    let waitset = bus.waitset()?;
    let mut lp = EventLoop::new(&waitset);
    lp.on_message(&ports.commands)?;
    // a quarter period: the deadline is met within 1/4 period of jitter from the grid
    let _tick = lp.every(period / 4)?;
    lp.set_max_wait(HEALTH_PERIOD.min(period))?;
    let mut shell = Shell {
        stream,
        backend,
        health,
        ports,
        warnings: aerobat_runtime::Warnings::default(),
        period_ns: period.as_nanos() as u64,
        last_sent_ns: 0,
        last_kind: SetpointKind::Idle,
        v_z: None,
        ap_v_z: None,
        clock: StackClock::new(CLOCK_WINDOW_NS),
        last_state_ns: 0,
    };
    let result = aerobat_runtime::serve(
        &lp,
        &mut shell,
        |s| &mut *s.health,
        |s, wake| {
            s.turn(wake);
            Ok(())
        },
    );
    tracing::info!(rejected = shell.stream.rejected_count(), "stopping");
    result
}
