//! One subscriber per topic, drained into a batch that is recorded in stamp order.

use aerobat_bus::{Bus, BusError, Subscriber};
use aerobat_messages::{BusMessage, Topic};
use aerobat_nodes::config::RecorderConfig;
use aerobat_recording::TopicStats;

/// One message waiting in a [`Batch`].
#[derive(Clone, Copy, Debug)]
pub struct Pending {
    /// `header.stamp_ns`.
    pub stamp_ns: u64,
    /// The payload's `header.seq` (the MCAP sequence, unless the tap numbers its own:
    /// [`Tap::local_seq`]).
    pub seq: u64,
    /// Index of the tap (= of the topic in `TOPICS`).
    pub tap: usize,
    /// Byte range in [`Batch::bytes`].
    pub start: usize,
    /// Payload length, bytes.
    pub len: usize,
}

/// The messages of one drain of every topic (buffers reused between drains).
#[derive(Default)]
pub struct Batch {
    /// Payload bytes, back to back.
    pub bytes: Vec<u8>,
    /// The messages, sorted by stamp before recording.
    pub items: Vec<Pending>,
}

impl Batch {
    /// Empties the batch (keeps the buffers).
    pub fn clear(&mut self) {
        self.bytes.clear();
        self.items.clear();
    }

    /// Appends item `p` of `from` (its bytes copied).
    pub fn push_from(&mut self, from: &Batch, p: &Pending) {
        self.items.push(Pending {
            start: self.bytes.len(),
            ..*p
        });
        self.bytes
            .extend_from_slice(&from.bytes[p.start..p.start + p.len]);
    }
}

/// Received-side counters of one topic: sequence gaps per publisher stream.
pub struct TapStats {
    /// Messages received from the bus.
    pub received: u64,
    /// One stream per publisher key (one for every topic but health, which has one per
    /// service).
    pub streams: Vec<(u32, TopicStats)>,
}

impl TapStats {
    /// Sum over the streams: (gaps, missing, restarts, backwards).
    pub fn totals(&self) -> (u64, u64, u64, u64) {
        self.streams.iter().fold((0, 0, 0, 0), |a, (_, s)| {
            (a.0 + s.gaps, a.1 + s.missing, a.2 + s.restarts, a.3 + s.backwards)
        })
    }
}

/// A topic's subscriber, type-erased.
pub trait Tap {
    /// The topic.
    fn topic(&self) -> &'static Topic;
    /// Moves every queued sample into `batch` (as tap `index`); returns how many.
    fn drain_into(&mut self, index: usize, batch: &mut Batch) -> Result<usize, BusError>;
    /// The counters.
    fn stats(&self) -> &TapStats;
    /// Whether the MCAP sequence is the recorder's own count, in write order (health:
    /// interleaved publishers; the payload keeps each publisher's own `seq`).
    fn local_seq(&self) -> bool;
}

struct TapOf<T: BusMessage> {
    sub: Subscriber<T>,
    /// Publisher stream of a message (health: the service id; others: 0).
    stream: fn(&T) -> u32,
    /// [`Tap::local_seq`].
    local_seq: bool,
    /// Record only the messages whose `seq` is a multiple of this (`recorder.keep_every`).
    keep_every: u64,
    stats: TapStats,
}

impl<T: BusMessage> Tap for TapOf<T> {
    fn topic(&self) -> &'static Topic {
        T::TOPIC
    }

    fn drain_into(&mut self, index: usize, batch: &mut Batch) -> Result<usize, BusError> {
        let (stream, keep_every, stats) = (self.stream, self.keep_every, &mut self.stats);
        self.sub.drain(|m| {
            let key = stream(m);
            let i = match stats.streams.iter().position(|(k, _)| *k == key) {
                Some(i) => i,
                None => {
                    stats.streams.push((key, TopicStats::new(T::TOPIC.service)));
                    stats.streams.len() - 1
                }
            };
            stats.streams[i].1.observe_seq(m.header().seq);
            stats.received += 1;
            if m.header().seq % keep_every != 0 {
                return;
            }
            let bytes = aerobat_messages::as_bytes(m);
            batch.items.push(Pending {
                stamp_ns: m.header().stamp_ns,
                seq: m.header().seq,
                tap: index,
                start: batch.bytes.len(),
                len: bytes.len(),
            });
            batch.bytes.extend_from_slice(bytes);
        })
    }

    fn stats(&self) -> &TapStats {
        &self.stats
    }

    fn local_seq(&self) -> bool {
        self.local_seq
    }
}

fn tap<T: BusMessage>(
    bus: &Bus,
    cfg: &RecorderConfig,
    stream: fn(&T) -> u32,
    local_seq: bool,
) -> Result<Box<dyn Tap>, BusError> {
    Ok(Box::new(TapOf {
        sub: bus.polled_subscriber::<T>()?,
        stream,
        local_seq,
        keep_every: cfg.keep_every_of(T::TOPIC.service).max(1),
        stats: TapStats {
            received: 0,
            streams: Vec::new(),
        },
    }))
}

/// Opens one tap.
type Opener = fn(&Bus, &RecorderConfig) -> Result<Box<dyn Tap>, BusError>;

/// A tap for every topic, in the order of `aerobat_messages::TOPICS` (the typed
/// dispatch of the topic table, `aerobat_messages::for_each_type`): the topic and how to
/// open its tap. Health has one publisher per service, told apart by its service id.
fn openers() -> Vec<(&'static Topic, Opener)> {
    struct Openers(Vec<(&'static Topic, Opener)>);
    impl aerobat_messages::TypeVisitor for Openers {
        fn visit<T: BusMessage + aerobat_messages::Fields>(&mut self) {
            let is_health =
                T::TOPIC.service == <aerobat_messages::ServiceHealth as BusMessage>::TOPIC.service;
            self.0
                .push((T::TOPIC, if is_health { health } else { plain::<T> }));
        }
    }
    fn plain<T: BusMessage>(bus: &Bus, cfg: &RecorderConfig) -> Result<Box<dyn Tap>, BusError> {
        tap::<T>(bus, cfg, |_| 0, false)
    }
    fn health(bus: &Bus, cfg: &RecorderConfig) -> Result<Box<dyn Tap>, BusError> {
        use aerobat_messages::ServiceHealth;
        tap::<ServiceHealth>(bus, cfg, |h: &ServiceHealth| h.service_id, true)
    }
    let mut all = Openers(Vec::new());
    aerobat_messages::for_each_type(&mut all);
    all.0
}

/// One tap per topic of `aerobat_messages::TOPICS`, in that order, thinned per
/// `cfg.keep_every`.
pub fn open_all(bus: &Bus, cfg: &RecorderConfig) -> Result<Vec<Box<dyn Tap>>, BusError> {
    openers().iter().map(|(_, open)| open(bus, cfg)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tap_for_every_topic_in_table_order() {
        // GIVEN the message crate's topic table; WHEN the recorder lists its taps
        let names: Vec<&str> = openers().iter().map(|(t, _)| t.service).collect();
        let table: Vec<&str> = aerobat_messages::TOPICS.iter().map(|t| t.service).collect();
        // THEN every topic is recorded, in the table's order (the MCAP channel ids)
        assert_eq!(names, table);
    }
}
