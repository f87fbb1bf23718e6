//! The event loop of a service: topic notifications, watchdog deadlines and timers, with
//! the listeners drained before every callback (so it never spins).
//!
//! Two ways to wait, chosen by [`EventLoop::run`] / [`EventLoop::run_once`] (the design,
//! the measurements behind it and the lost wake-up analysis are in the docs of
//! [`EventLoop`]):
//! * one listener (plus any timers and that listener's deadline): `select(2)` on the
//!   listener's file descriptor with the time to the next tick or deadline as timeout,
//!   ticks and deadlines computed here from the monotonic clock; no heap allocation per
//!   wake-up;
//! * no listener, or several: iceoryx2's `WaitSet` (which allocates per wake-up).

use crate::{BusError, Service, Subscriber};
use aerobat_messages::BusMessage;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::prelude::{
    CallbackProgression, SignalHandlingMode, WaitSet, WaitSetAttachmentId, WaitSetGuard,
};
use iceoryx2::waitset::WaitSetRunResult;
use iceoryx2_bb_posix::file_descriptor::FileDescriptorBased;
use iceoryx2_bb_posix::file_descriptor_set::{FileDescriptorSet, FileDescriptorSetWaitError, FileEvent};
use iceoryx2_bb_posix::signal::SignalHandler;
use std::cell::{Cell, OnceCell};
use std::time::{Duration, Instant};

/// Identifies one attachment of an [`EventLoop`] (compare with the value the `on_*` /
/// `every` call returned).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Token(usize);

/// Why the loop called back.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wake {
    /// New samples on the topic attached with this token (its listener is already
    /// drained: drain the subscriber's samples now). With [`EventLoop::recheck_every`]
    /// also sent when the topic had no notification for that long (a re-check: there
    /// may be nothing to drain).
    Message(Token),
    /// No notification on a topic attached with [`EventLoop::on_message_with_deadline`]
    /// within its deadline (a watchdog; repeated every deadline while the topic stays
    /// silent, re-armed by every notification).
    DeadlineMissed(Token),
    /// A timer attached with [`EventLoop::every`] expired.
    Tick(Token),
}

/// What the callback wants next.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Control {
    /// Keep waiting.
    Continue,
    /// Return from `run` / `run_once` with [`Exit::Stopped`].
    Stop,
}

/// Why `run` or `run_once` returned.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Exit {
    /// The callback returned [`Control::Stop`].
    Stopped,
    /// SIGINT or SIGTERM (iceoryx2's signal handling on). Latched: every later `run` /
    /// `run_once` of this loop returns it at once.
    Terminated,
    /// Another signal interrupted the wait (`run_once` only: `run` waits again).
    Interrupted,
    /// `run_once`: the events of one wake-up were handled (or the timeout passed).
    Handled,
}

/// A point that recurs every `period` on the loop's clock (nanoseconds since the loop was
/// created): `anchor + k * period`, `k >= 1`. Fires at most once per check however many
/// points passed (no burst after a long callback), like iceoryx2's deadline queue.
struct Grid {
    period: u128,
    anchor: Cell<u128>,
    next: Cell<u128>,
}

impl Grid {
    fn new(period: Duration, now: u128) -> Self {
        let period = period.as_nanos();
        Self {
            period,
            anchor: Cell::new(now),
            next: Cell::new(now + period),
        }
    }

    /// A deadline restarts from `now` (a notification arrived).
    fn rearm(&self, now: u128) {
        self.anchor.set(now);
        self.next.set(now + self.period);
    }

    /// True when a point passed since the last time this returned true; the next point
    /// is then the first one after `now`.
    fn fire(&self, now: u128) -> bool {
        if now < self.next.get() {
            return false;
        }
        let anchor = self.anchor.get();
        // period > 0 (refused at attach) and now >= next > anchor
        let k = (now - anchor) / self.period;
        self.next.set(anchor + (k + 1) * self.period);
        true
    }
}

// WaitSetGuard is invariant in its lifetimes and a timer's guard borrows nothing
// ('static), so timers and listeners are kept apart.
enum Entry<'w, 'a> {
    Listener {
        guard: WaitSetGuard<'w, 'a, Service>,
        listener: &'a Listener<Service>,
        /// The topic, for error messages.
        service: &'static str,
        deadline: Option<Grid>,
        /// Loop clock of the last `Wake::Message` (for `recheck_every`).
        last_message: Cell<u128>,
    },
    Interval {
        guard: WaitSetGuard<'w, 'static, Service>,
        grid: Grid,
    },
}

/// The single-listener path's wait: the listener's descriptor in a `select(2)` set, or
/// `None` when its number does not fit an `fd_set` (`FD_SETSIZE`, 1024): then the
/// listener's own (coarse) `timed_wait`.
struct Direct {
    set: Option<FileDescriptorSet>,
}

/// What a non-blocking drain or a wait of the single-listener path found.
enum Waited {
    /// Notifications consumed (0: none).
    Events(u64),
    /// A signal interrupted the call.
    Interrupted,
}

/// Topic notifications, deadlines and timers for one thread of a service. The loop
/// borrows the `WaitSet` (from [`crate::Bus::waitset`]) and the subscribers it watches,
/// so create them first:
///
/// ```no_run
/// # use aerobat_bus::*; use aerobat_messages::*; use std::time::Duration;
/// # let bus = Bus::new(BusConfig::new("controller"))?;
/// let estimate = bus.subscriber::<StateEstimate>()?;
/// let waitset = bus.waitset()?;
/// let mut lp = EventLoop::new(&waitset);
/// let est = lp.on_message_with_deadline(&estimate, Duration::from_millis(20))?;
/// lp.run(|wake| {
///     match wake {
///         Wake::Message(_) => { let _ = estimate.drain(|_e| { /* control step */ }); }
///         Wake::DeadlineMissed(_) => { /* estimate stale: failsafe */ }
///         Wake::Tick(_) => {}
///     }
///     Control::Continue
/// })?;
/// # Ok::<(), BusError>(())
/// ```
///
/// # Two ways to wait
///
/// **One listener: no heap allocation per wake-up.** The estimator, controller and bridge
/// each wait on exactly one topic (plus timers, and for the bridge a deadline on that
/// topic) at 1 kHz, and the stack's rule is no heap allocation in the 1 kHz paths.
/// iceoryx2 0.10's `WaitSet::wait_and_process_once_with_timeout` allocates on every
/// wake-up that carries an event: it collects the triggered descriptors into a fresh `Vec`
/// and then builds a second one (`fd_and_deadline_queue_idx`) to reset deadlines
/// (`tests/alloc.rs` counts 2 allocations per such wake-up: 3602 in 1800 wake-ups of a
/// 1 kHz stream, and 0 on the single-listener path). So when the loop has exactly one
/// listener, `run` and `run_once` do not use the `WaitSet` at all: they block in
/// `select(2)` on that listener's file descriptor (iceoryx2's own
/// `iceoryx2_bb_posix::file_descriptor_set::FileDescriptorSet`, a stack `fd_set`, built
/// once), with the time to the next tick, deadline or re-check as timeout, then consume
/// the notifications with `Listener::try_wait`. Neither allocates. The attachments are
/// still registered on the `WaitSet` when they are made (so attach errors come at the
/// same place as before), it is just never waited on.
///
/// Why not `Listener::timed_wait` (iceoryx2 0.10 has `try_wait`, `timed_wait` and
/// `blocking_wait`; no `timed_wait_one` / `timed_wait_all` any more): it sets the
/// timeout as `SO_RCVTIMEO` on the listener's Unix datagram socket, which the kernel
/// rounds up to whole jiffies (HZ = 250 here) and runs on the timer wheel. Measured on
/// this machine: a 0.1, 0.5, 1 or 2 ms `timed_wait` on a silent listener returns after
/// 8 ms (median; 12-15 ms max), a 5 ms one after 12 ms, while `select(2)` with the same
/// timeouts returns after 0.19, 0.6, 1.1, 2.1 and 5.1 ms (high-resolution timers). It
/// also switches the socket between blocking and non-blocking (two `fcntl` each way)
/// on every call. Only when the descriptor number is 1024 or more (it does not fit an
/// `fd_set`) does the loop fall back to `timed_wait`, with that coarse timing.
///
/// **Several listeners (or none): iceoryx2's `WaitSet`** (`attach_notification`,
/// `attach_deadline`, `attach_interval`), as before: the replay tool's multi-topic wait,
/// the recorder's timer-only loop. [`EventLoop::force_waitset`] selects it for a single
/// listener too (for comparisons). [`EventLoop::uses_waitset`] tells which one runs.
///
/// # Ticks and deadlines (single-listener path)
///
/// They are derived from the monotonic clock (`Instant`) with iceoryx2's semantics:
/// * a timer of period `p` attached at `t0` fires on the grid `t0 + k p`; a wake-up after
///   one or several grid points reports one [`Wake::Tick`], and the next is due at the
///   next grid point: one tick per period, no burst of ticks after a long callback, no
///   drift;
/// * a deadline `d` is armed when attached and re-armed (from the time of the wake-up)
///   by every notification of its listener; with no notification, [`Wake::DeadlineMissed`]
///   comes at `d`, `2 d`, ... after the last one. A notification that arrives just before
///   the deadline therefore cancels the miss (it re-arms before the deadline is checked).
///
/// The wait's timeout is the time to the nearest of these (and of [`EventLoop::set_max_wait`]);
/// it is rounded up to the microsecond, so a timer never fires early. In one wake-up the
/// callback gets [`Wake::Message`] first (the latency-critical hop), then
/// [`Wake::DeadlineMissed`], then the ticks in attachment order. (The `WaitSet` path
/// reports ticks and deadlines before messages.) Zero periods and deadlines are refused:
/// they would spin.
///
/// # Termination
///
/// With iceoryx2's signal handling on (the `WaitSet`'s `SignalHandlingMode`, set by
/// [`crate::BusConfig::handle_signals`]) SIGINT and SIGTERM end `run` and `run_once` with
/// [`Exit::Terminated`], on both paths. The single-listener path checks for a termination
/// request before every wait, i.e. after every wake-up (the check [`crate::Bus::termination_requested`]
/// makes: an atomic swap under an uncontended mutex, no system call). A signal delivered
/// to the loop's thread interrupts `select(2)` at once (`select` is never restarted); one
/// delivered to another thread does not, so no wait is longer than
/// [`EventLoop::DEFAULT_MAX_WAIT`] (20 ms, see [`EventLoop::set_max_wait`]): a signal is
/// seen within that, even on an idle loop (`tests/signal.rs`: 10-13 ms idle, under
/// 2.5 ms with 1 kHz traffic). The answer is latched in the loop. The `WaitSet` path is
/// bounded the same way (iceoryx2 checks at the start of every wait).
///
/// iceoryx2 keeps only the last signal it caught, and reading it clears it: a SIGCONT
/// that arrives after the SIGTERM but before the loop looks (GNU `timeout` and systemd
/// send one right after) replaces it, and `run_once` (either path, as before) returns
/// [`Exit::Interrupted`], not [`Exit::Terminated`], and `run` waits again (the stop then
/// comes from the supervisor's SIGKILL after `supervisor.stop_timeout_s`, as for every
/// service loop that goes on after an interruption). For the same reason, whoever checks
/// first (this loop, a `WaitSet`, [`crate::Bus::termination_requested`]) is the only
/// one to see a request.
///
/// # Lost wake-ups
///
/// Services saw, about once in ten runs under load, a wake-up that seemed never to
/// arrive. A cause found by reading iceoryx2 0.10's source (not reproduced on demand):
/// its Unix-datagram event keeps a shared notification state (idle / pending / notified)
/// so that a notifier sends a datagram only to an idle listener. The listener's
/// `try_wait` moves "notified" to "idle" and then empties the socket; a notifier in
/// between moves "idle" to "pending", sends a datagram (which that `try_wait` reads,
/// together with the notifier's event bit) and only then sets "notified". The state is
/// now "notified" with no datagram in the socket: every later notifier sees "notified"
/// and sends nothing, and a waiter blocked on the descriptor (the `WaitSet`'s epoll)
/// sleeps until something calls `try_wait` again (the services' 20 ms fallback timer
/// drains). The event bits are in shared memory, so no sample is lost, only the wake-up.
///
/// What the loop does about it:
/// * **Single-listener path: drain until empty before blocking.** The loop blocks only
///   right after a non-blocking `try_wait` that consumed nothing (it runs after the
///   callbacks, so the callback's own `Subscriber::drain` is covered too). A notifier
///   whose datagram that call read had set its event bit first, so the call would have
///   counted it; hence after a call that returns zero the state cannot turn "notified"
///   without a datagram in the socket, and `select` wakes for the next notification.
/// * **Bounded waits.** No wait is longer than [`EventLoop::set_max_wait`] (20 ms), and
///   every wait, event or timeout, is followed by a drain whose findings are reported as
///   [`Wake::Message`]; the `WaitSet` path drains each listener until empty (up to four
///   times) on its wake-ups and sweeps all listeners at least every 20 ms. A wake-up
///   lost anyway arrives at most that late. (A sweep of the `WaitSet` path that finds a
///   notification cannot re-arm iceoryx2's deadline for it: with several listeners, a
///   topic with a deadline may then see a spurious [`Wake::DeadlineMissed`].)
/// * **Re-checks, opt-in.** For callers that drain the subscriber on every
///   [`Wake::Message`] (all services do), [`EventLoop::recheck_every`] also reports
///   [`Wake::Message`] when the topic had no notification for that long. That covers a
///   sample that never had a notification (a publisher killed between `send` and
///   `notify`) and replaces a fallback timer that drains on its ticks. A re-check does
///   not re-arm the deadline. (iceoryx2's subscriber has `has_samples()`, but
///   [`Subscriber`] does not expose it, so the loop cannot tell a re-check with samples
///   from one without.)
pub struct EventLoop<'w, 'a> {
    waitset: &'w WaitSet<Service>,
    entries: Vec<Entry<'w, 'a>>,
    /// Zero of the loop clock.
    epoch: Instant,
    max_wait: Duration,
    /// `recheck_every`, in nanoseconds.
    recheck: Option<u128>,
    force_waitset: bool,
    terminated: Cell<bool>,
    direct: OnceCell<Direct>,
}

fn io(service: &str, op: &'static str, why: impl std::fmt::Debug) -> BusError {
    BusError::Io {
        service: service.into(),
        op,
        why: format!("{why:?}"),
    }
}

/// A timeout in nanoseconds as a `Duration` rounded up to the microsecond (`select` takes
/// microseconds; rounding down would wake before a timer is due).
fn timeout_of(ns: u128) -> Duration {
    Duration::from_micros(u64::try_from(ns.div_ceil(1000)).unwrap_or(u64::MAX))
}

impl<'w, 'a> EventLoop<'w, 'a> {
    /// The longest a wait lasts before the loop checks for a termination request and
    /// drains its listeners, unless [`EventLoop::set_max_wait`] changes it.
    pub const DEFAULT_MAX_WAIT: Duration = Duration::from_millis(20);

    /// An empty loop on `waitset`.
    pub fn new(waitset: &'w WaitSet<Service>) -> Self {
        Self {
            waitset,
            entries: Vec::new(),
            epoch: Instant::now(),
            max_wait: Self::DEFAULT_MAX_WAIT,
            recheck: None,
            force_waitset: false,
            terminated: Cell::new(false),
            direct: OnceCell::new(),
        }
    }

    fn now(&self) -> u128 {
        self.epoch.elapsed().as_nanos()
    }

    fn listener_of<T: BusMessage>(sub: &'a Subscriber<T>) -> Result<&'a Listener<Service>, BusError> {
        sub.listener().ok_or_else(|| BusError::Io {
            service: sub.topic().service.into(),
            op: "attach",
            why: "a polled subscriber has no listener to wake a loop".into(),
        })
    }

    fn attach_err(e: impl std::fmt::Debug) -> BusError {
        io("waitset", "attach", e)
    }

    fn nonzero(what: &str, op: &'static str, d: Duration) -> Result<(), BusError> {
        if d.is_zero() {
            return Err(BusError::Io {
                service: what.into(),
                op,
                why: "a zero period would wake the loop continuously".into(),
            });
        }
        Ok(())
    }

    fn push(&mut self, entry: Entry<'w, 'a>) -> Token {
        self.entries.push(entry);
        Token(self.entries.len() - 1)
    }

    /// Wake with [`Wake::Message`] when `sub`'s topic gets samples.
    pub fn on_message<T: BusMessage>(&mut self, sub: &'a Subscriber<T>) -> Result<Token, BusError> {
        let waitset: &'w WaitSet<Service> = self.waitset;
        let listener = Self::listener_of(sub)?;
        let guard = waitset.attach_notification(listener).map_err(Self::attach_err)?;
        let now = self.now();
        Ok(self.push(Entry::Listener {
            guard,
            listener,
            service: sub.topic().service,
            deadline: None,
            last_message: Cell::new(now),
        }))
    }

    /// As [`EventLoop::on_message`], plus [`Wake::DeadlineMissed`] whenever no sample
    /// arrived for `deadline` (a watchdog on a stale input). A zero deadline is refused.
    pub fn on_message_with_deadline<T: BusMessage>(
        &mut self,
        sub: &'a Subscriber<T>,
        deadline: Duration,
    ) -> Result<Token, BusError> {
        Self::nonzero(sub.topic().service, "attach a deadline", deadline)?;
        let waitset: &'w WaitSet<Service> = self.waitset;
        let listener = Self::listener_of(sub)?;
        let guard = waitset
            .attach_deadline(listener, deadline)
            .map_err(Self::attach_err)?;
        let now = self.now();
        Ok(self.push(Entry::Listener {
            guard,
            listener,
            service: sub.topic().service,
            deadline: Some(Grid::new(deadline, now)),
            last_message: Cell::new(now),
        }))
    }

    /// Wake with [`Wake::Tick`] every `period` (a loop timer on the monotonic clock, on
    /// the grid of the time of this call). A zero period is refused.
    pub fn every(&mut self, period: Duration) -> Result<Token, BusError> {
        Self::nonzero("event loop timer", "attach a timer", period)?;
        let waitset: &'w WaitSet<Service> = self.waitset;
        let guard = waitset.attach_interval(period).map_err(Self::attach_err)?;
        let now = self.now();
        Ok(self.push(Entry::Interval {
            guard,
            grid: Grid::new(period, now),
        }))
    }

    /// Bound every wait to `max_wait` (default [`EventLoop::DEFAULT_MAX_WAIT`], 20 ms):
    /// the latency with which a termination signal delivered to another thread is seen,
    /// and with which a lost wake-up is recovered. Zero is refused.
    pub fn set_max_wait(&mut self, max_wait: Duration) -> Result<(), BusError> {
        Self::nonzero("event loop", "set the longest wait", max_wait)?;
        self.max_wait = max_wait;
        Ok(())
    }

    /// Also report [`Wake::Message`] for a topic that had no notification (and no
    /// re-check) for `period`, for a callback that drains the subscriber on every
    /// [`Wake::Message`] anyway: a sample whose wake-up was lost is then handled within
    /// `period` (a fallback timer that drains on its ticks does the same). A re-check
    /// does not re-arm the topic's deadline. Zero is refused.
    pub fn recheck_every(&mut self, period: Duration) -> Result<(), BusError> {
        Self::nonzero("event loop", "set the re-check period", period)?;
        self.recheck = Some(period.as_nanos());
        Ok(())
    }

    /// Wait in the `WaitSet` even with a single listener (it allocates per wake-up; for
    /// comparisons and benchmarks).
    pub fn force_waitset(&mut self) {
        self.force_waitset = true;
    }

    /// Whether `run` waits in the `WaitSet` (no listener or several, or
    /// [`EventLoop::force_waitset`]) rather than on the single listener directly.
    pub fn uses_waitset(&self) -> bool {
        self.single_listener().is_none()
    }

    /// The index of the only listener, unless there are none or several.
    fn single_listener(&self) -> Option<usize> {
        if self.force_waitset {
            return None;
        }
        let mut listeners = self
            .entries
            .iter()
            .enumerate()
            .filter(|(_, e)| matches!(e, Entry::Listener { .. }));
        match (listeners.next(), listeners.next()) {
            (Some((i, _)), None) => Some(i),
            _ => None,
        }
    }

    /// Block and call `f` for every wake-up until it returns [`Control::Stop`] or a
    /// termination signal arrives. Another signal that interrupts a wait (SIGCONT after
    /// a SIGSTOP, SIGCHLD, SIGWINCH...) is not an exit: it waits again (a service that
    /// ran the loop once used to exit on SIGCONT).
    pub fn run(&self, mut f: impl FnMut(Wake) -> Control) -> Result<Exit, BusError> {
        loop {
            let exit = match self.single_listener() {
                Some(i) => self.run_direct(i, None, &mut f),
                None => self.run_waitset(None, &mut f),
            }?;
            if exit != Exit::Interrupted {
                return Ok(exit);
            }
        }
    }

    /// Block until the next wake-up (or `timeout`), call `f` for its events, return.
    pub fn run_once(&self, timeout: Duration, mut f: impl FnMut(Wake) -> Control) -> Result<Exit, BusError> {
        let until = Some(self.now().saturating_add(timeout.as_nanos()));
        match self.single_listener() {
            Some(i) => self.run_direct(i, until, &mut f),
            None => self.run_waitset(until, &mut f),
        }
    }

    /// True once SIGINT or SIGTERM arrived (iceoryx2's handling on); latched.
    fn termination(&self) -> bool {
        if !self.terminated.get()
            && self.waitset.signal_handling_mode() == SignalHandlingMode::HandleTerminationRequests
            && SignalHandler::termination_requested()
        {
            self.terminated.set(true);
        }
        self.terminated.get()
    }

    /// A signal interrupted a wait: a termination request, or another signal.
    fn interrupted(&self) -> Result<Exit, BusError> {
        Ok(if self.termination() {
            Exit::Terminated
        } else {
            Exit::Interrupted
        })
    }

    // ---- single listener -------------------------------------------------------------

    fn direct(&self, listener: &Listener<Service>, service: &str) -> Result<&Direct, BusError> {
        if let Some(d) = self.direct.get() {
            return Ok(d);
        }
        // SAFETY: only the number is read; the descriptor stays owned by the listener,
        // which outlives the loop (lifetime 'a), so the set never names a closed one.
        let fd = unsafe { listener.file_descriptor().native_handle() };
        let set = if fd >= 0 && (fd as usize) < FileDescriptorSet::capacity() {
            let set = FileDescriptorSet::new();
            // The guard would remove the descriptor from the set when dropped; the set
            // lives as long as the loop, so keep it in.
            let guard = set
                .add(listener)
                .map_err(|e| io(service, "add the listener to a select set", e))?;
            std::mem::forget(guard);
            Some(set)
        } else {
            None
        };
        Ok(self.direct.get_or_init(|| Direct { set }))
    }

    /// Consume the listener's pending notifications without blocking.
    fn try_drain(listener: &Listener<Service>, service: &str) -> Result<Waited, BusError> {
        match listener.try_wait(|_| {}) {
            Ok(n) => Ok(Waited::Events(n)),
            Err(ListenerWaitError::InterruptSignal) => Ok(Waited::Interrupted),
            Err(e) => Err(io(service, "listener try_wait", e)),
        }
    }

    /// Block until the listener's descriptor is readable or `timeout` passes, then drain.
    fn block(
        direct: &Direct,
        listener: &Listener<Service>,
        service: &str,
        timeout: Duration,
    ) -> Result<Waited, BusError> {
        match &direct.set {
            Some(set) => match set.timed_wait(timeout, FileEvent::Read, |_| {}) {
                Ok(_) => Self::try_drain(listener, service),
                Err(FileDescriptorSetWaitError::Interrupt) => Ok(Waited::Interrupted),
                Err(e) => Err(io(service, "select on the listener", e)),
            },
            None => match listener.timed_wait(|_| {}, timeout) {
                Ok(n) => Ok(match Self::try_drain(listener, service)? {
                    Waited::Events(m) => Waited::Events(n + m),
                    Waited::Interrupted => Waited::Interrupted,
                }),
                Err(ListenerWaitError::InterruptSignal) => Ok(Waited::Interrupted),
                Err(e) => Err(io(service, "listener timed_wait", e)),
            },
        }
    }

    /// The loop clock of the next tick, deadline or re-check of the single-listener path.
    fn next_due(&self, deadline: Option<&Grid>, last_message: u128) -> u128 {
        let mut due = deadline.map_or(u128::MAX, |d| d.next.get());
        if let Some(r) = self.recheck {
            due = due.min(last_message.saturating_add(r));
        }
        for e in &self.entries {
            if let Entry::Interval { grid, .. } = e {
                due = due.min(grid.next.get());
            }
        }
        due
    }

    fn run_direct(
        &self,
        index: usize,
        until: Option<u128>,
        f: &mut impl FnMut(Wake) -> Control,
    ) -> Result<Exit, BusError> {
        let Some(Entry::Listener {
            listener,
            service,
            deadline,
            last_message,
            ..
        }) = self.entries.get(index)
        else {
            return Err(io("event loop", "run", "the single listener is missing"));
        };
        let (listener, service, deadline) = (*listener, *service, deadline.as_ref());
        let direct = self.direct(listener, service)?;
        let token = Token(index);
        loop {
            if self.termination() {
                return Ok(Exit::Terminated);
            }
            // What is already there; blocking only after a drain that found nothing is
            // what rules out the lost wake-up (see the type's docs).
            let mut events = match Self::try_drain(listener, service)? {
                Waited::Events(n) => n,
                Waited::Interrupted => return self.interrupted(),
            };
            if events == 0 {
                let now = self.now();
                let wake_at = self
                    .next_due(deadline, last_message.get())
                    .min(now.saturating_add(self.max_wait.as_nanos()))
                    .min(until.unwrap_or(u128::MAX));
                if wake_at > now {
                    events = match Self::block(direct, listener, service, timeout_of(wake_at - now))? {
                        Waited::Events(n) => n,
                        Waited::Interrupted => return self.interrupted(),
                    };
                }
            }
            let now = self.now();
            let mut handled = false;
            if events > 0 {
                if let Some(d) = deadline {
                    d.rearm(now);
                }
                last_message.set(now);
                handled = true;
                if f(Wake::Message(token)) == Control::Stop {
                    return Ok(Exit::Stopped);
                }
            } else if let Some(r) = self.recheck {
                if now >= last_message.get().saturating_add(r) {
                    last_message.set(now);
                    handled = true;
                    if f(Wake::Message(token)) == Control::Stop {
                        return Ok(Exit::Stopped);
                    }
                }
            }
            if let Some(d) = deadline {
                if d.fire(now) {
                    handled = true;
                    if f(Wake::DeadlineMissed(token)) == Control::Stop {
                        return Ok(Exit::Stopped);
                    }
                }
            }
            for (i, e) in self.entries.iter().enumerate() {
                if let Entry::Interval { grid, .. } = e {
                    if grid.fire(now) {
                        handled = true;
                        if f(Wake::Tick(Token(i))) == Control::Stop {
                            return Ok(Exit::Stopped);
                        }
                    }
                }
            }
            if let Some(until) = until {
                if handled || now >= until {
                    return Ok(Exit::Handled);
                }
            }
        }
    }

    // ---- WaitSet ---------------------------------------------------------------------

    fn dispatch(
        &self,
        id: WaitSetAttachmentId<Service>,
        f: &mut impl FnMut(Wake) -> Control,
        handled: &mut bool,
    ) -> CallbackProgression {
        for (i, e) in self.entries.iter().enumerate() {
            let wake = match e {
                Entry::Listener {
                    guard,
                    listener,
                    last_message,
                    ..
                } if id.has_event_from(guard) => {
                    // Drain the events so the WaitSet does not fire again for them, and
                    // again until a drain finds none (the lost wake-up, see the docs).
                    // An error is the callback's to see when it drains the subscriber.
                    for _ in 0..4 {
                        match listener.try_wait(|_| {}) {
                            Ok(0) | Err(_) => break,
                            Ok(_) => {}
                        }
                    }
                    last_message.set(self.now());
                    Wake::Message(Token(i))
                }
                Entry::Listener {
                    guard,
                    deadline: Some(_),
                    ..
                } if id.has_missed_deadline(guard) => Wake::DeadlineMissed(Token(i)),
                Entry::Interval { guard, .. } if id.has_event_from(guard) => Wake::Tick(Token(i)),
                _ => continue,
            };
            *handled = true;
            return match f(wake) {
                Control::Continue => CallbackProgression::Continue,
                Control::Stop => CallbackProgression::Stop,
            };
        }
        CallbackProgression::Continue
    }

    fn run_waitset(
        &self,
        until: Option<u128>,
        f: &mut impl FnMut(Wake) -> Control,
    ) -> Result<Exit, BusError> {
        let max_wait = self.max_wait.as_nanos();
        let mut last_sweep = self.now();
        loop {
            if self.terminated.get() {
                return Ok(Exit::Terminated);
            }
            let now = self.now();
            let mut wake_at = now.saturating_add(max_wait).min(until.unwrap_or(u128::MAX));
            if let Some(r) = self.recheck {
                for e in &self.entries {
                    if let Entry::Listener { last_message, .. } = e {
                        wake_at = wake_at.min(last_message.get().saturating_add(r));
                    }
                }
            }
            let mut handled = false;
            let r = self.waitset.wait_and_process_once_with_timeout(
                |id| self.dispatch(id, f, &mut handled),
                timeout_of(wake_at.saturating_sub(now)),
            );
            match r {
                Ok(WaitSetRunResult::AllEventsHandled) => {}
                Ok(WaitSetRunResult::StopRequest) => return Ok(Exit::Stopped),
                Ok(WaitSetRunResult::TerminationRequest) => {
                    self.terminated.set(true);
                    return Ok(Exit::Terminated);
                }
                Ok(WaitSetRunResult::Interrupt) => return self.interrupted(),
                Err(e) => return Err(io("waitset", "wait", e)),
            }
            let now = self.now();
            // At least every max_wait, drain every listener: a callback's own drain
            // (`Subscriber::drain`) after the loop's can leave a listener in the stuck
            // state, which only a drain clears (see the docs).
            if now >= last_sweep.saturating_add(max_wait) {
                last_sweep = now;
                for (i, e) in self.entries.iter().enumerate() {
                    if let Entry::Listener {
                        listener,
                        last_message,
                        ..
                    } = e
                    {
                        let mut found = false;
                        for _ in 0..4 {
                            match listener.try_wait(|_| {}) {
                                Ok(0) | Err(_) => break,
                                Ok(_) => found = true,
                            }
                        }
                        if found {
                            last_message.set(now);
                            handled = true;
                            if f(Wake::Message(Token(i))) == Control::Stop {
                                return Ok(Exit::Stopped);
                            }
                        }
                    }
                }
            }
            if let Some(r) = self.recheck {
                for (i, e) in self.entries.iter().enumerate() {
                    if let Entry::Listener { last_message, .. } = e {
                        if now >= last_message.get().saturating_add(r) {
                            last_message.set(now);
                            handled = true;
                            if f(Wake::Message(Token(i))) == Control::Stop {
                                return Ok(Exit::Stopped);
                            }
                        }
                    }
                }
            }
            if let Some(until) = until {
                if handled || now >= until {
                    return Ok(Exit::Handled);
                }
            }
        }
    }
}
