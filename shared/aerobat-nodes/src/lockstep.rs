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
use crate::{answer, Node, NodeError};
use aerobat_messages::*;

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
    /// The planner's answer to the start mission (topic, payload), published at the
    /// first step.
    pending: Vec<(&'static str, Vec<u8>)>,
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
        let mut pending = Vec::new();
        if let Some(m) = &stack.mission {
            let req = PlannerNode::initial_request(m)?;
            planner.on_message((&req).into(), &mut |o| {
                pending.push((o.topic().service, o.bytes().to_vec()));
            })?;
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
    pub fn step(&mut self, mut out: impl FnMut(Message<'_>)) -> Vec<NodeError> {
        let mut errors = Vec::new();
        let mut fed = |r: Result<(), NodeError>| {
            if let Err(e) = r {
                errors.push(e);
            }
        };
        for (topic, bytes) in std::mem::take(&mut self.pending) {
            // the planner's answer to the start mission: trajectory first, then status
            with_message(topic, &bytes, |m| {
                out(m);
                fed(self.controller.on_message(m, &mut |_| {}));
            });
        }
        let mut imu = None;
        self.sim.poll(&mut |m| {
            out(m);
            match m {
                Message::MocapPose(_) => fed(self.estimator.on_message(m, &mut |_| {})),
                Message::Imu(i) => imu = Some(*i),
                _ => {}
            }
        });
        let motors = imu.and_then(
            |i| match answer::<_, StateEstimate>(&mut self.estimator, (&i).into()) {
                Ok(e) => e.and_then(|e| self.on_estimate(&e, &mut out, &mut fed)),
                Err(e) => {
                    fed(Err(e));
                    None
                }
            },
        );
        let cmd = self.delayed(motors);
        let stepped = match &cmd {
            Some(c) => self.sim.on_message(c.into(), &mut |_| {}),
            None => self.sim.step(None),
        };
        fed(stepped);
        errors
    }

    /// The estimate published, then the controller's and the bridge's answers to it: the
    /// motor command.
    fn on_estimate(
        &mut self,
        e: &StateEstimate,
        out: &mut impl FnMut(Message<'_>),
        fed: &mut impl FnMut(Result<(), NodeError>),
    ) -> Option<MotorCommand> {
        out(e.into());
        let bridge = &mut self.bridge;
        let r = self.controller.on_message(e.into(), &mut |a| {
            out(a);
            fed(bridge.on_message(a, &mut |_| {}));
        });
        fed(r);
        let mut motors = None;
        let r = self.bridge.on_message(e.into(), &mut |m| {
            out(m);
            if let Ok(c) = <&MotorCommand>::try_from(m) {
                motors = Some(*c);
            }
        });
        fed(r);
        motors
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
