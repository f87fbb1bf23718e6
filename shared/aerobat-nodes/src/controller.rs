//! The controller node: the 100 Hz outer loop (Sec. III, `aerobat_control::OuterLoop`)
//! flying the planner's trajectory on the estimator's state.
//!
//! * **Outer steps** fall on estimate stamps that are multiples of
//!   [`ControllerConfig::period_ms`] (lock-step); in real time
//!   ([`ControllerNode::with_realtime`]) on the first estimate of each new period. Every
//!   outer step gives exactly one [`AttitudeCommand`] stamped like the estimate.
//! * **Trajectories**: a received trajectory is the *next* one; it becomes active at the
//!   first outer step whose stamp is at or after its `start_ns`. The reference flown at
//!   stamp `t` is the active trajectory at `t - start_ns`, with the feed-forward terms
//!   (acceleration, jerk, snap, yaw rate and acceleration, sigma) taken
//!   [`ControllerConfig::feedforward_lead_s`] ahead, exactly as `aerobat_flight::simulate`
//!   does; past its end, its final sample as a hover.
//! * **Idle** (`ATTITUDE_MODE_IDLE`: the estimated attitude, zero rates and thrust) when
//!   there is no active trajectory, and after landing: past the end of a trajectory that
//!   ends on the ground, once the estimate is within `landed_height_m` of the ground and
//!   slower than `landed_speed_mps`, until a new trajectory becomes active. The outer
//!   loop's memory is reset when a trajectory becomes active from idle, and kept when
//!   one trajectory follows another in flight (the planner starts the new one at the old
//!   reference's state, so the switch is smooth).
//! * **Missions in lock-step** ([`ControllerNode::must_wait_for_plan`]): a mission request
//!   stamped `t` is pending until the planner's status for it arrives (and, for
//!   `PLAN_OK`, its trajectory); the shell must not step at or after `t + plan_delay`
//!   before that, so the switch happens at the same simulated time on every run.
//! * **Operator commands** ([`ControllerNode::on_vehicle_command`]): land and hold are
//!   pending like a mission request (the planner answers with a trajectory); a disarm is
//!   pending from its own stamp, and the planner's `PLAN_OK` for it drops the active and
//!   the next trajectory: idle from the next outer step.
//! * **Unusable estimate** (not `is_usable()`): idle when not flying; in flight the last
//!   command is repeated with the new stamp and `held = 1` (the bridge's estimate
//!   failsafe takes over). A refused outer-loop step does the same.

use crate::NodeError;
use aerobat_control::{OuterLoop, OuterState};
use aerobat_convert::prelude::*;
use aerobat_math::{FlatOutput, Quat};
use aerobat_messages::{
    AttitudeCommand, Header, MissionRequest, PlanStatus, StateEstimate, Trajectory, VehicleCommand,
    ATTITUDE_MODE_IDLE, COMMAND_DISARM, PLAN_PLANNING,
};
use aerobat_vehicle::VehicleConfig;
use serde::{Deserialize, Serialize};

/// `[controller]` of `config/stack.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControllerConfig {
    /// Outer-loop period, ms (10: 100 Hz, Sec. V). Outer steps fall on estimate stamps
    /// that are multiples of it.
    pub period_ms: u64,
    /// Feed-forward lead, s (see `aerobat_flight::SimOptions::feedforward_lead`).
    pub feedforward_lead_s: f64,
    /// At the end of a trajectory that ends on the ground, the controller goes idle once
    /// the estimate is this close to the ground, m.
    pub landed_height_m: f64,
    /// ... and slower than this, m/s.
    pub landed_speed_mps: f64,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            period_ms: 10,
            feedforward_lead_s: aerobat_vehicle::DEFAULT_FEEDFORWARD_LEAD,
            landed_height_m: 0.03,
            landed_speed_mps: 0.1,
        }
    }
}

impl ControllerConfig {
    /// Checks every field; the error names the dotted field.
    pub fn validate(&self) -> Result<(), (String, String)> {
        if !(1..=100).contains(&self.period_ms) {
            return Err((
                "controller.period_ms".into(),
                format!("must be in 1..=100 ms, got {}", self.period_ms),
            ));
        }
        if !(self.feedforward_lead_s >= 0.0 && self.feedforward_lead_s <= 0.1) {
            return Err((
                "controller.feedforward_lead_s".into(),
                format!("must be in [0, 0.1] s, got {}", self.feedforward_lead_s),
            ));
        }
        if !(self.landed_height_m > 0.0 && self.landed_height_m.is_finite()) {
            return Err(("controller.landed_height_m".into(), "must be > 0 m".into()));
        }
        if !(self.landed_speed_mps > 0.0 && self.landed_speed_mps.is_finite()) {
            return Err(("controller.landed_speed_mps".into(), "must be > 0 m/s".into()));
        }
        Ok(())
    }
}

/// Mission requests the controller tracks at once, count (a further one is refused).
pub const MAX_PENDING: usize = 8;
/// Longest outer-loop step, s: a longer gap between two outer steps (estimates missing)
/// integrates and differentiates over this.
pub const MAX_OUTER_DT_S: f64 = 0.1;

/// A trajectory the controller flies or will fly: the message's identification and the
/// planner's trajectory (serde, part of [`ControllerState`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// Stamp of the trajectory message, ns.
    pub stamp_ns: u64,
    /// Sequence number of the trajectory message.
    pub seq: u64,
    /// [`Trajectory::trajectory_id`].
    pub trajectory_id: u64,
    /// [`Trajectory::request_id`].
    pub request_id: u64,
    /// Stack time of trajectory time 0, ns.
    pub start_ns: u64,
    /// The trajectory (from `Trajectory::to_planner`).
    pub trajectory: aerobat_planner::Trajectory,
}

impl Plan {
    /// The message it came from (rebuilt: the same segments, header and ids).
    pub fn to_message(&self) -> Result<Trajectory, NodeError> {
        Ok(Trajectory::from_planner(
            Header::new(self.stamp_ns, self.seq),
            self.trajectory_id,
            self.request_id,
            self.start_ns,
            &self.trajectory,
        )?)
    }

    /// Length of the trajectory, s.
    pub fn duration(&self) -> f64 {
        self.trajectory.duration()
    }

    /// Trajectory time at stack time `stamp_ns`, s (negative before the start).
    fn time_at(&self, stamp_ns: u64) -> f64 {
        if stamp_ns >= self.start_ns {
            (stamp_ns - self.start_ns) as f64 * 1e-9
        } else {
            -((self.start_ns - stamp_ns) as f64 * 1e-9)
        }
    }

    /// The sample at trajectory time `t` (s); past the end the final sample as a hover
    /// ([`FlatOutput::along`], as `aerobat_flight::simulate`).
    fn sample_at(&self, t: f64) -> FlatOutput {
        FlatOutput::along(|t| self.trajectory.sample(t), self.duration(), t)
    }

    /// The reference the outer loop flies at trajectory time `t` (s): position, velocity
    /// and yaw at `t`, the feed-forward terms at `t + lead`.
    fn reference(&self, t: f64, lead: f64) -> FlatOutput {
        self.sample_at(t)
            .with_feedforward_of(&self.sample_at(t + lead.max(0.0)))
    }
}

/// A mission request waiting for the planner's answer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct PendingPlan {
    /// [`MissionRequest::request_id`].
    pub request_id: u64,
    /// When its trajectory is to start: the request's stamp plus the plan delay, ns.
    pub start_ns: u64,
    /// The planner said `PLAN_OK` for it: only its trajectory is still missing.
    pub status_ok: bool,
    /// A disarm command ([`COMMAND_DISARM`]): `PLAN_OK` for it means idle now, and no
    /// trajectory comes.
    #[serde(default)]
    pub disarm: bool,
}

/// What a lock-step shell must wait for before the outer step at a stamp
/// ([`ControllerNode::plan_wait`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlanWait {
    /// The planner's status for this request (a `PlanStatus` with this `request_id`).
    Status(u64),
    /// The trajectory answering this request (its status said `PLAN_OK`).
    Trajectory(u64),
}

impl PlanWait {
    /// The request waited for.
    pub fn request_id(&self) -> u64 {
        match *self {
            PlanWait::Status(id) | PlanWait::Trajectory(id) => id,
        }
    }
}

/// How a plan status was taken ([`ControllerNode::on_plan_status`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlanResolution {
    /// `PLAN_PLANNING`: not an answer yet.
    Planning,
    /// `PLAN_OK`: its trajectory is coming (or came).
    Ok,
    /// Infeasible, invalid or failed: the controller keeps flying what it flies (the
    /// shell logs the reason).
    Refused,
    /// For a request the controller does not track (answered already, or never seen).
    Unknown,
}

/// Counters of the node (also in its saved state).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ControllerStats {
    /// Outer steps taken (commands output), count.
    pub steps: u64,
    /// Outer steps with an unusable estimate while flying (last command repeated), count.
    pub unusable_estimates: u64,
    /// Outer steps whose outer-loop update was refused (last command repeated), count.
    pub failed_steps: u64,
    /// Trajectories that became active, count.
    pub activations: u64,
    /// Landings detected, count.
    pub landings: u64,
    /// Plans given up ([`ControllerNode::give_up_plan`]), count.
    pub plans_given_up: u64,
    /// Disarm commands done, count.
    #[serde(default)]
    pub disarms: u64,
}

/// Everything the controller node remembers, for [`ControllerNode::restore`] (serde):
/// the outer loop's memory and the node's own, which the node holds as it is.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ControllerState {
    /// The outer loop's memory.
    pub outer: OuterState,
    /// The node's memory beside the outer loop.
    pub flight: FlightMemory,
}

/// What the controller node remembers beside its outer loop: plans, requests, the
/// step clock and counters.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FlightMemory {
    /// The trajectory flown (or flown last, when landed).
    pub active: Option<Plan>,
    /// The trajectory received that has not started yet.
    pub next: Option<Plan>,
    /// Requests waiting for the planner, oldest first.
    pub pending: Vec<PendingPlan>,
    /// Idle after a detected landing.
    pub landed: bool,
    /// Index of the last period stepped (`stamp / period`).
    pub last_period: Option<u64>,
    /// Stamp of the last successful outer-loop update, ns (the next `dt`); `None`: the
    /// next step uses the nominal period.
    pub last_update_ns: Option<u64>,
    /// The last command flown (mode fly), repeated when the estimate is unusable.
    pub last_fly: Option<aerobat_control::AttitudeCommand>,
    /// Sequence number of the next command.
    pub seq: u64,
    /// Counters.
    pub stats: ControllerStats,
}

/// The position-loop controller as a pure state machine (see the module docs).
#[derive(Clone, Debug)]
pub struct ControllerNode {
    cfg: ControllerConfig,
    period_ns: u64,
    plan_delay_ns: u64,
    realtime: bool,
    outer: OuterLoop,
    mem: FlightMemory,
}

impl ControllerNode {
    /// A controller for `vehicle` (its `[vehicle]` parameters and `[control.position]`
    /// gains) with `cfg`. `plan_delay_s` (s, `planner.plan_delay_s`): a trajectory
    /// answering a request stamped `t` starts at `t + plan_delay_s`. `start_mission`:
    /// the planner plans the stack's start mission as request 0 stamped 0, so request 0
    /// is pending from the start (its trajectory starts at `plan_delay_s`). Lock-step
    /// outer steps (exact multiples of the period); see [`ControllerNode::with_realtime`].
    pub fn new(
        vehicle: &VehicleConfig,
        cfg: &ControllerConfig,
        plan_delay_s: f64,
        start_mission: bool,
    ) -> Result<Self, NodeError> {
        cfg.validate()
            .map_err(|(field, reason)| NodeError::config(field, reason))?;
        if !(0.0..=10.0).contains(&plan_delay_s) {
            return Err(NodeError::config(
                "planner.plan_delay_s",
                format!("must be in [0, 10] s, got {plan_delay_s}"),
            ));
        }
        let outer = OuterLoop::new(&vehicle.vehicle, &vehicle.control.position)
            .map_err(|e| NodeError::config("stack.vehicle", e.to_string()))?;
        let plan_delay_ns = aerobat_messages::s_to_ns(plan_delay_s);
        let mut pending = Vec::with_capacity(MAX_PENDING);
        if start_mission {
            pending.push(PendingPlan {
                request_id: 0,
                start_ns: plan_delay_ns,
                status_ok: false,
                disarm: false,
            });
        }
        Ok(Self {
            period_ns: cfg.period_ms * 1_000_000,
            cfg: cfg.clone(),
            plan_delay_ns,
            realtime: false,
            outer,
            mem: FlightMemory {
                pending,
                ..FlightMemory::default()
            },
        })
    }

    /// Real-time outer steps: on the first estimate of each new period (wall-clock
    /// stamps are never exact multiples) instead of on exact multiples.
    pub fn with_realtime(mut self, realtime: bool) -> Self {
        self.realtime = realtime;
        self
    }

    /// The configuration.
    pub fn config(&self) -> &ControllerConfig {
        &self.cfg
    }

    /// The counters.
    pub fn stats(&self) -> ControllerStats {
        self.mem.stats
    }

    /// The trajectory flown (or flown last, when landed).
    pub fn active(&self) -> Option<&Plan> {
        self.mem.active.as_ref()
    }

    /// The trajectory waiting for its start.
    pub fn next(&self) -> Option<&Plan> {
        self.mem.next.as_ref()
    }

    /// Requests waiting for the planner, oldest first.
    pub fn pending(&self) -> &[PendingPlan] {
        &self.mem.pending
    }

    /// True while a trajectory is active and no landing was detected since.
    pub fn is_flying(&self) -> bool {
        self.mem.active.is_some() && !self.mem.landed
    }

    /// Remembers a mission request: its trajectory is expected at `stamp + plan_delay`.
    /// Refused when `validate()` fails, or when [`MAX_PENDING`] requests are already
    /// waiting. A request id already pending is updated.
    pub fn on_mission_request(&mut self, r: &MissionRequest) -> Result<(), NodeError> {
        r.validate()?;
        self.track(PendingPlan {
            request_id: r.request_id,
            start_ns: r.header.stamp_ns.saturating_add(self.plan_delay_ns),
            status_ok: false,
            disarm: false,
        })
    }

    /// Remembers an operator's command: land and hold are answered like a mission (a
    /// trajectory at `stamp + plan_delay`), a disarm by its status alone, waited for from
    /// its stamp. Refused like [`ControllerNode::on_mission_request`].
    pub fn on_vehicle_command(&mut self, c: &VehicleCommand) -> Result<(), NodeError> {
        c.validate()?;
        let disarm = c.command == COMMAND_DISARM;
        let delay = if disarm { 0 } else { self.plan_delay_ns };
        self.track(PendingPlan {
            request_id: c.request_id,
            start_ns: c.header.stamp_ns.saturating_add(delay),
            status_ok: false,
            disarm,
        })
    }

    fn track(&mut self, p: PendingPlan) -> Result<(), NodeError> {
        if let Some(old) = self.mem.pending.iter_mut().find(|q| q.request_id == p.request_id) {
            *old = p;
            return Ok(());
        }
        if self.mem.pending.len() == MAX_PENDING {
            return Err(NodeError::Input(format!(
                "request {}: {MAX_PENDING} requests already wait for the planner",
                p.request_id
            )));
        }
        self.mem.pending.push(p);
        Ok(())
    }

    /// Resolves a pending request with the planner's answer: `PLAN_OK` leaves only its
    /// trajectory to wait for (resolved at once when it came already); any other final
    /// status resolves it (the controller keeps flying what it flies). Earlier requests
    /// still pending (their answers lost, e.g. to a restart) are resolved with it: the
    /// planner answers in order. A status for a request not tracked gives
    /// [`PlanResolution::Unknown`]. Refused when `validate()` fails.
    pub fn on_plan_status(&mut self, s: &PlanStatus) -> Result<PlanResolution, NodeError> {
        s.validate()?;
        if s.status == PLAN_PLANNING {
            return Ok(PlanResolution::Planning);
        }
        let ok = s.status == aerobat_messages::PLAN_OK;
        let tracked = self
            .mem
            .pending
            .iter()
            .find(|p| p.request_id == s.request_id)
            .copied();
        self.resolve_earlier(s.request_id, None);
        let Some(tracked) = tracked else {
            return Ok(PlanResolution::Unknown);
        };
        if tracked.disarm {
            self.mem.pending.retain(|p| p.request_id != s.request_id);
            if !ok {
                return Ok(PlanResolution::Refused);
            }
            // idle from the next outer step: nothing to fly, nothing coming
            self.mem.active = None;
            self.mem.next = None;
            self.mem.landed = false;
            self.mem.last_fly = None;
            self.mem.stats.disarms += 1;
            return Ok(PlanResolution::Ok);
        }
        let arrived = [&self.mem.next, &self.mem.active]
            .into_iter()
            .flatten()
            .any(|p| p.request_id == s.request_id && p.trajectory_id == s.trajectory_id);
        if ok && !arrived {
            if let Some(p) = self.mem.pending.iter_mut().find(|p| p.request_id == s.request_id) {
                p.status_ok = true;
            }
        } else {
            self.mem.pending.retain(|p| p.request_id != s.request_id);
        }
        Ok(if ok {
            PlanResolution::Ok
        } else {
            PlanResolution::Refused
        })
    }

    /// An answer to request `id` (whose trajectory starts at `start_ns`, when known)
    /// came: the requests before it were answered before it (the planner answers in
    /// order; their answers were lost, e.g. to a restart): those pending with an earlier
    /// start, and the start mission (request 0) for any other request.
    fn resolve_earlier(&mut self, id: u64, start_ns: Option<u64>) {
        let start = self
            .mem
            .pending
            .iter()
            .find(|p| p.request_id == id)
            .map(|p| p.start_ns)
            .or(start_ns);
        self.mem.pending.retain(|p| {
            p.request_id == id || (start.is_none_or(|s| p.start_ns > s) && !(p.request_id == 0 && id != 0))
        });
    }

    /// A new trajectory (validated and converted with `to_planner`): it becomes the next
    /// one and is flown from the first outer step at or after its `start_ns`. It resolves
    /// the request it answers and any earlier one still pending. The trajectory already
    /// active, received again (history on a reconnect), is ignored.
    pub fn on_trajectory(&mut self, t: &Trajectory) -> Result<(), NodeError> {
        let trajectory = t.to_planner()?;
        self.resolve_earlier(t.request_id, Some(t.start_ns));
        self.mem.pending.retain(|p| p.request_id != t.request_id);
        if self
            .mem
            .active
            .as_ref()
            .is_some_and(|a| a.trajectory_id == t.trajectory_id && a.start_ns == t.start_ns)
        {
            return Ok(());
        }
        self.mem.next = Some(Plan {
            stamp_ns: t.header.stamp_ns,
            seq: t.header.seq,
            trajectory_id: t.trajectory_id,
            request_id: t.request_id,
            start_ns: t.start_ns,
            trajectory,
        });
        Ok(())
    }

    /// Lock-step: what the shell must have before the outer step at `stamp_ns` (ns): the
    /// status, or the trajectory, of the earliest pending request whose trajectory is to
    /// start at or before the stamp. `None`: step.
    pub fn plan_wait(&self, stamp_ns: u64) -> Option<PlanWait> {
        self.mem
            .pending
            .iter()
            .filter(|p| p.start_ns <= stamp_ns)
            .min_by_key(|p| p.start_ns)
            .map(|p| {
                if p.status_ok {
                    PlanWait::Trajectory(p.request_id)
                } else {
                    PlanWait::Status(p.request_id)
                }
            })
    }

    /// Lock-step: the request whose answer the shell must wait for before calling
    /// [`ControllerNode::on_estimate`] with an outer-step stamp `stamp_ns` (ns); see
    /// [`ControllerNode::plan_wait`].
    pub fn must_wait_for_plan(&self, stamp_ns: u64) -> Option<u64> {
        self.plan_wait(stamp_ns).map(|w| w.request_id())
    }

    /// Stops waiting for request `request_id` (the shell's wait timed out): the
    /// controller flies on with what it has; a trajectory that still comes is taken.
    /// Returns whether it was pending.
    pub fn give_up_plan(&mut self, request_id: u64) -> bool {
        let n = self.mem.pending.len();
        self.mem.pending.retain(|p| p.request_id != request_id);
        let given_up = self.mem.pending.len() != n;
        if given_up {
            self.mem.stats.plans_given_up += 1;
        }
        given_up
    }

    /// True when an estimate stamped `stamp_ns` (ns) gets an outer step: lock-step, the
    /// stamp is a multiple of the period; real time, it is in a later period than the
    /// last step. Never twice in one period.
    pub fn is_outer_step(&self, stamp_ns: u64) -> bool {
        let idx = stamp_ns / self.period_ns;
        let new_period = self.mem.last_period.is_none_or(|l| idx > l);
        new_period && (self.realtime || stamp_ns.is_multiple_of(self.period_ns))
    }

    /// The plan flown at `stamp_ns`: the next one once its start is reached, else the
    /// active one.
    fn plan_at(&self, stamp_ns: u64) -> Option<&Plan> {
        match &self.mem.next {
            Some(n) if n.start_ns <= stamp_ns => Some(n),
            _ => self.mem.active.as_ref().filter(|a| a.start_ns <= stamp_ns),
        }
    }

    /// The reference sample flown at stamp `stamp_ns` (ns): position, velocity and yaw of
    /// the trajectory at `stamp - start_ns`, the feed-forward terms `feedforward_lead_s`
    /// later, past the end its final sample as a hover; `t` is the trajectory time, s.
    /// From the trajectory that is (or, received, would be) active at that stamp; `None`
    /// before any trajectory starts. (After a landing it is still the final hover.)
    pub fn reference_at(&self, stamp_ns: u64) -> Option<FlatOutput> {
        self.plan_at(stamp_ns)
            .map(|p| p.reference(p.time_at(stamp_ns), self.cfg.feedforward_lead_s))
    }

    fn idle(&mut self, stamp_ns: u64, e: &StateEstimate) -> AttitudeCommand {
        let q = if e.is_usable() {
            Quat::from_array(e.q).normalized()
        } else {
            Quat::IDENTITY
        };
        self.mem.last_fly = None;
        self.command(AttitudeCommand {
            header: Header::new(stamp_ns, 0),
            q_d: q.to_array(),
            omega_d: [0.0; 3],
            f_total: 0.0,
            sigma: 1.0,
            held: 0,
            mode: ATTITUDE_MODE_IDLE,
            pad: [0; 6],
        })
    }

    /// Sets the sequence number and counts the step.
    fn command(&mut self, mut c: AttitudeCommand) -> AttitudeCommand {
        c.header.seq = self.mem.seq;
        self.mem.seq += 1;
        self.mem.stats.steps += 1;
        c
    }

    /// The last command flown again, stamped `stamp_ns`, `held = 1`; idle when there is
    /// none.
    fn repeat(&mut self, stamp_ns: u64, e: &StateEstimate) -> AttitudeCommand {
        match self.mem.last_fly {
            Some(c) => {
                let mut m = AttitudeCommand::from_control(Header::new(stamp_ns, 0), &c);
                m.held = 1;
                self.command(m)
            }
            None => self.idle(stamp_ns, e),
        }
    }

    /// One state estimate. `None` unless its stamp is an outer step
    /// ([`ControllerNode::is_outer_step`]); then one command stamped like the estimate:
    /// idle when there is nothing to fly or after a landing, else the outer loop
    /// (Eqs. 6-19) on the reference of [`ControllerNode::reference_at`] with `dt` from the
    /// stamps (the first step after idle: the nominal period; at most
    /// [`MAX_OUTER_DT_S`]). Refused, the node keeping its state, when `validate()` fails.
    pub fn on_estimate(&mut self, e: &StateEstimate) -> Result<Option<AttitudeCommand>, NodeError> {
        e.validate()?;
        let stamp = e.header.stamp_ns;
        if !self.is_outer_step(stamp) {
            return Ok(None);
        }
        self.mem.last_period = Some(stamp / self.period_ns);
        // a trajectory due now becomes active
        if self.mem.next.as_ref().is_some_and(|n| n.start_ns <= stamp) {
            if !self.is_flying() {
                self.outer.reset();
                self.mem.last_update_ns = None;
                self.mem.last_fly = None;
            }
            self.mem.active = self.mem.next.take();
            self.mem.landed = false;
            self.mem.stats.activations += 1;
        }
        let Some(plan) = self.mem.active.as_ref().filter(|_| !self.mem.landed) else {
            return Ok(Some(self.idle(stamp, e)));
        };
        if !e.is_usable() {
            if self.mem.last_fly.is_none() {
                return Ok(Some(self.idle(stamp, e)));
            }
            self.mem.stats.unusable_estimates += 1;
            return Ok(Some(self.repeat(stamp, e)));
        }
        let t = plan.time_at(stamp);
        let duration = plan.duration();
        if t > duration {
            let end = plan.trajectory.sample(duration);
            let speed = aerobat_messages::vec3(&e.vel).norm();
            if end.pos.z <= self.cfg.landed_height_m
                && e.pos[2].abs() <= self.cfg.landed_height_m
                && speed < self.cfg.landed_speed_mps
            {
                self.mem.landed = true;
                self.mem.stats.landings += 1;
                return Ok(Some(self.idle(stamp, e)));
            }
        }
        let r = plan.reference(t, self.cfg.feedforward_lead_s);
        let dt = match self.mem.last_update_ns {
            Some(prev) if stamp > prev => ((stamp - prev) as f64 * 1e-9).min(MAX_OUTER_DT_S),
            _ => self.period_ns as f64 * 1e-9,
        };
        match self.outer.update(&e.to_control_state(), &r, dt) {
            Ok(c) => {
                self.mem.last_update_ns = Some(stamp);
                self.mem.last_fly = Some(c);
                let m = AttitudeCommand::from_control(Header::new(stamp, 0), &c);
                if m.validate().is_err() {
                    // cannot happen (the loop checks its outputs); never publish it
                    self.mem.stats.failed_steps += 1;
                    return Ok(Some(self.repeat(stamp, e)));
                }
                Ok(Some(self.command(m)))
            }
            Err(_) => {
                self.mem.stats.failed_steps += 1;
                Ok(Some(self.repeat(stamp, e)))
            }
        }
    }

    /// A snapshot of everything the node remembers (allocates).
    pub fn state(&self) -> ControllerState {
        ControllerState {
            outer: self.outer.state(),
            flight: self.mem.clone(),
        }
    }

    /// Continues from a snapshot of [`ControllerNode::state`] (of a node with the same
    /// vehicle and configuration): the next outputs are bit for bit those the original
    /// node would have given. Refused, leaving the node untouched, when the outer loop
    /// refuses its memory, a trajectory is invalid, or more than [`MAX_PENDING`] requests
    /// are pending.
    pub fn restore(&mut self, s: &ControllerState) -> Result<(), NodeError> {
        let bad = |why: String| NodeError::Input(format!("controller state: {why}"));
        let m = &s.flight;
        for (name, p) in [("active", &m.active), ("next", &m.next)] {
            if let Some(p) = p {
                p.to_message()
                    .map_err(|e| bad(format!("{name} trajectory: {e}")))?;
            }
        }
        if m.pending.len() > MAX_PENDING {
            return Err(bad(format!(
                "{} pending requests, at most {MAX_PENDING}",
                m.pending.len()
            )));
        }
        if let Some(c) = &m.last_fly {
            AttitudeCommand::from_control(Header::default(), c)
                .validate()
                .map_err(|e| bad(format!("last command: {e}")))?;
        }
        self.outer.restore(&s.outer).map_err(|e| bad(e.to_string()))?;
        self.mem = m.clone();
        // room for MAX_PENDING requests, as a new node has: none allocates on arrival
        let room = MAX_PENDING.saturating_sub(self.mem.pending.len());
        self.mem.pending.reserve_exact(room);
        Ok(())
    }
}

/// Serialises as [`ControllerState`], borrowing the node's memory (no `serde(flatten)`
/// anywhere here: checkpoints are postcard, which has no maps of unknown length).
#[derive(Serialize)]
struct ControllerView<'a> {
    outer: OuterState,
    flight: &'a FlightMemory,
}

impl crate::Checkpointed for ControllerNode {
    fn checkpoint(&self) -> impl Serialize + '_ {
        ControllerView {
            outer: self.outer.state(),
            flight: &self.mem,
        }
    }

    fn resume(&mut self, state: ControllerState) -> Result<(), NodeError> {
        self.restore(&state)
    }
}
