//! Publisher + notifier and subscriber + listener pairs.

use crate::{BusError, Service};
use aerobat_messages::{BusMessage, MessageError, Topic};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::listener::ListenerWaitError;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::PortFactory as _;
use iceoryx2::sample::Sample;
use std::cell::Cell;
use std::time::Duration;

thread_local! {
    /// Publishes of this thread whose set of connected subscribers or listeners differed
    /// from the previous publish of the same port, and receives that met a change of
    /// their topic's publishers.
    static PORT_CHANGES: Cell<u64> = const { Cell::new(0) };
}

/// How many publishes of this thread so far found a peer's port connected or dropped
/// since the previous publish on the same topic (the number of subscribers delivered to,
/// or of listeners notified, changed), and how many receives met a publisher connected
/// or dropped ([`Subscriber::receive_sample`]). iceoryx2 allocates when it connects or
/// drops a port (a peer started or stopped), inside that publish or receive; hot-path
/// accounting
/// (`aerobat_runtime::HotPath`) tells those steps apart from the steady state with it.
pub fn port_changes() -> u64 {
    PORT_CHANGES.with(Cell::get)
}

/// Counts a port change when `now` differs from the `last` count (not on the first).
fn note_connections(last: &Cell<Option<usize>>, now: usize) {
    if last.replace(Some(now)).is_some_and(|was| was != now) {
        PORT_CHANGES.with(|c| c.set(c.get() + 1));
    }
}

/// Publishes `T` on its topic and wakes the topic's listeners.
pub struct Publisher<T: BusMessage> {
    topic: &'static Topic,
    publisher: iceoryx2::port::publisher::Publisher<Service, T, ()>,
    notifier: Notifier<Service>,
    factory: PubSubFactory<T>,
    subscribers: Cell<usize>,
    /// Subscribers delivered to and listeners notified by the previous publish.
    connected: [Cell<Option<usize>>; 2],
    sent: Cell<u64>,
    period: Option<PeriodEvent>,
}

/// The second wake-up of [`Publisher::with_period_event`].
struct PeriodEvent {
    notifier: Notifier<Service>,
    period_ns: u64,
    /// Index (`stamp / period_ns`) of the last period notified.
    last: Cell<Option<u64>>,
    /// Listeners the previous notification reached.
    listeners: Cell<Option<usize>>,
}

pub(crate) type PubSubFactory<T> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<Service, T, ()>;

impl<T: BusMessage> std::fmt::Debug for Publisher<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Publisher")
            .field("service", &self.topic.service)
            .field("sent", &self.sent.get())
            .finish()
    }
}

impl<T: BusMessage> Publisher<T> {
    pub(crate) fn new(
        topic: &'static Topic,
        publisher: iceoryx2::port::publisher::Publisher<Service, T, ()>,
        notifier: Notifier<Service>,
        factory: PubSubFactory<T>,
    ) -> Self {
        let subscribers = Cell::new(factory.dynamic_config().number_of_subscribers());
        Self {
            topic,
            publisher,
            notifier,
            factory,
            subscribers,
            connected: Default::default(),
            sent: Cell::new(0),
            period: None,
        }
    }

    /// Also notify the event service `event` (no payload) after each message that opens
    /// a new period of `period_ns` (ns): the first message stamped in a later period than
    /// the last notified one (so stamps that are not multiples of the period work too).
    /// Consumers that only act once a period subscribe with
    /// [`crate::Bus::subscriber_woken_by`] and sleep through the messages in between. The
    /// estimator does this with [`aerobat_messages::ESTIMATE_PERIOD_EVENT`] for the
    /// controller.
    pub fn with_period_event(
        mut self,
        bus: &crate::Bus,
        event: &'static str,
        period_ns: u64,
    ) -> Result<Self, BusError> {
        if period_ns == 0 {
            return Err(self.io("with_period_event", "the period must be positive"));
        }
        self.period = Some(PeriodEvent {
            notifier: bus.event_notifier::<T>(event)?,
            period_ns,
            last: Cell::new(None),
            listeners: Cell::new(None),
        });
        Ok(self)
    }

    /// Subscribers connected to the topic now (all publishers' subscribers).
    pub fn subscribers(&self) -> usize {
        self.factory.dynamic_config().number_of_subscribers()
    }

    /// Connect subscribers that appeared since the last send and hand them the history
    /// (topics with `Qos::history > 0`: trajectory, plan status, health), then wake them
    /// when the set of subscribers changed. iceoryx2 delivers history only when the
    /// publisher updates its connections, so a publisher of a latched topic calls this
    /// from its heartbeat timer (a few Hz); `publish` does it by itself. Returns `true`
    /// when it notified.
    pub fn update_connections(&self) -> Result<bool, BusError> {
        use iceoryx2::port::update_connections::UpdateConnections;
        let n = self.subscribers();
        self.publisher
            .update_connections()
            .map_err(|e| self.io("update_connections", e))?;
        if n == self.subscribers.replace(n) {
            return Ok(false);
        }
        self.notifier.notify().map_err(|e| self.io("notify", e))?;
        Ok(true)
    }

    /// The topic.
    pub fn topic(&self) -> &'static Topic {
        self.topic
    }

    /// Messages sent so far.
    pub fn sent(&self) -> u64 {
        self.sent.get()
    }

    fn io(&self, op: &'static str, why: impl std::fmt::Debug) -> BusError {
        BusError::Io {
            service: self.topic.service.into(),
            op,
            why: format!("{why:?}"),
        }
    }

    fn notify(&self, stamp_ns: u64, delivered: usize) -> Result<usize, BusError> {
        self.sent.set(self.sent.get() + 1);
        self.subscribers.set(self.subscribers());
        let listeners = self.notifier.notify().map_err(|e| self.io("notify", e))?;
        note_connections(&self.connected[0], delivered);
        note_connections(&self.connected[1], listeners);
        if let Some(p) = &self.period {
            let idx = stamp_ns / p.period_ns;
            if p.last.get().is_none_or(|l| idx > l) {
                p.last.set(Some(idx));
                let n = p
                    .notifier
                    .notify()
                    .map_err(|e| self.io("notify the period event", e))?;
                note_connections(&p.listeners, n);
            }
        }
        Ok(delivered)
    }

    /// Loan a shared-memory sample, copy `msg` into it, send it, then notify the
    /// listeners. Returns the number of subscribers it was delivered to. The message is
    /// sent as given: stamping, sequencing and validating are the caller's.
    pub fn publish(&self, msg: &T) -> Result<usize, BusError> {
        let sample = self.publisher.loan_uninit().map_err(|e| self.io("loan", e))?;
        let delivered = sample
            .write_payload(*msg)
            .send()
            .map_err(|e| self.io("send", e))?;
        self.notify(msg.header().stamp_ns, delivered)
    }

    /// Fill a message in place in shared memory (zero copy: for the 22 KB trajectory):
    /// the loaned sample is zeroed, `fill` writes it, and it is sent and announced unless
    /// `fill` fails (then nothing is sent and the error is returned).
    pub fn publish_in_place(
        &self,
        fill: impl FnOnce(&mut T) -> Result<(), MessageError>,
    ) -> Result<usize, BusError> {
        let mut sample = self.publisher.loan_uninit().map_err(|e| self.io("loan", e))?;
        let slot = sample.payload_mut();
        // SAFETY: `BusMessage` types are plain data for which all-zero bytes are a valid
        // value (trait contract, tested for every message), so after zeroing the slot
        // holds an initialised `T`.
        let sample = unsafe {
            core::ptr::write_bytes(slot.as_mut_ptr(), 0, 1);
            sample.assume_init()
        };
        let mut sample = sample;
        fill(sample.payload_mut())?;
        let stamp_ns = sample.payload().header().stamp_ns;
        let delivered = sample.send().map_err(|e| self.io("send", e))?;
        self.notify(stamp_ns, delivered)
    }
}

/// Receives `T` from its topic; its listener wakes an [`crate::EventLoop`].
pub struct Subscriber<T: BusMessage> {
    topic: &'static Topic,
    subscriber: iceoryx2::port::subscriber::Subscriber<Service, T, ()>,
    listener: Option<Listener<Service>>,
    factory: PubSubFactory<T>,
    received: Cell<u64>,
    /// Publishers of the topic seen after the previous receive.
    publishers: Cell<Option<usize>>,
    /// The previous receive saw the publishers change after iceoryx2 may have checked
    /// them: the next one may connect, so it counts as a change too.
    change_pending: Cell<bool>,
}

impl<T: BusMessage> std::fmt::Debug for Subscriber<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Subscriber")
            .field("service", &self.topic.service)
            .field("received", &self.received.get())
            .finish()
    }
}

impl<T: BusMessage> Subscriber<T> {
    pub(crate) fn new(
        topic: &'static Topic,
        subscriber: iceoryx2::port::subscriber::Subscriber<Service, T, ()>,
        listener: Option<Listener<Service>>,
        factory: PubSubFactory<T>,
    ) -> Self {
        Self {
            topic,
            subscriber,
            listener,
            factory,
            received: Cell::new(0),
            publishers: Cell::new(None),
            change_pending: Cell::new(false),
        }
    }

    /// The topic.
    pub fn topic(&self) -> &'static Topic {
        self.topic
    }

    /// Messages received so far.
    pub fn received(&self) -> u64 {
        self.received.get()
    }

    /// The listener of the topic's event service (to attach to a `WaitSet` by hand);
    /// `None` for a subscriber from [`crate::Bus::polled_subscriber`].
    pub fn listener(&self) -> Option<&Listener<Service>> {
        self.listener.as_ref()
    }

    fn io(&self, op: &'static str, why: impl std::fmt::Debug) -> BusError {
        BusError::Io {
            service: self.topic.service.into(),
            op,
            why: format!("{why:?}"),
        }
    }

    /// Consume pending wake-up events without blocking (the event loop does this before
    /// it calls back; call it when polling by hand).
    pub fn clear_events(&self) -> Result<u64, BusError> {
        match &self.listener {
            Some(l) => l.try_wait(|_| {}).map_err(|e| self.io("listener try_wait", e)),
            None => Ok(0),
        }
    }

    /// Block up to `timeout` for a wake-up event (no sleeping loop: the listener's
    /// file descriptor); `true` when one arrived. Drain the samples afterwards. A signal
    /// that ends the wait early is [`BusError::Interrupted`].
    pub fn wait(&self, timeout: Duration) -> Result<bool, BusError> {
        let Some(l) = &self.listener else {
            return Err(self.io("wait", "a polled subscriber has no listener to wait on"));
        };
        let n = l.timed_wait(|_| {}, timeout).map_err(|e| match e {
            ListenerWaitError::InterruptSignal => BusError::Interrupted {
                service: self.topic.service,
            },
            e => self.io("listener timed_wait", e),
        })?;
        Ok(n > 0)
    }

    /// The next sample, borrowed from shared memory (no copy), or `None`.
    ///
    /// iceoryx2 connects to new publishers and drops gone ones inside a receive, and
    /// that allocates: a receive that meets a change of the topic's publishers counts
    /// as a port change ([`port_changes`]). The count is read before and after, and a
    /// change seen only after also marks the next receive (iceoryx2 may have checked
    /// before it happened), so no window is left uncounted.
    pub fn receive_sample(&self) -> Result<Option<Sample<Service, T, ()>>, BusError> {
        let publishers = || self.factory.dynamic_config().number_of_publishers();
        let before = publishers();
        let last = self.publishers.replace(Some(before));
        let mut changed = self.change_pending.replace(false) || last.is_some_and(|n| n != before);
        let s = self.subscriber.receive().map_err(|e| self.io("receive", e))?;
        let after = publishers();
        if after != before {
            self.publishers.set(Some(after));
            self.change_pending.set(true);
            changed = true;
        }
        if changed {
            PORT_CHANGES.with(|c| c.set(c.get() + 1));
        }
        if s.is_some() {
            self.received.set(self.received.get() + 1);
        }
        Ok(s)
    }

    /// A copy of the next sample, or `None`.
    pub fn receive(&self) -> Result<Option<T>, BusError> {
        Ok(self.receive_sample()?.map(|s| *s.payload()))
    }

    /// Consume the pending events, then hand every queued sample to `f` in order (by
    /// reference into shared memory); returns how many. A sample published after the
    /// events were consumed leaves a new event, so no wake-up is lost.
    pub fn drain(&self, mut f: impl FnMut(&T)) -> Result<usize, BusError> {
        self.clear_events()?;
        let mut n = 0;
        while let Some(s) = self.receive_sample()? {
            f(s.payload());
            n += 1;
        }
        Ok(n)
    }

    /// As [`Subscriber::drain`], each sample passed through `validate()` first: `f` gets
    /// `Ok(msg)` or the error naming the bad field.
    pub fn drain_validated(&self, mut f: impl FnMut(Result<&T, MessageError>)) -> Result<usize, BusError> {
        self.drain(|m| f(m.validate().map(|()| m)))
    }

    /// Drain everything and keep a copy of the newest sample (`None` when nothing was
    /// queued).
    pub fn latest(&self) -> Result<Option<T>, BusError> {
        self.clear_events()?;
        let mut last = None;
        while let Some(s) = self.receive_sample()? {
            last = Some(*s.payload());
        }
        Ok(last)
    }
}
