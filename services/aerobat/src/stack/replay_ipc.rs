//! `aerobat replay` through the real service processes: the recording's inputs go over
//! iceoryx2 to the replayed services, each started as its own process exactly as the
//! supervisor starts it, in lock-step, and every output they publish is compared with the
//! recorded one by the same function as the in-process replay
//! (`aerobat_nodes::replay::compare`).
//!
//! ## Who runs what
//! * **The set.** [`replay_set`] decides it, as in-process: the services asked for, plus
//!   the estimator when the recording thins the estimates and the controller or bridge
//!   reads them.
//! * **The services.** Each service of the set runs as `aerobat service NAME --config FILE
//!   --prefix P` ([`Supervisor`]: own process group, `PR_SET_PDEATHSIG`), started in the
//!   recorded `supervisor.services` order, each after its first health message (its ports
//!   are open). `P` is a fresh prefix ([`aerobat_bus::unique_prefix`]): parallel replays
//!   never see each other. `FILE` is a temporary copy of the recorded stack config (what
//!   makes the nodes identical) with only `stack.clock = "lockstep"` and
//!   `recorder.enabled = false` forced. Mid-flight, every service also gets
//!   `AEROBAT_RESTORE=<the saved state>` ([`RESTORE_ENV`]) and restores its node from it
//!   (the planner then does not plan the start mission again).
//! * **The replayer** (this process) plays every other service of the stack: the sim, the
//!   mission sender, and the services of the stack that are not replayed. One bus, one
//!   source per topic: it publishes the set's recorded inputs in [`feed_order`], except
//!   the topics a service of the set publishes itself, which reach their readers over the
//!   bus as in flight (with a thinned estimate topic, the estimator's estimates reach the
//!   controller and the bridge; with all four services only the IMU, the motion capture
//!   and the mission requests are fed). Payloads are decoded into their message types
//!   ([`decode`]) and published with typed publishers; an input that does not decode is
//!   counted as refused by the services that read it, as in-process. It subscribes to the
//!   set's output topics (before the services start, so the planner's answer to the start
//!   mission is not missed) and keeps every message (topic and payload bytes).
//!
//! ## Pacing (lock-step)
//! Inputs are fed one stamp at a time. After the inputs of stamp `t`, the replayer waits
//! until the newest output the recording holds up to `t` has arrived on each output topic
//! (as the comparison counts them: after the saved state's stamp, on a thinned topic only
//! `seq` multiples of `keep_every`), blocked on the output topics' events (no busy
//! polling). So the replayer is never more than a step ahead of the services and each
//! service meets its inputs as it did in flight. The wait is bounded by
//! `lockstep.step_timeout_ms` of wall time but at least [`MIN_STEP_WAIT_MS`]
//! (`lockstep.plan_timeout_ms` for the planner's answers): then the replay goes on (a
//! warning) and the comparison reports the missing output; a topic that timed out
//! [`GIVE_UP_AFTER`] times is not waited for any more.
//! While waiting, a service that exits is an error naming it, with the tail of its log
//! (a service that does not start, too; its log then stays in the temporary folder).
//!
//! ## The end
//! After the last stamp the services are stopped in reverse start order (SIGTERM, SIGKILL
//! after `supervisor.stop_timeout_s`), also on every error path (drop); then the
//! resources that dead nodes left under the prefix are removed, the prefix's last file
//! (iceoryx2's management segment) once no node is left, and the temporary folder. The
//! refused inputs of a report are the ones that did not decode plus the service's own
//! `rejected` counter from the health message it publishes as it stops (the same count
//! as in-process for the estimator and the controller; the bridge also counts invalid
//! estimates there, the planner the missions it refused).

use super::supervisor::Supervisor;
use crate::error::CliError;
use aerobat_bus::{
    AnyPublisher, AnySubscriber, Bus, BusConfig, BusError, Control, EventLoop, Exit, Subscriber,
};
use aerobat_messages::{topic_by_service, BusMessage, ServiceHealth, StateEstimate, Topic};
use aerobat_nodes::config::SupervisorConfig;
use aerobat_nodes::replay::{
    compare, feed_order, replay_set, seq_of, stamp_of, Outcome, Recorded, Service, Snapshot,
};
use aerobat_nodes::{ClockMode, LoadedStack};
use aerobat_runtime::RESTORE_ENV;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// A topic whose wait timed out this many times is not waited for any more: a service
/// that stopped publishing, or publishes fewer messages than recorded, must not cost a
/// timeout per stamp (its comparison fails anyway).
pub const GIVE_UP_AFTER: u32 = 3;
/// The shortest wall-time wait for a step's outputs, ms: a replay is not a flight, and on
/// a loaded machine a service can be descheduled for longer than the stack's
/// `lockstep.step_timeout_ms` (250 ms); going on too early would feed it inputs ahead of
/// its state (a motion-capture frame beyond its queue, say) and fail a good replay.
const MIN_STEP_WAIT_MS: u64 = 2_000;
/// While waiting, the services are checked for having exited at least this often.
const LIVENESS_PERIOD: Duration = Duration::from_millis(50);
/// Lines of a service's log quoted in an error.
const LOG_TAIL_LINES: usize = 20;

/// Where a mid-flight replay starts: the saved state file (the services read it) and its
/// contents.
#[derive(Clone, Copy, Debug)]
pub struct FromState<'a> {
    /// The file, as given (`--from-state`).
    pub path: &'a Path,
    /// Its contents.
    pub snapshot: &'a Snapshot,
}

/// Replays `asked` (and the services [`replay_set`] adds) on `recorded` through the
/// service processes, with the nodes built from `stack` (the recorded config); from the
/// start or, with `from`, mid-flight. A divergence is in the [`Outcome`] (the same as the
/// in-process replay gives); an error is bad input (exit 2: a saved state without a
/// service's state) or a failure of the processes (exit 1: a service that did not start
/// or died, the bus).
pub fn replay(
    stack: &LoadedStack,
    recorded: &[Recorded<'_>],
    asked: &[Service],
    from: Option<FromState<'_>>,
) -> Result<Outcome, CliError> {
    let (set, added, _derived) = replay_set(stack, asked);
    let from_ns = from.map(|f| f.snapshot.stamp_ns);
    if let Some(f) = from {
        if let Some(s) = set.iter().find(|s| !f.snapshot.has(**s)) {
            return Err(CliError::input(format!(
                "saved state `{}`: it holds no {n} state (save it with the {n} among the replayed services)",
                f.path.display(),
                n = s.name()
            )));
        }
    }
    // one bus: a topic a replayed service publishes reaches its readers from that service
    let produced: Vec<&'static str> = set.iter().flat_map(|s| s.outputs()).collect();
    let order = feed_order(recorded, &set, &produced, from_ns);

    let prefix = aerobat_bus::unique_prefix("replay");
    let mut work = WorkDir::new(&prefix)?;
    let config = work.path.join("stack.toml");
    let cfg = lockstep_copy(stack, &config)?;

    // declared before the bus: dropped after it, once no node of the prefix is left
    let mut prefix_files = aerobat_bus::PrivatePrefix::default();
    let bus = Bus::new(BusConfig::new("replay").with_prefix(prefix.clone())).map_err(bus_err)?;
    prefix_files.own(&bus);
    let health = bus.subscriber::<ServiceHealth>().map_err(bus_err)?;
    let outputs = Outputs::open(&bus, &produced)?;
    let fed: Vec<&str> = set
        .iter()
        .flat_map(|s| s.inputs())
        .filter(|t| !produced.contains(t))
        .collect();
    let inputs = Inputs::open(&bus, &fed, cfg.controller.period_ms * 1_000_000)?;
    let waitset = bus.waitset().map_err(bus_err)?;
    let mut lp = EventLoop::new(&waitset);
    outputs.attach(&mut lp)?;
    let env = from
        .map(|f| {
            let abs = std::path::absolute(f.path).unwrap_or_else(|_| f.path.to_path_buf());
            vec![(RESTORE_ENV.to_string(), abs.display().to_string())]
        })
        .unwrap_or_default();

    let mut procs = Processes::default();
    let mut pacer = Pacer::new(stack, recorded, &produced, from_ns);
    // inputs that did not decode, per service that reads them, in Service::ALL order
    let mut undecodable = [0usize; 4];
    let started = Instant::now();
    let run = (|| -> Result<(), CliError> {
        procs.start(
            &set,
            &config,
            &prefix,
            &cfg.supervisor,
            &work.path,
            &env,
            &bus,
            &health,
        )?;
        tracing::debug!(prefix = %prefix, "replay: services started in {:.2} s", started.elapsed().as_secs_f64());
        feed(
            &bus,
            recorded,
            &order,
            &set,
            &inputs,
            &outputs,
            &lp,
            &mut pacer,
            &mut procs,
            &mut undecodable,
        )?;
        procs.check()
    })();
    // every path: stop the services, then clean the prefix
    let rejected = procs.stop(&health, cfg.supervisor.stop_timeout_s);
    drop(lp);
    match bus.cleanup_dead_nodes() {
        Ok(n) if n > 0 => tracing::debug!("replay: cleaned the resources of {n} dead node(s)"),
        Ok(_) => {}
        Err(e) => tracing::warn!("replay: dead-node cleanup: {e}"),
    }
    if run.is_err() && procs.failed {
        work.keep = true; // the services' logs stay for a look (the error says where)
    }
    run?;
    tracing::info!(
        "replay: {} inputs through {} service process(es), {} outputs, in {:.2} s",
        order.len(),
        set.len(),
        pacer.out.len(),
        started.elapsed().as_secs_f64()
    );
    let reports = set
        .iter()
        .map(|&s| {
            let k = index(s);
            compare(
                stack,
                s,
                recorded,
                &pacer.out,
                from_ns,
                undecodable[k] + rejected[k],
            )
        })
        .collect();
    Ok(Outcome {
        reports,
        added,
        snapshot: None,
    })
}

/// The position of `s` in [`Service::ALL`].
fn index(s: Service) -> usize {
    Service::ALL.iter().position(|x| *x == s).unwrap_or(0)
}

/// Writes the recorded config to `path` as the replayed services run it: lock-step, no
/// recorder, its files by absolute paths; everything else as recorded.
fn lockstep_copy(stack: &LoadedStack, path: &Path) -> Result<aerobat_nodes::StackConfig, CliError> {
    let mut cfg = stack.config.clone();
    cfg.stack.clock = ClockMode::Lockstep;
    cfg.recorder.enabled = false;
    let abs = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    cfg.stack.vehicle = abs(&cfg.stack.vehicle);
    cfg.stack.recordings = abs(&cfg.stack.recordings);
    cfg.stack.mission = cfg.stack.mission.as_deref().map(abs);
    super::write_resolved(&cfg, path)?;
    Ok(cfg)
}

fn bus_err(e: BusError) -> CliError {
    CliError::failure(format!("replay bus: {e}"))
}

/// Publishes the inputs in `order`, one stamp at a time, each followed by the wait for
/// the outputs up to that stamp; then the wait for the rest of the recorded outputs.
/// SIGINT or SIGTERM ends it with an error.
#[allow(clippy::too_many_arguments)]
fn feed(
    bus: &Bus,
    recorded: &[Recorded<'_>],
    order: &[usize],
    set: &[Service],
    inputs: &Inputs,
    outputs: &Outputs,
    lp: &EventLoop<'_, '_>,
    pacer: &mut Pacer,
    procs: &mut Processes,
    undecodable: &mut [usize; 4],
) -> Result<(), CliError> {
    let bar = indicatif::ProgressBar::new(order.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{spinner} replay [{bar:40}] {pos}/{len} inputs, {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    let (mut i, mut steps) = (0, 0u64);
    while i < order.len() {
        if bus.termination_requested() {
            return Err(CliError::failure("replay interrupted"));
        }
        let stamp = stamp_of(recorded[order[i]].bytes);
        while let Some(&k) = order.get(i).filter(|&&k| stamp_of(recorded[k].bytes) == stamp) {
            let r = &recorded[k];
            if !inputs.publish(r).map_err(bus_err)? {
                for s in set.iter().filter(|s| s.inputs().contains(&r.topic)) {
                    undecodable[index(*s)] += 1;
                }
            }
            i += 1;
        }
        pacer.wait(stamp, outputs, lp, procs)?;
        steps += 1;
        if steps % 64 == 0 || i == order.len() {
            bar.set_position(i as u64);
            bar.set_message(format!("t = {:.2} s", stamp as f64 * 1e-9));
        }
    }
    pacer.wait(u64::MAX, outputs, lp, procs)?;
    bar.finish_and_clear();
    Ok(())
}

/// One output topic the replayer waits for.
struct Watch {
    topic: &'static str,
    /// `recorder.keep_every` of the topic.
    keep: u64,
    /// Stamps of the recorded messages compared (after the saved state), sorted.
    stamps: Vec<u64>,
    /// The newest stamp received among the messages the comparison counts, ns.
    newest: Option<u64>,
    /// Wall-time bound of one wait.
    timeout: Duration,
    /// Waits that timed out.
    timeouts: u32,
    given_up: bool,
}

/// The output topics, what has arrived, and the wait.
struct Pacer {
    watches: Vec<Watch>,
    from_ns: Option<u64>,
    /// Every output received: topic and payload bytes, in arrival order.
    out: Vec<(&'static str, Vec<u8>)>,
}

impl Pacer {
    fn new(
        stack: &LoadedStack,
        recorded: &[Recorded<'_>],
        produced: &[&'static str],
        from_ns: Option<u64>,
    ) -> Self {
        let c = &stack.config;
        // `produced` is the set's declared outputs (`Service::outputs`), disjoint per service
        let watches = produced
            .iter()
            .map(|&topic| {
                let mut stamps: Vec<u64> = recorded
                    .iter()
                    .filter(|r| r.topic == topic)
                    .map(|r| stamp_of(r.bytes))
                    .filter(|s| from_ns.is_none_or(|a| *s > a))
                    .collect();
                stamps.sort_unstable();
                let planner = Service::Planner.outputs().contains(&topic);
                let ms = if planner {
                    c.lockstep.plan_timeout_ms
                } else {
                    c.lockstep.step_timeout_ms.max(MIN_STEP_WAIT_MS)
                };
                Watch {
                    topic,
                    keep: c.recorder.keep_every_of(topic).max(1),
                    stamps,
                    newest: None,
                    timeout: Duration::from_millis(ms),
                    timeouts: 0,
                    given_up: false,
                }
            })
            .collect();
        Self {
            watches,
            from_ns,
            out: Vec::new(),
        }
    }

    fn take(&mut self, topic: &'static str, bytes: &[u8]) {
        let after = self.from_ns.is_none_or(|a| stamp_of(bytes) > a);
        if let Some(w) = self.watches.iter_mut().find(|w| w.topic == topic) {
            if after && seq_of(bytes).is_multiple_of(w.keep) {
                w.newest = w.newest.max(Some(stamp_of(bytes)));
            }
        }
        self.out.push((topic, bytes.to_vec()));
    }

    /// Waits until every recorded output stamped up to `stamp` has arrived (see the
    /// module docs), each topic at most its timeout.
    fn wait(
        &mut self,
        stamp: u64,
        outputs: &Outputs,
        lp: &EventLoop<'_, '_>,
        procs: &mut Processes,
    ) -> Result<(), CliError> {
        let start = Instant::now();
        let mut last_check = start;
        loop {
            outputs.drain(self).map_err(bus_err)?;
            let now = Instant::now();
            let mut next_deadline: Option<Instant> = None;
            for w in self.watches.iter_mut().filter(|w| !w.given_up) {
                // the newest recorded output due by `stamp` (outputs come in stamp order)
                let due = w.stamps.partition_point(|s| *s <= stamp);
                let Some(&need) = due.checked_sub(1).and_then(|i| w.stamps.get(i)) else {
                    continue;
                };
                if w.newest.is_some_and(|n| n >= need) {
                    continue;
                }
                let deadline = start + w.timeout;
                if now < deadline {
                    next_deadline = Some(next_deadline.map_or(deadline, |d| d.min(deadline)));
                    continue;
                }
                w.timeouts += 1;
                tracing::warn!(
                    "replay: the `{}` output stamped {need} ns did not come within {} ms: going on",
                    w.topic,
                    w.timeout.as_millis()
                );
                if w.timeouts >= GIVE_UP_AFTER {
                    w.given_up = true;
                    tracing::warn!(
                        "replay: `{}` timed out {GIVE_UP_AFTER} times: not waiting for it any more",
                        w.topic
                    );
                }
            }
            let Some(deadline) = next_deadline else {
                return Ok(());
            };
            if now.duration_since(last_check) >= LIVENESS_PERIOD {
                procs.check()?;
                last_check = now;
            }
            let slice = deadline.saturating_duration_since(now).min(LIVENESS_PERIOD);
            match lp.run_once(slice, |_| Control::Continue).map_err(bus_err)? {
                Exit::Terminated => return Err(CliError::failure("replay interrupted")),
                Exit::Stopped | Exit::Interrupted | Exit::Handled => {}
            }
        }
    }
}

fn topic(service: &str) -> Result<&'static Topic, CliError> {
    topic_by_service(service).ok_or_else(|| CliError::failure(format!("replay: `{service}` is not a topic")))
}

/// The replayer's subscribers to the set's outputs.
struct Outputs(Vec<AnySubscriber>);

impl Outputs {
    fn open(bus: &Bus, topics: &[&str]) -> Result<Self, CliError> {
        let open = |t: &&str| AnySubscriber::open(bus, topic(t)?).map_err(bus_err);
        Ok(Self(topics.iter().map(open).collect::<Result<_, _>>()?))
    }

    fn attach<'a>(&'a self, lp: &mut EventLoop<'_, 'a>) -> Result<(), CliError> {
        for s in &self.0 {
            s.attach(lp).map_err(bus_err)?;
        }
        Ok(())
    }

    /// Takes every queued output into `p`; how many.
    fn drain(&self, p: &mut Pacer) -> Result<usize, BusError> {
        let mut n = 0;
        for s in &self.0 {
            let t = s.topic().service;
            n += s.drain_bytes(|b| p.take(t, b))?;
        }
        Ok(n)
    }
}

/// The replayer's publishers of the fed inputs.
struct Inputs(Vec<AnyPublisher>);

impl Inputs {
    /// The publishers of `topics`; the estimates' also wakes the controller once per
    /// outer period of `outer_period_ns` (ns), as the estimator's does.
    fn open(bus: &Bus, topics: &[&str], outer_period_ns: u64) -> Result<Self, CliError> {
        let open = |t: &&str| {
            let topic = topic(t)?;
            let event = (topic.service == StateEstimate::TOPIC.service)
                .then_some((aerobat_messages::ESTIMATE_PERIOD_EVENT, outer_period_ns));
            AnyPublisher::open(bus, topic, event).map_err(bus_err)
        };
        let mut unique = topics.to_vec();
        unique.sort_unstable();
        unique.dedup(); // a topic several services read is published once
        Ok(Self(unique.iter().map(open).collect::<Result<_, _>>()?))
    }

    /// Publishes one recorded input; `Ok(false)` when it does not decode (or nobody of
    /// the set reads the topic).
    fn publish(&self, r: &Recorded<'_>) -> Result<bool, BusError> {
        match self.0.iter().find(|p| p.topic().service == r.topic) {
            Some(p) => p.publish_bytes(r.bytes),
            None => Ok(false),
        }
    }
}

/// The replayed service processes, one supervisor each (its own log); stopped on drop.
#[derive(Default)]
struct Processes {
    list: Vec<(String, Supervisor, PathBuf)>,
    /// A service did not start or died.
    failed: bool,
}

impl Processes {
    /// Starts the services of `set` in the recorded start order, each after its first
    /// health message.
    #[allow(clippy::too_many_arguments)]
    fn start(
        &mut self,
        set: &[Service],
        config: &Path,
        prefix: &str,
        sv: &SupervisorConfig,
        dir: &Path,
        env: &[(String, String)],
        bus: &Bus,
        health: &Subscriber<ServiceHealth>,
    ) -> Result<(), CliError> {
        let mut names: Vec<&str> = sv
            .services
            .iter()
            .map(String::as_str)
            .filter(|n| set.iter().any(|s| s.name() == *n))
            .collect();
        for s in set {
            if !names.contains(&s.name()) {
                names.push(s.name());
            }
        }
        for name in names {
            let log = dir.join(format!("{name}.log"));
            let one = SupervisorConfig {
                services: vec![name.to_string()],
                ..sv.clone()
            };
            let sup = Supervisor::new(config, prefix, &one, Some(log.clone()))?.with_env(env.to_vec());
            self.list.push((name.to_string(), sup, log));
            let (_, sup, log) = self.list.last_mut().expect("just pushed");
            if let Err(e) = sup.start_all(bus, health) {
                self.failed = true;
                return Err(CliError::failure(format!("replay: {e}{}", tail(log))));
            }
        }
        Ok(())
    }

    /// An error naming the first service that exited, with the tail of its log.
    fn check(&mut self) -> Result<(), CliError> {
        for (_, sup, log) in &mut self.list {
            if let Some((name, why)) = sup.exited().into_iter().next() {
                self.failed = true;
                return Err(CliError::failure(format!(
                    "replay: service `{name}` died mid-replay ({why}); its log is in `{}`{}",
                    log.display(),
                    tail(log)
                )));
            }
        }
        Ok(())
    }

    /// Stops every service in reverse start order (SIGTERM, SIGKILL after the stop
    /// timeout: a warning); their own `rejected` counters from the last health message
    /// each published as it stopped, in [`Service::ALL`] order.
    fn stop(&mut self, health: &Subscriber<ServiceHealth>, stop_timeout_s: f64) -> [usize; 4] {
        let pids: Vec<(String, u32)> = self.list.iter().flat_map(|(_, s, _)| s.pids()).collect();
        let killed = self.stop_all();
        if !killed.is_empty() {
            tracing::warn!(
                "replay: had to kill after {stop_timeout_s} s: {}",
                killed.join(", ")
            );
        }
        let mut rejected = [0; 4];
        let _ = health.drain(|h| {
            let service = pids
                .iter()
                .find(|(_, pid)| *pid == h.pid)
                .and_then(|(n, _)| Service::parse(n));
            if let Some(s) = service {
                rejected[index(s)] = h.rejected as usize;
            }
        });
        rejected
    }

    fn stop_all(&mut self) -> Vec<String> {
        self.list
            .iter_mut()
            .rev()
            .flat_map(|(_, s, _)| s.stop_all())
            .collect()
    }
}

impl Drop for Processes {
    fn drop(&mut self) {
        self.stop_all();
    }
}

/// The last lines of a service's log, as a suffix for an error message.
fn tail(log: &Path) -> String {
    let text = std::fs::read_to_string(log).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    if lines.is_empty() {
        return "; it wrote nothing to stderr".into();
    }
    let start = lines.len().saturating_sub(LOG_TAIL_LINES);
    format!("; the last lines of its stderr:\n{}", lines[start..].join("\n"))
}

/// A temporary folder for the replay's config copy and the services' logs, removed on
/// drop unless `keep`.
struct WorkDir {
    path: PathBuf,
    keep: bool,
}

impl WorkDir {
    fn new(prefix: &str) -> Result<Self, CliError> {
        let path = std::env::temp_dir().join(prefix.trim_end_matches('_'));
        std::fs::create_dir_all(&path)
            .map_err(|e| CliError::failure(format!("cannot create `{}`: {e}", path.display())))?;
        Ok(Self { path, keep: false })
    }
}

impl Drop for WorkDir {
    fn drop(&mut self) {
        if !self.keep {
            let _ = std::fs::remove_dir_all(&self.path);
        }
    }
}
