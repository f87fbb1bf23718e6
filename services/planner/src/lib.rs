//! The planner service: a thin shell around [`aerobat_nodes::planner::PlannerNode`].
//!
//! At start it plans the stack config's start mission (request 0 stamped 0) when there is
//! one, then plans every [`MissionRequest`] and answers every operator's
//! [`VehicleCommand`] it receives, in stamp order. Each answer is published as the
//! trajectory first (only with `PLAN_OK`), then the plan status; both topics keep a
//! history of 1 and a 100 ms timer updates their connections, so a controller that
//! starts late or restarts gets the newest plan. Planning takes milliseconds to tens of
//! milliseconds, well within `planner.plan_delay_s`.

use aerobat_bus::{EventLoop, Publisher, Wake};
use aerobat_messages::{MissionRequest, PlanStatus, Trajectory, VehicleCommand, HEALTH_OK, PLAN_OK};
use aerobat_nodes::planner::{PlanOutput, PlannerNode};
use aerobat_nodes::Node;
use aerobat_runtime::{Health, RuntimeError, ServiceArgs};
use std::time::{Duration, Instant};

/// Period of the timer that hands the latched plan to late subscribers and publishes
/// health.
const HEARTBEAT: Duration = Duration::from_millis(100);

/// Runs the service until SIGINT or SIGTERM (mid-flight with `AEROBAT_RESTORE`: restored,
/// without planning the start mission; a restart resumes from its checkpoint, saved after
/// every answer, the same way).
pub fn run(args: &ServiceArgs) -> Result<(), RuntimeError> {
    let mut service = aerobat_runtime::start("planner", args)?;
    let stack = &service.stack;
    let mut node = PlannerNode::from_stack(stack).map_err(|source| RuntimeError::Node {
        service: "planner",
        source,
    })?;
    // restored mid-flight: the start mission was answered before the saved state
    let restored = aerobat_runtime::restore_saved_state("planner", |snap| {
        snap.planner.clone().map(|st| node.restore(st))
    })?;
    // a restart resumes the flight it planned (its checkpoint): the start mission, if
    // any, was answered by the process it replaces
    let (mut warm, resumed) =
        aerobat_runtime::checkpoint::Warm::start("planner", service.bus.prefix(), &mut node);
    let initial = match &stack.mission {
        Some(_) if restored || resumed.is_some() => None,
        Some(m) => Some(
            PlannerNode::initial_request(m).map_err(|source| RuntimeError::Node {
                service: "planner",
                source,
            })?,
        ),
        None => None,
    };
    let trajectories = service.bus.publisher::<Trajectory>()?;
    let statuses = service.bus.publisher::<PlanStatus>()?;
    let requests = service.bus.subscriber::<MissionRequest>()?;
    let commands = service.bus.subscriber::<VehicleCommand>()?;
    let health = &mut service.health;
    // A restarted planner must not plan the start mission again (its trajectory would
    // start in the past): if estimates are flowing, the stack is already flying it. Up
    // to 100 ms of wall time for one (a fresh stack has none: its planner starts before
    // the estimator), over at the first one past t = 0 (a restart in flight).
    let flying = initial.is_some() && {
        let estimates = service
            .bus
            .polled_subscriber::<aerobat_messages::StateEstimate>()?;
        let t0 = std::time::Instant::now();
        let mut flying = false;
        while !flying && t0.elapsed() < std::time::Duration::from_millis(100) {
            if !service.bus.wait(std::time::Duration::from_millis(2)) {
                break;
            }
            flying = estimates.latest()?.is_some_and(|e| e.header.stamp_ns > 0);
        }
        flying
    };
    match initial {
        Some(_) if flying => {
            tracing::info!("the stack is already flying: the start mission is not planned again")
        }
        Some(req) => answer(
            &mut node,
            &mut warm,
            Input::Mission(&req),
            &trajectories,
            &statuses,
            health,
        ),
        None => {}
    }
    health.set_status(HEALTH_OK);
    health.publish_now();

    let waitset = service.bus.waitset()?;
    let mut lp = EventLoop::new(&waitset);
    let on_request = lp.on_message(&requests)?;
    let on_command = lp.on_message(&commands)?;
    let tick = lp.every(HEARTBEAT)?;
    aerobat_runtime::serve(
        &lp,
        health,
        |h| h,
        |health, wake| {
            match wake {
                Wake::Message(t) if t == on_request || t == on_command => {
                    let mut missions = Vec::new();
                    let mut cmds = Vec::new();
                    if requests.drain(|r| missions.push(*r)).is_err()
                        || commands.drain(|c| cmds.push(*c)).is_err()
                    {
                        health.error();
                    }
                    // answered in the order they were sent (the controller expects it)
                    let mut batch: Vec<Input> = missions.iter().map(Input::Mission).collect();
                    batch.extend(cmds.iter().map(Input::Command));
                    batch.sort_by_key(|i| i.stamp());
                    for input in batch {
                        answer(&mut node, &mut warm, input, &trajectories, &statuses, health);
                    }
                }
                Wake::Tick(t) if t == tick => {
                    for r in [trajectories.update_connections(), statuses.update_connections()] {
                        if r.is_err() {
                            health.error();
                        }
                    }
                }
                _ => {}
            }
            Ok(())
        },
    )?;
    tracing::info!("stopping");
    Ok(())
}

/// What the planner answers.
#[derive(Clone, Copy)]
enum Input<'a> {
    Mission(&'a MissionRequest),
    Command(&'a VehicleCommand),
}

impl Input<'_> {
    fn stamp(&self) -> u64 {
        match self {
            Input::Mission(m) => m.header.stamp_ns,
            Input::Command(c) => c.header.stamp_ns,
        }
    }

    /// The mission's name, or the command's.
    fn name(&self) -> &str {
        match self {
            Input::Mission(m) => m.name(),
            Input::Command(c) => c.name(),
        }
    }
}

/// Plans one request and publishes the answer (trajectory, then status), logging it.
fn answer(
    node: &mut PlannerNode,
    warm: &mut aerobat_runtime::checkpoint::Warm,
    input: Input<'_>,
    trajectories: &Publisher<Trajectory>,
    statuses: &Publisher<PlanStatus>,
    health: &mut Health,
) {
    let stamp = input.stamp();
    health.received(stamp);
    let started = Instant::now();
    let out: PlanOutput = match input {
        Input::Mission(m) => node.on_request(m),
        Input::Command(c) => node.on_command(c),
    };
    let took = started.elapsed().as_secs_f64();
    // before publishing: a kill between the two must not lose the flight published
    warm.save(stamp, node);
    if let Some(tr) = &out.trajectory {
        match trajectories.publish_in_place(|slot| {
            *slot = **tr;
            Ok(())
        }) {
            Ok(_) => health.published(),
            Err(e) => {
                tracing::error!("cannot publish trajectory {}: {e}", tr.trajectory_id);
                health.error();
            }
        }
    }
    match statuses.publish(&out.status) {
        Ok(_) => health.published(),
        Err(e) => {
            tracing::error!(
                "cannot publish the plan status of request {}: {e}",
                out.status.request_id
            );
            health.error();
        }
    }
    let st = &out.status;
    if st.status == PLAN_OK {
        let pieces: Vec<String> = out
            .pieces
            .iter()
            .map(|p| format!("{} {:.3} s/{}", p.kind.name(), p.duration_s, p.segments))
            .collect();
        tracing::info!(
            request = st.request_id,
            trajectory = st.trajectory_id,
            name = input.name(),
            "planned in {:.3} s: {:.3} s of flight, {} segments, start {} ns: {}{}",
            took,
            st.total_time,
            st.segment_count,
            out.trajectory.as_ref().map_or(0, |t| t.start_ns),
            pieces.join(", "),
            if out.reason.is_empty() {
                String::new()
            } else {
                format!(" ({})", out.reason)
            }
        );
    } else {
        tracing::warn!(
            request = st.request_id,
            status = st.status,
            name = input.name(),
            "refused: {}",
            out.reason
        );
        health.rejected();
    }
}
