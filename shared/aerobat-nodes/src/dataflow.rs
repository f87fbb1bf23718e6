//! The stack's dataflow, declared once: for each service of [`crate::SERVICES`], the
//! topics it reads and writes (entries of `aerobat_messages::TOPICS`), and under which
//! config each port is opened.
//!
//! This is the one place that says which service reads and writes which topic. The
//! replays take their inputs and compared outputs from it ([`crate::replay::Service`]),
//! `aerobat graph` prints it, and a test flies the real stack and checks every service's
//! ports on the live bus against it. The service shells open their ports themselves (their
//! loops differ by config); when a shell gains or loses a port, this table changes with
//! it, or that test fails.
//!
//! Not topics, so not here: the event service [`aerobat_messages::ESTIMATE_PERIOD_EVENT`]
//! (the estimator notifies it, the controller's estimate subscriber listens on it), and the
//! command line's own ports (`aerobat fly` and `aerobat mission` send mission requests,
//! `aerobat land|hold|disarm` operator commands, `aerobat status` reads health).

use crate::bridge::BackendKind;
use crate::config::{ClockMode, StackConfig};
use crate::estimator::ImuSource;
use crate::sim::HilMode;
use aerobat_messages::*;

/// A config condition a port depends on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cond {
    /// `stack.clock = "lockstep"`.
    Lockstep,
    /// `stack.clock = "realtime"`.
    Realtime,
    /// `bridge.backend = "sim"`: the bridge runs the inner loop and sends motor commands.
    MotorLevelBridge,
    /// `bridge.backend` is `"mavlink"` or `"betaflight"`: the autopilot runs the attitude
    /// loop ([`BackendKind::attitude_level`]).
    AttitudeLevelBridge,
    /// `sim.hil = "off"`: the sim flies Aerobat's motor commands.
    NoHil,
    /// `sim.hil` is a firmware (`"betaflight"`, `"ardupilot"`, `"px4"`): the sim flies the
    /// firmware's motor outputs and publishes them.
    Hil,
    /// `sim.hil = "betaflight"`.
    HilBetaflight,
    /// `estimator.imu_source = "sensor"`: the estimator integrates `aerobat/imu`.
    SensorImu,
    /// `estimator.imu_source = "autopilot"`: it integrates the autopilot's IMU.
    AutopilotImu,
    /// `gateway.publish` lists the topic (its service name): the gateway forwards it.
    GatewayPublishes(&'static str),
    /// `gateway.commands = true`: the gateway takes remote missions and commands.
    GatewayCommands,
    /// `gateway.mocap_in = true`: motion capture comes from the network, through the
    /// gateway.
    NetworkMocap,
    /// `gateway.mocap_in = false`: the sim publishes motion capture.
    SimMocap,
}

impl Cond {
    /// Whether `cfg` opens a port with this condition.
    pub fn holds(self, cfg: &StackConfig) -> bool {
        let attitude_level = cfg.bridge.backend.attitude_level();
        match self {
            Cond::Lockstep => cfg.stack.clock == ClockMode::Lockstep,
            Cond::Realtime => cfg.stack.clock == ClockMode::Realtime,
            Cond::MotorLevelBridge => !attitude_level,
            Cond::AttitudeLevelBridge => attitude_level,
            Cond::NoHil => cfg.sim.hil == HilMode::Off,
            Cond::Hil => cfg.sim.hil != HilMode::Off,
            Cond::HilBetaflight => cfg.sim.hil == HilMode::Betaflight,
            Cond::SensorImu => cfg.estimator.imu_source == ImuSource::Sensor,
            Cond::AutopilotImu => cfg.estimator.imu_source == ImuSource::Autopilot,
            Cond::GatewayPublishes(topic) => cfg.gateway.publish.contains_key(topic),
            Cond::GatewayCommands => cfg.gateway.commands,
            Cond::NetworkMocap => cfg.gateway.mocap_in,
            Cond::SimMocap => !cfg.gateway.mocap_in,
        }
    }

    /// The condition as config keys, e.g. `stack.clock = lockstep`.
    pub fn describe(self) -> &'static str {
        match self {
            Cond::Lockstep => "stack.clock = lockstep",
            Cond::Realtime => "stack.clock = realtime",
            Cond::MotorLevelBridge => "bridge.backend = sim",
            Cond::AttitudeLevelBridge => "bridge.backend = mavlink|betaflight",
            Cond::NoHil => "sim.hil = off",
            Cond::Hil => "sim.hil = betaflight|ardupilot|px4",
            Cond::HilBetaflight => "sim.hil = betaflight",
            Cond::SensorImu => "estimator.imu_source = sensor",
            Cond::AutopilotImu => "estimator.imu_source = autopilot",
            Cond::GatewayPublishes(_) => "gateway.publish lists it",
            Cond::GatewayCommands => "gateway.commands = true",
            Cond::NetworkMocap => "gateway.mocap_in = true",
            Cond::SimMocap => "gateway.mocap_in = false",
        }
    }
}

// The config types the conditions read, named so that a new backend or HIL mode is a
// compile error here (exhaustive matches) rather than a silently wrong graph.
const _: fn(BackendKind, HilMode, ImuSource) = |b, h, i| {
    match i {
        ImuSource::Sensor | ImuSource::Autopilot => {}
    }
    match b {
        BackendKind::Sim | BackendKind::Mavlink | BackendKind::Betaflight => {}
    }
    match h {
        HilMode::Off | HilMode::Betaflight | HilMode::Ardupilot | HilMode::Px4 => {}
    }
};

/// What a replay runs (`aerobat replay`, in-process or through the processes): the
/// nodes in lock-step, the bridge at motor level, the sim's own motor commands.
pub const REPLAY: &[Cond] = &[
    Cond::Lockstep,
    Cond::MotorLevelBridge,
    Cond::NoHil,
    Cond::SensorImu,
];

/// The order in which the inputs of one stamp reach the nodes (the step protocol of the
/// crate docs): the planner's messages, then the motion-capture frames, the attitude
/// commands, and last every other topic (IMU samples, estimates). What a replay feeds in
/// this order, each node meets at the point of its stream where the service did.
pub const STEP_ORDER: [&[&Topic]; 3] = [
    &[
        Trajectory::TOPIC,
        PlanStatus::TOPIC,
        MissionRequest::TOPIC,
        VehicleCommand::TOPIC,
    ],
    &[MocapPose::TOPIC],
    &[AttitudeCommand::TOPIC],
];

/// The rank of `topic` (a service name) in [`STEP_ORDER`]: lower first; every topic
/// not listed ranks last.
pub fn step_rank(topic: &str) -> u8 {
    let rank = STEP_ORDER
        .iter()
        .position(|group| group.iter().any(|t| t.service == topic))
        .unwrap_or(STEP_ORDER.len());
    rank as u8
}

/// How long a port stays open.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Lifetime {
    /// From the service's start to its stop.
    Running,
    /// Only while the service starts, closed before it is ready (the planner's check
    /// whether the stack is already flying, at a restart).
    Start,
}

/// One port of a service: a topic it reads or writes, and when.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Port {
    /// The topic (an entry of `aerobat_messages::TOPICS`).
    pub topic: &'static Topic,
    /// Conditions that must all hold for the port to be open (empty: always).
    pub only_if: &'static [Cond],
    /// How long it is open.
    pub lifetime: Lifetime,
}

impl Port {
    /// Always open, for the whole run.
    const fn always(topic: &'static Topic) -> Port {
        Port {
            topic,
            only_if: &[],
            lifetime: Lifetime::Running,
        }
    }

    /// Open for the whole run when every condition of `only_if` holds.
    const fn when(topic: &'static Topic, only_if: &'static [Cond]) -> Port {
        Port {
            topic,
            only_if,
            lifetime: Lifetime::Running,
        }
    }

    /// Whether the port is on `topic` (by service name: the table's names are unique,
    /// while the address of a `const` table's entry is not).
    pub fn is_on(&self, topic: &Topic) -> bool {
        self.topic.service == topic.service
    }

    /// Whether `cfg` opens this port.
    pub fn opened_by(&self, cfg: &StackConfig) -> bool {
        self.only_if.iter().all(|c| c.holds(cfg))
    }

    /// Whether a run where exactly the conditions of `set` hold opens this port, for
    /// the whole run (e.g. [`REPLAY`]).
    pub fn open_while_running_under(&self, set: &[Cond]) -> bool {
        self.lifetime == Lifetime::Running && self.only_if.iter().all(|c| set.contains(c))
    }

    /// The conditions, joined with `and` (empty when always open).
    pub fn conditions(&self) -> String {
        let mut s: Vec<&str> = self.only_if.iter().map(|c| c.describe()).collect();
        if self.lifetime == Lifetime::Start {
            s.push("at start only");
        }
        s.join(" and ")
    }
}

/// What one service reads and writes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ServicePorts {
    /// The service's name (an entry of [`crate::SERVICES`]; also its iceoryx2 node name).
    pub service: &'static str,
    /// The topics it subscribes to.
    pub reads: &'static [Port],
    /// The topics it publishes.
    pub writes: &'static [Port],
}

impl ServicePorts {
    /// The topics it reads under `cfg`, for the whole run (in declaration order).
    pub fn reads_under(&self, cfg: &StackConfig) -> Vec<&'static Topic> {
        running_under(self.reads, cfg)
    }

    /// The topics it writes under `cfg`, for the whole run (in declaration order).
    pub fn writes_under(&self, cfg: &StackConfig) -> Vec<&'static Topic> {
        running_under(self.writes, cfg)
    }
}

fn running_under(ports: &[Port], cfg: &StackConfig) -> Vec<&'static Topic> {
    ports
        .iter()
        .filter(|p| p.lifetime == Lifetime::Running && p.opened_by(cfg))
        .map(|p| p.topic)
        .collect()
}

use Cond::*;

/// Every service's heartbeat (`aerobat_runtime::Health`).
const HEALTH: Port = Port::always(ServiceHealth::TOPIC);

/// The dataflow of the stack: one entry per service, in [`crate::SERVICES`] order.
pub const DATAFLOW: [ServicePorts; 7] = [
    ServicePorts {
        service: "sim",
        reads: &[
            Port::when(MotorCommand::TOPIC, &[NoHil]),
            // the start of a new plan ends a lock-step pause on the ground
            Port::when(Trajectory::TOPIC, &[NoHil, Lockstep]),
            Port::when(AutopilotStatus::TOPIC, &[HilBetaflight]),
        ],
        writes: &[
            Port::always(SimTruth::TOPIC),
            Port::when(MocapPose::TOPIC, &[SimMocap]),
            Port::always(Imu::TOPIC),
            // the firmware's motor outputs, for the recording
            Port::when(MotorCommand::TOPIC, &[Hil]),
            HEALTH,
        ],
    },
    ServicePorts {
        service: "estimator",
        reads: &[
            Port::when(Imu::TOPIC, &[SensorImu]),
            Port::when(AutopilotState::TOPIC, &[AutopilotImu]),
            Port::always(MocapPose::TOPIC),
        ],
        writes: &[Port::always(StateEstimate::TOPIC), HEALTH],
    },
    ServicePorts {
        service: "planner",
        reads: &[
            Port::always(MissionRequest::TOPIC),
            Port::always(VehicleCommand::TOPIC),
            Port {
                topic: StateEstimate::TOPIC,
                only_if: &[],
                lifetime: Lifetime::Start,
            },
        ],
        writes: &[
            Port::always(Trajectory::TOPIC),
            Port::always(PlanStatus::TOPIC),
            HEALTH,
        ],
    },
    ServicePorts {
        service: "controller",
        reads: &[
            Port::always(StateEstimate::TOPIC),
            Port::always(Trajectory::TOPIC),
            Port::always(PlanStatus::TOPIC),
            Port::always(MissionRequest::TOPIC),
            Port::always(VehicleCommand::TOPIC),
        ],
        writes: &[Port::always(AttitudeCommand::TOPIC), HEALTH],
    },
    ServicePorts {
        service: "bridge",
        reads: &[
            Port::always(StateEstimate::TOPIC),
            Port::always(AttitudeCommand::TOPIC),
            // real time only: the no-estimate failsafe flies on the IMU
            Port::when(Imu::TOPIC, &[MotorLevelBridge, Realtime]),
            Port::when(MocapPose::TOPIC, &[AttitudeLevelBridge]),
        ],
        writes: &[
            Port::when(MotorCommand::TOPIC, &[MotorLevelBridge]),
            Port::when(AutopilotStatus::TOPIC, &[AttitudeLevelBridge]),
            Port::when(AutopilotState::TOPIC, &[AttitudeLevelBridge]),
            HEALTH,
        ],
    },
    ServicePorts {
        service: "recorder",
        // every topic of the table, in its order (the MCAP channel ids)
        reads: &[
            Port::always(&TOPICS[0]),
            Port::always(&TOPICS[1]),
            Port::always(&TOPICS[2]),
            Port::always(&TOPICS[3]),
            Port::always(&TOPICS[4]),
            Port::always(&TOPICS[5]),
            Port::always(&TOPICS[6]),
            Port::always(&TOPICS[7]),
            Port::always(&TOPICS[8]),
            Port::always(&TOPICS[9]),
            Port::always(&TOPICS[10]),
            Port::always(&TOPICS[11]),
            Port::always(&TOPICS[12]),
        ],
        writes: &[HEALTH],
    },
    ServicePorts {
        service: "gateway",
        // the newest stack time (a remote mission's stamp), the planner's answers and
        // every service's health are read always; the rest as `gateway.publish` says
        reads: &[
            Port::when(&TOPICS[0], GW[0]),
            Port::when(&TOPICS[1], GW[1]),
            Port::when(&TOPICS[2], GW[2]),
            Port::always(&TOPICS[3]),
            Port::when(&TOPICS[4], GW[4]),
            Port::when(&TOPICS[5], GW[5]),
            Port::always(&TOPICS[6]),
            Port::when(&TOPICS[7], GW[7]),
            Port::when(&TOPICS[8], GW[8]),
            Port::always(&TOPICS[9]),
            Port::when(&TOPICS[10], GW[10]),
            Port::when(&TOPICS[11], GW[11]),
            Port::when(&TOPICS[12], GW[12]),
        ],
        writes: &[
            Port::when(MocapPose::TOPIC, &[NetworkMocap]),
            Port::when(MissionRequest::TOPIC, &[GatewayCommands]),
            Port::when(VehicleCommand::TOPIC, &[GatewayCommands]),
            HEALTH,
        ],
    },
];

/// The gateway's condition per topic of the table (index as in `TOPICS`).
const GW: [&[Cond]; 13] = [
    &[GatewayPublishes(TOPICS[0].service)],
    &[GatewayPublishes(TOPICS[1].service)],
    &[GatewayPublishes(TOPICS[2].service)],
    &[GatewayPublishes(TOPICS[3].service)],
    &[GatewayPublishes(TOPICS[4].service)],
    &[GatewayPublishes(TOPICS[5].service)],
    &[GatewayPublishes(TOPICS[6].service)],
    &[GatewayPublishes(TOPICS[7].service)],
    &[GatewayPublishes(TOPICS[8].service)],
    &[GatewayPublishes(TOPICS[9].service)],
    &[GatewayPublishes(TOPICS[10].service)],
    &[GatewayPublishes(TOPICS[11].service)],
    &[GatewayPublishes(TOPICS[12].service)],
];

/// The declaration of `service` (a name of [`crate::SERVICES`]).
pub fn ports_of(service: &str) -> Option<&'static ServicePorts> {
    DATAFLOW.iter().find(|s| s.service == service)
}

/// One edge of the dataflow graph: `writer` publishes `topic`, `reader` subscribes to it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Edge {
    /// The publishing service.
    pub writer: &'static str,
    /// The topic.
    pub topic: &'static Topic,
    /// The subscribing service.
    pub reader: &'static str,
}

/// Every `writer -> topic -> reader` of the declaration whose two ports `cfg` opens
/// (`None`: every port, whatever the config), start-only ports included, in
/// (topic table, writer, reader) order.
pub fn edges(cfg: Option<&StackConfig>) -> Vec<Edge> {
    let open = |p: &Port| cfg.is_none_or(|c| p.opened_by(c));
    let mut out = Vec::new();
    for topic in TOPICS {
        for w in DATAFLOW.iter() {
            if !w.writes.iter().any(|p| p.is_on(topic) && open(p)) {
                continue;
            }
            for r in DATAFLOW.iter() {
                if r.reads.iter().any(|p| p.is_on(topic) && open(p)) {
                    out.push(Edge {
                        writer: w.service,
                        topic,
                        reader: r.service,
                    });
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_entry_per_service_in_services_order() {
        // GIVEN the service names of the stack; WHEN the declaration is listed
        let names: Vec<&str> = DATAFLOW.iter().map(|s| s.service).collect();
        // THEN it has one entry per service, in the same order
        assert_eq!(names, crate::SERVICES);
    }

    #[test]
    fn every_port_is_a_topic_of_the_table_and_every_service_beats() {
        // GIVEN the declaration (WHEN each port is looked up in the table)
        for s in DATAFLOW {
            for p in s.reads.iter().chain(s.writes) {
                // THEN every port's topic is an entry of the table (every field equal)
                assert!(
                    TOPICS.iter().any(|t| t == p.topic),
                    "{}: {} is not in TOPICS",
                    s.service,
                    p.topic.service
                );
            }
            // AND every service publishes its health
            assert!(s.writes.contains(&HEALTH), "{} has no health port", s.service);
        }
    }

    #[test]
    fn each_replayable_service_finds_its_own_entry() {
        // GIVEN the services a replay can run; WHEN each looks up its declaration
        for s in crate::replay::Service::ALL {
            // THEN it is the entry of its own name
            assert_eq!(s.ports().service, s.name());
        }
    }

    #[test]
    fn the_recorder_reads_the_whole_table_in_order() {
        // GIVEN the topic table; WHEN the recorder's reads are listed
        let reads: Vec<&str> = DATAFLOW[5].reads.iter().map(|p| p.topic.service).collect();
        let table: Vec<&str> = TOPICS.iter().map(|t| t.service).collect();
        // THEN they are the table
        assert_eq!(reads, table);
    }

    #[test]
    fn conditions_follow_the_config() {
        // GIVEN the default config (lock-step, sim backend, no HIL) and a real-time
        // MAVLink one with Betaflight HIL
        let lockstep = StackConfig::default();
        let mut other = StackConfig::default();
        other.stack.clock = ClockMode::Realtime;
        other.bridge.backend = BackendKind::Mavlink;
        other.sim.hil = HilMode::Betaflight;
        let bridge = ports_of("bridge").unwrap();
        let sim = ports_of("sim").unwrap();
        // THEN the bridge sends motor commands in the first and autopilot telemetry in
        // the second, and the sim flies motor commands only without HIL
        assert!(bridge.writes_under(&lockstep).contains(&MotorCommand::TOPIC));
        assert!(!bridge.writes_under(&other).contains(&MotorCommand::TOPIC));
        assert!(bridge.writes_under(&other).contains(&AutopilotState::TOPIC));
        assert!(sim.reads_under(&lockstep).contains(&MotorCommand::TOPIC));
        assert_eq!(sim.reads_under(&other), vec![AutopilotStatus::TOPIC]);
        assert!(sim.writes_under(&other).contains(&MotorCommand::TOPIC));
        // AND the whole-table edges hold the union of both
        let all = edges(None);
        let has = |w: &str, t: &Topic, r: &str| {
            all.iter()
                .any(|e| e.writer == w && e.topic.service == t.service && e.reader == r)
        };
        assert!(has("bridge", MotorCommand::TOPIC, "sim"));
        assert!(has("bridge", AutopilotStatus::TOPIC, "sim"));
        assert!(!edges(Some(&lockstep))
            .iter()
            .any(|e| e.topic == AutopilotStatus::TOPIC));
    }
}
