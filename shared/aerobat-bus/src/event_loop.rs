//! A small event loop on an iceoryx2 `WaitSet`: topic notifications, watchdog deadlines
//! and timers, with the listeners drained before every callback (so it never spins).

use crate::{BusError, Service, Subscriber};
use aerobat_messages::BusMessage;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::{CallbackProgression, WaitSet, WaitSetAttachmentId, WaitSetGuard};
use iceoryx2::waitset::WaitSetRunResult;
use std::time::Duration;

/// Identifies one attachment of an [`EventLoop`] (compare with the value the `on_*` /
/// `every` call returned).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Token(usize);

/// Why the loop called back.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wake {
    /// New samples on the topic attached with this token (its listener is already
    /// drained: drain the subscriber's samples now).
    Message(Token),
    /// No sample on a topic attached with [`EventLoop::on_message_with_deadline`] within
    /// its deadline (a watchdog; it re-arms by itself).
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
    /// SIGINT or SIGTERM (iceoryx2's signal handling on).
    Terminated,
    /// A signal interrupted the wait.
    Interrupted,
    /// `run_once`: the events of one wake-up were handled (or the timeout passed).
    Handled,
}

// WaitSetGuard is invariant in its lifetimes and a timer's guard borrows nothing
// ('static), so timers and listeners are kept apart.
enum Entry<'w, 'a> {
    Listener {
        guard: WaitSetGuard<'w, 'a, Service>,
        listener: &'a Listener<Service>,
        deadline: bool,
    },
    Interval {
        guard: WaitSetGuard<'w, 'static, Service>,
    },
}

/// Topic notifications, deadlines and timers on one `WaitSet` (from [`crate::Bus::waitset`]).
/// The loop borrows the `WaitSet` and the subscribers it watches, so create them first:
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
pub struct EventLoop<'w, 'a> {
    waitset: &'w WaitSet<Service>,
    entries: Vec<Entry<'w, 'a>>,
}

impl<'w, 'a> EventLoop<'w, 'a> {
    /// An empty loop on `waitset`.
    pub fn new(waitset: &'w WaitSet<Service>) -> Self {
        Self {
            waitset,
            entries: Vec::new(),
        }
    }

    fn listener_of<T: BusMessage>(sub: &'a Subscriber<T>) -> Result<&'a Listener<Service>, BusError> {
        sub.listener().ok_or_else(|| BusError::Io {
            service: sub.topic().service.into(),
            op: "attach",
            why: "a polled subscriber has no listener to wake a loop".into(),
        })
    }

    fn attach_err(e: impl std::fmt::Debug) -> BusError {
        BusError::Io {
            service: "waitset".into(),
            op: "attach",
            why: format!("{e:?}"),
        }
    }

    fn push(&mut self, entry: Entry<'w, 'a>) -> Token {
        self.entries.push(entry);
        Token(self.entries.len() - 1)
    }

    /// Wake with [`Wake::Message`] when `sub`'s topic gets samples.
    pub fn on_message<T: BusMessage>(&mut self, sub: &'a Subscriber<T>) -> Result<Token, BusError> {
        let waitset: &'w WaitSet<Service> = self.waitset;
        let listener = Self::listener_of(sub)?;
        let guard = waitset
            .attach_notification(listener)
            .map_err(Self::attach_err)?;
        Ok(self.push(Entry::Listener {
            guard,
            listener,
            deadline: false,
        }))
    }

    /// As [`EventLoop::on_message`], plus [`Wake::DeadlineMissed`] whenever no sample
    /// arrived for `deadline` (a watchdog on a stale input).
    pub fn on_message_with_deadline<T: BusMessage>(
        &mut self,
        sub: &'a Subscriber<T>,
        deadline: Duration,
    ) -> Result<Token, BusError> {
        let waitset: &'w WaitSet<Service> = self.waitset;
        let listener = Self::listener_of(sub)?;
        let guard = waitset
            .attach_deadline(listener, deadline)
            .map_err(Self::attach_err)?;
        Ok(self.push(Entry::Listener {
            guard,
            listener,
            deadline: true,
        }))
    }

    /// Wake with [`Wake::Tick`] every `period` (a loop timer on the monotonic clock).
    pub fn every(&mut self, period: Duration) -> Result<Token, BusError> {
        let waitset: &'w WaitSet<Service> = self.waitset;
        let guard = waitset.attach_interval(period).map_err(Self::attach_err)?;
        Ok(self.push(Entry::Interval { guard }))
    }

    fn dispatch(
        entries: &[Entry<'w, 'a>],
        id: WaitSetAttachmentId<Service>,
        f: &mut impl FnMut(Wake) -> Control,
    ) -> CallbackProgression {
        for (i, e) in entries.iter().enumerate() {
            let wake = match e {
                Entry::Listener {
                    guard, listener, ..
                } if id.has_event_from(guard) => {
                    // Drain the events so the WaitSet does not fire again for them.
                    let _ = listener.try_wait(|_| {});
                    Wake::Message(Token(i))
                }
                Entry::Listener {
                    guard,
                    deadline: true,
                    ..
                } if id.has_missed_deadline(guard) => Wake::DeadlineMissed(Token(i)),
                Entry::Interval { guard } if id.has_event_from(guard) => Wake::Tick(Token(i)),
                _ => continue,
            };
            return match f(wake) {
                Control::Continue => CallbackProgression::Continue,
                Control::Stop => CallbackProgression::Stop,
            };
        }
        CallbackProgression::Continue
    }

    fn exit(r: Result<WaitSetRunResult, impl std::fmt::Debug>) -> Result<Exit, BusError> {
        match r {
            Ok(WaitSetRunResult::StopRequest) => Ok(Exit::Stopped),
            Ok(WaitSetRunResult::TerminationRequest) => Ok(Exit::Terminated),
            Ok(WaitSetRunResult::Interrupt) => Ok(Exit::Interrupted),
            Ok(WaitSetRunResult::AllEventsHandled) => Ok(Exit::Handled),
            Err(e) => Err(BusError::Io {
                service: "waitset".into(),
                op: "wait",
                why: format!("{e:?}"),
            }),
        }
    }

    /// Block and call `f` for every wake-up until it returns [`Control::Stop`] or a
    /// termination signal arrives.
    pub fn run(&self, mut f: impl FnMut(Wake) -> Control) -> Result<Exit, BusError> {
        let entries = &self.entries;
        Self::exit(
            self.waitset
                .wait_and_process(|id| Self::dispatch(entries, id, &mut f)),
        )
    }

    /// Block until the next wake-up (or `timeout`), call `f` for its events, return.
    pub fn run_once(
        &self,
        timeout: Duration,
        mut f: impl FnMut(Wake) -> Control,
    ) -> Result<Exit, BusError> {
        let entries = &self.entries;
        Self::exit(
            self.waitset.wait_and_process_once_with_timeout(
                |id| Self::dispatch(entries, id, &mut f),
                timeout,
            ),
        )
    }
}
