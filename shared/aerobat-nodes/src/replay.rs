//! Replay: a recording's inputs fed to a service's node, its outputs compared with the
//! recorded ones, bit for bit (in-process, no IPC; the same library code the service
//! processes run). The recorded stack config (`FILE.mcap.stack.toml`, written by
//! `aerobat fly`) builds the node exactly as the service was built.
//!
//! Inputs are fed in the order of the step protocol (crate docs), whatever order the
//! recorder wrote them in: for each stamp the planner's messages, then the motion-capture
//! frames, the attitude commands, and last the IMU samples and estimates, so the node
//! meets every input at the same point of its stream as the service did.
//!
//! **Several services at once.** Each replayed service takes its inputs from the
//! recording, so a divergence is pinned on the service that made it. The exception is a
//! thinned estimate topic (`recorder.keep_every`, used by the small reference flights):
//! the controller and the bridge then take the estimates the replayed estimator makes
//! (the estimator is added to the set), and the estimates are checked on the messages
//! the recording kept (matched by `seq`).
//!
//! **Mid-flight.** [`Options::save_at_ns`] takes a [`Snapshot`] of every replayed node
//! (the serde states of `state()` / `restore()`) once every input stamped up to that time
//! is fed; [`Options::from`] restores one and replays only the inputs after its stamp,
//! comparing the outputs after it. The same outputs as a replay from the start, bit for
//! bit, is the test of a complete state.

use crate::bridge::{BridgeNode, BridgeState};
use crate::config::LoadedStack;
use crate::controller::{ControllerNode, ControllerState};
use crate::dataflow::{step_rank, Port, ServicePorts, DATAFLOW, REPLAY};
use crate::estimator::{EstimatorNode, EstimatorNodeState};
use crate::planner::{PlannerNode, PlannerState};
use crate::{Node, NodeError};
use aerobat_messages::fields::Field;
use aerobat_messages::*;
use serde::{Deserialize, Serialize};

/// A service whose node can be replayed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Service {
    /// IMU + motion capture -> estimates.
    Estimator,
    /// Estimates + trajectory + plan status + mission requests -> attitude commands.
    Controller,
    /// Estimates + attitude commands -> motor commands.
    Bridge,
    /// Mission requests (and the start mission of the config) -> trajectories + status.
    Planner,
}

impl Service {
    /// Every replayable service.
    pub const ALL: [Service; 4] = [
        Service::Estimator,
        Service::Controller,
        Service::Bridge,
        Service::Planner,
    ];

    /// By name (`estimator`, `controller`, `bridge`, `planner`).
    pub fn parse(s: &str) -> Option<Service> {
        Self::ALL.into_iter().find(|v| v.name() == s)
    }

    /// The name.
    pub fn name(self) -> &'static str {
        match self {
            Service::Estimator => "estimator",
            Service::Controller => "controller",
            Service::Bridge => "bridge",
            Service::Planner => "planner",
        }
    }

    /// What the service reads and writes ([`crate::dataflow`]).
    pub fn ports(self) -> &'static ServicePorts {
        let i = match self {
            Service::Estimator => 1,
            Service::Planner => 2,
            Service::Controller => 3,
            Service::Bridge => 4,
        };
        &DATAFLOW[i]
    }

    /// The topics the service reads in a replay (its declared reads open for the whole
    /// run under [`REPLAY`]), in declaration order.
    pub fn inputs(self) -> Vec<&'static str> {
        replayed(self.ports().reads)
    }

    /// The topics the service publishes in a replay (and the replay compares): its
    /// declared writes under [`REPLAY`] but the health heartbeat, which is the shell's,
    /// not the node's.
    pub fn outputs(self) -> Vec<&'static str> {
        replayed(self.ports().writes)
            .into_iter()
            .filter(|t| *t != ServiceHealth::TOPIC.service)
            .collect()
    }
}

fn replayed(ports: &[Port]) -> Vec<&'static str> {
    ports
        .iter()
        .filter(|p| p.open_while_running_under(REPLAY))
        .map(|p| p.topic.service)
        .collect()
}

/// The first output that differs from the recording.
#[derive(Clone, Debug, PartialEq)]
pub struct Divergence {
    /// Topic.
    pub topic: &'static str,
    /// Index of the message on that topic (0 = first), and its header sequence number.
    pub index: usize,
    /// The recorded message's header sequence number.
    pub seq: u64,
    /// The recorded message's stamp, ns.
    pub stamp_ns: u64,
    /// The field (with element index), e.g. `pos[2]`.
    pub field: String,
    /// The recorded value (decoded), or `missing`.
    pub recorded: String,
    /// The replayed value, or `missing`.
    pub replayed: String,
}

impl std::fmt::Display for Divergence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} message {} (seq {}, stamp {} ns): `{}` recorded {} replayed {}",
            self.topic, self.index, self.seq, self.stamp_ns, self.field, self.recorded, self.replayed
        )
    }
}

/// What one service's replay found.
#[derive(Clone, Debug, PartialEq)]
pub struct Report {
    /// The service.
    pub service: Service,
    /// Outputs compared (equal up to the divergence, if any).
    pub compared: usize,
    /// The first difference, if any.
    pub divergence: Option<Divergence>,
    /// Inputs the node refused (the service would have logged and counted them).
    pub refused: usize,
}

/// One recorded message: topic and payload bytes (without the CDR header).
#[derive(Clone, Copy, Debug)]
pub struct Recorded<'a> {
    /// Topic (service name).
    pub topic: &'a str,
    /// Payload bytes.
    pub bytes: &'a [u8],
}

pub use aerobat_messages::decode;

/// `header.stamp_ns` of a payload (every message starts with its header), ns.
pub fn stamp_of(b: &[u8]) -> u64 {
    b.get(..8)
        .map_or(0, |s| u64::from_le_bytes(s.try_into().unwrap_or([0; 8])))
}

/// `header.seq` of a payload.
pub fn seq_of(b: &[u8]) -> u64 {
    b.get(8..16)
        .map_or(0, |s| u64::from_le_bytes(s.try_into().unwrap_or([0; 8])))
}

/// The field (of `fields`) holding byte `off`, with the decoded values of both messages.
fn field_at(off: usize, a: &[u8], b: &[u8], fields: &[Field]) -> (String, String, String) {
    for f in fields {
        if off >= f.offset && off < f.offset + f.size {
            let elem = if f.ros_type.starts_with("float64") || f.ros_type.starts_with("uint64") {
                8
            } else {
                1
            };
            let i = (off - f.offset) / elem;
            let start = f.offset + i * elem;
            let name = if f.size > elem {
                format!("{}[{i}]", f.name)
            } else {
                f.name.to_string()
            };
            let show = |x: &[u8]| -> String {
                let s = &x[start..start + elem];
                if f.ros_type.starts_with("float64") {
                    format!("{:?}", f64::from_le_bytes(s.try_into().unwrap_or([0; 8])))
                } else if elem == 8 {
                    u64::from_le_bytes(s.try_into().unwrap_or([0; 8])).to_string()
                } else {
                    s[0].to_string()
                }
            };
            let name = if f.ros_type.starts_with("aerobat_msgs/") {
                format!(
                    "{} (byte {} of the nested {})",
                    f.name,
                    off - f.offset,
                    f.ros_type
                )
            } else {
                name
            };
            return (name, show(a), show(b));
        }
    }
    (format!("byte {off}"), "?".into(), "?".into())
}

fn diff(topic: &'static str, index: usize, rec: Option<&[u8]>, mine: Option<&[u8]>) -> Option<Divergence> {
    let stamp_ns = rec.or(mine).map_or(0, stamp_of);
    let seq = rec.map_or(0, seq_of);
    match (rec, mine) {
        (Some(a), Some(b)) if a == b => None,
        (Some(a), Some(b)) if a.len() == b.len() => {
            let off = a.iter().zip(b).position(|(x, y)| x != y).unwrap_or(0);
            let (field, recorded, replayed) = field_at(
                off,
                a,
                b,
                &aerobat_messages::fields::of_topic(topic).unwrap_or_default(),
            );
            Some(Divergence {
                topic,
                index,
                seq,
                stamp_ns,
                field,
                recorded,
                replayed,
            })
        }
        (a, b) => Some(Divergence {
            topic,
            index,
            seq,
            stamp_ns,
            field: "(whole message)".into(),
            recorded: a.map_or("missing".into(), |x| format!("{} bytes", x.len())),
            replayed: b.map_or("missing".into(), |x| format!("{} bytes", x.len())),
        }),
    }
}

/// The saved states of the replayed nodes at one stamp: where a replay can start
/// mid-flight (JSON with serde; every float round-trips exactly).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Snapshot {
    /// [`SNAPSHOT_FORMAT`].
    pub format: String,
    /// Every input stamped at or before this was fed, none after, ns.
    pub stamp_ns: u64,
    /// The estimator node's state, if it was replayed.
    pub estimator: Option<EstimatorNodeState>,
    /// The controller node's state, if it was replayed.
    pub controller: Option<ControllerState>,
    /// The bridge node's state, if it was replayed.
    pub bridge: Option<BridgeState>,
    /// The planner node's state, if it was replayed.
    pub planner: Option<PlannerState>,
}

/// The format name a [`Snapshot`] carries.
pub const SNAPSHOT_FORMAT: &str = "aerobat-replay-state/1";

/// How to replay.
#[derive(Clone, Debug, Default)]
pub struct Options<'a> {
    /// Start mid-flight from these saved states (replays the inputs after its stamp).
    pub from: Option<&'a Snapshot>,
    /// Save the nodes' states once every input stamped up to this is fed, ns.
    pub save_at_ns: Option<u64>,
}

/// Why a replay could not run (a divergence is not an error: it is in the [`Report`]).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ReplayError {
    /// A node refused the recorded stack config (or a saved state).
    #[error("{service}: {source}")]
    Node {
        /// The service.
        service: &'static str,
        /// The node's error.
        source: NodeError,
    },
    /// The snapshot does not fit this replay.
    #[error("saved state: {0}")]
    Snapshot(String),
}

/// What a replay found.
#[derive(Clone, Debug, PartialEq)]
pub struct Outcome {
    /// One report per replayed service, in [`Service::ALL`] order.
    pub reports: Vec<Report>,
    /// Services replayed besides the ones asked for, and why.
    pub added: Vec<(Service, String)>,
    /// The states saved at [`Options::save_at_ns`].
    pub snapshot: Option<Snapshot>,
}

impl Outcome {
    /// The first report with a divergence.
    pub fn divergence(&self) -> Option<&Report> {
        self.reports.iter().find(|r| r.divergence.is_some())
    }
}

/// The replayed nodes (one per service of the set).
struct Nodes {
    est: Option<EstimatorNode>,
    ctl: Option<ControllerNode>,
    br: Option<BridgeNode>,
    pl: Option<PlannerNode>,
    /// The topics each service reads ([`Service::inputs`]), in [`Service::ALL`] order.
    inputs: [Vec<&'static str>; 4],
    /// Refused inputs per service, in [`Service::ALL`] order.
    refused: [usize; 4],
    out: Vec<(&'static str, Vec<u8>)>,
}

/// Feeds `m` to `node` (the replayed node of service `k` of [`Service::ALL`], if any)
/// when the service reads its topic; what it publishes goes to `out`, a refusal to
/// `refused`.
fn give_to<N: Node>(node: &mut Option<N>, k: usize, m: Message<'_>, nodes: &mut Tally<'_>) {
    let Some(n) = node.as_mut() else { return };
    if !nodes.inputs[k].contains(&m.topic().service) {
        return;
    }
    let out = &mut *nodes.out;
    if n.on_message(m, &mut |o| out.push((o.topic().service, o.bytes().to_vec())))
        .is_err()
    {
        nodes.refused[k] += 1;
    }
}

/// The parts of [`Nodes`] that feeding a node writes to.
struct Tally<'a> {
    inputs: &'a [Vec<&'static str>; 4],
    refused: &'a mut [usize; 4],
    out: &'a mut Vec<(&'static str, Vec<u8>)>,
}

impl Nodes {
    fn new(stack: &LoadedStack, set: &[Service]) -> Result<Self, ReplayError> {
        fn build<N: Node>(
            stack: &LoadedStack,
            set: &[Service],
            s: Service,
        ) -> Result<Option<N>, ReplayError> {
            set.contains(&s)
                .then(|| N::from_stack(stack))
                .transpose()
                .map_err(|source| ReplayError::Node {
                    service: N::SERVICE,
                    source,
                })
        }
        Ok(Nodes {
            est: build(stack, set, Service::Estimator)?,
            ctl: build(stack, set, Service::Controller)?,
            br: build(stack, set, Service::Bridge)?,
            pl: build(stack, set, Service::Planner)?,
            inputs: Service::ALL.map(Service::inputs),
            refused: [0; 4],
            out: Vec::new(),
        })
    }

    fn snapshot(&self, stamp_ns: u64) -> Snapshot {
        Snapshot {
            format: SNAPSHOT_FORMAT.into(),
            stamp_ns,
            estimator: self.est.as_ref().map(Node::state),
            controller: self.ctl.as_ref().map(Node::state),
            bridge: self.br.as_ref().map(Node::state),
            planner: self.pl.as_ref().map(Node::state),
        }
    }

    fn restore(&mut self, s: &Snapshot) -> Result<(), ReplayError> {
        if s.format != SNAPSHOT_FORMAT {
            return Err(ReplayError::Snapshot(format!(
                "format `{}`, expected `{SNAPSHOT_FORMAT}`",
                s.format
            )));
        }
        fn back<N: Node>(n: &mut Option<N>, state: &Option<N::State>) -> Result<(), ReplayError> {
            let Some(n) = n.as_mut() else { return Ok(()) };
            let name = N::SERVICE;
            let state = state.as_ref().ok_or_else(|| {
                ReplayError::Snapshot(format!(
                    "it holds no {name} state (save it with the {name} among the replayed services)"
                ))
            })?;
            n.restore(state).map_err(|source| ReplayError::Node {
                service: name,
                source,
            })
        }
        back(&mut self.est, &s.estimator)?;
        back(&mut self.ctl, &s.controller)?;
        back(&mut self.br, &s.bridge)?;
        back(&mut self.pl, &s.planner)
    }

    /// Feeds `m` to every replayed node that reads it, in [`Service::ALL`] order; with
    /// `derived_estimates`, the estimates the estimator makes go on to their readers.
    fn give(&mut self, m: Message<'_>, derived_estimates: bool) {
        let start = self.out.len();
        let mut t = Tally {
            inputs: &self.inputs,
            refused: &mut self.refused,
            out: &mut self.out,
        };
        give_to(&mut self.est, 0, m, &mut t);
        give_to(&mut self.ctl, 1, m, &mut t);
        give_to(&mut self.br, 2, m, &mut t);
        give_to(&mut self.pl, 3, m, &mut t);
        if !derived_estimates {
            return;
        }
        for i in start..self.out.len() {
            // a copy on the stack, not of the bytes: the nodes fed next push to `out`
            let derived = (self.out[i].0 == StateEstimate::TOPIC.service)
                .then(|| decode::<StateEstimate>(&self.out[i].1))
                .flatten();
            if let Some(e) = derived {
                self.give((&e).into(), false);
            }
        }
    }

    /// The planner's answer to the start mission of the config.
    fn answer(&mut self, req: &MissionRequest) {
        let mut t = Tally {
            inputs: &self.inputs,
            refused: &mut self.refused,
            out: &mut self.out,
        };
        give_to(&mut self.pl, 3, req.into(), &mut t);
    }

    /// Feeds one recorded input to every node that reads it (a payload that does not
    /// decode is refused by each of them).
    fn feed(&mut self, r: &Recorded<'_>, derived_estimates: bool) {
        if with_message(r.topic, r.bytes, |m| self.give(m, derived_estimates)).is_none() {
            let present = [
                self.est.is_some(),
                self.ctl.is_some(),
                self.br.is_some(),
                self.pl.is_some(),
            ];
            for k in 0..4 {
                if present[k] && self.inputs[k].contains(&r.topic) {
                    self.refused[k] += 1;
                }
            }
        }
    }
}

/// The recorded inputs of `services` (without the topics in `skip`) stamped after
/// `after_ns`, in feeding order (by stamp, then [`step_rank`], then recorded order):
/// indices into `recorded`.
pub fn feed_order(
    recorded: &[Recorded<'_>],
    services: &[Service],
    skip: &[&str],
    after_ns: Option<u64>,
) -> Vec<usize> {
    let inputs: Vec<&str> = services
        .iter()
        .flat_map(|s| s.inputs())
        .filter(|t| !skip.contains(t))
        .collect();
    let mut feed: Vec<(u64, u8, usize)> = recorded
        .iter()
        .enumerate()
        .filter(|(_, r)| inputs.contains(&r.topic))
        .map(|(i, r)| (stamp_of(r.bytes), step_rank(r.topic), i))
        .filter(|(s, _, _)| after_ns.is_none_or(|a| *s > a))
        .collect();
    feed.sort_unstable();
    feed.into_iter().map(|(_, _, i)| i).collect()
}

/// The replay set for `asked`: the services asked for, plus the estimator when the
/// estimate topic is thinned and the controller or bridge reads it; and whether the
/// estimates are derived.
pub fn replay_set(stack: &LoadedStack, asked: &[Service]) -> (Vec<Service>, Vec<(Service, String)>, bool) {
    let keep = stack.config.recorder.keep_every_of(StateEstimate::TOPIC.service);
    let reads = asked
        .iter()
        .any(|s| matches!(s, Service::Controller | Service::Bridge));
    let derived = keep > 1 && reads;
    let mut added = Vec::new();
    if derived && !asked.contains(&Service::Estimator) {
        added.push((
            Service::Estimator,
            format!(
                "the recording keeps 1 estimate in {keep} (recorder.keep_every): the replayed estimator makes the others"
            ),
        ));
    }
    let set = Service::ALL
        .into_iter()
        .filter(|s| asked.contains(s) || (derived && *s == Service::Estimator))
        .collect();
    (set, added, derived)
}

/// Compares `service`'s replayed outputs with the recorded ones after `after_ns`, per
/// output topic in order; a thinned topic (`recorder.keep_every` = N) is compared on the
/// replayed messages whose `seq` is a multiple of N. A recording that ends mid-step may
/// hold inputs whose outputs were not recorded: the recorded messages are the ones
/// compared.
pub fn compare(
    stack: &LoadedStack,
    service: Service,
    recorded: &[Recorded<'_>],
    replayed: &[(&'static str, Vec<u8>)],
    after_ns: Option<u64>,
    refused: usize,
) -> Report {
    let after = |b: &[u8]| after_ns.is_none_or(|a| stamp_of(b) > a);
    let mut compared = 0;
    for topic in service.outputs() {
        let keep = stack.config.recorder.keep_every_of(topic).max(1);
        let rec: Vec<&[u8]> = recorded
            .iter()
            .filter(|r| r.topic == topic && after(r.bytes))
            .map(|r| r.bytes)
            .collect();
        let mine: Vec<&[u8]> = replayed
            .iter()
            .filter(|(t, b)| *t == topic && after(b) && seq_of(b).is_multiple_of(keep))
            .map(|(_, b)| b.as_slice())
            .collect();
        for (k, r) in rec.iter().enumerate() {
            if let Some(d) = diff(topic, k, Some(r), mine.get(k).copied()) {
                return Report {
                    service,
                    compared,
                    divergence: Some(d),
                    refused,
                };
            }
            compared += 1;
        }
    }
    Report {
        service,
        compared,
        divergence: None,
        refused,
    }
}

/// Replays `services` on the recorded messages with the nodes built from `stack` (the
/// config they flew with), in the step protocol's order, and compares every output.
pub fn replay(
    stack: &LoadedStack,
    recorded: &[Recorded<'_>],
    services: &[Service],
    options: &Options<'_>,
) -> Result<Outcome, ReplayError> {
    let (set, added, derived) = replay_set(stack, services);
    let node = |service: &'static str| move |source| ReplayError::Node { service, source };
    let mut nodes = Nodes::new(stack, &set)?;
    let from = options.from.map(|s| s.stamp_ns);
    match options.from {
        Some(s) => nodes.restore(s)?,
        None => {
            // the start mission of the config: request 0, stamped 0, answered first
            if let (Some(m), true) = (&stack.mission, nodes.pl.is_some()) {
                nodes.answer(&PlannerNode::initial_request(m).map_err(node("planner"))?);
            }
        }
    }
    let skip: &[&str] = if derived {
        &[StateEstimate::TOPIC.service]
    } else {
        &[]
    };
    let order = feed_order(recorded, &set, skip, from);
    let mut snapshot = None;
    for i in order {
        let r = &recorded[i];
        if let Some(at) = options.save_at_ns {
            if snapshot.is_none() && stamp_of(r.bytes) > at {
                snapshot = Some(nodes.snapshot(at));
            }
        }
        nodes.feed(r, derived);
    }
    if let (Some(at), None) = (options.save_at_ns, &snapshot) {
        let end = recorded.iter().map(|r| stamp_of(r.bytes)).max().unwrap_or(0);
        return Err(ReplayError::Snapshot(format!(
            "cannot save at {at} ns: the recording ends at {end} ns"
        )));
    }
    let reports = set
        .iter()
        .map(|&s| {
            let k = Service::ALL.iter().position(|x| *x == s).unwrap_or(0);
            compare(stack, s, recorded, &nodes.out, from, nodes.refused[k])
        })
        .collect();
    Ok(Outcome {
        reports,
        added,
        snapshot,
    })
}

impl Snapshot {
    /// Parses a snapshot (JSON) and checks its format.
    pub fn from_json(text: &str) -> Result<Snapshot, String> {
        let s: Snapshot = serde_json::from_str(text).map_err(|e| e.to_string())?;
        if s.format != SNAPSHOT_FORMAT {
            return Err(format!("format `{}`, expected `{SNAPSHOT_FORMAT}`", s.format));
        }
        Ok(s)
    }

    /// The snapshot as JSON (every float round-trips exactly).
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }

    /// Whether it holds the state of `service`.
    pub fn has(&self, service: Service) -> bool {
        match service {
            Service::Estimator => self.estimator.is_some(),
            Service::Controller => self.controller.is_some(),
            Service::Bridge => self.bridge.is_some(),
            Service::Planner => self.planner.is_some(),
        }
    }
}

/// Where a recording stops being replayable: the first message of a topic whose
/// sequence numbers jump forward (a chunk the reader rejected, or messages the recorder
/// lost), or a topic that does not start at sequence 0 (the file's start is missing).
#[derive(Clone, Debug, PartialEq)]
pub struct Hole {
    /// The topic.
    pub topic: &'static str,
    /// The last stamp before the hole on that topic, ns (what is replayed ends there);
    /// `None` when the topic's first messages are missing.
    pub last_ns: Option<u64>,
    /// Sequence numbers missing.
    pub missing: u64,
}

/// The part of `recorded` (in log-time order) that can be replayed from the flight's
/// start: every message up to the first [`Hole`] in the topics that are never thinned and
/// always contiguous from 0 (IMU, motion capture, motor commands), and the hole if there
/// is one. After a hole the nodes would meet their inputs with some missing, so nothing
/// after it can match; a hole at the start leaves nothing.
pub fn complete_prefix<'a, 'b>(recorded: &'b [Recorded<'a>]) -> (&'b [Recorded<'a>], Option<Hole>) {
    let earlier = |a: &Hole, b: &Hole| match (a.last_ns, b.last_ns) {
        (None, Some(_)) => true,
        (Some(x), Some(y)) => x < y,
        _ => false,
    };
    let mut hole: Option<Hole> = None;
    for topic in [
        Imu::TOPIC.service,
        MocapPose::TOPIC.service,
        MotorCommand::TOPIC.service,
    ] {
        let mut prev: Option<(u64, u64)> = None;
        for r in recorded.iter().filter(|r| r.topic == topic) {
            let (seq, stamp) = (seq_of(r.bytes), stamp_of(r.bytes));
            let found = match prev {
                None if seq > 0 => Some(Hole {
                    topic,
                    last_ns: None,
                    missing: seq,
                }),
                Some((p, last_ns)) if seq > p + 1 => Some(Hole {
                    topic,
                    last_ns: Some(last_ns),
                    missing: seq - p - 1,
                }),
                _ => None,
            };
            if let Some(h) = found {
                if hole.as_ref().is_none_or(|old| earlier(&h, old)) {
                    hole = Some(h);
                }
                break;
            }
            prev = Some((seq, stamp));
        }
    }
    match &hole {
        None => (recorded, None),
        Some(Hole { last_ns: None, .. }) => (&recorded[..0], hole),
        Some(Hole {
            last_ns: Some(last), ..
        }) => {
            // log-time order: the first message stamped after the hole's start (health is
            // logged at the stack time reached, whatever its own stamp)
            let end = recorded
                .iter()
                .position(|r| stamp_of(r.bytes) > *last && r.topic != ServiceHealth::TOPIC.service)
                .unwrap_or(recorded.len());
            (&recorded[..end], hole)
        }
    }
}
