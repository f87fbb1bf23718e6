//! The in-process lock-step runner: every node of the stack wired in one thread, without
//! IPC, following the step protocol of the crate docs exactly. It is the second
//! implementation of the protocol: a lock-step flight through the service processes must
//! publish exactly the messages this runner produces (the determinism test compares
//! them), and replays and fast tests use it directly.

use crate::bridge::BridgeNode;
use crate::config::LoadedStack;
use crate::controller::ControllerNode;
use crate::estimator::EstimatorNode;
use crate::planner::PlannerNode;
use crate::sim::SimNode;
use crate::{Node, NodeError};
use aerobat_messages::*;

/// One message the stack published, in publish order.
#[derive(Clone, Copy, Debug)]
pub enum Published<'a> {
    /// `aerobat/sim/truth`.
    Truth(&'a SimTruth),
    /// `aerobat/mocap`.
    Mocap(&'a MocapPose),
    /// `aerobat/imu`.
    Imu(&'a Imu),
    /// `aerobat/estimate`.
    Estimate(&'a StateEstimate),
    /// `aerobat/trajectory`.
    Trajectory(&'a Trajectory),
    /// `aerobat/plan/status`.
    PlanStatus(&'a PlanStatus),
    /// `aerobat/attitude_command`.
    Attitude(&'a AttitudeCommand),
    /// `aerobat/motor_command`.
    Motor(&'a MotorCommand),
}

impl Published<'_> {
    /// The topic's service name.
    pub fn topic(&self) -> &'static str {
        match self {
            Published::Truth(_) => SimTruth::TOPIC.service,
            Published::Mocap(_) => MocapPose::TOPIC.service,
            Published::Imu(_) => Imu::TOPIC.service,
            Published::Estimate(_) => StateEstimate::TOPIC.service,
            Published::Trajectory(_) => Trajectory::TOPIC.service,
            Published::PlanStatus(_) => PlanStatus::TOPIC.service,
            Published::Attitude(_) => AttitudeCommand::TOPIC.service,
            Published::Motor(_) => MotorCommand::TOPIC.service,
        }
    }

    /// The payload bytes (what the recorder writes after the CDR header).
    pub fn bytes(&self) -> &[u8] {
        use aerobat_messages::as_bytes as b;
        match self {
            Published::Truth(m) => b(*m),
            Published::Mocap(m) => b(*m),
            Published::Imu(m) => b(*m),
            Published::Estimate(m) => b(*m),
            Published::Trajectory(m) => b(*m),
            Published::PlanStatus(m) => b(*m),
            Published::Attitude(m) => b(*m),
            Published::Motor(m) => b(*m),
        }
    }
}

/// The whole stack in one thread.
pub struct Lockstep {
    /// The simulator.
    pub sim: SimNode,
    /// The estimator.
    pub estimator: EstimatorNode,
    /// The planner.
    pub planner: PlannerNode,
    /// The controller.
    pub controller: ControllerNode,
    /// The bridge.
    pub bridge: BridgeNode,
    pending: Option<(Box<Trajectory>, PlanStatus)>,
    /// Motor commands not applied yet (`sim.motor_delay_steps` of them).
    motors: std::collections::VecDeque<MotorCommand>,
    delay: u64,
}

impl Lockstep {
    /// Builds every node from a loaded stack config.
    pub fn new(stack: &LoadedStack) -> Result<Self, NodeError> {
        let sim = SimNode::from_stack(stack)?;
        let estimator = EstimatorNode::from_stack(stack)?;
        let mut planner = PlannerNode::from_stack(stack)?;
        let controller = ControllerNode::from_stack(stack)?;
        let bridge = BridgeNode::from_stack(stack)?;
        let mut pending = None;
        if let Some(m) = &stack.mission {
            let req = PlannerNode::initial_request(m)?;
            let out = planner.on_request(&req);
            pending = Some((
                out.trajectory.unwrap_or_else(|| Box::new(Trajectory::default())),
                out.status,
            ));
            if pending.as_ref().is_some_and(|(_, s)| s.status != PLAN_OK) {
                pending = pending.map(|(_, s)| (Box::new(Trajectory::default()), s));
            }
        }
        Ok(Self {
            sim,
            estimator,
            planner,
            controller,
            bridge,
            pending,
            motors: std::collections::VecDeque::with_capacity(8),
            delay: stack.config.sim.motor_delay_steps,
        })
    }

    /// Simulated time of the next step, ns.
    pub fn time_ns(&self) -> u64 {
        self.sim.time_ns()
    }

    /// Runs one 1 ms step of the protocol, handing every published message to `out` in
    /// publish order. Errors of single inputs are what the services would log and count:
    /// they are returned after the step completed.
    pub fn step(&mut self, mut out: impl FnMut(Published<'_>)) -> Vec<NodeError> {
        let mut errors = Vec::new();
        if let Some((traj, status)) = self.pending.take() {
            // the planner's answer to the start mission: trajectory first, then status
            if status.status == PLAN_OK {
                out(Published::Trajectory(&traj));
                if let Err(e) = self.controller.on_trajectory(&traj) {
                    errors.push(e);
                }
            }
            out(Published::PlanStatus(&status));
            if let Err(e) = self.controller.on_plan_status(&status) {
                errors.push(e);
            }
        }
        let o = self.sim.outputs();
        out(Published::Truth(&o.truth));
        for m in o.mocap.iter() {
            out(Published::Mocap(m));
            if let Err(e) = self.estimator.on_mocap(m) {
                errors.push(e);
            }
        }
        out(Published::Imu(&o.imu));
        let est = match self.estimator.on_imu(&o.imu) {
            Ok(e) => e,
            Err(e) => {
                errors.push(e);
                let cmd = self.delayed(None);
                if let Err(e) = self.sim.step(cmd.as_ref()) {
                    errors.push(e);
                }
                return errors;
            }
        };
        out(Published::Estimate(&est));
        match self.controller.on_estimate(&est) {
            Ok(Some(cmd)) => {
                out(Published::Attitude(&cmd));
                if let Err(e) = self.bridge.on_attitude_command(&cmd) {
                    errors.push(e);
                }
            }
            Ok(None) => {}
            Err(e) => errors.push(e),
        }
        let motors = self.bridge.on_estimate(&est);
        out(Published::Motor(&motors));
        let cmd = self.delayed(Some(motors));
        if let Err(e) = self.sim.step(cmd.as_ref()) {
            errors.push(e);
        }
        errors
    }

    /// The command the sim applies at this step: the one computed `motor_delay_steps`
    /// steps ago (as the sim service waits for it), `None` before there is one.
    fn delayed(&mut self, now: Option<MotorCommand>) -> Option<MotorCommand> {
        let k = self.sim.step_index();
        if let Some(m) = now {
            self.motors.push_back(m);
        }
        let target = k.checked_sub(self.delay)?.checked_mul(crate::STEP_NS)?;
        while self.motors.front().is_some_and(|m| m.header.stamp_ns < target) {
            self.motors.pop_front();
        }
        match self.motors.front() {
            Some(m) if m.header.stamp_ns == target => self.motors.pop_front(),
            _ => None,
        }
    }
}
