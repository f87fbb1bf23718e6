//! # aerobat-runtime
//!
//! What every service binary of the stack shares, so that each `main.rs` stays a thin
//! shell: the common command-line arguments ([`ServiceArgs`]), loading and checking
//! `config/stack.toml` ([`start`]), the bus node with the stack's prefix, the health
//! publisher ([`Health`]), the clocks ([`monotonic_ns`] for real time; in lock-step time
//! is the simulator's stamps) and the bounded lock-step wait ([`wait_for`]).
//!
//! Dependencies point one way: `aerobat-messages` and the algorithm crates <-
//! `aerobat-nodes` (pure cores) <- `aerobat-bus` + this crate (plumbing) <- the service
//! binaries.

#![warn(missing_docs)]

use aerobat_bus::{Bus, BusConfig, BusError, Publisher, Subscriber};
use aerobat_messages::{BusMessage, Header, ServiceHealth};
use aerobat_nodes::{ClockMode, LoadedStack, StackConfig};
use std::path::PathBuf;
use std::time::{Duration, Instant};

pub use aerobat_bus;
pub use aerobat_nodes;

pub mod checkpoint;
pub mod hot;
pub use hot::{CountingAllocator, HotPath};
pub mod version;

/// The arguments every service takes (flatten into the service's own clap parser).
#[derive(Clone, Debug, clap::Args)]
pub struct ServiceArgs {
    /// Stack config file.
    #[arg(long, default_value = "config/stack.toml")]
    pub config: PathBuf,
    /// iceoryx2 prefix of the stack (default: `AEROBAT_PREFIX`, else `stack.prefix`).
    #[arg(long)]
    pub prefix: Option<String>,
    /// Start as a hot standby (the supervisor's, `supervisor.standby`): load the config
    /// and open the bus, then wait for the go (one byte on stdin) before opening any
    /// port, and take over warm from the checkpoint of the process it replaces. End of
    /// stdin, SIGINT or SIGTERM before the go ends it cleanly. Its process name is
    /// [`STANDBY_COMM`] until the go.
    #[arg(long)]
    pub standby: bool,
}

/// The process name (`/proc/PID/comm`) of a standby until it takes over: `pgrep -f` on
/// a service's command line finds its standby too, this tells them apart.
pub const STANDBY_COMM: &str = "aerobat-standby";

/// Why a service could not start or had to stop.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    /// The stack config (or a file it names) was refused.
    #[error(transparent)]
    Config(#[from] aerobat_nodes::ConfigError),
    /// The bus refused an operation.
    #[error(transparent)]
    Bus(#[from] BusError),
    /// A node refused its parameters.
    #[error("{service}: {source}")]
    Node {
        /// The service.
        service: &'static str,
        /// The node's error.
        source: aerobat_nodes::NodeError,
    },
    /// Anything else, said in words.
    #[error("{0}")]
    Other(String),
    /// A standby was released before the go (the stack stopped): not a failure.
    #[error("released as a standby before taking over")]
    Released,
}

/// A started service: its stack config, bus node and health publisher.
pub struct Service {
    /// The service's name (`"sim"`, ...).
    pub name: &'static str,
    /// The stack config with the vehicle and mission it names.
    pub stack: LoadedStack,
    /// The bus node (prefix of this stack).
    pub bus: Bus,
    /// The health publisher.
    pub health: Health,
    /// The PM QoS request of `stack.cpu_wakeup_latency_us`, held while the service runs.
    _wakeup_latency: Option<std::fs::File>,
    /// When [`start`] began, and how long it took to load the config and open the bus
    /// (logged by [`Service::ready`]: the parts of a restart's latency).
    started: (Instant, Duration, Duration),
}

impl Service {
    /// The stack config.
    pub fn config(&self) -> &StackConfig {
        &self.stack.config
    }

    /// True in lock-step (the sim's stamps drive time).
    pub fn lockstep(&self) -> bool {
        self.stack.config.stack.clock == ClockMode::Lockstep
    }

    /// Call once every port is open: publishes the first health message (status OK). The
    /// supervisor starts the next service only after it, so that in lock-step no message
    /// is published before its subscribers exist.
    pub fn ready(&mut self) {
        self.health.set_status(aerobat_messages::HEALTH_OK);
        self.health.publish_now();
        let (t0, config, bus) = self.started;
        let ms = |d: Duration| d.as_secs_f64() * 1e3;
        let total = t0.elapsed();
        tracing::info!(
            service = self.name,
            config_ms = ms(config),
            bus_ms = ms(bus),
            ports_ms = ms(total.saturating_sub(config + bus)),
            total_ms = ms(total),
            "ready"
        );
    }

    /// `lockstep.step_timeout_ms` as a duration.
    pub fn step_timeout(&self) -> Duration {
        Duration::from_millis(self.stack.config.lockstep.step_timeout_ms)
    }
}

/// Sets up logging (`RUST_LOG`, default `info`, to stderr), loads the stack config, opens
/// the bus with the stack's prefix (argument, else `AEROBAT_PREFIX`, else
/// `stack.prefix`) and the health publisher. `name` is one of
/// [`aerobat_nodes::SERVICES`].
pub fn start(name: &'static str, args: &ServiceArgs) -> Result<Service, RuntimeError> {
    let t0 = Instant::now();
    init_tracing();
    let stack = StackConfig::load(&args.config)?;
    let config = t0.elapsed();
    let prefix = args
        .prefix
        .clone()
        .unwrap_or_else(|| aerobat_bus::prefix_from_env_or(&stack.config.stack.prefix));
    let bus = Bus::new(BusConfig::new(name).with_prefix(prefix))?;
    let bus_open = t0.elapsed() - config;
    // iceoryx2 installs its SIGINT/SIGTERM handler on the first check for a termination
    // request: do it now, so that a SIGTERM during start-up ends the service cleanly.
    let _ = bus.termination_requested();
    // a standby's start-up is done before the go: its parts are timed from the go
    let (t0, config, bus_open) = if args.standby {
        standby_wait(&bus, name)?;
        (Instant::now(), Duration::ZERO, Duration::ZERO)
    } else {
        (t0, config, bus_open)
    };
    let health = Health::new(&bus, name)?;
    let priority = stack.config.stack.realtime_priority;
    if stack.config.stack.clock == ClockMode::Realtime && priority > 0 && REALTIME_SERVICES.contains(&name) {
        match set_fifo_priority(priority) {
            Ok(()) => tracing::info!(priority, "real-time scheduling (SCHED_FIFO)"),
            Err(e) => tracing::warn!(
                priority,
                "no real-time scheduling ({e}: needs root, CAP_SYS_NICE or LimitRTPRIO): normal scheduling"
            ),
        }
    }
    let wakeup_latency = stack.config.stack.cpu_wakeup_latency_us.and_then(|us| {
        match aerobat_bus::hold_cpu_wakeup_latency(us) {
            Ok(f) => {
                tracing::info!(us, "CPU wake-up latency held (PM QoS)");
                Some(f)
            }
            Err(e) => {
                tracing::warn!(
                    us,
                    "CPU wake-up latency not set ({e}: needs write access to {}): the system's setting",
                    aerobat_bus::CPU_DMA_LATENCY
                );
                None
            }
        }
    });
    tracing::info!(
        service = name,
        prefix = bus.prefix(),
        clock = ?stack.config.stack.clock,
        config = %args.config.display(),
        "started"
    );
    Ok(Service {
        name,
        stack,
        bus,
        health,
        _wakeup_latency: wakeup_latency,
        started: (t0, config, bus_open),
    })
}

/// A standby's wait for the supervisor's go: one byte on stdin (module docs of the
/// supervisor, `ServiceArgs::standby`). `Err(Released)` on end of input, SIGINT or SIGTERM.
fn standby_wait(bus: &Bus, name: &str) -> Result<(), RuntimeError> {
    set_comm(STANDBY_COMM);
    tracing::info!(
        service = name,
        "standby: config loaded, bus open; waiting for the go"
    );
    let mut byte = [0u8; 1];
    loop {
        if bus.termination_requested() {
            return Err(RuntimeError::Released);
        }
        let mut fd = libc::pollfd {
            fd: 0,
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: poll on one valid pollfd; a signal ends it early (EINTR), checked above.
        if unsafe { libc::poll(&mut fd, 1, 100) } <= 0 {
            continue;
        }
        // SAFETY: read of at most 1 byte into a 1-byte buffer that outlives the call.
        match unsafe { libc::read(0, byte.as_mut_ptr().cast(), 1) } {
            1 => break,
            0 => return Err(RuntimeError::Released),
            _ if std::io::Error::last_os_error().kind() == std::io::ErrorKind::Interrupted => {}
            _ => return Err(RuntimeError::Released),
        }
    }
    set_comm("aerobat");
    tracing::info!(service = name, "standby: taking over");
    Ok(())
}

/// Sets this process's name (`/proc/self/comm`, at most 15 bytes).
fn set_comm(name: &str) {
    if let Ok(c) = std::ffi::CString::new(name) {
        // SAFETY: PR_SET_NAME reads a NUL-terminated string that outlives the call.
        unsafe {
            libc::prctl(libc::PR_SET_NAME, c.as_ptr());
        }
    }
}

/// The services that take `stack.realtime_priority` (their loops run at 1 kHz or on its
/// messages; the planner's optimisations and the recorder's compression must not).
pub const REALTIME_SERVICES: [&str; 4] = ["sim", "estimator", "controller", "bridge"];

/// Puts this process under `SCHED_FIFO` at `priority` (1..=99); the error is the
/// operating system's.
pub fn set_fifo_priority(priority: u8) -> Result<(), std::io::Error> {
    let param = libc::sched_param {
        sched_priority: i32::from(priority),
    };
    // SAFETY: sched_setscheduler reads the valid sched_param; pid 0 is this process.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// Puts every thread of this process (and so the threads it starts later) under
/// `SCHED_IDLE`: it runs only on a core that no other process wants. Needs no privilege
/// (it lowers the priority); the error is the operating system's, for the first thread
/// that refused.
pub fn set_idle_priority() -> Result<(), std::io::Error> {
    let param = libc::sched_param { sched_priority: 0 };
    for task in std::fs::read_dir("/proc/self/task")? {
        let Some(tid) = task?.file_name().to_str().and_then(|t| t.parse::<i32>().ok()) else {
            continue;
        };
        // SAFETY: sched_setscheduler reads the valid sched_param; tid is one of ours.
        if unsafe { libc::sched_setscheduler(tid, libc::SCHED_IDLE, &param) } != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(())
}

/// Logging to stderr with `RUST_LOG` (default `info`); a second call does nothing.
pub fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .try_init();
}

/// `CLOCK_MONOTONIC`, ns: the real-time stack clock (the same in every process of one
/// machine).
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec into the valid pointer it is given.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    if rc != 0 {
        return 0;
    }
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Logs on the 1st, 2nd, 4th, 8th... occurrence of a repeated problem (`count` is how
/// many so far): no flood of warnings at 1 kHz, and the count says how often. Marks the
/// hot-path step as one that handled a fault ([`hot::fault`]).
pub fn log_sparse(count: u64, what: &str, why: &dyn std::fmt::Display) {
    hot::fault();
    if count.is_power_of_two() {
        tracing::warn!(count, "{what}: {why}");
    }
}

/// A service's own warnings: the first [`Warnings::LOUD`] at warn level, the rest at
/// debug level (a persistent fault in a 1 kHz loop must not flood the log).
#[derive(Debug, Default)]
pub struct Warnings {
    count: u64,
}

impl Warnings {
    /// Warnings logged at warn level.
    pub const LOUD: u64 = 10;

    /// Logs one warning (and marks the hot-path step as a fault's, [`hot::fault`]).
    pub fn warn(&mut self, what: std::fmt::Arguments) {
        hot::fault();
        self.count += 1;
        if self.count <= Self::LOUD {
            tracing::warn!("{what}");
        } else {
            tracing::debug!("{what}");
        }
    }

    /// Warnings so far.
    pub fn count(&self) -> u64 {
        self.count
    }
}

/// Sleeps until `CLOCK_MONOTONIC` reaches `deadline_ns` (absolute, so a loop of such
/// sleeps does not drift); returns early on a signal (check for termination).
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: clock_nanosleep reads the valid timespec; the remainder pointer may be null
    // with TIMER_ABSTIME.
    unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &ts,
            std::ptr::null_mut(),
        );
    }
}

/// Sets this thread's timer slack to 1 ns (Linux's default of 50 us lets every sleep
/// wake up to 50 us late): for the real-time 1 kHz loops.
pub fn tight_timer_slack() {
    // SAFETY: PR_SET_TIMERSLACK takes an integer argument and changes only this thread.
    unsafe {
        libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong);
    }
}

/// The time between two stamps, s, clamped to `[0, max_s]` (a stamp going backwards, a
/// restart, or a long gap never gives a negative or huge step).
pub fn clamped_dt(prev_ns: Option<u64>, now_ns: u64, nominal_s: f64, max_s: f64) -> f64 {
    match prev_ns {
        None => nominal_s,
        Some(p) if now_ns <= p => 0.0,
        Some(p) => ((now_ns - p) as f64 * 1e-9).min(max_s),
    }
}

/// Lock-step wait: hands every sample that arrives on `sub` to `f` (in order) until `f`
/// returns `Some`, or until `timeout` of wall time has passed (`Ok(None)`). Blocks on the
/// subscriber's event (no polling).
pub fn wait_for<T: BusMessage, R>(
    sub: &Subscriber<T>,
    timeout: Duration,
    mut f: impl FnMut(&T) -> Option<R>,
) -> Result<Option<R>, BusError> {
    let deadline = Instant::now() + timeout;
    loop {
        let mut found = None;
        sub.drain(|m| {
            if found.is_none() {
                found = f(m);
            } else {
                // keep handing later samples over so none is lost
                let _ = f(m);
            }
        })?;
        if found.is_some() {
            return Ok(found);
        }
        let now = Instant::now();
        if now >= deadline {
            return Ok(None);
        }
        sub.wait(deadline - now)?;
    }
}

/// A publisher that sets the header of each message: the stamp given and its own
/// sequence number from 0.
pub struct Stamped<T: BusMessage> {
    publisher: Publisher<T>,
    seq: u64,
}

impl<T: BusMessage> Stamped<T> {
    /// Opens the topic of `T`.
    pub fn new(bus: &Bus) -> Result<Self, BusError> {
        Ok(Self {
            publisher: bus.publisher::<T>()?,
            seq: 0,
        })
    }

    /// Publishes `msg` with `header = (stamp_ns, next seq)`.
    pub fn publish(&mut self, mut msg: T, stamp_ns: u64) -> Result<(), BusError> {
        *msg.header_mut() = Header::new(stamp_ns, self.seq);
        self.seq += 1;
        self.publisher.publish(&msg).map(|_| ())
    }

    /// The underlying publisher.
    pub fn inner(&self) -> &Publisher<T> {
        &self.publisher
    }
}

/// The loop of every event-driven service shell: waits in `lp` until SIGINT or SIGTERM
/// (other signals are waited through: [`aerobat_bus::EventLoop::run`] retries on EINTR) or until
/// `turn` fails, hands each wake-up to `turn` with the shell's state, and publishes the
/// health of `health(shell)` when due after each. At the end the health goes out once
/// more, `HEALTH_STOPPING`, or `HEALTH_ERROR` with the error returned (a failed wait
/// included): the supervisor and `aerobat status` see why the service ended.
pub fn serve<S: ?Sized>(
    lp: &aerobat_bus::EventLoop,
    shell: &mut S,
    health: fn(&mut S) -> &mut Health,
    mut turn: impl FnMut(&mut S, aerobat_bus::Wake) -> Result<(), RuntimeError>,
) -> Result<(), RuntimeError> {
    let polling = Polling {
        period: |_: &S| None,
        idle: |_: &mut S| {},
    };
    serve_polling(lp, shell, health, polling, |s, wake| {
        turn(s, wake).map(|()| aerobat_bus::Control::Continue)
    })
}

/// The loop of a shell that keeps its own time instead of waking on the bus (the sim:
/// lock-step waits, the 1 kHz wall clock, a firmware's packets): runs `turn` until
/// SIGINT or SIGTERM is requested, `turn` returns [`aerobat_bus::Control::Stop`] or
/// fails, and publishes the health of `health(shell)` when due after each turn. A turn
/// that waits checks `bus.termination_requested()` itself. It ends as [`serve`] does:
/// the health goes out once more, `HEALTH_STOPPING`, or `HEALTH_ERROR` with the error
/// returned.
pub fn serve_clocked<S: ?Sized>(
    bus: &Bus,
    shell: &mut S,
    health: fn(&mut S) -> &mut Health,
    mut turn: impl FnMut(&mut S) -> Result<aerobat_bus::Control, RuntimeError>,
) -> Result<(), RuntimeError> {
    let mut result = Ok(());
    while !bus.termination_requested() {
        match turn(shell) {
            Ok(c) => {
                health(shell).maybe_publish();
                if c == aerobat_bus::Control::Stop {
                    break;
                }
            }
            Err(e) => {
                result = Err(e);
                break;
            }
        }
    }
    last_health(health(shell), result)
}

/// The end of a service loop: its health goes out once more, `HEALTH_STOPPING`, or
/// `HEALTH_ERROR` when `result` is the error it ends with.
fn last_health(h: &mut Health, result: Result<(), RuntimeError>) -> Result<(), RuntimeError> {
    h.set_status(if result.is_ok() {
        aerobat_messages::HEALTH_STOPPING
    } else {
        aerobat_messages::HEALTH_ERROR
    });
    h.publish_now();
    result
}

/// When a shell served by [`serve_polling`] also runs on a period of its own.
pub struct Polling<P, I> {
    /// The period the shell wants to run on now, if any (the bridge: 1 ms while it flies
    /// on the IMU because the estimates stopped).
    pub period: P,
    /// Called after every wake-up (or elapsed period) while `period` gives one.
    pub idle: I,
}

/// [`serve`] for a shell that at times runs on a period of its own: while
/// `polling.period(shell)` gives one, each wait lasts at most that long and
/// `polling.idle(shell)` runs after it. `turn` returning [`aerobat_bus::Control::Stop`]
/// ends the current wait (to start polling); it ends the loop when no polling is wanted
/// then.
pub fn serve_polling<S: ?Sized, P, I>(
    lp: &aerobat_bus::EventLoop,
    shell: &mut S,
    health: fn(&mut S) -> &mut Health,
    mut polling: Polling<P, I>,
    mut turn: impl FnMut(&mut S, aerobat_bus::Wake) -> Result<aerobat_bus::Control, RuntimeError>,
) -> Result<(), RuntimeError>
where
    P: Fn(&S) -> Option<std::time::Duration>,
    I: FnMut(&mut S),
{
    use aerobat_bus::{Control, Exit};
    let mut result = Ok(());
    let waited = loop {
        let period = (polling.period)(shell);
        let mut callback = |wake| match turn(shell, wake) {
            Ok(c) => {
                health(shell).maybe_publish();
                c
            }
            Err(e) => {
                result = Err(e);
                Control::Stop
            }
        };
        let exit = match period {
            Some(p) => lp.run_once(p, &mut callback),
            None => lp.run(&mut callback),
        };
        if period.is_some() && matches!(exit, Ok(Exit::Handled | Exit::Stopped)) && result.is_ok() {
            (polling.idle)(shell);
        }
        match exit {
            Ok(Exit::Interrupted | Exit::Handled) if result.is_ok() => continue,
            // the shell stopped the wait to poll
            Ok(Exit::Stopped) if result.is_ok() && (polling.period)(shell).is_some() => continue,
            other => break other,
        }
    };
    let result = waited.map(drop).map_err(RuntimeError::from).and(result);
    last_health(health(shell), result)
}

/// Health of one service on `aerobat/health`: counters, the newest input stamp and a
/// status, published every [`HEALTH_PERIOD`] of wall time from the service's loop (it is
/// about the process, not the flight: `aerobat status` reads it, and it is the heartbeat
/// of the supervisor's watchdog).
pub struct Health {
    publisher: Publisher<ServiceHealth>,
    msg: ServiceHealth,
    seq: u64,
    last_publish: Option<Instant>,
    last_rate: Option<Instant>,
    received_at_last: u64,
    newest_input_ns: u64,
    newest_input_wall: Option<Instant>,
}

/// Health publish period (wall clock): the heartbeat the supervisor's watchdog watches
/// (`supervisor.heartbeat_deadline_ms`).
pub const HEALTH_PERIOD: Duration = Duration::from_millis(10);

/// The window over which [`Health`] measures the input rate (wall clock).
pub const RATE_WINDOW: Duration = Duration::from_millis(500);

impl Health {
    /// Opens the health topic for service `name`.
    pub fn new(bus: &Bus, name: &str) -> Result<Self, BusError> {
        let id = aerobat_messages::SERVICE_NAMES
            .iter()
            .position(|n| *n == name)
            .unwrap_or(0) as u32;
        let msg = ServiceHealth {
            pid: std::process::id(),
            service_id: id,
            status: aerobat_messages::HEALTH_STARTING,
            ..ServiceHealth::default()
        };
        Ok(Self {
            publisher: bus.publisher::<ServiceHealth>()?,
            msg,
            seq: 0,
            last_publish: None,
            last_rate: None,
            received_at_last: 0,
            newest_input_ns: 0,
            newest_input_wall: None,
        })
    }

    /// One input message received, with its stamp (ns).
    pub fn received(&mut self, stamp_ns: u64) {
        self.msg.received += 1;
        self.newest_input_ns = self.newest_input_ns.max(stamp_ns);
        self.newest_input_wall = Some(Instant::now());
    }
    /// One input message received and refused (invalid): counted as received and
    /// rejected, but its stamp is not taken as the newest input (a refused message's
    /// stamp may be anything: it must not become the health stamp).
    pub fn received_refused(&mut self) {
        hot::fault();
        self.msg.received += 1;
        self.msg.rejected += 1;
        self.newest_input_wall = Some(Instant::now());
    }
    /// One message published.
    pub fn published(&mut self) {
        self.msg.published += 1;
    }
    /// One input refused (invalid). This and the other fault counters mark the hot-path
    /// step as one that handled a fault ([`hot::fault`]).
    pub fn rejected(&mut self) {
        hot::fault();
        self.msg.rejected += 1;
    }
    /// One error (bus, I/O).
    pub fn error(&mut self) {
        hot::fault();
        self.msg.errors += 1;
    }
    /// Sets the status (`HEALTH_*` of `aerobat-messages`).
    pub fn set_status(&mut self, status: u8) {
        self.msg.status = status;
    }
    /// The counters so far.
    pub fn current(&self) -> &ServiceHealth {
        &self.msg
    }

    /// Publishes when [`HEALTH_PERIOD`] has passed since the last one (call it often).
    pub fn maybe_publish(&mut self) {
        let due = self.last_publish.is_none_or(|t| t.elapsed() >= HEALTH_PERIOD);
        if due {
            self.publish_now();
        }
    }

    /// Publishes now: the stamp is the newest input stamp, the rate is inputs per second
    /// of wall time over the last [`RATE_WINDOW`].
    pub fn publish_now(&mut self) {
        let now = Instant::now();
        match self.last_rate {
            Some(t) if now.duration_since(t) >= RATE_WINDOW => {
                let dt = now.duration_since(t).as_secs_f64();
                self.msg.rate_hz = (self.msg.received - self.received_at_last) as f64 / dt;
                self.received_at_last = self.msg.received;
                self.last_rate = Some(now);
            }
            Some(_) => {}
            None => {
                self.received_at_last = self.msg.received;
                self.last_rate = Some(now);
            }
        }
        self.msg.last_input_age = self
            .newest_input_wall
            .map_or(-1.0, |t| now.duration_since(t).as_secs_f64());
        self.msg.header = Header::new(self.newest_input_ns, self.seq);
        self.seq += 1;
        self.last_publish = Some(now);
        if self.publisher.publish(&self.msg).is_err() {
            self.msg.errors += 1;
        }
    }
}

/// Wall-clock periods of a loop, in 10 us bins up to 10 ms (one allocation, at
/// construction): the real-time jitter of a 1 kHz loop.
pub struct PeriodHistogram {
    bins: Vec<u64>,
    last: Option<Instant>,
    n: u64,
    max_us: u64,
}

impl Default for PeriodHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl PeriodHistogram {
    /// Bin width, us.
    pub const BIN_US: u64 = 10;

    /// Empty.
    pub fn new() -> Self {
        Self {
            bins: vec![0; 1000],
            last: None,
            n: 0,
            max_us: 0,
        }
    }

    /// One loop iteration now.
    pub fn tick(&mut self) {
        let now = Instant::now();
        if let Some(t) = self.last {
            let us = now.duration_since(t).as_micros() as u64;
            let i = ((us / Self::BIN_US) as usize).min(self.bins.len() - 1);
            self.bins[i] += 1;
            self.n += 1;
            self.max_us = self.max_us.max(us);
        }
        self.last = Some(now);
    }

    /// The period at quantile `q` (0..1), us (upper edge of its bin).
    pub fn quantile_us(&self, q: f64) -> u64 {
        let target = (q * self.n as f64).ceil() as u64;
        let mut seen = 0;
        for (i, c) in self.bins.iter().enumerate() {
            seen += c;
            if seen >= target.max(1) {
                return (i as u64 + 1) * Self::BIN_US;
            }
        }
        self.max_us
    }

    /// `periods N, p1 .. us, p50 .. us, p99 .. us, p99.9 .. us, max .. us`.
    pub fn report(&self) -> String {
        format!(
            "periods {}, p1 {} us, p50 {} us, p99 {} us, p99.9 {} us, max {} us",
            self.n,
            self.quantile_us(0.01),
            self.quantile_us(0.5),
            self.quantile_us(0.99),
            self.quantile_us(0.999),
            self.max_us
        )
    }
}

/// The environment variable naming a saved state (an `aerobat_nodes::replay::Snapshot`
/// JSON file, written by `aerobat replay --save-state`) that the estimator, controller,
/// bridge and planner services restore their node from at start: a replay over processes
/// that starts mid-flight. Unset or empty: no restore.
pub const RESTORE_ENV: &str = "AEROBAT_RESTORE";

/// Reads a saved state file; the error names the file.
pub fn read_saved_state(path: &std::path::Path) -> Result<aerobat_nodes::replay::Snapshot, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("saved state `{}`: cannot read it: {e}", path.display()))?;
    aerobat_nodes::replay::Snapshot::from_json(&text)
        .map_err(|e| format!("saved state `{}`: {e}", path.display()))
}

/// Mid-flight start of `service`: when [`RESTORE_ENV`] names a saved state, `restore`
/// takes its part of it (`None`: the file holds no state of this service) into the node.
/// True when restored; the error names the variable, the file and the service.
pub fn restore_saved_state(
    service: &'static str,
    restore: impl FnOnce(&aerobat_nodes::replay::Snapshot) -> Option<Result<(), aerobat_nodes::NodeError>>,
) -> Result<bool, RuntimeError> {
    let path = match std::env::var_os(RESTORE_ENV) {
        Some(p) if !p.is_empty() => PathBuf::from(p),
        _ => return Ok(false),
    };
    let at = |why: String| RuntimeError::Other(format!("{RESTORE_ENV}: {why}"));
    let snap = read_saved_state(&path).map_err(at)?;
    let at = |why: String| at(format!("saved state `{}`: {why}", path.display()));
    match restore(&snap) {
        None => Err(at(format!("it holds no `{service}` state"))),
        Some(Err(e)) => Err(at(format!("`{service}` refused: {e}"))),
        Some(Ok(())) => {
            tracing::info!(stamp_ns = snap.stamp_ns, "restored from `{}`", path.display());
            Ok(true)
        }
    }
}
