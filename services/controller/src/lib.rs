//! The controller service: the 100 Hz position loop
//! (`aerobat_nodes::controller::ControllerNode`, step 3 of the step protocol in
//! `aerobat_nodes`). State estimates, trajectories, plan statuses, mission requests and
//! operator commands in; one attitude command per outer step out.
//!
//! It wakes once per outer period: the estimator notifies
//! [`aerobat_messages::ESTIMATE_PERIOD_EVENT`] with the first estimate of each period,
//! and the controller's estimate subscriber listens on that event instead of the topic's
//! own (1 kHz) one, so the nine estimates in ten that get no outer step cost it no
//! wake-up. On each wake-up it drains mission requests, operator commands, trajectories
//! and plan statuses first, then the estimates queued since. In lock-step, before an outer step at or after a pending
//! request's start, it waits (at most `lockstep.plan_timeout_ms` of wall time) for the
//! planner's status for it (and, with `PLAN_OK`, its trajectory), so that the switch
//! happens at the same simulated time on every run. The trajectory and plan-status topics
//! keep a history of 1, delivered by their publisher: a restarted controller gets the
//! current plan on its first drains.
use aerobat_bus::{EventLoop, Subscriber, Wake};
use aerobat_messages::{
    AttitudeCommand, MissionRequest, PlanStatus, StateEstimate, Trajectory, VehicleCommand, HEALTH_DEGRADED,
    HEALTH_OK, PLAN_PLANNING,
};
use aerobat_nodes::controller::{ControllerNode, PlanResolution, PlanWait};
use aerobat_nodes::Node;
use aerobat_runtime::{wait_for, Health, RuntimeError, ServiceArgs};
use std::time::Duration;

/// The node and health of the service, with the handlers of each input.
struct Shell {
    node: ControllerNode,
    health: Health,
    /// The node's checkpoint, saved after every input that changed it.
    warm: aerobat_runtime::checkpoint::Warm,
}

impl Shell {
    fn request(&mut self, r: &MissionRequest) {
        self.remember(r.into(), r.request_id, "mission request");
    }

    fn command(&mut self, c: &VehicleCommand) {
        self.remember(c.into(), c.request_id, c.name());
    }

    /// A request (mission or operator's command) the node tracks until it is answered.
    fn remember(&mut self, m: aerobat_messages::Message<'_>, id: u64, what: &str) {
        let stamp = m.header().stamp_ns;
        self.health.received(stamp);
        let r0 = self.node.on_message(m, &mut |_| {});
        self.warm.save(stamp, &self.node);
        match r0 {
            Ok(()) => tracing::info!(request = id, "{what}"),
            Err(e) => {
                self.health.rejected();
                tracing::warn!("{what} refused: {e}");
            }
        }
    }

    fn trajectory(&mut self, t: &Trajectory) {
        self.health.received(t.header.stamp_ns);
        let r = self.node.on_message(t.into(), &mut |_| {});
        self.warm.save(t.header.stamp_ns, &self.node);
        match r {
            Ok(()) => tracing::debug!(trajectory = t.trajectory_id, start_ns = t.start_ns, "trajectory"),
            Err(e) => {
                self.health.rejected();
                tracing::warn!("trajectory refused: {e}");
            }
        }
    }

    fn status(&mut self, s: &PlanStatus) {
        self.health.received(s.header.stamp_ns);
        let r = self.node.on_plan_status(s);
        self.warm.save(s.header.stamp_ns, &self.node);
        match r {
            Ok(PlanResolution::Refused) => tracing::warn!(
                request = s.request_id,
                status = s.status,
                "plan refused, flying on with the current plan: {}",
                s.reason()
            ),
            Ok(PlanResolution::Ok) => {
                tracing::info!(request = s.request_id, trajectory = s.trajectory_id, "planned")
            }
            Ok(_) => {}
            Err(e) => {
                self.health.rejected();
                tracing::warn!("plan status refused: {e}");
            }
        }
    }
}

/// Runs the service until SIGINT or SIGTERM (mid-flight with `AEROBAT_RESTORE`; a
/// restart resumes the node from its checkpoint, saved after each input that changed it).
pub fn run(args: &ServiceArgs) -> Result<(), RuntimeError> {
    let mut service = aerobat_runtime::start("controller", args)?;
    let lockstep = service.lockstep();
    let cfg = service.config().clone();
    let plan_timeout = Duration::from_millis(cfg.lockstep.plan_timeout_ms);
    let mut node = ControllerNode::from_stack(&service.stack).map_err(|source| RuntimeError::Node {
        service: "controller",
        source,
    })?;
    aerobat_runtime::restore_saved_state("controller", |snap| {
        snap.controller.as_ref().map(|st| node.restore(st))
    })?;
    let (warm, _) = aerobat_runtime::checkpoint::Warm::start("controller", service.bus.prefix(), &mut node);
    let bus = &service.bus;
    // woken once per outer period by the estimator (ESTIMATE_PERIOD_EVENT), it drains
    // the estimates queued since: no wake-up for the 9 in 10 that get no outer step
    let estimates = bus.subscriber_woken_by::<StateEstimate>(aerobat_messages::ESTIMATE_PERIOD_EVENT)?;
    let trajectories = bus.subscriber::<Trajectory>()?;
    let statuses = bus.subscriber::<PlanStatus>()?;
    let requests = bus.subscriber::<MissionRequest>()?;
    let commands = bus.subscriber::<VehicleCommand>()?;
    let out = bus.publisher::<AttitudeCommand>()?;
    let waitset = bus.waitset()?;
    let mut lp = EventLoop::new(&waitset);
    let on_estimate = lp.on_message(&estimates)?;
    // the health timer doubles as a fallback: estimates whose wake-up came late (or,
    // rarely, never) are handled within 20 ms anyway (outputs depend only on stamps)
    let tick = lp.every(Duration::from_millis(20))?;
    service.ready();
    let aerobat_runtime::Service {
        bus: _bus, health, ..
    } = service;
    let mut sh = Shell { node, health, warm };

    let drain_plans = |sh: &mut Shell| -> Result<(), RuntimeError> {
        requests.drain(|r| sh.request(r))?;
        commands.drain(|c| sh.command(c))?;
        trajectories.drain(|t| sh.trajectory(t))?;
        statuses.drain(|s| sh.status(s))?;
        Ok(())
    };
    // Lock-step: wait until the plan due at `stamp` is known.
    let wait_plan = |sh: &mut Shell, stamp: u64| -> Result<(), RuntimeError> {
        while let Some(w) = sh.node.plan_wait(stamp) {
            let got = match w {
                PlanWait::Status(id) => {
                    let got = wait_for(&statuses, plan_timeout, |s: &PlanStatus| {
                        sh.status(s);
                        (s.request_id == id && s.status != PLAN_PLANNING).then_some(s.status)
                    })?;
                    trajectories.drain(|t| sh.trajectory(t))?;
                    got.map(|_| ())
                }
                PlanWait::Trajectory(id) => wait(&trajectories, plan_timeout, |t| {
                    sh.trajectory(t);
                    t.request_id == id
                })?,
            };
            if got.is_none() {
                sh.health.error();
                tracing::error!(
                    request = w.request_id(),
                    timeout_ms = plan_timeout.as_millis() as u64,
                    "no answer from the planner for the mission due now: flying on without it"
                );
                sh.node.give_up_plan(w.request_id());
            }
        }
        Ok(())
    };
    drain_plans(&mut sh)?;

    let step = |sh: &mut Shell| -> Result<(), RuntimeError> {
        drain_plans(sh)?;
        let mut result = Ok(());
        estimates.drain(|e| {
            if result.is_err() {
                sh.health.received(e.header.stamp_ns);
                return;
            }
            let stamp = e.header.stamp_ns;
            if lockstep && sh.node.is_outer_step(stamp) {
                result = wait_plan(sh, stamp);
            }
            let before = sh.node.stats();
            let stepped = aerobat_nodes::answer::<_, AttitudeCommand>(&mut sh.node, e.into());
            match &stepped {
                Ok(_) => sh.health.received(stamp),
                Err(_) => sh.health.received_refused(),
            }
            match stepped {
                Ok(Some(cmd)) => {
                    sh.warm.save(stamp, &sh.node);
                    let after = sh.node.stats();
                    let degraded = after.unusable_estimates > before.unusable_estimates
                        || after.failed_steps > before.failed_steps;
                    sh.health
                        .set_status(if degraded { HEALTH_DEGRADED } else { HEALTH_OK });
                    match out.publish(&cmd) {
                        Ok(_) => sh.health.published(),
                        Err(e) => {
                            sh.health.error();
                            aerobat_runtime::log_sparse(
                                sh.health.current().errors,
                                "publishing the command failed",
                                &e,
                            );
                        }
                    }
                }
                Ok(None) => {}
                Err(err) => {
                    aerobat_runtime::log_sparse(sh.health.current().rejected, "estimate refused", &err);
                }
            }
        })?;
        result
    };

    let result = aerobat_runtime::serve(
        &lp,
        &mut sh,
        |sh| &mut sh.health,
        |sh, wake| match wake {
            Wake::Message(t) if t == on_estimate => step(sh),
            // plans may arrive while no estimate flows (the sim is not running yet)
            Wake::Tick(t) if t == tick => drain_plans(sh).and_then(|()| step(sh)),
            _ => Ok(()),
        },
    );
    tracing::info!(stats = ?sh.node.stats(), "controller stopped");
    result
}

/// [`wait_for`] with a predicate: `Some(())` once `f` said true.
fn wait<T: aerobat_messages::BusMessage>(
    sub: &Subscriber<T>,
    timeout: Duration,
    mut f: impl FnMut(&T) -> bool,
) -> Result<Option<()>, RuntimeError> {
    Ok(wait_for(sub, timeout, |m| f(m).then_some(()))?)
}
