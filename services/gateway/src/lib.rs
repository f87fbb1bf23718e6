//! The gateway service: the stack's bus bridged to Zenoh, for a ground station on another
//! host, remote commands and a lab's other computers (issue 13).
//!
//! ## Design
//! * **Two sides.** The bus side is the service loop: every [`DRAIN_PERIOD`] it drains
//!   its subscribers (the topics `gateway.publish` lists, and the estimate, the plan
//!   status and the health, which it always reads), thins each listed topic to its rate
//!   by message stamp ([`Thinner`]), and hands the payloads to the network side in a
//!   bounded queue ([`net::Net`]). The network side, one thread, owns the Zenoh session:
//!   it puts the payloads and takes the remote commands. The bus side never waits for
//!   the network: a full queue (a dead link, a stuck peer) drops the message, counts it
//!   in the health's `errors` and sets the status degraded for [`DEGRADED_FOR`]. The
//!   1 kHz services are not touched: the gateway is a subscriber like the recorder, in
//!   its own process, and its buffers are reused (no allocation per message once the
//!   queue's buffers exist).
//! * **Keys and payloads.** Topic `aerobat/estimate` is put on `aerobat/<vehicle>/estimate`
//!   ([`keys`]); the payload is what the recorder writes, the 4-byte CDR encapsulation
//!   header then the message, which is plain little-endian CDR of the topic's ROS 2
//!   schema (`aerobat_messages::schema`), with encoding `application/cdr` and the ROS 2
//!   type name as its schema: ROS 2 tools on Zenoh and any CDR decoder read it.
//! * **Commands.** With `gateway.commands`, a Zenoh query on
//!   `aerobat/<vehicle>/cmd/mission` carrying a `MissionRequest` (or on `cmd/land`,
//!   `cmd/hold`, `cmd/disarm` carrying a `VehicleCommand` of that code) is checked
//!   (`validate()`), stamped with the stack's newest time (the newest estimate, or the
//!   estimator's heartbeat when a lock-step stack is paused), published on the bus, and
//!   answered with the planner's `PlanStatus` (or an error reply with the reason). Who may
//!   query is Zenoh's access control, in the Zenoh config file (`gateway.zenoh_config`);
//!   each query it refuses is counted in the health's `rejected` and logged
//!   ([`refusals`]).
//! * **Motion capture from the network** (`gateway.mocap_in`, [`mocap`]): poses a lab's
//!   mocap computer puts on `aerobat/<vehicle>/mocap`, stamped on its clock, are taken
//!   with their arrival time (in Zenoh's thread), brought onto the stack's clock on the
//!   bus side and published on `aerobat/mocap` for the estimator; poses too old or from
//!   the future are refused and counted in the health's `rejected`; the clock offset is
//!   logged every [`MOCAP_REPORT`].
//! * **Off unless asked.** The gateway runs only when `supervisor.services` lists it,
//!   puts only the topics `gateway.publish` lists, and takes commands only with
//!   `gateway.commands = true`.

pub mod keys;
pub mod mocap;
pub mod net;
pub mod refusals;
pub mod remote;
pub mod zconfig;

use aerobat_bus::{AnySubscriber, Bus, EventLoop, Publisher, Wake};
use aerobat_messages::*;
use aerobat_nodes::config::{ClockMode, GatewayConfig};
use aerobat_runtime::{Health, RuntimeError, ServiceArgs};
use mocap::NetMocap;
use net::{Answer, Command, Net, Outgoing};
use std::sync::mpsc::TrySendError;
use std::time::{Duration, Instant};

/// How often the bus side drains its subscribers (wall clock): the longest a message
/// waits before it goes to the network (README "Benchmarks": bus to remote).
pub const DRAIN_PERIOD: Duration = Duration::from_millis(2);
/// How long the status stays degraded after a dropped message (wall clock).
pub const DEGRADED_FOR: Duration = Duration::from_secs(1);
/// How long a remote mission waits for the planner's answer (wall clock).
pub const ANSWER_TIMEOUT: Duration = Duration::from_secs(30);
/// How often the network motion capture is reported in the log (wall clock).
pub const MOCAP_REPORT: Duration = Duration::from_secs(5);

/// Thins one topic to a rate by message stamp: a message goes when its stamp is at least
/// one period (less 1 %, for stamps on a 1 ms grid) after the last one that went, per
/// publisher stream (health: one per service). A stamp that goes back (a restarted
/// publisher) goes and restarts the stream. A stalled stream, whose stamp repeats the one
/// before (the health of a paused or idle service), goes once a period of `now` (wall
/// clock) has passed since the last one went, so a remote view still sees it alive.
#[derive(Clone, Debug)]
pub struct Thinner {
    period_ns: u64,
    streams: [Option<Stream>; 16],
}

/// What a [`Thinner`] keeps of one stream.
#[derive(Clone, Copy, Debug)]
struct Stream {
    /// Stamp of the last message that went, ns, and when it went.
    sent_ns: u64,
    sent_at: Instant,
    /// Stamp of the last message offered, ns.
    seen_ns: u64,
}

impl Thinner {
    /// A thinner to `rate_hz` (0: every message).
    pub fn new(rate_hz: f64) -> Self {
        let period_ns = if rate_hz > 0.0 {
            (0.99e9 / rate_hz) as u64
        } else {
            0
        };
        Self {
            period_ns,
            streams: [None; 16],
        }
    }

    /// Whether the message of `stream` stamped `stamp_ns` and arriving at `now` goes.
    pub fn admit(&mut self, stream: usize, stamp_ns: u64, now: Instant) -> bool {
        let slot = &mut self.streams[stream % 16];
        let period = self.period_ns;
        let go = slot.is_none_or(|s| {
            let stalled =
                stamp_ns == s.seen_ns && now.duration_since(s.sent_at).as_nanos() >= u128::from(period);
            stamp_ns < s.sent_ns || stamp_ns - s.sent_ns >= period || stalled
        });
        match slot {
            Some(s) if !go => s.seen_ns = stamp_ns,
            _ => {
                *slot = Some(Stream {
                    sent_ns: stamp_ns,
                    sent_at: now,
                    seen_ns: stamp_ns,
                })
            }
        }
        go
    }
}

/// One topic the gateway reads.
struct Tap {
    sub: AnySubscriber,
    /// Publisher index on the network side and its thinner, when the topic goes out.
    out: Option<(usize, Thinner)>,
}

/// A remote mission waiting for the planner.
struct Pending {
    token: u64,
    request_id: u64,
    since: Instant,
}

/// The bus side.
struct Gateway {
    taps: Vec<Tap>,
    /// With `gateway.commands`: the mission and operator-command publishers.
    commands: Option<(Publisher<MissionRequest>, Publisher<VehicleCommand>)>,
    net: Net,
    /// Buffers back from the network side.
    pool: Vec<Vec<u8>>,
    /// Newest estimate stamp and estimator heartbeat stamp, ns.
    now_ns: (Option<u64>, Option<u64>),
    pending: Vec<Pending>,
    /// Sequence number of the next command put on the bus (missions and operator commands).
    command_seq: u64,
    dropped: u64,
    last_drop: Option<Instant>,
    /// With `gateway.mocap_in`: the clocks, the bus publisher and the last report.
    mocap: Option<(NetMocap, Publisher<MocapPose>, Instant)>,
}

/// Runs the service until SIGINT or SIGTERM.
pub fn run(args: &ServiceArgs) -> Result<(), RuntimeError> {
    let mut service = aerobat_runtime::start("gateway", args)?;
    if !service.bus.wait(Duration::ZERO) {
        return Ok(());
    }
    let cfg = service.config().gateway.clone();
    let vehicle = cfg.vehicle_name(service.bus.prefix()).to_string();
    let waitset = service.bus.waitset()?;
    let mut lp = EventLoop::new(&waitset);
    let tick = lp.every(DRAIN_PERIOD)?;
    // not with mocap_in: the poses feed the estimator, so that path is part of the flight
    let realtime = service.config().stack.clock == ClockMode::Realtime;
    if cfg.idle_priority && realtime && !cfg.mocap_in {
        // before Zenoh starts its threads, which inherit it
        match aerobat_runtime::set_idle_priority() {
            Ok(()) => tracing::info!("idle scheduling (SCHED_IDLE): the flight stack comes first"),
            Err(e) => tracing::warn!("no idle scheduling ({e}): normal scheduling"),
        }
    }
    let mut gw = Gateway::open(&service.bus, &cfg, &vehicle)?;
    tracing::info!(
        vehicle,
        topics = ?cfg.publish.keys().collect::<Vec<_>>(),
        commands = cfg.commands,
        "gateway on Zenoh"
    );
    service.ready();
    let served = aerobat_runtime::serve(
        &lp,
        &mut service.health,
        |h| h,
        |health, wake| {
            if wake == Wake::Tick(tick) {
                gw.turn(health);
            }
            Ok(())
        },
    );
    gw.net.stop();
    served
}

impl Gateway {
    fn open(bus: &Bus, cfg: &GatewayConfig, vehicle: &str) -> Result<Self, RuntimeError> {
        let always = [StateEstimate::TOPIC, PlanStatus::TOPIC, ServiceHealth::TOPIC];
        let mut taps = Vec::new();
        let mut out_topics = Vec::new();
        for t in TOPICS {
            let rate = cfg.publish.get(t.service);
            if rate.is_none() && !always.iter().any(|a| a.service == t.service) {
                continue;
            }
            let out = rate.map(|r| {
                out_topics.push(t);
                (out_topics.len() - 1, Thinner::new(*r))
            });
            taps.push(Tap {
                sub: AnySubscriber::open(bus, t)?,
                out,
            });
        }
        let commands = if cfg.commands {
            Some((
                bus.publisher::<MissionRequest>()?,
                bus.publisher::<VehicleCommand>()?,
            ))
        } else {
            None
        };
        let z = zconfig::zenoh_config(cfg).map_err(RuntimeError::Other)?;
        let net = Net::start(z, vehicle, &out_topics, cfg.commands, cfg.queue, cfg.mocap_in)
            .map_err(RuntimeError::Other)?;
        let mocap = if cfg.mocap_in {
            let m = NetMocap::new(cfg.mocap_max_age_ms);
            Some((m, bus.publisher::<MocapPose>()?, Instant::now()))
        } else {
            None
        };
        Ok(Self {
            taps,
            commands,
            net,
            pool: Vec::new(),
            now_ns: (None, None),
            pending: Vec::new(),
            command_seq: 0,
            dropped: 0,
            last_drop: None,
            mocap,
        })
    }

    /// One drain of every tap, then the commands and the pending answers.
    fn turn(&mut self, health: &mut Health) {
        while let Ok(b) = self.net.spent.try_recv() {
            self.pool.push(b);
        }
        let mut answers = Vec::new();
        for i in 0..self.taps.len() {
            let tap = &mut self.taps[i];
            let topic = tap.sub.topic();
            let (pool, net, now_ns) = (&mut self.pool, &self.net, &mut self.now_ns);
            let (pending, dropped, last_drop) = (&mut self.pending, &mut self.dropped, &mut self.last_drop);
            let now = Instant::now();
            let drained = tap.sub.drain_bytes(|bytes| {
                let Some(header) = header_of(bytes) else { return };
                health.received(header.stamp_ns);
                let stream = observe(topic, bytes, now_ns, pending, &mut answers);
                let Some((index, thin)) = tap.out.as_mut() else {
                    return;
                };
                if !thin.admit(stream, header.stamp_ns, now) {
                    return;
                }
                let mut buf = pool.pop().unwrap_or_default();
                buf.clear();
                buf.extend_from_slice(&CDR_HEADER);
                buf.extend_from_slice(bytes);
                match net.out.try_send(Outgoing {
                    index: *index,
                    bytes: buf,
                }) {
                    Ok(()) => health.published(),
                    Err(TrySendError::Full(m) | TrySendError::Disconnected(m)) => {
                        pool.push(m.bytes);
                        *dropped += 1;
                        *last_drop = Some(Instant::now());
                        health.error();
                        aerobat_runtime::log_sparse(
                            *dropped,
                            "network queue full, message dropped",
                            &topic.service,
                        );
                    }
                }
            });
            if let Err(e) = drained {
                health.error();
                tracing::warn!(topic = topic.service, "{e}");
            }
        }
        for a in answers {
            let _ = self.net.answers.send(a);
        }
        self.mocap_in(health);
        while let Ok(c) = self.net.commands.try_recv() {
            self.command(c, health);
        }
        self.expire_pending();
        let (refused, count) = refusals::take();
        for _ in 0..count {
            health.rejected();
        }
        for r in refused {
            tracing::warn!("refused a remote command (Zenoh access control): {r}");
        }
        let degraded = self.last_drop.is_some_and(|t| t.elapsed() < DEGRADED_FOR);
        health.set_status(if degraded { HEALTH_DEGRADED } else { HEALTH_OK });
    }

    /// One remote command: checked, stamped with the stack's newest time, published;
    /// its answer is the planner's status for its request id (or why there is none).
    fn command(&mut self, c: Command, health: &mut Health) {
        let token = match &c {
            Command::Mission { token, .. } | Command::Vehicle { token, .. } => *token,
        };
        let refuse = |net: &Net, why: String| {
            let _ = net.answers.send(Answer {
                token,
                result: Err(why),
            });
        };
        let Some((missions, vehicle)) = self.commands.as_ref() else {
            return refuse(&self.net, "this gateway takes no commands".into());
        };
        let checked = match &c {
            Command::Mission { request, .. } => request.validate(),
            Command::Vehicle { command, .. } => command.validate(),
        };
        if let Err(e) = checked {
            health.rejected();
            tracing::warn!("refused a remote command: {e}");
            return refuse(&self.net, format!("invalid command: {e}"));
        }
        let Some(now_ns) = self.now_ns.0.max(self.now_ns.1) else {
            return refuse(
                &self.net,
                "no state estimate on the stack's bus yet: is it running?".into(),
            );
        };
        let header = Header::new(now_ns, self.command_seq);
        self.command_seq += 1;
        let (request_id, published) = match c {
            Command::Mission { mut request, .. } => {
                if request.request_id == 0 {
                    request.request_id = u64::from(std::process::id()) << 32 | self.command_seq;
                }
                request.header = header;
                (request.request_id, missions.publish(&request))
            }
            Command::Vehicle { mut command, .. } => {
                command.header = header;
                (command.request_id, vehicle.publish(&command))
            }
        };
        match published {
            Ok(_) => {
                health.published();
                self.pending.push(Pending {
                    token,
                    request_id,
                    since: Instant::now(),
                });
            }
            Err(e) => {
                health.error();
                refuse(&self.net, format!("bus: {e}"));
            }
        }
    }

    /// The poses from the network: each brought onto the stack's clock and published,
    /// or refused and counted (`mocap` module docs); a report now and then.
    fn mocap_in(&mut self, health: &mut Health) {
        let (Some((m, publisher, reported)), Some(rx)) = (self.mocap.as_mut(), self.net.mocap.as_ref())
        else {
            return;
        };
        // after the drain: the estimate read was delivered before this instant
        if let Some(t) = self.now_ns.0 {
            m.observe_stack(t, self.net.base.elapsed().as_nanos() as u64);
        }
        while let Ok(p) = rx.try_recv() {
            let out = p
                .pose
                .map_err(mocap::Refusal::Invalid)
                .and_then(|pose| m.on_pose(&pose, p.local_ns));
            match out {
                Ok(pose) => match publisher.publish(&pose) {
                    Ok(_) => health.published(),
                    Err(e) => {
                        health.error();
                        aerobat_runtime::log_sparse(
                            m.stats().published,
                            "publishing a network pose failed",
                            &e,
                        );
                    }
                },
                Err(why) => {
                    health.rejected();
                    let st = m.stats();
                    aerobat_runtime::log_sparse(
                        st.old + st.future + st.other,
                        "refused a network pose",
                        &why,
                    );
                }
            }
        }
        if reported.elapsed() >= MOCAP_REPORT {
            *reported = Instant::now();
            let st = m.stats();
            let offset = m
                .clock_offset_ns()
                .map_or("unknown".to_string(), |o| format!("{:+.2} ms", o as f64 * 1e-6));
            tracing::info!(
                poses = st.published,
                old = st.old,
                future = st.future,
                other = st.other,
                "motion capture from the network: clock offset {offset} (mocap minus stack)"
            );
        }
    }

    fn expire_pending(&mut self) {
        let answers = &self.net.answers;
        self.pending.retain(|p| {
            let waiting = p.since.elapsed() < ANSWER_TIMEOUT;
            if !waiting {
                let _ = answers.send(Answer {
                    token: p.token,
                    result: Err(format!(
                        "no answer from the planner within {} s (request {})",
                        ANSWER_TIMEOUT.as_secs(),
                        p.request_id
                    )),
                });
            }
            waiting
        });
    }
}

/// The header at the start of every payload (`stamp_ns`, then `seq`).
fn header_of(bytes: &[u8]) -> Option<Header> {
    let word = |i: usize| Some(u64::from_le_bytes(bytes.get(8 * i..8 * i + 8)?.try_into().ok()?));
    Some(Header::new(word(0)?, word(1)?))
}

/// What the gateway itself takes from a message: the stack's time (estimates, the
/// estimator's heartbeat) and the planner's answers to pending missions. Returns the
/// message's publisher stream for thinning (health: the service id).
fn observe(
    topic: &Topic,
    bytes: &[u8],
    now_ns: &mut (Option<u64>, Option<u64>),
    pending: &mut Vec<Pending>,
    answers: &mut Vec<Answer>,
) -> usize {
    if topic.service == StateEstimate::TOPIC.service {
        if let Some(e) = decode::<StateEstimate>(bytes) {
            now_ns.0 = now_ns.0.max(Some(e.header.stamp_ns));
        }
    } else if topic.service == ServiceHealth::TOPIC.service {
        if let Some(h) = decode::<ServiceHealth>(bytes) {
            if h.service_id == SERVICE_ESTIMATOR && h.received > 0 {
                now_ns.1 = now_ns.1.max(Some(h.header.stamp_ns));
            }
            return h.service_id as usize;
        }
    } else if topic.service == PlanStatus::TOPIC.service {
        if let Some(s) = decode::<PlanStatus>(bytes).filter(|s| s.status != PLAN_PLANNING) {
            if let Some(i) = pending.iter().position(|p| p.request_id == s.request_id) {
                let p = pending.swap_remove(i);
                answers.push(Answer {
                    token: p.token,
                    result: Ok(s),
                });
            }
        }
    }
    0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_1khz_stream_thinned_to_20_hz_keeps_every_50th_message() {
        // GIVEN a thinner to 20 Hz and 1 s of stamps on the 1 ms grid, all arriving at once
        let mut t = Thinner::new(20.0);
        let now = Instant::now();
        // WHEN each is offered
        let kept: Vec<u64> = (0..1000u64)
            .map(|i| i * 1_000_000)
            .filter(|s| t.admit(0, *s, now))
            .collect();
        // THEN exactly 20 go, 50 ms apart
        assert_eq!(kept.len(), 20);
        assert!(kept.windows(2).all(|w| w[1] - w[0] == 50_000_000), "{kept:?}");
    }

    #[test]
    fn streams_are_thinned_apart_and_a_stamp_going_back_restarts_one() {
        // GIVEN a thinner to 2 Hz
        let mut t = Thinner::new(2.0);
        let now = Instant::now();
        // WHEN two services' health come at the same stamps
        assert!(t.admit(1, 0, now) && t.admit(2, 0, now));
        assert!(!t.admit(1, 100_000_000, now) && !t.admit(2, 100_000_000, now));
        // THEN each stream has its own period; AND a restarted publisher's older stamp goes
        assert!(t.admit(1, 500_000_000, now));
        assert!(t.admit(2, 600_000_000, now) && t.admit(2, 10_000_000, now));
        assert!(!t.admit(2, 20_000_000, now));
    }

    #[test]
    fn a_stalled_stream_goes_once_a_wall_clock_period() {
        // GIVEN a thinner to 2 Hz and a service's health that went at 9.8 s, then stalls at
        // 9.999 s (a paused stack), arriving every 100 ms of wall clock for 2 s
        let mut t = Thinner::new(2.0);
        let t0 = Instant::now();
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        assert!(t.admit(0, 9_800_000_000, at(0)));
        let kept: Vec<u64> = (1..=20u64)
            .map(|i| i * 100)
            .filter(|ms| t.admit(0, 9_999_000_000, at(*ms)))
            .collect();
        // THEN one goes each 500 ms (less 1 %) of wall clock
        assert_eq!(kept, vec![500, 1000, 1500, 2000]);
    }

    #[test]
    fn a_stream_slower_than_the_wall_clock_is_thinned_by_stamp_alone() {
        // GIVEN a thinner to 20 Hz and a lock-step stream at a tenth of real time: a
        // message each 1 ms of stamp and 10 ms of wall clock
        let mut t = Thinner::new(20.0);
        let t0 = Instant::now();
        let kept: Vec<u64> = (0..1000u64)
            .filter(|i| t.admit(0, i * 1_000_000, t0 + Duration::from_millis(10 * i)))
            .collect();
        // THEN the wall clock adds none: 20 go, 50 ms of stamp apart
        assert_eq!(kept.len(), 20);
        assert!(kept.windows(2).all(|w| w[1] - w[0] == 50), "{kept:?}");
    }

    #[test]
    fn rate_zero_passes_everything() {
        let mut t = Thinner::new(0.0);
        let now = Instant::now();
        assert!((0..10).all(|_| t.admit(0, 5, now)));
    }
}
