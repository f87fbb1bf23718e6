//! `config/stack.toml`: one file every service of a stack reads.
//!
//! Paths inside it are relative to the file's own folder. The `[stack]` table names the
//! vehicle file, the mission flown at start (optional), the clock, the seed and the
//! recordings folder; each service has its own table (`[sim]`, `[estimator]`,
//! `[planner]`, `[controller]`, `[bridge]`, `[recorder]`, `[lockstep]`, `[supervisor]`,
//! `[viewer]`, `[gateway]`)
//! whose every key has a default. Unknown keys are refused (a typo is an error, never
//! silently ignored), and every error names the file and the dotted field.

use crate::bridge::BridgeConfig;
use crate::controller::ControllerConfig;
use crate::error::ConfigError;
use crate::estimator::EstimatorConfig;
use crate::planner::PlannerConfig;
use crate::sim::SimConfig;
use aerobat_planner::Mission;
use aerobat_vehicle::VehicleConfig;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Which clock drives the stack.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ClockMode {
    /// The simulator's time drives everything: each service waits (at most
    /// [`LockstepConfig::step_timeout_ms`] of wall time) for the outputs it needs for
    /// the current step, so a flight runs as fast as the processes allow and gives the
    /// same messages on every run.
    #[default]
    Lockstep,
    /// Wall clock (`CLOCK_MONOTONIC`) at the same rates, for the flight computer.
    Realtime,
}

/// `[stack]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StackSection {
    /// Clock mode, `"lockstep"` (default) or `"realtime"`.
    pub clock: ClockMode,
    /// iceoryx2 prefix of this stack instance (the environment variable `AEROBAT_PREFIX`
    /// overrides it); letters, digits, `_` and `-`.
    pub prefix: String,
    /// Vehicle file (relative to this file).
    pub vehicle: PathBuf,
    /// Mission flown at start (relative to this file); none: the vehicle waits on the
    /// ground for `aerobat mission`.
    pub mission: Option<PathBuf>,
    /// Seed of every random generator (sensor noise), so a lock-step flight is
    /// reproducible.
    pub seed: u64,
    /// Folder the recorder writes MCAP files to (relative to this file).
    pub recordings: PathBuf,
    /// Where the vehicle stands at start: `[x, y]`, m (inertial; on the ground, z = 0).
    /// The sim starts there, landed, and the planner takes off from there.
    pub home: [f64; 2],
    /// Heading at start, deg.
    pub home_yaw_deg: f64,
    /// Real-time clock only: `SCHED_FIFO` priority (1..=99) of the services whose loops
    /// run at 1 kHz or on its messages (sim, estimator, controller, bridge), so a tick
    /// or an estimate is served as soon as it is due; 0 (default): normal scheduling.
    /// Needs the right to it (root, `CAP_SYS_NICE`, or systemd's `LimitRTPRIO`); without
    /// it the service warns and runs with normal scheduling.
    pub realtime_priority: u8,
    /// Both clocks: the CPU wake-up latency every service asks the kernel for while it
    /// runs (PM QoS, `/dev/cpu_dma_latency`), us. The kernel then keeps idle CPUs out of
    /// sleep states slower to leave than this (with 0 an idle CPU polls), so a message
    /// wakes its service in microseconds instead of waiting for a CPU to come out of a
    /// halt: on the project's 2-core VM a lock-step flight runs about 1.7 times faster and
    /// a bus hop's median drops by a quarter. The price is power: idle CPUs stay busy.
    /// Unset (default): the system's setting. Needs write access to
    /// `/dev/cpu_dma_latency` (root); without it each service warns and runs on.
    pub cpu_wakeup_latency_us: Option<u32>,
}

impl Default for StackSection {
    fn default() -> Self {
        Self {
            clock: ClockMode::Lockstep,
            prefix: "aerobat".into(),
            vehicle: "vehicles/acl-variable-pitch.toml".into(),
            mission: None,
            seed: 1,
            recordings: "../recordings".into(),
            home: [0.0, 0.0],
            home_yaw_deg: 0.0,
            realtime_priority: 0,
            cpu_wakeup_latency_us: None,
        }
    }
}

/// `[lockstep]`: how long simulated time waits for a missing output.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LockstepConfig {
    /// Wall-clock wait for the output a step needs (the motor command at the sim, the
    /// attitude command at the bridge) before the step goes on without it, ms. A killed
    /// service therefore slows simulated time down but never stops it.
    pub step_timeout_ms: u64,
    /// Wall-clock wait of the controller for the planner's answer to a mission request
    /// once simulated time reaches the trajectory's start, ms.
    pub plan_timeout_ms: u64,
}

impl Default for LockstepConfig {
    fn default() -> Self {
        Self {
            step_timeout_ms: 250,
            plan_timeout_ms: 10_000,
        }
    }
}

/// `[recorder]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecorderConfig {
    /// Record the bus (default true).
    pub enabled: bool,
    /// Longest time between two flushes of the MCAP file, s (at most 1).
    pub flush_interval_s: f64,
    /// How often the recorder drains its subscribers, ms (wall clock).
    pub drain_period_ms: u64,
    /// File name inside `stack.recordings`; empty: `flight-<UTC date and time>.mcap`.
    pub file: String,
    /// Thinned topics: topic name -> N, record only the messages whose `header.seq` is a
    /// multiple of N (gaps are still counted on every message received). Only the topics
    /// of [`THINNABLE`] (a replay rebuilds or does not need them); default: none, every
    /// message is recorded. The reference flights in `recordings/` use it to stay small.
    pub keep_every: std::collections::BTreeMap<String, u64>,
    /// Also write the Foxglove view of the flight (`foxglove/*` topics, README
    /// "Foxglove"; default true). The live viewer serves them either way.
    pub foxglove: bool,
    /// Size limit of one file of the recording, MB (10^6 bytes; 0, the default: none).
    /// A file about to pass it is finished and the recording goes on in the next part
    /// (`<stem>.1.mcap`, `<stem>.2.mcap`...), each a complete MCAP that replays alone.
    /// 0 or at least [`MIN_FILE_MB`].
    pub max_file_mb: f64,
    /// Stack-time span of one file, s (message log times; 0, the default: none); the
    /// same rotation as `max_file_mb`. 0 or at least [`MIN_FILE_S`].
    pub max_file_s: f64,
    /// Parts of one recording kept (0, the default: all): after a rotation the oldest
    /// parts (and their sidecars) beyond this many, the part being written included, are
    /// deleted. 0 or at least 2; needs `max_file_mb` or `max_file_s`.
    pub keep_files: u32,
    /// Free-space floor of the recordings folder, MB (10^6 bytes; 0: none). Checked when
    /// a file is opened and then about once a second (wall clock): below it the recorder
    /// deletes the oldest finished parts of this recording when `keep_files` is set, and
    /// if that does not lift it, finishes the file and stops writing (health ERROR; the
    /// flight goes on). Default 500.
    pub min_free_mb: f64,
}

/// Smallest non-zero `recorder.max_file_mb`, MB: a part also holds the embedded files,
/// the schemas (twice: once more in the summary) and the indexes, tens of kB with the
/// Foxglove view, and always at least one message.
pub const MIN_FILE_MB: f64 = 0.1;

/// Smallest non-zero `recorder.max_file_s`, s.
pub const MIN_FILE_S: f64 = 1.0;

/// Topics `recorder.keep_every` may thin: the state estimate (a replay of the controller
/// or bridge then rebuilds it with the estimator node, checked on the messages kept) and
/// the simulator's truth (no service reads it).
pub const THINNABLE: [&str; 2] = ["aerobat/estimate", "aerobat/sim/truth"];

impl RecorderConfig {
    /// The `keep_every` of `topic` (1: every message).
    pub fn keep_every_of(&self, topic: &str) -> u64 {
        self.keep_every.get(topic).copied().unwrap_or(1)
    }

    /// Whether a limit rotates the recording into parts.
    pub fn rotates(&self) -> bool {
        self.max_file_mb > 0.0 || self.max_file_s > 0.0
    }

    /// Checks the size, span, ring and floor keys; the error is `(dotted field, reason)`.
    fn validate_limits(&self) -> Result<(), (String, String)> {
        let limit = |key: &str, v: f64, min: f64, unit: &str| {
            if v.is_finite() && (v == 0.0 || v >= min) {
                Ok(())
            } else {
                Err((
                    format!("recorder.{key}"),
                    format!("must be 0 (no limit) or a finite value >= {min} {unit}, got {v}"),
                ))
            }
        };
        limit("max_file_mb", self.max_file_mb, MIN_FILE_MB, "MB")?;
        limit("max_file_s", self.max_file_s, MIN_FILE_S, "s")?;
        if !(self.min_free_mb.is_finite() && self.min_free_mb >= 0.0) {
            return Err((
                "recorder.min_free_mb".into(),
                format!(
                    "must be a finite value >= 0 MB (0: no floor), got {}",
                    self.min_free_mb
                ),
            ));
        }
        if self.keep_files == 1 {
            return Err((
                "recorder.keep_files".into(),
                "must be 0 (keep all) or >= 2: 1 would delete each part as soon as it is finished".into(),
            ));
        }
        if self.keep_files > 0 && !self.rotates() {
            return Err((
                "recorder.keep_files".into(),
                format!(
                    "{} parts, but nothing rotates the recording: set recorder.max_file_mb or \
                     recorder.max_file_s, or keep_files = 0",
                    self.keep_files
                ),
            ));
        }
        Ok(())
    }
}

impl Default for RecorderConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            flush_interval_s: 1.0,
            drain_period_ms: 5,
            file: String::new(),
            keep_every: Default::default(),
            foxglove: true,
            max_file_mb: 0.0,
            max_file_s: 0.0,
            keep_files: 0,
            min_free_mb: 500.0,
        }
    }
}

/// `[viewer]`: the live Foxglove view served by the recorder.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ViewerConfig {
    /// `host:port` to serve the Foxglove WebSocket protocol on (e.g. `"127.0.0.1:8765"`;
    /// port 0: the system picks one, the recorder logs it); empty (default): off. Keep it
    /// on loopback and reach it through an SSH tunnel: the server has no authentication.
    pub listen: String,
}

impl ViewerConfig {
    /// The address to serve on, `None` when off; the error says what is wrong.
    pub fn address(&self) -> Result<Option<std::net::SocketAddr>, String> {
        if self.listen.trim().is_empty() {
            return Ok(None);
        }
        self.listen.trim().parse().map(Some).map_err(|e| {
            format!(
                "`{}`: not an IP address and port such as \"127.0.0.1:8765\" ({e})",
                self.listen
            )
        })
    }
}

/// `[gateway]`: the bus bridged to Zenoh for a ground station, remote commands and a
/// lab's other hosts (the `gateway` service; it runs when `supervisor.services` lists it).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GatewayConfig {
    /// Vehicle name: Zenoh keys are `aerobat/<vehicle>/<topic>`; letters, digits, `_`
    /// and `-` (empty, the default: `stack.prefix`).
    pub vehicle: String,
    /// Zenoh config file (JSON5, relative to this file): endpoints, authentication and
    /// access control (`config/zenoh/*.json5`, README "Lab setup"); empty: Zenoh's
    /// defaults with multicast scouting off.
    pub zenoh_config: PathBuf,
    /// Zenoh mode when `zenoh_config` is empty: `"peer"` (default), `"client"` or
    /// `"router"`.
    pub mode: String,
    /// Zenoh endpoints to listen on (e.g. `"tcp/127.0.0.1:7447"`); when given, they
    /// replace the file's.
    pub listen: Vec<String>,
    /// Zenoh endpoints to connect to (a router, e.g. `"tcp/10.0.0.1:7447"`); when given,
    /// they replace the file's.
    pub connect: Vec<String>,
    /// The bus topics put on Zenoh (service names of the topic table), each with its
    /// rate, Hz (thinned by message stamp; 0: every message). Empty (the default):
    /// nothing leaves the host.
    pub publish: std::collections::BTreeMap<String, f64>,
    /// Whether remote commands (`aerobat/<vehicle>/cmd/...`: a mission, land, hold,
    /// disarm) are taken
    /// (default false). Who may send them is the Zenoh config's access control.
    pub commands: bool,
    /// Messages waiting for the network at most; more are dropped and counted (the bus
    /// side never waits for the network).
    pub queue: usize,
    /// Take motion capture from the network: poses a lab's mocap computer puts on
    /// `aerobat/<vehicle>/mocap`, stamped on its own clock, published on the bus on the
    /// stack's (default false; real time only; the simulator then publishes none).
    pub mocap_in: bool,
    /// A network pose taken longer than this before it arrived is refused and counted
    /// (as is one from the future: taken after it was sent), ms.
    pub mocap_max_age_ms: f64,
    /// Run the gateway under `SCHED_IDLE` in real time (default true): every process of
    /// the flight stack then takes a core from it at once, so its Zenoh threads never
    /// delay a 1 kHz tick; it runs in the time they leave. Lock-step ignores it (no
    /// wall-clock deadline to protect; a busy lock-step loop would starve the gateway), and
    /// so does `mocap_in` (the poses feed the estimator: that path is part of the flight).
    pub idle_priority: bool,
}

impl Default for GatewayConfig {
    fn default() -> Self {
        Self {
            vehicle: String::new(),
            zenoh_config: PathBuf::new(),
            mode: "peer".into(),
            listen: vec![],
            connect: vec![],
            publish: Default::default(),
            commands: false,
            queue: 256,
            mocap_in: false,
            mocap_max_age_ms: 100.0,
            idle_priority: true,
        }
    }
}

/// Topics `gateway.publish` may name at a rate above [`GATEWAY_FAST_LIMIT_HZ`] or at 0
/// (every message): the sporadic and slow ones. A 1 kHz stream goes at a display rate
/// unless it is asked for at its own rate explicitly (its nominal rate).
pub const GATEWAY_FAST_LIMIT_HZ: f64 = 100.0;

impl GatewayConfig {
    /// The vehicle name: `vehicle`, else `prefix`.
    pub fn vehicle_name<'a>(&'a self, prefix: &'a str) -> &'a str {
        if self.vehicle.is_empty() {
            prefix
        } else {
            &self.vehicle
        }
    }

    /// Checks the section; the error is `(dotted field, reason)`.
    pub fn validate(&self) -> Result<(), (String, String)> {
        if !self
            .vehicle
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        {
            return Err((
                "gateway.vehicle".into(),
                format!("`{}`: use letters, digits, `_` and `-` only", self.vehicle),
            ));
        }
        if !["peer", "client", "router"].contains(&self.mode.as_str()) {
            return Err((
                "gateway.mode".into(),
                format!("`{}`: one of \"peer\", \"client\", \"router\"", self.mode),
            ));
        }
        for (key, list) in [("listen", &self.listen), ("connect", &self.connect)] {
            for (i, e) in list.iter().enumerate() {
                let ok = e.split_once('/').is_some_and(|(proto, addr)| {
                    !proto.is_empty() && proto.chars().all(|c| c.is_ascii_alphanumeric()) && !addr.is_empty()
                });
                if !ok {
                    return Err((
                        format!("gateway.{key}[{i}]"),
                        format!("`{e}`: a Zenoh endpoint such as \"tcp/127.0.0.1:7447\""),
                    ));
                }
            }
        }
        for (topic, rate) in &self.publish {
            let field = format!("gateway.publish.\"{topic}\"");
            let Some(t) = aerobat_messages::TOPICS.iter().find(|t| t.service == topic) else {
                let names: Vec<&str> = aerobat_messages::TOPICS.iter().map(|t| t.service).collect();
                return Err((field, format!("not a topic of the bus (one of {names:?})")));
            };
            if !(rate.is_finite() && *rate >= 0.0) {
                return Err((field, format!("{rate}: a rate in Hz >= 0 (0: every message)")));
            }
            let every = *rate == 0.0 || *rate >= t.rate_hz;
            if t.rate_hz > GATEWAY_FAST_LIMIT_HZ && every && *rate != t.rate_hz {
                return Err((
                    field,
                    format!(
                        "a {} Hz stream: give a display rate below {GATEWAY_FAST_LIMIT_HZ} Hz, \
                         or {} to send every message",
                        t.rate_hz, t.rate_hz
                    ),
                ));
            }
        }
        let age = self.mocap_max_age_ms;
        if !(age.is_finite() && age > 0.0 && age <= 10_000.0) {
            return Err((
                "gateway.mocap_max_age_ms".into(),
                format!("{age}: in (0, 10000] ms"),
            ));
        }
        if self.mocap_in
            && self
                .publish
                .contains_key(<aerobat_messages::MocapPose as aerobat_messages::BusMessage>::TOPIC.service)
        {
            return Err((
                "gateway.mocap_in".into(),
                "takes poses from aerobat/<vehicle>/mocap, which gateway.publish also puts \
                 \"aerobat/mocap\" on: the gateway would take its own frames back (remove one)"
                    .into(),
            ));
        }
        if self.queue == 0 || self.queue > 65536 {
            return Err((
                "gateway.queue".into(),
                format!("{}: 1..=65536 messages", self.queue),
            ));
        }
        Ok(())
    }
}

/// `[supervisor]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SupervisorConfig {
    /// Services started, in start order (shutdown runs in reverse, the recorder last).
    pub services: Vec<String>,
    /// Wait before restarting a service that exited, s, one entry per consecutive
    /// restart (the last repeats); reset after the service ran for 10 s.
    pub restart_backoff_s: Vec<f64>,
    /// Wall-clock time a service gets to exit after SIGTERM before SIGKILL, s.
    pub stop_timeout_s: f64,
    /// Watchdog: a sim, estimator, controller or bridge whose newest heartbeat (its health
    /// message, published every `aerobat_runtime::HEALTH_PERIOD`, 10 ms, from its loop) is
    /// older than this is killed (SIGKILL) and restarted, ms of wall time (default 50). In
    /// lock-step `lockstep.step_timeout_ms` is added (and for the controller
    /// `lockstep.plan_timeout_ms`): the waits a lock-step loop may block in. 0: off.
    pub heartbeat_deadline_ms: u64,
    /// The same for the planner, the recorder and the gateway (which may be busy planning
    /// or writing a chunk for longer, and are off the flight path), ms (default 5000).
    /// 0: off.
    pub heartbeat_deadline_slow_ms: u64,
    /// Services kept with a hot standby: a second process started, its config loaded and
    /// its bus open, that takes over warm when the running one dies (any of
    /// [`STANDBY_SERVICES`]; default all four, empty: none; one not in `services` is not
    /// started, so has none).
    pub standby: Vec<String>,
}

/// The services that can have a hot standby: those that resume from a checkpoint (the
/// sim resumes the world from its truth and the recorder starts a new file, both at
/// their restart).
pub const STANDBY_SERVICES: [&str; 4] = ["planner", "estimator", "controller", "bridge"];

impl Default for SupervisorConfig {
    fn default() -> Self {
        Self {
            services: ["recorder", "planner", "estimator", "controller", "bridge", "sim"]
                .iter()
                .map(|s| s.to_string())
                .collect(),
            restart_backoff_s: vec![0.0, 0.2, 0.5, 1.0, 2.0],
            stop_timeout_s: 3.0,
            heartbeat_deadline_ms: 50,
            heartbeat_deadline_slow_ms: 5000,
            standby: STANDBY_SERVICES.iter().map(|s| s.to_string()).collect(),
        }
    }
}

/// The whole `config/stack.toml`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StackConfig {
    /// `[stack]`.
    pub stack: StackSection,
    /// `[lockstep]`.
    pub lockstep: LockstepConfig,
    /// `[sim]`.
    pub sim: SimConfig,
    /// `[estimator]`.
    pub estimator: EstimatorConfig,
    /// `[planner]`.
    pub planner: PlannerConfig,
    /// `[controller]`.
    pub controller: ControllerConfig,
    /// `[bridge]`.
    pub bridge: BridgeConfig,
    /// `[recorder]`.
    pub recorder: RecorderConfig,
    /// `[supervisor]`.
    pub supervisor: SupervisorConfig,
    /// `[viewer]`.
    pub viewer: ViewerConfig,
    /// `[gateway]`.
    pub gateway: GatewayConfig,
}

/// A stack config with the files it names, loaded and checked.
#[derive(Clone, Debug)]
pub struct LoadedStack {
    /// The config, with `stack.vehicle`, `stack.mission` and `stack.recordings` made
    /// absolute (or relative to the working directory when the file's own path was).
    pub config: StackConfig,
    /// The file it came from.
    pub path: PathBuf,
    /// The vehicle file, parsed and validated.
    pub vehicle: VehicleConfig,
    /// The start mission, parsed (planned by the planner).
    pub mission: Option<Mission>,
}

impl StackConfig {
    /// Parses the text of a stack config; `origin` names the file in errors (no file
    /// named in it is read).
    pub fn parse(text: &str, origin: impl AsRef<Path>) -> Result<Self, ConfigError> {
        let path = origin.as_ref().to_path_buf();
        let mut cfg: Self = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: path.clone(),
            message: e.to_string().trim_end().to_string(),
        })?;
        cfg.fill_estimator_noise();
        cfg.validate()
            .map_err(|(field, reason)| ConfigError::Invalid { path, field, reason })?;
        Ok(cfg)
    }

    /// A file without `[estimator.noise]` (nor `[estimator.filter]`) was written when the
    /// estimator matched its noise model to `[sim]`'s sensor models: give it those, so
    /// every such file (the reference recordings' among them) means what it meant. The
    /// estimator node itself reads only `[estimator]`.
    fn fill_estimator_noise(&mut self) {
        let e = &mut self.estimator;
        if e.noise.is_none() && e.filter.is_none() {
            e.noise = Some(crate::estimator::NoiseModel {
                imu: self.sim.imu.clone(),
                mocap: self.sim.mocap.clone(),
            });
        }
    }

    /// Checks every section; the error is `(dotted field, reason)`.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let s = &self.stack;
        if s.prefix.is_empty()
            || !s
                .prefix
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        {
            return Err((
                "stack.prefix".into(),
                format!("`{}`: use letters, digits, `_` and `-` only", s.prefix),
            ));
        }
        if s.realtime_priority > 99 {
            return Err((
                "stack.realtime_priority".into(),
                format!("{}: 0 (off) or 1..=99", s.realtime_priority),
            ));
        }
        if !(s.home.iter().all(|v| v.is_finite()) && s.home_yaw_deg.is_finite()) {
            return Err(("stack.home".into(), "must be finite".into()));
        }
        if self.lockstep.step_timeout_ms == 0 {
            return Err(("lockstep.step_timeout_ms".into(), "must be > 0".into()));
        }
        if self.lockstep.plan_timeout_ms == 0 {
            return Err(("lockstep.plan_timeout_ms".into(), "must be > 0".into()));
        }
        let r = &self.recorder;
        if !(r.flush_interval_s > 0.0 && r.flush_interval_s <= 1.0) {
            return Err((
                "recorder.flush_interval_s".into(),
                format!("must be in (0, 1] s, got {}", r.flush_interval_s),
            ));
        }
        if r.drain_period_ms == 0 || r.drain_period_ms > 100 {
            return Err((
                "recorder.drain_period_ms".into(),
                format!("must be in 1..=100 ms, got {}", r.drain_period_ms),
            ));
        }
        if r.file.contains('/') {
            return Err(("recorder.file".into(), "a file name, not a path".into()));
        }
        for (topic, n) in &r.keep_every {
            let field = format!("recorder.keep_every.\"{topic}\"");
            if !THINNABLE.contains(&topic.as_str()) {
                return Err((
                    field,
                    format!("only {THINNABLE:?} can be thinned (replay needs every other message)"),
                ));
            }
            if *n == 0 {
                return Err((field, "must be >= 1".into()));
            }
        }
        r.validate_limits()?;
        if let Err(reason) = self.viewer.address() {
            return Err(("viewer.listen".into(), reason));
        }
        self.gateway.validate()?;
        let sv = &self.supervisor;
        if self.gateway.mocap_in {
            if self.stack.clock != ClockMode::Realtime {
                return Err((
                    "gateway.mocap_in".into(),
                    "needs stack.clock = \"realtime\" (a mocap computer keeps the wall clock)".into(),
                ));
            }
            if !sv.services.iter().any(|s| s == "gateway") {
                return Err((
                    "gateway.mocap_in".into(),
                    "needs \"gateway\" in supervisor.services (else no motion capture at all)".into(),
                ));
            }
        }
        for (i, name) in sv.services.iter().enumerate() {
            if !crate::SERVICES.contains(&name.as_str()) {
                return Err((
                    format!("supervisor.services[{i}]"),
                    format!("`{name}` is not a service (one of {:?})", crate::SERVICES),
                ));
            }
        }
        for (i, name) in sv.standby.iter().enumerate() {
            if !STANDBY_SERVICES.contains(&name.as_str()) {
                return Err((
                    format!("supervisor.standby[{i}]"),
                    format!("`{name}` cannot have a standby: one of {STANDBY_SERVICES:?}"),
                ));
            }
        }
        if sv.restart_backoff_s.is_empty()
            || sv.restart_backoff_s.iter().any(|b| !(b.is_finite() && *b >= 0.0))
        {
            return Err((
                "supervisor.restart_backoff_s".into(),
                "one or more finite waits >= 0 s".into(),
            ));
        }
        if !(sv.stop_timeout_s > 0.0 && sv.stop_timeout_s.is_finite()) {
            return Err(("supervisor.stop_timeout_s".into(), "must be > 0 s".into()));
        }
        if self.sim.hil != crate::sim::HilMode::Off && self.stack.clock != ClockMode::Realtime {
            return Err((
                "sim.hil".into(),
                "hardware in the loop runs on the firmware's wall clock: needs stack.clock = \"realtime\""
                    .into(),
            ));
        }
        let bf = &self.bridge.betaflight.profile;
        if self.sim.hil == crate::sim::HilMode::Betaflight
            && self.bridge.backend == crate::bridge::BackendKind::Betaflight
            && self.sim.hil_reversible != bf.three_d
        {
            return Err((
                "sim.hil_reversible".into(),
                format!(
                    "{}: the firmware's outputs are {} with bridge.betaflight.profile.three_d = {}; set both alike",
                    self.sim.hil_reversible,
                    if bf.three_d { "signed (3D mode)" } else { "one-way" },
                    bf.three_d
                ),
            ));
        }
        self.sim.validate()?;
        // [sim]'s sensor models are checked here too (not only when the sim node is
        // built): a file without `[estimator.noise]` gives them to the estimator, and a
        // bad value must name the section it was written in, not the estimator's
        self.sim
            .imu
            .validate()
            .and_then(|()| self.sim.mocap.validate())
            .map_err(|e| (format!("sim.{}", e.field), e.reason))?;
        self.estimator.validate()?;
        if self.estimator.imu_source == crate::estimator::ImuSource::Autopilot
            && !self.bridge.backend.attitude_level()
        {
            return Err((
                "estimator.imu_source".into(),
                "\"autopilot\" reads the autopilot's IMU from aerobat/autopilot/state: needs \
                 bridge.backend = \"mavlink\" or \"betaflight\""
                    .into(),
            ));
        }
        self.planner.validate()?;
        self.controller.validate()?;
        self.bridge.validate()?;
        Ok(())
    }

    /// Resolves the relative paths of `[stack]` against `base` (the folder of the file).
    pub fn resolve_paths(&mut self, base: &Path) {
        let abs = |p: &Path| {
            if p.is_absolute() {
                p.to_path_buf()
            } else {
                clean(&base.join(p))
            }
        };
        self.stack.vehicle = abs(&self.stack.vehicle);
        self.stack.mission = self.stack.mission.as_deref().map(abs);
        self.stack.recordings = abs(&self.stack.recordings);
        if !self.gateway.zenoh_config.as_os_str().is_empty() {
            self.gateway.zenoh_config = abs(&self.gateway.zenoh_config);
        }
    }

    /// Reads a stack config, resolves its paths, and loads the vehicle and mission files
    /// it names.
    pub fn load(path: impl AsRef<Path>) -> Result<LoadedStack, ConfigError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let mut config = Self::parse(&text, path)?;
        config.resolve_paths(path.parent().unwrap_or(Path::new(".")));
        config.load_referenced(path)
    }

    /// Loads the vehicle and mission files of an already resolved config; `path` names
    /// the stack config in errors.
    pub fn load_referenced(self, path: &Path) -> Result<LoadedStack, ConfigError> {
        let vehicle = VehicleConfig::load(&self.stack.vehicle).map_err(|e| ConfigError::Referenced {
            path: path.to_path_buf(),
            field: "stack.vehicle",
            message: e.to_string(),
        })?;
        let mission = match &self.stack.mission {
            None => None,
            Some(m) => Some(load_mission(m).map_err(|message| ConfigError::Referenced {
                path: path.to_path_buf(),
                field: "stack.mission",
                message,
            })?),
        };
        Ok(LoadedStack {
            config: self,
            path: path.to_path_buf(),
            vehicle,
            mission,
        })
    }

    /// The config as TOML text (the supervisor writes the resolved config it started the
    /// services with next to the recording).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_else(|e| format!("# cannot serialise: {e}\n"))
    }
}

/// Reads and parses a mission file; the error names the file.
pub fn load_mission(path: &Path) -> Result<Mission, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("mission file `{}`: cannot read it: {e}", path.display()))?;
    Mission::from_toml_str(&text).map_err(|e| format!("mission file `{}`: {e}", path.display()))
}

/// `p` with `a/..` pairs and `.` removed, lexically (`config/../recordings` ->
/// `recordings`), so the paths a stack prints read as the user wrote the layout; a
/// leading `..` stays.
fn clean(p: &Path) -> PathBuf {
    use std::path::Component;
    let mut out: Vec<Component<'_>> = Vec::new();
    for c in p.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir if matches!(out.last(), Some(Component::Normal(_))) => {
                out.pop();
            }
            c => out.push(c),
        }
    }
    if out.is_empty() {
        return PathBuf::from(".");
    }
    out.iter().collect()
}
