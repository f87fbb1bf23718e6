//! Ports of a topic chosen at run time (by its entry of the topic table), the payload
//! type erased: for tools that move the bytes of whichever topics they are given (the
//! process replay feeds recorded inputs and collects outputs this way). The type is
//! found by `aerobat_messages::visit_topic`, the table's one topic-to-type dispatch.

use crate::{Bus, BusError, EventLoop, Publisher, Subscriber, Token};
use aerobat_messages::{decode, visit_topic, BusMessage, Fields, Topic, TypeVisitor};

/// A publisher of one topic of the table, its payload type erased.
pub struct AnyPublisher {
    inner: Box<dyn ErasedPublisher>,
}

trait ErasedPublisher {
    fn topic(&self) -> &'static Topic;
    fn publish_bytes(&self, bytes: &[u8]) -> Result<bool, BusError>;
}

impl<T: BusMessage> ErasedPublisher for Publisher<T> {
    fn topic(&self) -> &'static Topic {
        T::TOPIC
    }

    fn publish_bytes(&self, bytes: &[u8]) -> Result<bool, BusError> {
        match decode::<T>(bytes) {
            Some(m) => self.publish(&m).map(|_| true),
            None => Ok(false),
        }
    }
}

impl AnyPublisher {
    /// A publisher of `topic`; `period_event`: also notify this event once per period of
    /// `period_ns` ns of stamps ([`Publisher::with_period_event`]).
    pub fn open(
        bus: &Bus,
        topic: &'static Topic,
        period_event: Option<(&'static str, u64)>,
    ) -> Result<Self, BusError> {
        struct Open<'b> {
            bus: &'b Bus,
            period_event: Option<(&'static str, u64)>,
            made: Option<Result<Box<dyn ErasedPublisher>, BusError>>,
        }
        impl TypeVisitor for Open<'_> {
            fn visit<T: BusMessage + Fields>(&mut self) {
                let p = self.bus.publisher::<T>().and_then(|p| match self.period_event {
                    Some((event, period_ns)) => p.with_period_event(self.bus, event, period_ns),
                    None => Ok(p),
                });
                self.made = Some(p.map(|p| Box::new(p) as Box<dyn ErasedPublisher>));
            }
        }
        let mut v = Open {
            bus,
            period_event,
            made: None,
        };
        visit_topic(topic.service, &mut v);
        let inner = v.made.unwrap_or_else(|| Err(not_in_table(topic)))?;
        Ok(Self { inner })
    }

    /// The topic.
    pub fn topic(&self) -> &'static Topic {
        self.inner.topic()
    }

    /// Publishes a payload (as `aerobat_messages::as_bytes` gives it); `Ok(false)` when
    /// its length is not the topic type's (nothing published).
    pub fn publish_bytes(&self, bytes: &[u8]) -> Result<bool, BusError> {
        self.inner.publish_bytes(bytes)
    }
}

/// A subscriber to one topic of the table, its payload type erased.
pub struct AnySubscriber {
    inner: Box<dyn ErasedSubscriber>,
}

trait ErasedSubscriber {
    fn topic(&self) -> &'static Topic;
    fn drain_bytes(&self, f: &mut dyn FnMut(&[u8])) -> Result<usize, BusError>;
    fn attach<'a>(&'a self, lp: &mut EventLoop<'_, 'a>) -> Result<Token, BusError>;
}

impl<T: BusMessage> ErasedSubscriber for Subscriber<T> {
    fn topic(&self) -> &'static Topic {
        T::TOPIC
    }

    fn drain_bytes(&self, f: &mut dyn FnMut(&[u8])) -> Result<usize, BusError> {
        self.drain(|m| f(aerobat_messages::as_bytes(m)))
    }

    fn attach<'a>(&'a self, lp: &mut EventLoop<'_, 'a>) -> Result<Token, BusError> {
        lp.on_message(self)
    }
}

impl AnySubscriber {
    /// A subscriber to `topic` ([`Bus::subscriber`]).
    pub fn open(bus: &Bus, topic: &'static Topic) -> Result<Self, BusError> {
        struct Open<'b> {
            bus: &'b Bus,
            made: Option<Result<Box<dyn ErasedSubscriber>, BusError>>,
        }
        impl TypeVisitor for Open<'_> {
            fn visit<T: BusMessage + Fields>(&mut self) {
                let s = self.bus.subscriber::<T>();
                self.made = Some(s.map(|s| Box::new(s) as Box<dyn ErasedSubscriber>));
            }
        }
        let mut v = Open { bus, made: None };
        visit_topic(topic.service, &mut v);
        let inner = v.made.unwrap_or_else(|| Err(not_in_table(topic)))?;
        Ok(Self { inner })
    }

    /// The topic.
    pub fn topic(&self) -> &'static Topic {
        self.inner.topic()
    }

    /// Hands every queued payload to `f` (as `aerobat_messages::as_bytes` gives it);
    /// how many.
    pub fn drain_bytes(&self, mut f: impl FnMut(&[u8])) -> Result<usize, BusError> {
        self.inner.drain_bytes(&mut f)
    }

    /// Wakes `lp` when a message arrives ([`EventLoop::on_message`]).
    pub fn attach<'a>(&'a self, lp: &mut EventLoop<'_, 'a>) -> Result<Token, BusError> {
        self.inner.attach(lp)
    }
}

fn not_in_table(topic: &Topic) -> BusError {
    BusError::Config {
        path: topic.service.to_string(),
        why: "not a topic of the topic table (aerobat_messages::TOPICS)".into(),
    }
}
