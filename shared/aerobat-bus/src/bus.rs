//! The node of a process and the one place that opens services.

use crate::config::load_iceoryx2_config;
use crate::ports::{Publisher, Subscriber};
use crate::{BusError, Service};
use aerobat_messages::{BusMessage, Topic};
use iceoryx2::config::Config;
use iceoryx2::node::{Node, NodeBuilder, NodeState};
use iceoryx2::prelude::{
    CallbackProgression, MessagingPattern, NodeName, SemanticString, ServiceName, SignalHandlingMode,
    WaitSet, WaitSetBuilder, ZeroCopySend,
};
use iceoryx2::service::builder::event::{EventCreateError, EventOpenError, EventOpenOrCreateError};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeCreateError, PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::Service as _;
use iceoryx2_prefix::valid_prefix;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// Environment variable that sets the stack's iceoryx2 prefix (default of
/// [`BusConfig::prefix`]).
pub const PREFIX_ENV: &str = "AEROBAT_PREFIX";
/// The prefix when neither the caller nor `AEROBAT_PREFIX` sets one.
pub const DEFAULT_PREFIX: &str = "aerobat_";

mod iceoryx2_prefix {
    /// Prefix rule: 1 to 64 characters from `[A-Za-z0-9_.-]` (it starts file names).
    pub fn valid_prefix(p: &str) -> Result<(), String> {
        if p.is_empty() || p.len() > 64 {
            return Err(format!("must be 1 to 64 characters, has {}", p.len()));
        }
        if let Some(c) = p
            .chars()
            .find(|c| !(c.is_ascii_alphanumeric() || "_.-".contains(*c)))
        {
            return Err(format!("character {c:?} is not one of A-Z a-z 0-9 _ . -"));
        }
        Ok(())
    }
}

/// A process-unique prefix for tests and tools: `aerobat_<tag>_<pid>_<n>_` (every call
/// returns a new one). Two buses with different prefixes never see each other.
pub fn unique_prefix(tag: &str) -> String {
    static N: AtomicU64 = AtomicU64::new(0);
    let tag: String = tag
        .chars()
        .filter(|c| c.is_ascii_alphanumeric())
        .take(16)
        .collect();
    format!(
        "aerobat_{tag}_{}_{}_",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// How to create a [`Bus`].
#[derive(Clone, Debug)]
pub struct BusConfig {
    /// The stack instance's iceoryx2 prefix (`global.prefix`): 1 to 64 characters from
    /// `[A-Za-z0-9_.-]`. [`BusConfig::new`] takes `AEROBAT_PREFIX`, else [`DEFAULT_PREFIX`].
    pub prefix: String,
    /// The node's name (the service: `"estimator"`, ...), shown by iceoryx2's tools.
    pub node_name: String,
    /// Root folder for iceoryx2's files (`global.root-path`); `None`: the config's.
    pub root_path: Option<PathBuf>,
    /// iceoryx2 config file; `None`: `AEROBAT_ICEORYX2_CONFIG`, else
    /// `config/iceoryx2.toml` in the working directory, else the shipped copy compiled in.
    pub iceoryx2_config: Option<PathBuf>,
    /// Keep iceoryx2's SIGINT/SIGTERM handling (default `true`); `false` for a process
    /// with its own signal handler (`SignalHandlingMode::Disabled` on the node and on
    /// every `WaitSet` of this bus).
    pub handle_signals: bool,
    /// How long opening a service is retried while another process creates, removes or
    /// cleans it up (default 2 s).
    pub open_timeout: Duration,
    /// The prefix is private to this bus's process (set by [`BusConfig::isolated`]): the
    /// bus removes the prefix's last iceoryx2 files when it drops and no node is left
    /// under it ([`PrivatePrefix`]).
    pub own_prefix: bool,
}

impl BusConfig {
    /// Defaults for a node called `node_name`, prefix from `AEROBAT_PREFIX` or
    /// [`DEFAULT_PREFIX`].
    pub fn new(node_name: &str) -> Self {
        Self {
            prefix: prefix_from_env_or(DEFAULT_PREFIX),
            node_name: node_name.to_string(),
            root_path: None,
            iceoryx2_config: None,
            handle_signals: true,
            open_timeout: Duration::from_secs(2),
            own_prefix: false,
        }
    }

    /// The same with another prefix.
    pub fn with_prefix(mut self, prefix: impl Into<String>) -> Self {
        self.prefix = prefix.into();
        self
    }

    /// A config with a fresh [`unique_prefix`] (tests), owned by the bus made from it.
    pub fn isolated(node_name: &str) -> Self {
        let mut cfg = Self::new(node_name).with_prefix(unique_prefix(node_name));
        cfg.own_prefix = true;
        cfg
    }

    /// The iceoryx2 config of this bus config (prefix, root path, config file) and where
    /// the file came from.
    fn iceoryx2(&self) -> Result<(Config, String), BusError> {
        valid_prefix(&self.prefix).map_err(|why| BusError::InvalidPrefix {
            prefix: self.prefix.clone(),
            why,
        })?;
        let (mut config, origin) = load_iceoryx2_config(self.iceoryx2_config.as_deref())?;
        config.global.prefix = iceoryx2::prelude::FileName::new(self.prefix.as_bytes()).map_err(|e| {
            BusError::InvalidPrefix {
                prefix: self.prefix.clone(),
                why: format!("{e:?}"),
            }
        })?;
        if let Some(root) = &self.root_path {
            let mut s = root.display().to_string();
            if !s.ends_with('/') {
                s.push('/');
            }
            let path = iceoryx2::prelude::Path::new(s.as_bytes()).map_err(|e| BusError::Config {
                path: s.clone(),
                why: format!("root path: {e:?}"),
            })?;
            std::fs::create_dir_all(&s).map_err(|e| BusError::Config {
                path: s.clone(),
                why: format!("root path: {e}"),
            })?;
            config.global.set_root_path(&path);
        }
        Ok((config, origin))
    }
}

/// `AEROBAT_PREFIX` when set and not empty, else `default` (for a stack whose config file
/// names a prefix: the environment wins, so a supervisor can move its children).
pub fn prefix_from_env_or(default: &str) -> String {
    match std::env::var(PREFIX_ENV) {
        Ok(p) if !p.is_empty() => p,
        _ => default.to_string(),
    }
}

/// The owners of one topic's ports ([`Bus::port_owners`]): node names, one per port.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct PortOwners {
    /// Node name of each publisher, sorted.
    pub publishers: Vec<String>,
    /// Node name of each subscriber, sorted.
    pub subscribers: Vec<String>,
}

/// One process's (or thread's) connection to the stack: an iceoryx2 node with the stack's
/// prefix. Not `Send`: create one per thread.
pub struct Bus {
    node: Node<Service>,
    config: Config,
    prefix: String,
    config_origin: String,
    signal_mode: SignalHandlingMode,
    open_timeout: Duration,
    terminated: std::cell::Cell<bool>,
    /// Declared after `node`, so it drops after it (see [`BusConfig::own_prefix`]).
    _owned: PrivatePrefix,
}

impl std::fmt::Debug for Bus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Bus")
            .field("prefix", &self.prefix)
            .field("node", &self.node.name().as_str())
            .field("config", &self.config_origin)
            .finish()
    }
}

impl Bus {
    /// Create the node (see the crate docs for the config lookup and isolation).
    pub fn new(cfg: BusConfig) -> Result<Self, BusError> {
        let (config, origin) = cfg.iceoryx2()?;
        let signal_mode = if cfg.handle_signals {
            SignalHandlingMode::HandleTerminationRequests
        } else {
            SignalHandlingMode::Disabled
        };
        let node_err = |why: String| BusError::Node {
            name: cfg.node_name.clone(),
            prefix: cfg.prefix.clone(),
            why,
        };
        let name = NodeName::new(&cfg.node_name).map_err(|e| node_err(format!("node name: {e:?}")))?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&config)
            .signal_handling_mode(signal_mode)
            .create::<Service>()
            .map_err(|e| node_err(e.to_string()))?;
        tracing::debug!(prefix = %cfg.prefix, node = %cfg.node_name, config = %origin, "bus node created");
        let owned = PrivatePrefix(cfg.own_prefix.then(|| (config.clone(), cfg.prefix.clone())));
        Ok(Self {
            node,
            config,
            prefix: cfg.prefix,
            config_origin: origin,
            signal_mode,
            open_timeout: cfg.open_timeout,
            terminated: std::cell::Cell::new(false),
            _owned: owned,
        })
    }

    /// The stack's prefix.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// Where the iceoryx2 config came from (a path or `<shipped>`).
    pub fn config_origin(&self) -> &str {
        &self.config_origin
    }

    /// The iceoryx2 config in use (prefix applied).
    pub fn iceoryx2_config(&self) -> &Config {
        &self.config
    }

    /// The iceoryx2 node.
    pub fn node(&self) -> &Node<Service> {
        &self.node
    }

    /// A publisher (with its notifier) on `T`'s topic.
    pub fn publisher<T: BusMessage>(&self) -> Result<Publisher<T>, BusError> {
        use iceoryx2::port::publisher::PublisherCreateError as E;
        let topic = T::TOPIC;
        let pubsub = self.open_pubsub::<T>()?;
        let event = self.open_event(topic)?;
        let publisher = self.create_port(
            topic,
            "publisher",
            |e| matches!(e, E::ExceedsMaxSupportedPublishers),
            || {
                pubsub
                    .publisher_builder()
                    .max_loaned_samples(topic.qos.max_loaned)
                    .create()
            },
        )?;
        let notifier =
            self.create_port(topic, "notifier", |_| false, || event.notifier_builder().create())?;
        Ok(Publisher::new(topic, publisher, notifier, pubsub))
    }

    /// A notifier on the event service `event` with `T`'s topic's limits (for
    /// [`Publisher::with_period_event`]).
    pub(crate) fn event_notifier<T: BusMessage>(
        &self,
        event: &'static str,
    ) -> Result<iceoryx2::port::notifier::Notifier<Service>, BusError> {
        let topic = T::TOPIC;
        let factory = self.open_event_named(topic, event)?;
        self.create_port(
            topic,
            "notifier",
            |_| false,
            || factory.notifier_builder().create(),
        )
    }

    /// A subscriber (with its listener) on `T`'s topic.
    pub fn subscriber<T: BusMessage>(&self) -> Result<Subscriber<T>, BusError> {
        self.subscriber_with::<T>(true)
    }

    /// A subscriber without a listener, for a consumer that drains on its own timer (the
    /// recorder, the supervisor's monitor): publishers then send it no wake-up
    /// notifications (each costs the publisher a system call), and it cannot wake an
    /// [`crate::EventLoop`] or [`Subscriber::wait`].
    pub fn polled_subscriber<T: BusMessage>(&self) -> Result<Subscriber<T>, BusError> {
        self.subscriber_with::<T>(false)
    }

    /// A subscriber on `T`'s topic whose listener is on the event service `event`
    /// instead of the topic's own, e.g. [`aerobat_messages::ESTIMATE_PERIOD_EVENT`]: it
    /// wakes only when a publisher made with [`Publisher::with_period_event`] says so.
    pub fn subscriber_woken_by<T: BusMessage>(&self, event: &'static str) -> Result<Subscriber<T>, BusError> {
        self.subscriber_on::<T>(Some(event))
    }

    fn subscriber_with<T: BusMessage>(&self, with_listener: bool) -> Result<Subscriber<T>, BusError> {
        self.subscriber_on::<T>(with_listener.then_some(T::TOPIC.service))
    }

    /// A subscriber with its listener on the event service `event` (none: polled).
    fn subscriber_on<T: BusMessage>(&self, event: Option<&'static str>) -> Result<Subscriber<T>, BusError> {
        use iceoryx2::port::subscriber::SubscriberCreateError as E;
        let topic = T::TOPIC;
        let pubsub = self.open_pubsub::<T>()?;
        // Create the listener first: a sample published between the two is then announced.
        let listener = if let Some(event) = event {
            let event = self.open_event_named(topic, event)?;
            Some(self.create_port(topic, "listener", |_| false, || event.listener_builder().create())?)
        } else {
            None
        };
        let subscriber = self.create_port(
            topic,
            "subscriber",
            |e| matches!(e, E::ExceedsMaxSupportedSubscribers),
            || {
                pubsub
                    .subscriber_builder()
                    .buffer_size(topic.qos.subscriber_buffer)
                    .create()
            },
        )?;
        Ok(Subscriber::new(topic, subscriber, listener, pubsub))
    }

    /// Create a port, retrying while `transient` says the slots may be held by a dead
    /// process (see [`Bus::cleanup_dead_nodes`]).
    fn create_port<R, E: std::fmt::Display + std::fmt::Debug>(
        &self,
        topic: &Topic,
        port: &'static str,
        transient: impl Fn(&E) -> bool,
        mut create: impl FnMut() -> Result<R, E>,
    ) -> Result<R, BusError> {
        self.retry(transient, &mut create).map_err(|why| BusError::Port {
            port,
            service: topic.service.to_string(),
            why: why.to_string(),
        })
    }

    /// A `WaitSet` with this bus's signal handling, for an [`crate::EventLoop`].
    pub fn waitset(&self) -> Result<WaitSet<Service>, BusError> {
        WaitSetBuilder::new()
            .signal_handling_mode(self.signal_mode)
            .create::<Service>()
            .map_err(|e| BusError::Io {
                service: "waitset".into(),
                op: "create",
                why: format!("{e:?}"),
            })
    }

    /// Sleep up to `timeout` unless a termination signal arrives: `false` on SIGINT or
    /// SIGTERM (with iceoryx2's signal handling on).
    pub fn wait(&self, timeout: Duration) -> bool {
        if self.terminated.get() {
            return false;
        }
        self.node.wait(timeout).is_ok()
    }

    /// True once SIGINT or SIGTERM has arrived (with iceoryx2's signal handling on),
    /// without sleeping: `wait(Duration::ZERO)` costs a `nanosleep` (tens of us with the
    /// kernel's timer slack), this a relaxed atomic load. The first call installs
    /// iceoryx2's handler. The answer is latched: [`Bus::wait`] returns `false` from then
    /// on too.
    pub fn termination_requested(&self) -> bool {
        if !self.terminated.get()
            && self.signal_mode == SignalHandlingMode::HandleTerminationRequests
            && iceoryx2_bb_posix::signal::SignalHandler::termination_requested()
        {
            self.terminated.set(true);
        }
        self.terminated.get()
    }

    /// Remove what nodes of dead processes left behind under this prefix (their ports and
    /// service registrations); returns how many dead nodes were cleaned.
    pub fn cleanup_dead_nodes(&self) -> Result<usize, BusError> {
        self.count_nodes(|state| match state {
            NodeState::Dead(view) => view.try_remove_stale_resources().is_ok(),
            _ => false,
        })
    }

    /// Number of nodes alive under this prefix (this one included).
    pub fn alive_nodes(&self) -> Result<usize, BusError> {
        self.count_nodes(|state| matches!(state, NodeState::Alive(_)))
    }

    /// Who has ports on `T`'s topic under this prefix, read from iceoryx2's records of
    /// the service (not from what the processes say): the names of the nodes (the
    /// service names, `BusConfig::node_name`) of its publishers and of its subscribers,
    /// one entry per port, sorted. A port whose node is gone is named `?`. Opens the
    /// service (creates it if nobody has), without a port: this node is not listed.
    pub fn port_owners<T: BusMessage>(&self) -> Result<PortOwners, BusError> {
        use iceoryx2::node::NodeView;
        use iceoryx2::service::port_factory::PortFactory;
        let pubsub = self.open_pubsub::<T>()?;
        let mut names = std::collections::BTreeMap::new();
        self.count_nodes(|state| {
            let (id, details) = match &state {
                NodeState::Alive(v) => (*v.id(), v.details()),
                NodeState::Dead(v) => (*v.id(), v.details()),
                NodeState::Inaccessible(_) | NodeState::Undefined(_) => return false,
            };
            if let Some(d) = details {
                names.insert(id, d.name().as_str().to_string());
            }
            false
        })?;
        let name = |id| names.get(&id).cloned().unwrap_or_else(|| "?".to_string());
        let dynamic = pubsub.dynamic_config();
        let mut owners = PortOwners::default();
        dynamic.list_publishers(|d| {
            owners.publishers.push(name(d.node_id));
            CallbackProgression::Continue
        });
        dynamic.list_subscribers(|d| {
            owners.subscribers.push(name(d.node_id));
            CallbackProgression::Continue
        });
        owners.publishers.sort();
        owners.subscribers.sort();
        Ok(owners)
    }

    /// Lists the nodes under this prefix and counts those for which `f` is true.
    fn count_nodes(&self, f: impl FnMut(NodeState<Service>) -> bool) -> Result<usize, BusError> {
        count_nodes(&self.config, f)
    }

    /// Call `f` until it succeeds, fails for good, or `open_timeout` passes; `transient`
    /// tells the failures that clear by themselves.
    fn retry<R, E: std::fmt::Debug>(
        &self,
        transient: impl Fn(&E) -> bool,
        mut f: impl FnMut() -> Result<R, E>,
    ) -> Result<R, E> {
        let start = Instant::now();
        let mut pause = Duration::from_micros(200);
        let mut cleaned = false;
        loop {
            match f() {
                Ok(r) => return Ok(r),
                Err(why) if transient(&why) && start.elapsed() < self.open_timeout => {
                    if !cleaned {
                        // Ports or nodes of a killed process may hold the slots.
                        let _ = self.cleanup_dead_nodes();
                        cleaned = true;
                    }
                    tracing::debug!(?why, "retrying");
                    std::thread::sleep(pause);
                    pause = (pause * 2).min(Duration::from_millis(50));
                }
                Err(why) => return Err(why),
            }
        }
    }

    fn service_name(topic: &Topic) -> Result<ServiceName, BusError> {
        Self::service_name_of(topic.service, topic)
    }

    /// The iceoryx2 name of the service `name`, which carries `topic` (named in errors).
    fn service_name_of(name: &str, topic: &Topic) -> Result<ServiceName, BusError> {
        ServiceName::new(name).map_err(|e| BusError::Open {
            service: name.into(),
            type_name: topic.type_name.into(),
            why: format!("invalid service name: {e:?}"),
        })
    }

    /// The payload type of an existing publish-subscribe service, as "name (N bytes,
    /// align A)".
    fn existing_payload(&self, name: &ServiceName) -> Option<String> {
        let d = Service::details(name, &self.config, MessagingPattern::PublishSubscribe).ok()??;
        let p = &d
            .static_details
            .publish_subscribe()
            .message_type_details()
            .payload;
        Some(format!(
            "{} ({} bytes, align {})",
            p.type_name(),
            p.size(),
            p.alignment()
        ))
    }

    fn open_pubsub<T: BusMessage>(
        &self,
    ) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<Service, T, ()>, BusError>
    {
        let topic = T::TOPIC;
        let name = Self::service_name(topic)?;
        let q = &topic.qos;
        let r = self.retry(pubsub_transient, || {
            self.node
                .service_builder(&name)
                .publish_subscribe::<T>()
                .subscriber_max_buffer_size(q.subscriber_buffer)
                .history_size(q.history)
                .max_publishers(q.max_publishers)
                .max_subscribers(q.max_subscribers)
                .max_nodes(q.max_nodes)
                .subscriber_max_borrowed_samples(q.max_borrowed)
                .enable_safe_overflow(true)
                .open_or_create()
        });
        r.map_err(|why| {
            use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError as O;
            use PublishSubscribeOpenOrCreateError as E;
            if matches!(why, E::PublishSubscribeOpenError(O::IncompatibleTypes)) {
                // SAFETY: type_name only returns a static string.
                let ours = unsafe { <T as ZeroCopySend>::type_name() };
                BusError::IncompatibleType {
                    service: topic.service.into(),
                    ours: format!(
                        "{ours} ({} bytes, align {})",
                        core::mem::size_of::<T>(),
                        core::mem::align_of::<T>()
                    ),
                    theirs: self
                        .existing_payload(&name)
                        .unwrap_or_else(|| "another type".into()),
                }
            } else {
                BusError::Open {
                    service: topic.service.into(),
                    type_name: topic.type_name.into(),
                    why: format!("{why:?}{}", pubsub_hint(&why)),
                }
            }
        })
    }

    fn open_event(
        &self,
        topic: &'static Topic,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<Service>, BusError> {
        self.open_event_named(topic, topic.service)
    }

    /// The event service `event` with `topic`'s limits (`topic` also names it in errors).
    fn open_event_named(
        &self,
        topic: &'static Topic,
        event: &'static str,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<Service>, BusError> {
        let name = Self::service_name_of(event, topic)?;
        let q = &topic.qos;
        self.retry(event_transient, || {
            self.node
                .service_builder(&name)
                .event()
                .max_notifiers(q.max_publishers)
                .max_listeners(q.max_subscribers)
                .max_nodes(q.max_nodes)
                .open_or_create()
        })
        .map_err(|why| BusError::Open {
            service: format!("{event} (event)"),
            type_name: topic.type_name.into(),
            why: format!("{why:?}{}", event_hint(&why)),
        })
    }
}

/// Why an open failed, in the stack's words (the variant itself is printed too).
enum Hint {
    /// The service exists with other QoS limits.
    OtherQos,
    /// The prefix's files belong to another user.
    Permissions,
    None,
}

impl Hint {
    fn text(self) -> &'static str {
        match self {
            Hint::OtherQos => {
                " (the service was created with other QoS: a process built from another \
                 aerobat-messages is running on this prefix)"
            }
            Hint::Permissions => " (another user owns this prefix's files: choose another AEROBAT_PREFIX)",
            Hint::None => "",
        }
    }
}

fn pubsub_hint(e: &PublishSubscribeOpenOrCreateError) -> &'static str {
    use iceoryx2::service::builder::publish_subscribe::{
        PublishSubscribeCreateError as C, PublishSubscribeOpenError as O,
    };
    use PublishSubscribeOpenOrCreateError as E;
    match e {
        E::PublishSubscribeOpenError(
            O::DoesNotSupportRequestedMinBufferSize
            | O::DoesNotSupportRequestedMinHistorySize
            | O::DoesNotSupportRequestedMinSubscriberBorrowedSamples
            | O::DoesNotSupportRequestedAmountOfPublishers
            | O::DoesNotSupportRequestedAmountOfSubscribers
            | O::DoesNotSupportRequestedAmountOfNodes
            | O::IncompatibleOverflowBehavior,
        ) => Hint::OtherQos,
        E::PublishSubscribeOpenError(O::InsufficientPermissions)
        | E::PublishSubscribeCreateError(C::InsufficientPermissions) => Hint::Permissions,
        _ => Hint::None,
    }
    .text()
}

fn event_hint(e: &EventOpenOrCreateError) -> &'static str {
    use iceoryx2::service::builder::event::{EventCreateError as C, EventOpenError as O};
    use EventOpenOrCreateError as E;
    match e {
        E::EventOpenError(
            O::DoesNotSupportRequestedAmountOfNotifiers
            | O::DoesNotSupportRequestedAmountOfListeners
            | O::DoesNotSupportRequestedMaxEventId
            | O::DoesNotSupportRequestedAmountOfNodes,
        ) => Hint::OtherQos,
        E::EventOpenError(O::InsufficientPermissions) | E::EventCreateError(C::InsufficientPermissions) => {
            Hint::Permissions
        }
        _ => Hint::None,
    }
    .text()
}

/// Failures that clear by themselves when another process finishes creating, removing or
/// cleaning up the service (the open and create errors of both messaging patterns share
/// these variant names).
macro_rules! transient {
    ($name:ident, $all:ident, $open_v:ident, $create_v:ident, $open:ty, $create:ty) => {
        fn $name(e: &$all) -> bool {
            use $create as C;
            use $open as O;
            match e {
                $all::SystemInFlux => true,
                $all::$open_v(o) => matches!(
                    o,
                    O::Interrupt
                        | O::DoesNotExist
                        | O::HangsInCreation
                        | O::IsMarkedForDestruction
                        | O::ServiceInCorruptedState
                        | O::ExceedsMaxNumberOfNodes
                        | O::InternalFailure
                ),
                $all::$create_v(c) => matches!(
                    c,
                    C::Interrupt
                        | C::AlreadyExists
                        | C::IsBeingCreatedByAnotherInstance
                        | C::ServiceInCorruptedState
                        | C::InternalFailure
                ),
            }
        }
    };
}

transient!(
    pubsub_transient,
    PublishSubscribeOpenOrCreateError,
    PublishSubscribeOpenError,
    PublishSubscribeCreateError,
    PublishSubscribeOpenError,
    PublishSubscribeCreateError
);
transient!(
    event_transient,
    EventOpenOrCreateError,
    EventOpenError,
    EventCreateError,
    EventOpenError,
    EventCreateError
);

/// Lists the nodes under `config`'s prefix and counts those for which `f` is true.
fn count_nodes(config: &Config, mut f: impl FnMut(NodeState<Service>) -> bool) -> Result<usize, BusError> {
    let mut n = 0;
    Node::<Service>::list(config, |state| {
        if f(state) {
            n += 1;
        }
        CallbackProgression::Continue
    })
    .map_err(|e| BusError::Io {
        service: "nodes".into(),
        op: "list",
        why: format!("{e:?}"),
    })?;
    Ok(n)
}

/// A stack's private prefix (one made by [`unique_prefix`] for one flight or replay),
/// whose last file, iceoryx2's global management segment (a node counter that outlives
/// every node), is removed on drop once no node is left under the prefix. Declare it
/// before the [`Bus`] it [`own`](PrivatePrefix::own)s, so it drops after it. The
/// services' checkpoint files of the prefix ([`checkpoint_path`]) go with it.
#[derive(Default)]
pub struct PrivatePrefix(Option<(Config, String)>);

/// Where the checkpoint of `service` in the stack on `prefix` lives (warm restarts,
/// `aerobat_runtime::checkpoint`): `/dev/shm` when it exists (memory), else the
/// temporary directory.
pub fn checkpoint_path(prefix: &str, service: &str) -> std::path::PathBuf {
    let shm = std::path::Path::new("/dev/shm");
    let dir = if shm.is_dir() {
        shm.to_path_buf()
    } else {
        std::env::temp_dir()
    };
    dir.join(format!("{prefix}checkpoint_{service}"))
}

/// Removes every checkpoint file of `prefix` ([`checkpoint_path`]): call it when none is
/// in use (the stack stopped, or no node is left). A file that cannot be removed is
/// logged, not an error: the next first start of a service truncates it anyway.
pub fn remove_checkpoints(prefix: &str) {
    let any = checkpoint_path(prefix, "");
    let (Some(dir), Some(stem)) = (any.parent(), any.file_name().and_then(|f| f.to_str())) else {
        return;
    };
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        if e.file_name().to_str().is_some_and(|n| n.starts_with(stem)) {
            if let Err(err) = std::fs::remove_file(e.path()) {
                if err.kind() != std::io::ErrorKind::NotFound {
                    tracing::warn!("cannot remove `{}`: {err}", e.path().display());
                }
            }
        }
    }
}

impl PrivatePrefix {
    /// Takes charge of `bus`'s prefix: call it only for a prefix no other process will
    /// open after this one is gone.
    pub fn own(&mut self, bus: &Bus) {
        self.0 = Some((bus.iceoryx2_config().clone(), bus.prefix().to_string()));
    }

    /// Takes charge of `cfg`'s prefix without a bus (a test or tool whose child processes
    /// make the nodes): declare it before starting them, drop it after they are reaped.
    pub fn of(cfg: &BusConfig) -> Result<Self, BusError> {
        Ok(Self(Some((cfg.iceoryx2()?.0, cfg.prefix.clone()))))
    }

    /// [`PrivatePrefix::of`] `prefix` with the default iceoryx2 config (tests and
    /// benches; an invalid prefix owns nothing, as no bus can be made on it).
    pub fn named(prefix: &str) -> Self {
        Self::of(&BusConfig::new("owner").with_prefix(prefix)).unwrap_or_default()
    }
}

impl PrivatePrefix {
    /// Removes the stale resources of every dead node under the prefix: the nodes left
    /// alive, and the dead ones whose clean-up failed (another process may be cleaning
    /// them up at the same moment), or `None` when they cannot be listed.
    fn sweep(cfg: &Config) -> Option<(usize, usize)> {
        let mut failed = 0;
        let alive = count_nodes(cfg, |state| match state {
            NodeState::Dead(v) => {
                failed += usize::from(v.try_remove_stale_resources().is_err());
                false
            }
            _ => true,
        })
        .ok()?;
        Some((alive, failed))
    }
}

impl Drop for PrivatePrefix {
    fn drop(&mut self) {
        let Some((cfg, prefix)) = &self.0 else { return };
        // a dead node another process is cleaning up is retried for up to 0.2 s; a live
        // node means the prefix is still in use (its files stay, nothing waits)
        for _ in 0..20 {
            match Self::sweep(cfg) {
                Some((0, 0)) => {
                    // SAFETY: no node is left under this private prefix, and no process
                    // but this one uses it (the `own` contract), so nobody uses the segment.
                    let _ = unsafe { iceoryx2::testing::remove_global_mgmt_segment::<crate::Service>(cfg) };
                    remove_checkpoints(prefix);
                    return;
                }
                Some((0, _)) => std::thread::sleep(Duration::from_millis(10)),
                Some((alive, _)) => {
                    tracing::debug!("{alive} node(s) alive under the prefix: its files stay");
                    return;
                }
                None => return,
            }
        }
        tracing::debug!("dead nodes under the prefix could not be cleaned up: its files stay");
    }
}
