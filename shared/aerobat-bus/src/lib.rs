//! # aerobat-bus
//!
//! The service plumbing of Aerobat's flight stack over iceoryx2 0.10 (zero-copy shared
//! memory between processes). Every topic of `aerobat_messages::TOPICS` is opened here and
//! nowhere else, so every process of a stack uses the same service names, payload types
//! and quality of service.
//!
//! ## Design
//! * **One node per process, one prefix per stack.** [`Bus::new`] creates an iceoryx2
//!   `Node` with an explicit config (never iceoryx2's global one): the shipped
//!   `config/iceoryx2.toml` (or another file, see [`BusConfig`]) with `global.prefix`
//!   replaced by the stack's prefix. Everything iceoryx2 creates in shared memory and under
//!   its root path carries that prefix, so two stacks on one machine, or tests running in
//!   parallel, never see each other. The prefix comes from [`BusConfig::prefix`], whose
//!   default is the environment variable `AEROBAT_PREFIX`, else [`DEFAULT_PREFIX`].
//! * **Every service from the table.** iceoryx2 lets the first process that creates a
//!   service fix its limits and treats the settings of later openers as minimums. All
//!   services are therefore opened by [`Bus::publisher`] / [`Bus::subscriber`] with the
//!   table's [`aerobat_messages::Qos`], whoever comes first. A payload type of another
//!   version (type name, size or alignment differ) is refused at open with
//!   [`BusError::IncompatibleType`], naming both types. `open_or_create` is retried for
//!   up to [`BusConfig::open_timeout`] while another process is creating, removing or
//!   cleaning up the same service.
//! * **Publish, then notify.** iceoryx2's publish-subscribe ports cannot wake a `WaitSet`
//!   by themselves, so every topic is paired with an event service of the same name: a
//!   [`Publisher`] `send`s the sample and then `notify`s; a [`Subscriber`] owns the
//!   matching listener. Consumers block in an [`EventLoop`], which drains the listener of
//!   every topic that woke it before it calls back, so it never spins; the callback then
//!   drains the samples ([`Subscriber::drain`]). A loop on one listener (the estimator,
//!   controller, bridge, planner) blocks in `select(2)` on that listener's descriptor and
//!   derives its ticks and deadlines from the monotonic clock: no heap allocation per
//!   wake-up. A loop on several listeners or timers only uses an iceoryx2 `WaitSet`
//!   (`attach_notification`, `attach_deadline`, `attach_interval`), which allocates a
//!   small `Vec` per wake-up. No wait lasts longer than 20 ms, so a termination request
//!   or a lost wake-up is seen within that. Nothing here polls with sleeps.
//! * **Stamps are the publisher's.** The bus copies payloads and never touches
//!   `Header::stamp_ns` or `Header::seq`: in lock-step the stamps are simulated time.
//! * **Signals.** By default iceoryx2's own SIGINT/SIGTERM handling stays on: a
//!   termination request ends [`EventLoop::run`] with [`Exit::Terminated`] and
//!   [`Bus::wait`] with `false`. A process that installs its own handler sets
//!   [`BusConfig::handle_signals`] to `false`, which disables iceoryx2's handling on the
//!   node and on every `WaitSet` the bus builds (`SignalHandlingMode::Disabled`).
//! * **Crash and restart.** A process killed with SIGKILL leaves its ports behind;
//!   [`Bus::cleanup_dead_nodes`] removes them (the supervisor, once a replacement runs),
//!   as does a port creation that finds its topic's slots full, and iceoryx2 when a node
//!   is dropped. The shipped config does not scan at every node creation and service
//!   open: a scan reads every node's records and made each port about 1.5 ms slower. Subscribers reconnect to a restarted publisher by themselves; its
//!   sequence numbers start again at 0.
//!
//! ## Example
//! ```no_run
//! use aerobat_bus::{Bus, BusConfig, Control, EventLoop, Wake};
//! use aerobat_messages::{Header, Imu};
//! use std::time::Duration;
//!
//! let bus = Bus::new(BusConfig::new("estimator"))?;
//! let imu = bus.subscriber::<Imu>()?;
//! let waitset = bus.waitset()?;
//! let mut lp = EventLoop::new(&waitset);
//! let on_imu = lp.on_message(&imu)?;
//! let tick = lp.every(Duration::from_millis(500))?;
//! lp.run(|wake| {
//!     match wake {
//!         Wake::Message(t) if t == on_imu => {
//!             let _ = imu.drain(|m| println!("imu at {} ns", m.header.stamp_ns));
//!         }
//!         Wake::Tick(t) if t == tick => println!("heartbeat"),
//!         _ => {}
//!     }
//!     Control::Continue
//! })?;
//! # Ok::<(), aerobat_bus::BusError>(())
//! ```
//!
//! ## Measured (bench `benches/latency.rs`, 2-core VM shared with other builds)
//! One hop publish -> subscriber wake-up with event wake-ups (no busy polling), 1 kHz
//! paced, through a single-listener [`EventLoop`]: p50 20-31 us, p99 68-106 us (through
//! a `WaitSet`: p50 21-29 us, p99 78-118 us); a bare Unix datagram wake-up on this
//! machine: p50 6-12 us, p99 40-72 us, the floor of a hop that wakes an idle vCPU. A hot
//! hop with both threads on one CPU: p50 8.7 us, p99 34 us. With the CPU wake-up latency
//! held at 0 us ([`hold_cpu_wakeup_latency`], `stack.cpu_wakeup_latency_us`, as shipped):
//! p50 15-22 us, p99 43-66 us over 5 runs. Details in the bench.
//! Allocations per wake-up: 0 on the single-listener path, 2 through a `WaitSet`; per
//! publish: 0 ([`Service`] recycles the block iceoryx2's `ipc::Service` allocates for
//! every loaned sample; `tests/alloc.rs`).

#![warn(missing_docs)]

mod any;
mod bus;
mod config;
mod error;
mod event_loop;
mod pooled;
mod ports;
mod service;

pub use any::{AnyPublisher, AnySubscriber};
pub use bus::{
    checkpoint_path, prefix_from_env_or, remove_checkpoints, unique_prefix, Bus, BusConfig, PortOwners,
    PrivatePrefix, DEFAULT_PREFIX, PREFIX_ENV,
};
pub use config::{load_iceoryx2_config, ICEORYX2_CONFIG_ENV, SHIPPED_ICEORYX2_CONFIG};
pub use error::BusError;
pub use event_loop::{Control, EventLoop, Exit, Token, Wake};
pub use ports::{port_changes, Publisher, Subscriber};

/// The iceoryx2 version this crate is built against (re-exported so that services use the
/// same one).
pub use iceoryx2;

pub use pooled::{Pooled, PooledGuard, POOLED_LAYOUTS};
pub use service::Service;

/// The kernel's PM QoS device for the CPU wake-up latency.
pub const CPU_DMA_LATENCY: &str = "/dev/cpu_dma_latency";

/// Asks the kernel to keep every CPU's wake-up latency at most `us` microseconds (PM
/// QoS) for as long as the returned file stays open; the kernel honours the smallest
/// request of all processes. What `cyclictest` does for its measurements; the stack's
/// services do it with `stack.cpu_wakeup_latency_us`, the latency bench to compare.
pub fn hold_cpu_wakeup_latency(us: u32) -> Result<std::fs::File, std::io::Error> {
    use std::io::Write;
    let mut f = std::fs::OpenOptions::new().write(true).open(CPU_DMA_LATENCY)?;
    let value = i32::try_from(us).map_err(|_| std::io::Error::other("latency beyond i32 us"))?;
    // the device takes a binary s32
    f.write_all(&value.to_ne_bytes())?;
    Ok(f)
}
