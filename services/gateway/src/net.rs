//! The network side of the gateway: one thread that owns the Zenoh session, puts what the
//! bus side hands it and takes remote commands. The two sides meet only in bounded
//! channels, so the bus side never waits for the network: a full queue drops the message
//! and the bus side counts it.

use crate::keys;
use aerobat_messages::{
    decode, BusMessage, MissionRequest, MocapPose, PlanStatus, Topic, VehicleCommand, CDR_HEADER,
};
use std::collections::HashMap;
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender};
use std::time::{Duration, Instant};
use zenoh::bytes::Encoding;
use zenoh::qos::CongestionControl;
use zenoh::query::Query;
use zenoh::Wait;

/// One message for the network: publisher `index` (order of the topics given to
/// [`Net::start`]) and the payload with its CDR header.
pub struct Outgoing {
    /// Index of the topic's publisher.
    pub index: usize,
    /// CDR encapsulation header and payload.
    pub bytes: Vec<u8>,
}

/// A remote command for the bus side, with the token its answer carries back.
pub enum Command {
    /// A mission (already decoded and checked for size; the bus side stamps it).
    Mission {
        /// Echoed by the [`Answer`].
        token: u64,
        /// The request as received (its stamp is the sender's and is replaced).
        request: Box<MissionRequest>,
    },
    /// An operator's command (decoded, its code that of the key it came on).
    Vehicle {
        /// Echoed by the [`Answer`].
        token: u64,
        /// The command as received (its stamp is replaced).
        command: VehicleCommand,
    },
}

/// The bus side's answer to a [`Command`].
pub struct Answer {
    /// The command's token.
    pub token: u64,
    /// The planner's status, or why there is none.
    pub result: Result<PlanStatus, String>,
}

/// A motion-capture pose from the network and when it arrived.
pub struct NetPose {
    /// Arrival, ns of [`Net::base`].
    pub local_ns: u64,
    /// The pose as sent (its stamps on the mocap clock), or why its payload is not one.
    pub pose: Result<MocapPose, String>,
}

/// Poses waiting for the bus side at most (1 s at 100 Hz would be far too old anyway).
pub const MOCAP_QUEUE: usize = 64;

/// The bus side's ends of the channels to the network thread.
pub struct Net {
    /// The monotonic clock both sides read arrival times on.
    pub base: Instant,
    /// With `gateway.mocap_in`: poses from `aerobat/<vehicle>/mocap`.
    pub mocap: Option<Receiver<NetPose>>,
    /// Messages to put (bounded: `try_send` only).
    pub out: SyncSender<Outgoing>,
    /// Buffers the network thread has finished with, for reuse.
    pub spent: Receiver<Vec<u8>>,
    /// Remote commands.
    pub commands: Receiver<Command>,
    /// Answers to them.
    pub answers: mpsc::Sender<Answer>,
    thread: Option<std::thread::JoinHandle<()>>,
}

/// How long the network thread waits for an outgoing message before it looks at the
/// commands and answers again.
const POLL: Duration = Duration::from_millis(5);
/// How often the network thread logs a change in its connected peers.
const PEER_CHECK: Duration = Duration::from_secs(1);

impl Net {
    /// Opens the Zenoh session of `config`, declares a publisher per topic of `topics`
    /// (keys of `vehicle`), with `commands` the command queryables and with `mocap_in`
    /// the motion-capture subscriber, and starts the network thread. The error says what Zenoh refused.
    pub fn start(
        config: zenoh::Config,
        vehicle: &str,
        topics: &[&'static Topic],
        commands: bool,
        queue: usize,
        mocap_in: bool,
    ) -> Result<Net, String> {
        let session = zenoh::open(config)
            .wait()
            .map_err(|e| format!("cannot open the Zenoh session: {e}"))?;
        let base = Instant::now();
        let (mocap_sub, mocap) = if mocap_in {
            let (tx, rx) = mpsc::sync_channel::<NetPose>(MOCAP_QUEUE);
            let key = keys::topic_key(vehicle, MocapPose::TOPIC.service);
            // in Zenoh's thread: the arrival time is taken as it comes
            let sub = session
                .declare_subscriber(key.clone())
                .callback(move |sample| {
                    let local_ns = base.elapsed().as_nanos() as u64;
                    let bytes = sample.payload().to_bytes();
                    let pose = body::<MocapPose>(&bytes, "mocap");
                    let _ = tx.try_send(NetPose { local_ns, pose });
                })
                .wait()
                .map_err(|e| format!("Zenoh subscriber `{key}`: {e}"))?;
            (Some(sub), Some(rx))
        } else {
            (None, None)
        };
        let mut publishers = Vec::with_capacity(topics.len());
        for t in topics {
            let key = keys::topic_key(vehicle, t.service);
            let p = session
                .declare_publisher(key.clone())
                .encoding(Encoding::APPLICATION_CDR.with_schema(t.schema_name))
                .congestion_control(CongestionControl::Drop)
                .wait()
                .map_err(|e| format!("Zenoh publisher `{key}`: {e}"))?;
            publishers.push(p);
        }
        // (command code, queryable): 0 for the mission, COMMAND_* for the others
        let mut queryables = Vec::new();
        if commands {
            let names = [(0, keys::CMD_MISSION)].into_iter().chain(keys::CMD_VEHICLE);
            for (code, name) in names {
                let key = keys::command_key(vehicle, name);
                let q = session
                    .declare_queryable(key.clone())
                    .wait()
                    .map_err(|e| format!("Zenoh queryable `{key}`: {e}"))?;
                queryables.push((code, q));
            }
        }
        let (out, out_rx) = mpsc::sync_channel::<Outgoing>(queue);
        let (spent_tx, spent) = mpsc::channel();
        let (cmd_tx, cmd_rx) = mpsc::channel();
        let (answers, ans_rx) = mpsc::channel::<Answer>();
        let thread = std::thread::Builder::new()
            .name("gateway-net".into())
            .spawn(move || {
                // alive as long as the thread: dropped, it stops taking poses
                let _mocap_sub = mocap_sub;
                let mut pending: HashMap<u64, Query> = HashMap::new();
                let mut next_token = 1u64;
                let mut peers = (0usize, Instant::now() - PEER_CHECK);
                let mut put_errors = 0u64;
                loop {
                    match out_rx.recv_timeout(POLL) {
                        Ok(m) => {
                            if let Err(e) = publishers[m.index].put(&m.bytes[..]).wait() {
                                put_errors += 1;
                                aerobat_runtime::log_sparse(put_errors, "Zenoh put failed", &e);
                            }
                            let _ = spent_tx.send(m.bytes);
                        }
                        Err(RecvTimeoutError::Timeout) => {}
                        // the bus side is gone: the service stops
                        Err(RecvTimeoutError::Disconnected) => break,
                    }
                    for (code, q) in &queryables {
                        while let Ok(Some(query)) = q.try_recv() {
                            let token = next_token;
                            if let Some(c) = take(&query, *code, token) {
                                next_token += 1;
                                let _ = cmd_tx.send(c);
                                pending.insert(token, query);
                            }
                        }
                    }
                    while let Ok(a) = ans_rx.try_recv() {
                        reply(&mut pending, a);
                    }
                    if peers.1.elapsed() >= PEER_CHECK {
                        peers = (log_peers(&session, peers.0), Instant::now());
                    }
                }
                let _ = session.close().wait();
            })
            .map_err(|e| format!("cannot start the network thread: {e}"))?;
        Ok(Net {
            base,
            mocap,
            out,
            spent,
            commands: cmd_rx,
            answers,
            thread: Some(thread),
        })
    }

    /// Stops the network thread (after the messages already queued) and closes the
    /// session.
    pub fn stop(mut self) {
        let Net { out, thread, .. } = &mut self;
        // dropping the sender ends the thread's loop
        let (dead, _) = mpsc::sync_channel(1);
        drop(std::mem::replace(out, dead));
        if let Some(t) = thread.take() {
            let _ = t.join();
        }
    }
}

/// Decodes a command query (`code` 0: a mission, else the `COMMAND_*` of its key) into
/// the command for the bus side; a malformed one is answered with an error at once,
/// naming what is wrong.
fn take(query: &Query, code: u8, token: u64) -> Option<Command> {
    let bytes = query
        .payload()
        .map(|p| p.to_bytes().into_owned())
        .unwrap_or_default();
    let decoded = if code == 0 {
        body::<MissionRequest>(&bytes, "mission").map(|request| {
            tracing::info!(token, name = %request.name(), "remote mission received");
            Command::Mission {
                token,
                request: Box::new(request),
            }
        })
    } else {
        let name = keys::command_name(code).unwrap_or("command");
        body::<VehicleCommand>(&bytes, name).and_then(|command| {
            if command.command != code {
                return Err(format!(
                    "{name} payload: VehicleCommand.command is {} (`{}`), not the key's {code}",
                    command.command,
                    command.name()
                ));
            }
            tracing::info!(token, force = command.force, "remote {name} received");
            Ok(Command::Vehicle { token, command })
        })
    };
    decoded
        .map_err(|why| {
            tracing::warn!("refused a remote command: {why}");
            let _ = query.reply_err(why).wait();
        })
        .ok()
}

/// The message of a command payload: the CDR header, then exactly one `T`.
fn body<T: BusMessage>(bytes: &[u8], what: &str) -> Result<T, String> {
    let want = 4 + std::mem::size_of::<T>();
    match bytes.strip_prefix(&CDR_HEADER[..]) {
        None => Err(format!(
            "{what} payload: not little-endian CDR (its first 4 bytes are not {CDR_HEADER:?})"
        )),
        Some(body) => decode::<T>(body).ok_or_else(|| {
            format!(
                "{what} payload: {} bytes, a {} is {want} with its CDR header",
                bytes.len(),
                T::TOPIC.schema_name.rsplit('/').next().unwrap_or("message")
            )
        }),
    }
}

/// Sends the answer to the query it belongs to.
fn reply(pending: &mut HashMap<u64, Query>, a: Answer) {
    let Some(query) = pending.remove(&a.token) else {
        return;
    };
    let sent = match a.result {
        Ok(status) => {
            let mut bytes = CDR_HEADER.to_vec();
            bytes.extend_from_slice(aerobat_messages::as_bytes(&status));
            let key = query.key_expr().clone();
            query
                .reply(key, bytes)
                .encoding(Encoding::APPLICATION_CDR.with_schema(PlanStatus::TOPIC.schema_name))
                .wait()
        }
        Err(why) => query.reply_err(why).wait(),
    };
    if let Err(e) = sent {
        tracing::warn!("cannot answer a remote command: {e}");
    }
}

/// Logs when the number of connected Zenoh routers and peers changes; the new number.
fn log_peers(session: &zenoh::Session, before: usize) -> usize {
    let info = session.info();
    let now = info.routers_zid().wait().count() + info.peers_zid().wait().count();
    if now != before {
        tracing::info!(connected = now, "Zenoh routers and peers connected");
    }
    now
}
