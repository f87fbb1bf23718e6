//! Starting, watching, restarting and stopping the service processes of one stack.
//!
//! Each service runs as `aerobat service NAME --config FILE --prefix PREFIX` (this same
//! executable, so the binaries always match), in its own process group (a Ctrl-C at the
//! terminal reaches the supervisor only, which then stops the services in order) and with
//! `PR_SET_PDEATHSIG` (a service whose supervisor died gets SIGTERM). Services start in
//! `supervisor.services` order, each after the previous one has published its first
//! health message (its ports are open), so that in lock-step nothing the sim publishes is
//! missed. A service that exits or is killed is restarted after the backoff of
//! `supervisor.restart_backoff_s` while the others go on: [`Supervisor::wait`] wakes on
//! its exit (a pidfd per child), and the dead process's iceoryx2 resources are removed
//! once its replacement runs. Shutdown runs in reverse start order (the sim first, the
//! recorder last so that it records everything and finishes its file): SIGTERM, then
//! SIGKILL after `supervisor.stop_timeout_s`.
//!
//! **Watchdog.** Every service publishes its health every 10 ms from its loop (the
//! heartbeat, `aerobat_runtime::HEALTH_PERIOD`); whoever runs the supervisor hands each
//! health message it receives to [`Supervisor::heard`]. A running service whose newest
//! heartbeat (of its current process) is older than its deadline is killed with SIGKILL
//! and then restarted like any service that died (a stopped or hung process is alive:
//! only the heartbeat shows it). The deadline is `supervisor.heartbeat_deadline_ms` for
//! the sim, estimator, controller and bridge and `supervisor.heartbeat_deadline_slow_ms`
//! for the planner, recorder and gateway, plus in lock-step the longest wait the service's loop
//! may block in (`lockstep.step_timeout_ms`, the controller's `lockstep.plan_timeout_ms`).
//! A service is watched from its first heartbeat on (start-up is the ready timeout's).
//!
//! **Hot standbys.** For each service of `supervisor.standby` a second process waits
//! beside the running one, its executable loaded, config read and bus node open
//! (`aerobat service NAME ... --standby`, process name `aerobat-standby`). When the
//! running one dies, the supervisor (woken by its pidfd) writes the go to the standby's
//! stdin, and the standby opens its ports and resumes from the checkpoint: the
//! replacement skips process start, config and bus open. The next standby starts
//! [`STANDBY_AGAIN`] later; without a standby a restart starts a new process as before.
//!
//! **Warm restarts.** A restarted service gets `AEROBAT_WARM_RESTART=1` and resumes its
//! node from the checkpoint its previous process saved after every step
//! (`aerobat_runtime::checkpoint`); a first start does not. The checkpoint files are
//! removed when the stack stops.

use crate::error::CliError;
use aerobat_bus::{Bus, Subscriber};
use aerobat_messages::{ServiceHealth, SimTruth};
use aerobat_nodes::config::{LockstepConfig, SupervisorConfig};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::time::{Duration, Instant};

/// A service runs this long without exiting: its backoff starts again from the first entry.
const STABLE_AFTER: Duration = Duration::from_secs(10);
/// A started service must report its first health within this (wall clock).
const READY_TIMEOUT: Duration = Duration::from_secs(20);
/// The dead node's iceoryx2 resources are removed this long after its replacement was
/// spawned: by then it runs, so the clean-up does not compete with its start-up for the
/// CPUs (the stale ports cost nothing meanwhile: a notification to a dead listener drops
/// the connection, and every topic has room for a stale port of each kind).
const CLEANUP_DELAY: Duration = Duration::from_millis(100);
/// The next standby starts this long after one took over (after the dead node's
/// clean-up, clear of the new process's first steps), or after one died on its own.
const STANDBY_AGAIN: Duration = Duration::from_millis(300);
/// A standby that died on its own (it cannot start: a config edited into an error, a
/// full disk) is started again after `STANDBY_AGAIN` doubled per such death in a row, up
/// to 2^5 times (9.6 s): no busy loop of failing starts beside a flight.
const STANDBY_MAX_DOUBLINGS: u32 = 5;

/// A hot standby (`supervisor.standby`): a started process of a service, config loaded
/// and bus open, that opens its ports and resumes warm when it reads the go on its stdin.
struct Standby {
    child: Child,
    go: ChildStdin,
}

struct Slot {
    name: String,
    child: Option<Child>,
    /// The child's pidfd (readable once it exits: [`Supervisor::wait`] wakes at once).
    pidfd: Option<OwnedFd>,
    started: Instant,
    consecutive_restarts: usize,
    restart_at: Option<Instant>,
    restarts: u64,
    /// Wall time of the newest heartbeat of the current process.
    heard: Option<Instant>,
    /// Watchdog deadline (None: not watched).
    deadline: Option<Duration>,
    /// Kills by the watchdog so far.
    watchdog_kills: u64,
    /// The standby waiting to take over, if any.
    standby: Option<Standby>,
    /// When to start the next standby (`None`: none is due).
    standby_at: Option<Instant>,
    /// Standbys of this service that died on their own in a row.
    standby_deaths: u32,
}

/// The services of one stack instance.
pub struct Supervisor {
    exe: PathBuf,
    config_path: PathBuf,
    prefix: String,
    cfg: SupervisorConfig,
    slots: Vec<Slot>,
    log: Option<PathBuf>,
    env: Vec<(String, String)>,
    /// When the resources of the services that died are to be removed.
    cleanup_at: Option<Instant>,
}

impl Supervisor {
    /// A supervisor for the services of `cfg`, started with the stack config at
    /// `config_path` and the iceoryx2 `prefix`; service logs go to `log` (appended) or to
    /// this process's stderr.
    pub fn new(
        config_path: &Path,
        prefix: &str,
        cfg: &SupervisorConfig,
        log: Option<PathBuf>,
    ) -> Result<Self, CliError> {
        let exe = std::env::current_exe()
            .map_err(|e| CliError::failure(format!("cannot find the aerobat executable: {e}")))?;
        Ok(Self {
            exe,
            config_path: config_path.to_path_buf(),
            prefix: prefix.to_string(),
            cfg: cfg.clone(),
            slots: cfg
                .services
                .iter()
                .map(|n| Slot {
                    name: n.clone(),
                    child: None,
                    pidfd: None,
                    started: Instant::now(),
                    consecutive_restarts: 0,
                    restart_at: None,
                    restarts: 0,
                    heard: None,
                    deadline: None,
                    watchdog_kills: 0,
                    standby: None,
                    standby_at: None,
                    standby_deaths: 0,
                })
                .collect(),
            log,
            env: Vec::new(),
            cleanup_at: None,
        })
    }

    /// Arms the watchdog (see the module docs) with the deadlines of `cfg` for the clock
    /// (`lockstep`: the waits of `lock` are added). A deadline of 0 leaves it off.
    pub fn with_watchdog(mut self, lockstep: Option<&LockstepConfig>) -> Self {
        for s in &mut self.slots {
            let slow = matches!(s.name.as_str(), "planner" | "recorder" | "gateway");
            let base = if slow {
                self.cfg.heartbeat_deadline_slow_ms
            } else {
                self.cfg.heartbeat_deadline_ms
            };
            let wait = match (lockstep, s.name.as_str()) {
                (None, _) => 0,
                (Some(l), "controller") => l.step_timeout_ms.max(l.plan_timeout_ms),
                (Some(l), _) => l.step_timeout_ms,
            };
            s.deadline = (base > 0).then(|| Duration::from_millis(base + wait));
        }
        self
    }

    /// A health message (the heartbeat) received from one of the services.
    pub fn heard(&mut self, h: &ServiceHealth) {
        let now = Instant::now();
        for s in &mut self.slots {
            if s.child.as_ref().is_some_and(|c| c.id() == h.pid) {
                s.heard = Some(now);
            }
        }
    }

    /// Kills (SIGKILL) every watched service whose heartbeat is older than its deadline,
    /// saying so; [`Supervisor::poll`] then restarts it.
    fn watchdog(&mut self) {
        let now = Instant::now();
        for s in &mut self.slots {
            let (Some(deadline), Some(heard), Some(c)) = (s.deadline, s.heard, s.child.as_ref()) else {
                continue;
            };
            let age = now.duration_since(heard);
            if age > deadline {
                tracing::warn!(service = %s.name, pid = c.id(),
                    "watchdog: no heartbeat for {} ms (deadline {} ms): killing it to restart it",
                    age.as_millis(), deadline.as_millis());
                // SAFETY: kill(2) on our own child's pid (not reaped yet: still ours).
                unsafe {
                    libc::kill(c.id() as libc::pid_t, libc::SIGKILL);
                }
                s.heard = None;
                s.watchdog_kills += 1;
            }
        }
    }

    /// Kills by the watchdog so far per service.
    pub fn watchdog_kills(&self) -> Vec<(String, u64)> {
        self.slots
            .iter()
            .map(|s| (s.name.clone(), s.watchdog_kills))
            .collect()
    }

    /// The same, with extra environment variables for every service it starts (a replay
    /// mid-flight: `AEROBAT_RESTORE`).
    pub fn with_env(mut self, env: Vec<(String, String)>) -> Self {
        self.env = env;
        self
    }

    fn spawn(&self, name: &str) -> Result<Child, CliError> {
        self.spawn_with(name, &[], false)
    }

    /// Starts a standby of `name` (it resumes warm when it takes over).
    fn spawn_standby(&self, name: &str) -> Result<Standby, CliError> {
        let warm = [(aerobat_runtime::checkpoint::WARM_ENV.to_string(), "1".to_string())];
        let mut child = self.spawn_with(name, &warm, true)?;
        match child.stdin.take() {
            Some(go) => Ok(Standby { child, go }),
            None => {
                let _ = child.kill();
                let _ = child.wait();
                Err(CliError::failure(format!(
                    "standby of `{name}`: no pipe to its stdin"
                )))
            }
        }
    }

    fn spawn_with(&self, name: &str, env: &[(String, String)], standby: bool) -> Result<Child, CliError> {
        let mut cmd = Command::new(&self.exe);
        cmd.envs(self.env.iter().chain(env).map(|(k, v)| (k, v)));
        cmd.arg("service")
            .arg(name)
            .arg("--config")
            .arg(&self.config_path)
            .arg("--prefix")
            .arg(&self.prefix)
            .env(aerobat_bus::PREFIX_ENV, &self.prefix)
            .stdin(if standby { Stdio::piped() } else { Stdio::null() })
            .process_group(0);
        if standby {
            cmd.arg("--standby");
        }
        if let Some(log) = &self.log {
            let f = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(log)
                .map_err(|e| CliError::failure(format!("log file `{}`: {e}", log.display())))?;
            let f2 = f
                .try_clone()
                .map_err(|e| CliError::failure(format!("log file `{}`: {e}", log.display())))?;
            cmd.stdout(f).stderr(f2);
        }
        // SAFETY: prctl is async-signal-safe; nothing else runs between fork and exec.
        unsafe {
            cmd.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                Ok(())
            });
        }
        cmd.spawn()
            .map_err(|e| CliError::failure(format!("cannot start service `{name}`: {e}")))
    }

    /// Starts every service in order, each after the previous one reported its first
    /// health on `health` (or exited: an error naming it).
    pub fn start_all(&mut self, bus: &Bus, health: &Subscriber<ServiceHealth>) -> Result<(), CliError> {
        for i in 0..self.slots.len() {
            let name = self.slots[i].name.clone();
            let child = self.spawn(&name)?;
            let pid = child.id();
            self.slots[i].pidfd = pidfd_of(&child);
            self.slots[i].child = Some(child);
            self.slots[i].started = Instant::now();
            let deadline = Instant::now() + READY_TIMEOUT;
            let mut ready = false;
            while !ready {
                let _ = health.drain(|h| {
                    if h.pid == pid {
                        ready = true;
                    }
                });
                if ready {
                    break;
                }
                if let Some(Ok(Some(status))) = self.slots[i].child.as_mut().map(|c| c.try_wait()) {
                    self.slots[i].child = None;
                    self.slots[i].pidfd = None;
                    return Err(CliError::failure(format!(
                        "service `{name}` exited during start-up ({status}){}",
                        self.log_hint()
                    )));
                }
                if Instant::now() >= deadline {
                    return Err(CliError::failure(format!(
                        "service `{name}` did not report ready within {} s{}",
                        READY_TIMEOUT.as_secs(),
                        self.log_hint()
                    )));
                }
                if !bus.wait(Duration::from_millis(5)) {
                    return Err(CliError::failure("interrupted during start-up"));
                }
            }
            tracing::debug!(service = %name, pid, "ready");
        }
        // the standbys start from the first poll on, once the stack is up
        let now = Instant::now();
        for s in &mut self.slots {
            if self.cfg.standby.contains(&s.name) {
                s.standby_at = Some(now);
            }
        }
        Ok(())
    }

    fn log_hint(&self) -> String {
        match &self.log {
            Some(l) => format!("; its log is in `{}`", l.display()),
            None => String::new(),
        }
    }

    /// Reaps services that exited and restarts those whose backoff has passed; call it
    /// often. `env_for` gives extra environment variables for a restart (the sim's
    /// resume file). Returns the names restarted now.
    pub fn poll(&mut self, bus: &Bus, env_for: &mut dyn FnMut(&str) -> Vec<(String, String)>) -> Vec<String> {
        self.watchdog();
        let mut restarted = Vec::new();
        let now = Instant::now();
        for i in 0..self.slots.len() {
            let exited = match self.slots[i].child.as_mut().map(|c| c.try_wait()) {
                Some(Ok(Some(status))) => Some(status.to_string()),
                Some(Err(e)) => Some(format!("cannot be waited for: {e}")),
                _ => None,
            };
            let s = &mut self.slots[i];
            if let Some(why) = exited {
                s.child = None;
                s.pidfd = None;
                if s.started.elapsed() >= STABLE_AFTER {
                    s.consecutive_restarts = 0;
                }
                let b = &self.cfg.restart_backoff_s;
                let wait = b[s.consecutive_restarts.min(b.len() - 1)];
                s.consecutive_restarts += 1;
                s.restart_at = Some(now + Duration::from_secs_f64(wait));
                tracing::warn!(service = %s.name, "exited ({why}); restarting in {wait} s");
                self.cleanup_at = Some(now + Duration::from_secs_f64(wait) + CLEANUP_DELAY);
            }
            if self.slots[i].child.is_none() && self.slots[i].restart_at.is_some_and(|t| now >= t) {
                let name = self.slots[i].name.clone();
                if self.take_over(i, now) {
                    restarted.push(name);
                    continue;
                }
                // warm: it resumes from the checkpoint of the process it replaces
                let mut env = env_for(&name);
                env.push((aerobat_runtime::checkpoint::WARM_ENV.to_string(), "1".to_string()));
                match self.spawn_with(&name, &env, false) {
                    Ok(c) => {
                        let s = &mut self.slots[i];
                        tracing::info!(service = %name, pid = c.id(), "restarted");
                        s.pidfd = pidfd_of(&c);
                        s.child = Some(c);
                        s.started = now;
                        s.restart_at = None;
                        s.restarts += 1;
                        s.heard = None;
                        restarted.push(name);
                    }
                    Err(e) => {
                        tracing::error!("{e}");
                        self.slots[i].restart_at = Some(now + Duration::from_secs(1));
                    }
                }
            }
        }
        if self.cleanup_at.is_some_and(|t| now >= t) {
            self.cleanup_at = None;
            cleanup_dead(bus);
        }
        for i in 0..self.slots.len() {
            self.tend_standby(i, now);
        }
        restarted
    }

    /// Hands slot `i` to its standby (the go on its stdin): false when it has none or
    /// the standby is gone (then a new process is started as without one).
    fn take_over(&mut self, i: usize, now: Instant) -> bool {
        use std::io::Write;
        let s = &mut self.slots[i];
        let Some(mut sb) = s.standby.take() else {
            return false;
        };
        s.standby_at = Some(now + STANDBY_AGAIN);
        s.standby_deaths = 0;
        if let Err(e) = sb.go.write_all(b"\n") {
            tracing::warn!(service = %s.name, pid = sb.child.id(), "the standby did not take the go ({e}): starting a new process");
            let _ = sb.child.kill();
            let _ = sb.child.wait();
            return false;
        }
        tracing::info!(service = %s.name, pid = sb.child.id(), "restarted (the standby took over)");
        s.pidfd = pidfd_of(&sb.child);
        s.child = Some(sb.child);
        s.started = now;
        s.restart_at = None;
        s.restarts += 1;
        s.heard = None;
        true
    }

    /// Reaps slot `i`'s standby if it exited, and starts one when due (only beside a
    /// running service: a standby takes over from someone).
    fn tend_standby(&mut self, i: usize, now: Instant) {
        let s = &mut self.slots[i];
        if let Some(sb) = s.standby.as_mut() {
            let gone = match sb.child.try_wait() {
                Ok(Some(status)) => Some(status.to_string()),
                Ok(None) => None,
                Err(e) => Some(format!("cannot be waited for: {e}")),
            };
            if let Some(why) = gone {
                let wait = STANDBY_AGAIN * 2u32.pow(s.standby_deaths.min(STANDBY_MAX_DOUBLINGS));
                s.standby_deaths += 1;
                tracing::warn!(service = %s.name, "its standby exited ({why}); another in {wait:?}");
                s.standby = None;
                s.standby_at = Some(now + wait);
            }
            return;
        }
        if s.child.is_none() || s.standby_at.is_none_or(|t| now < t) {
            return;
        }
        s.standby_at = None;
        let name = s.name.clone();
        match self.spawn_standby(&name) {
            Ok(sb) => {
                tracing::debug!(service = %name, pid = sb.child.id(), "standby started");
                self.slots[i].standby = Some(sb);
            }
            Err(e) => {
                tracing::warn!("{e}; trying again in {STANDBY_AGAIN:?}");
                self.slots[i].standby_at = Some(now + STANDBY_AGAIN);
            }
        }
    }

    /// Sleeps up to `timeout`, waking as soon as a service exits (its pidfd becomes
    /// readable), so that [`Supervisor::poll`] restarts it without a polling delay;
    /// `false` on SIGINT or SIGTERM, as [`Bus::wait`].
    pub fn wait(&self, bus: &Bus, timeout: Duration) -> bool {
        if bus.termination_requested() {
            return false;
        }
        let mut fds: Vec<libc::pollfd> = self
            .slots
            .iter()
            .filter_map(|s| s.pidfd.as_ref())
            .map(|fd| libc::pollfd {
                fd: fd.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            })
            .collect();
        if fds.is_empty() {
            return bus.wait(timeout);
        }
        let ms = timeout.as_millis().min(i32::MAX as u128) as libc::c_int;
        // SAFETY: poll reads and writes `fds.len()` valid pollfd entries; a signal ends
        // it early (EINTR), which the check below reports.
        unsafe {
            libc::poll(fds.as_mut_ptr(), fds.len() as libc::nfds_t, ms);
        }
        !bus.termination_requested()
    }

    /// Reaps the services that exited, without restarting them (a replay, where a dead
    /// service is an error): their names and exit statuses.
    pub fn exited(&mut self) -> Vec<(String, String)> {
        let mut gone = Vec::new();
        for s in &mut self.slots {
            let why = match s.child.as_mut().map(|c| c.try_wait()) {
                Some(Ok(Some(status))) => status.to_string(),
                Some(Err(e)) => format!("cannot be waited for: {e}"),
                _ => continue,
            };
            s.child = None;
            s.pidfd = None;
            s.restart_at = None;
            gone.push((s.name.clone(), why));
        }
        gone
    }

    /// Sends SIGKILL to the running process of `name` (a fault test; it is restarted
    /// like any that died); its pid, or `None` when it is not running.
    pub fn kill(&mut self, name: &str) -> Option<u32> {
        let c = self.slots.iter_mut().find(|s| s.name == name)?.child.as_mut()?;
        c.kill().ok().map(|()| c.id())
    }

    /// The process ids of the services running now, by name.
    pub fn pids(&self) -> Vec<(String, u32)> {
        self.slots
            .iter()
            .filter_map(|s| s.child.as_ref().map(|c| (s.name.clone(), c.id())))
            .collect()
    }

    /// Restarts so far per service.
    pub fn restarts(&self) -> Vec<(String, u64)> {
        self.slots.iter().map(|s| (s.name.clone(), s.restarts)).collect()
    }

    /// Stops every service in reverse start order: SIGTERM, then SIGKILL after
    /// `stop_timeout_s`; returns the services that had to be killed.
    pub fn stop_all(&mut self) -> Vec<String> {
        let mut killed = Vec::new();
        let timeout = Duration::from_secs_f64(self.cfg.stop_timeout_s);
        // the standbys: end of stdin releases them all at once; they are waited for after
        // the services, so that the sim still stops first (in lock-step every wall
        // millisecond before it stops is 20 more of flight in the recording)
        let mut standbys = Vec::new();
        for s in &mut self.slots {
            s.standby_at = None;
            if let Some(Standby { child, go }) = s.standby.take() {
                drop(go);
                standbys.push((s.name.clone(), child));
            }
        }
        for s in self.slots.iter_mut().rev() {
            s.restart_at = None;
            s.pidfd = None;
            let Some(mut c) = s.child.take() else { continue };
            if stop_child(&mut c, timeout) {
                tracing::warn!(service = %s.name, "did not stop within {timeout:?}: killed");
                killed.push(s.name.clone());
            }
        }
        for (name, mut child) in standbys {
            if stop_child(&mut child, timeout) {
                tracing::warn!(service = %name, "its standby did not stop within {timeout:?}: killed");
            }
        }
        aerobat_bus::remove_checkpoints(&self.prefix);
        killed
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        self.stop_all();
    }
}

/// A mission request id unlikely to repeat: wall-clock ns (the start mission is 0).
pub fn request_id() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(1)
        .max(1)
}

/// The environment variable naming the file a restarted sim resumes from.
pub const SIM_RESUME_ENV: &str = "AEROBAT_SIM_RESUME";

/// A truth message as the JSON the sim service reads at a resume.
fn truth_json(t: &SimTruth) -> String {
    serde_json::json!({
        "stamp_ns": t.header.stamp_ns,
        "pos": t.pos, "vel": t.vel, "q": t.q, "omega": t.omega, "thrust": t.thrust,
        "landed": t.landed,
    })
    .to_string()
}

/// The environment of a restarted `name`: for the sim, [`SIM_RESUME_ENV`] naming `path`,
/// where the newest truth `last` is written first, so that it continues the world rather
/// than start again on the ground; nothing for the other services, or when there is no
/// truth yet or the file cannot be written (logged: the sim then restarts from home).
pub fn sim_resume_env(name: &str, last: Option<&SimTruth>, path: &Path) -> Vec<(String, String)> {
    let (Some(t), "sim") = (last, name) else {
        return Vec::new();
    };
    match std::fs::write(path, truth_json(t)) {
        Ok(()) => vec![(SIM_RESUME_ENV.to_string(), path.display().to_string())],
        Err(e) => {
            tracing::warn!(
                "cannot write `{}`: {e}: the sim restarts from home",
                path.display()
            );
            Vec::new()
        }
    }
}

/// Stops `c`: SIGTERM, then SIGKILL after `timeout`; true if it had to be killed.
fn stop_child(c: &mut Child, timeout: Duration) -> bool {
    // SAFETY: kill(2) on our own child's pid (not reaped yet: still ours).
    unsafe {
        libc::kill(c.id() as libc::pid_t, libc::SIGTERM);
    }
    let deadline = Instant::now() + timeout;
    loop {
        match c.try_wait() {
            Ok(Some(_)) => return false,
            Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(5)),
            _ => {
                let _ = c.kill();
                let _ = c.wait();
                return true;
            }
        }
    }
}

/// A pidfd for `child` (`None` on a kernel before 5.3: [`Supervisor::wait`] then sleeps).
fn pidfd_of(child: &Child) -> Option<OwnedFd> {
    // SAFETY: pidfd_open takes a pid and flags and returns a new descriptor or -1.
    let fd = unsafe { libc::syscall(libc::SYS_pidfd_open, child.id() as libc::pid_t, 0) };
    // SAFETY: a non-negative result is a descriptor that this process now owns alone.
    (fd >= 0).then(|| unsafe { OwnedFd::from_raw_fd(fd as RawFd) })
}

/// Removes the iceoryx2 resources of the stack's dead nodes, logging how many and how long
/// it took.
fn cleanup_dead(bus: &Bus) {
    let t0 = Instant::now();
    match bus.cleanup_dead_nodes() {
        Ok(n) if n > 0 => tracing::info!(
            "cleaned the resources of {n} dead node(s) in {:.1} ms",
            t0.elapsed().as_secs_f64() * 1e3
        ),
        Ok(_) => {}
        Err(e) => tracing::warn!("dead-node cleanup: {e}"),
    }
}
