//! The one shape of every node: built from the stack config, messages in, messages out,
//! its memory saved and restored as one value (crate docs).
//!
//! The live services, the lock-step runner and both replays hand a node its inputs
//! through [`Node::on_message`] and take what it publishes from the `out` callback, in
//! publish order, as [`Message`]s of the topic table: which node reads which topic is
//! declared in [`crate::dataflow`], and a node refuses a topic it does not read.

use crate::bridge::BridgeNode;
use crate::config::LoadedStack;
use crate::controller::ControllerNode;
use crate::estimator::{EstimatorNode, ImuSource};
use crate::planner::PlannerNode;
use crate::sim::SimNode;
use crate::{autopilot, ClockMode, NodeError};
use aerobat_messages::{BusMessage, Message};
use serde::de::DeserializeOwned;
use serde::Serialize;

/// A node of the stack (module docs).
pub trait Node: Sized {
    /// The service that runs it (one of [`crate::SERVICES`]).
    const SERVICE: &'static str;

    /// Everything the node remembers, as one value: what a replay saves mid-flight and a
    /// warm restart resumes.
    type State: Clone + Serialize + DeserializeOwned;

    /// The node of a loaded stack config; an invalid section is refused naming the field.
    fn from_stack(stack: &LoadedStack) -> Result<Self, NodeError>;

    /// Takes one input (a topic the service reads, [`crate::dataflow::DATAFLOW`]) and
    /// hands what it publishes in answer to `out`, in publish order. An invalid input, or
    /// one of a topic the node does not read, is refused with an error naming it; the
    /// node keeps its state (the sim's step, which happens all the same, is the one
    /// exception: its time always advances).
    fn on_message(&mut self, input: Message<'_>, out: &mut dyn FnMut(Message<'_>)) -> Result<(), NodeError>;

    /// What a source publishes at the start of its step, before any input: the sim's
    /// truth, motion-capture frames and IMU sample at its current time. The other nodes
    /// publish only in answer to inputs (nothing here).
    fn poll(&mut self, _out: &mut dyn FnMut(Message<'_>)) {}

    /// Its memory ([`Node::State`]).
    fn state(&self) -> Self::State;

    /// Continues from a saved state (of a node built from the same config); refused,
    /// leaving the node as it was, when the state does not validate.
    fn restore(&mut self, state: &Self::State) -> Result<(), NodeError>;
}

/// Feeds `input` to `node` and returns the first message of type `T` it publishes in
/// answer (the estimate of an IMU sample, the motor command of an estimate), if any.
pub fn answer<N: Node, T: BusMessage>(node: &mut N, input: Message<'_>) -> Result<Option<T>, NodeError>
where
    for<'a> &'a T: TryFrom<Message<'a>>,
{
    let mut got = None;
    node.on_message(input, &mut |m| {
        if let (None, Ok(t)) = (&got, <&T>::try_from(m)) {
            got = Some(*t);
        }
    })?;
    Ok(got)
}

/// The refusal of a topic `service` does not read.
fn unread(service: &str, m: Message<'_>) -> NodeError {
    NodeError::Input(format!(
        "the {service} does not read `{}` (stack dataflow)",
        m.topic().service
    ))
}

/// Motor commands in (a step each), truth, motion capture and IMU out ([`Node::poll`]);
/// trajectories are taken and left to the service (they end its lock-step pause).
/// A step without a command (none arrived) is [`SimNode::step`] with `None`.
impl Node for SimNode {
    const SERVICE: &'static str = "sim";
    type State = crate::sim::SimState;

    fn from_stack(stack: &LoadedStack) -> Result<Self, NodeError> {
        let s = &stack.config.stack;
        Self::new(&stack.vehicle, &stack.config.sim, s.home, s.home_yaw_deg, s.seed)
    }

    fn on_message(&mut self, input: Message<'_>, _out: &mut dyn FnMut(Message<'_>)) -> Result<(), NodeError> {
        match input {
            Message::MotorCommand(c) => self.step(Some(c)),
            // nothing for the physics: the service's lock-step pause on the ground ends
            // on it
            Message::Trajectory(_) => Ok(()),
            m => Err(unread(Self::SERVICE, m)),
        }
    }

    fn poll(&mut self, out: &mut dyn FnMut(Message<'_>)) {
        let o = self.outputs();
        out(Message::SimTruth(&o.truth));
        for m in o.mocap.iter() {
            out(Message::MocapPose(m));
        }
        out(Message::Imu(&o.imu));
    }

    fn state(&self) -> Self::State {
        SimNode::state(self)
    }

    fn restore(&mut self, state: &Self::State) -> Result<(), NodeError> {
        SimNode::restore(self, state)
    }
}

/// Motion capture in (queued), an estimate out per IMU sample.
impl Node for EstimatorNode {
    const SERVICE: &'static str = "estimator";
    type State = crate::estimator::EstimatorNodeState;

    fn from_stack(stack: &LoadedStack) -> Result<Self, NodeError> {
        Self::new(&stack.config.estimator)
    }

    fn on_message(&mut self, input: Message<'_>, out: &mut dyn FnMut(Message<'_>)) -> Result<(), NodeError> {
        match input {
            Message::MocapPose(m) => self.on_mocap(m),
            Message::Imu(m) if self.imu_source() == ImuSource::Sensor => {
                self.on_imu(m).map(|e| out(Message::StateEstimate(&e)))
            }
            Message::AutopilotState(s) if self.imu_source() == ImuSource::Autopilot => {
                s.validate()?;
                // a state that brings no new IMU sample (attitude only) changes nothing
                match s.new_imu_sample() {
                    Some(imu) => self.on_imu(&imu).map(|e| out(Message::StateEstimate(&e))),
                    None => Ok(()),
                }
            }
            m => Err(unread(Self::SERVICE, m)),
        }
    }

    fn state(&self) -> Self::State {
        EstimatorNode::state(self)
    }

    fn restore(&mut self, state: &Self::State) -> Result<(), NodeError> {
        EstimatorNode::restore(self, state)
    }
}

/// With the planner's delay (the controller waits that long for a plan) and whether the
/// stack flies a start mission; stepping on stamps exactly in lock-step, on the first
/// estimate of each period in real time. An attitude command out per outer step.
impl Node for ControllerNode {
    const SERVICE: &'static str = "controller";
    type State = crate::controller::ControllerState;

    fn from_stack(stack: &LoadedStack) -> Result<Self, NodeError> {
        let c = &stack.config;
        let n = Self::new(
            &stack.vehicle,
            &c.controller,
            c.planner.plan_delay_s,
            stack.mission.is_some(),
        )?;
        Ok(n.with_realtime(c.stack.clock == ClockMode::Realtime))
    }

    fn on_message(&mut self, input: Message<'_>, out: &mut dyn FnMut(Message<'_>)) -> Result<(), NodeError> {
        match input {
            Message::StateEstimate(e) => {
                if let Some(a) = self.on_estimate(e)? {
                    out(Message::AttitudeCommand(&a));
                }
                Ok(())
            }
            Message::Trajectory(t) => self.on_trajectory(t),
            Message::PlanStatus(s) => self.on_plan_status(s).map(drop),
            Message::MissionRequest(r) => self.on_mission_request(r),
            Message::VehicleCommand(c) => self.on_vehicle_command(c),
            m => Err(unread(Self::SERVICE, m)),
        }
    }

    fn state(&self) -> Self::State {
        ControllerNode::state(self)
    }

    fn restore(&mut self, state: &Self::State) -> Result<(), NodeError> {
        ControllerNode::restore(self, state)
    }
}

/// With the controller's period (a command older than one period is flown on). A motor
/// command out per estimate (and per IMU sample while estimates are missing).
impl Node for BridgeNode {
    const SERVICE: &'static str = "bridge";
    type State = crate::bridge::BridgeState;

    fn from_stack(stack: &LoadedStack) -> Result<Self, NodeError> {
        Self::new(
            &stack.vehicle,
            &stack.config.bridge,
            stack.config.controller.period_ms,
        )
    }

    fn on_message(&mut self, input: Message<'_>, out: &mut dyn FnMut(Message<'_>)) -> Result<(), NodeError> {
        match input {
            Message::StateEstimate(e) => {
                out(Message::MotorCommand(&self.on_estimate(e)));
                Ok(())
            }
            Message::AttitudeCommand(c) => self.on_attitude_command(c),
            Message::Imu(i) => {
                if let Some(c) = self.on_imu(i) {
                    out(Message::MotorCommand(&c));
                }
                Ok(())
            }
            m => Err(unread(Self::SERVICE, m)),
        }
    }

    fn state(&self) -> Self::State {
        BridgeNode::state(self)
    }

    fn restore(&mut self, state: &Self::State) -> Result<(), NodeError> {
        BridgeNode::restore(self, state)
    }
}

/// The planner's answer: its trajectory (when planned), then its status.
fn publish(o: &crate::planner::PlanOutput, out: &mut dyn FnMut(Message<'_>)) {
    if let Some(t) = &o.trajectory {
        out(Message::Trajectory(t));
    }
    out(Message::PlanStatus(&o.status));
}

/// With the home pose and what `bridge.backend` can fly
/// ([`PlannerNode::with_capabilities`]). A mission request or an operator's command in;
/// its trajectory (when planned) and then its status out.
impl Node for PlannerNode {
    const SERVICE: &'static str = "planner";
    type State = crate::planner::PlannerState;

    fn from_stack(stack: &LoadedStack) -> Result<Self, NodeError> {
        let c = &stack.config;
        let caps = autopilot::Capabilities::of(&c.bridge, stack.vehicle.vehicle.actuator.f_min);
        Ok(
            Self::new(&stack.vehicle, &c.planner, c.stack.home, c.stack.home_yaw_deg)?
                .with_capabilities(c.bridge.backend.name(), caps),
        )
    }

    fn on_message(&mut self, input: Message<'_>, out: &mut dyn FnMut(Message<'_>)) -> Result<(), NodeError> {
        match input {
            Message::MissionRequest(r) => {
                publish(&self.on_request(r), out);
                Ok(())
            }
            Message::VehicleCommand(c) => {
                publish(&self.on_command(c), out);
                Ok(())
            }
            m => Err(unread(Self::SERVICE, m)),
        }
    }

    fn state(&self) -> Self::State {
        PlannerNode::state(self)
    }

    fn restore(&mut self, state: &Self::State) -> Result<(), NodeError> {
        PlannerNode::restore(self, state.clone())
    }
}
