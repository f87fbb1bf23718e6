//! # aerobat-nodes
//!
//! The cores of the flight stack's services, as pure state machines: messages of
//! `aerobat-messages` in, messages out. No IPC, no clock, no threads: time comes only from
//! message stamps, so the same inputs give the same bits. Each service binary under
//! `services/` is a thin shell (open ports, wait, call the node, publish); the in-process
//! lock-step runner ([`lockstep`]) wires the same nodes without IPC for fast tests and
//! replays, and an IPC flight must produce exactly the messages of that runner.
//!
//! | node | inputs | outputs |
//! |---|---|---|
//! | [`sim::SimNode`] | motor command | truth, IMU (1 kHz), motion capture (100 Hz) |
//! | [`estimator::EstimatorNode`] | IMU, motion capture | state estimate (per IMU) |
//! | [`planner::PlannerNode`] | mission request | plan status, trajectory |
//! | [`controller::ControllerNode`] | estimate, trajectory, plan status | attitude command (100 Hz) |
//! | [`bridge::BridgeNode`] | estimate, attitude command | motor command (1 kHz) |
//!
//! **One shape.** Every node implements [`Node`]: built from the loaded stack config by
//! [`Node::from_stack`] (its vehicle, its own section and what it shares with other
//! sections), one input at a time through [`Node::on_message`] with its outputs handed
//! back in publish order, and its memory as one value ([`Node::State`]). The services,
//! the lock-step runner and both replays wire nodes the same way, so a config key reaches
//! a node along one path and a message reaches it through one door.
//!
//! **Which service reads and writes which topic** is declared once, in [`dataflow`]
//! ([`dataflow::DATAFLOW`], one entry per name of [`SERVICES`], typed by the topic table
//! of `aerobat-messages`, with the config each port depends on): the replays derive
//! their inputs and outputs from it, `aerobat graph` prints it, and a test checks it
//! against the ports the running services open on the bus.
//!
//! ## The step protocol (both clocks)
//! The simulator's step is 1 ms; step `k` has stamp `t_k = k * 1_000_000` ns.
//! 1. **sim** publishes, in this order: the truth at `t_k`, the motion-capture frames
//!    delivered by `t_k` (taken earlier: latency), the IMU sample at `t_k`.
//! 2. **estimator**, on the IMU sample `t_k`: first every motion-capture frame received
//!    so far (they were published before it), then the prediction to `t_k`; publishes
//!    one estimate stamped `t_k` (status `ESTIMATE_UNINITIALISED` until the first frame).
//! 3. **controller**, on an estimate whose stamp is a multiple of `controller.period_ms`:
//!    one outer-loop step, an attitude command stamped like the estimate (mode idle when
//!    it has nothing to fly).
//! 4. **bridge**, on every estimate `t_k`: the inner loop with the newest attitude
//!    command; a motor command stamped `t_k`. In lock-step, on an outer-step stamp it
//!    first waits for the attitude command stamped `t_k`.
//! 5. **sim** applies the motor command stamped `t_k` for `[t_k, t_k+1]` (in lock-step
//!    it waits for it; in real time it takes the newest) and goes to step `k + 1`.
//!
//! Waits are bounded by `lockstep.step_timeout_ms` of wall time: a killed service slows
//! simulated time down but never stops it (the sim then holds the last motor command, the
//! bridge flies the newest command and its failsafes run on stamps).
//!
//! **Missions.** A mission request stamped `t` is answered by a trajectory whose
//! `start_ns` is `t + planner.plan_delay_s`; the start mission of `config/stack.toml` is
//! request 0 stamped 0 (the planner reads it from the config). In lock-step the controller
//! does not take an outer step at or after a pending request's start before it has the
//! planner's status for it (bounded by `lockstep.plan_timeout_ms`), so the switch
//! happens at the same simulated time on every run.
//!
//! Every node sets the header of what it outputs: the stamp (as above) and its own
//! sequence numbers from 0 (a service restarted warm, from its [`checkpoint`], goes on
//! from its checkpoint's numbers; the sim and the recorder start again at 0).

#![warn(missing_docs)]

pub mod autopilot;
pub mod betaflight;
pub mod bridge;
pub mod checkpoint;
pub mod config;
pub mod controller;
pub mod dataflow;
pub mod error;
pub mod estimator;
pub mod lockstep;
pub mod mavlink;
mod node;
pub mod planner;
pub mod replay;
pub mod sim;

pub use checkpoint::Checkpointed;
pub use config::{ClockMode, LoadedStack, StackConfig};
pub use error::{ConfigError, NodeError};
pub use node::{answer, Node};

/// The services of a stack, by the names `config/stack.toml` and the command line use
/// (what each reads and writes: [`dataflow::DATAFLOW`], in this order).
pub const SERVICES: [&str; 7] = [
    "sim",
    "estimator",
    "planner",
    "controller",
    "bridge",
    "recorder",
    "gateway",
];

/// The simulator step, ns (1 kHz).
pub const STEP_NS: u64 = 1_000_000;
