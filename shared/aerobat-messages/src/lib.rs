//! # aerobat-messages
//!
//! The single source of truth for Aerobat's bus (iceoryx2, see `aerobat-bus`): every
//! message type, its versioned type name, its service name, its quality of service and the
//! ROS 2 `.msg` schema the recorder writes next to the raw payload bytes.
//!
//! ## Rules every payload follows
//! * `#[repr(C)]`, `#[derive(ZeroCopySend)]`, plain data only: `f64`, `u64`, `u32`, `u8`,
//!   `i8` and fixed arrays of them or of other message structs of this crate. No `bool`
//!   (flags are `u8`, 0 or 1), no `usize`, no enums (status and mode fields are integers
//!   with documented `pub const` codes), no pointers, no heap.
//! * **No implicit padding.** Fields are ordered so that each is naturally aligned and
//!   explicit `pad` fields (always zero) fill the rest, so `size_of` equals the sum of the
//!   field sizes. The tests assert it for every type from the schema text.
//! * **Header first.** Every topic payload starts with a [`Header`]: `stamp_ns` (ns on the
//!   stack's clock: simulated time in lock-step, `CLOCK_MONOTONIC`-like wall time in real
//!   time; services take time only from stamps) and `seq` (per publisher, from 0, +1 per
//!   message: a subscriber or the recorder detects gaps, and a restarted publisher starts
//!   again at 0). iceoryx2's sample header carries neither. Stamps and sequence numbers
//!   are the publisher's business: nothing in this crate or in `aerobat-bus` sets them.
//! * **SI units**, named on every field (m, m/s, m/s^2, rad, rad/s, N, s, ns, Hz);
//!   degrees only where the mission file uses them and the field name says `_deg`.
//!   Quaternions follow Eq. 1 of the paper (`q = [q0, q1, q2, q3]`, scalar first, `q`
//!   maps inertial to body coordinates; see `aerobat-math`). Inertial z is up.
//! * **Versioned type names** (`aerobat::ImuV1`). iceoryx2 matches types between
//!   processes by name, size and alignment only, so a layout change must bump the version
//!   in the name (and the schema name): an old binary is then refused when it opens the
//!   service instead of misreading the bytes.
//!
//! ## Validation and conversion
//! Every message has `validate()` (trait [`BusMessage`]): NaN or infinity, a code out of
//! range, a flag other than 0/1, a non-unit quaternion, a count beyond its array are
//! refused with a [`MessageError`] that names the message and the field
//! (`Trajectory.segments[3].coeffs[2][5]: not finite (NaN)`). Validation does not allocate
//! unless it fails. The arrays convert to and from `aerobat_math::Vec3` and `Quat`
//! ([`arr3`], [`vec3`], [`quat`]). The conversions to and from the algorithms' types
//! (`aerobat_sensors::ImuSample`, `aerobat_control::AttitudeCommand`,
//! `aerobat_planner::Trajectory` and `Mission`, `aerobat_estimator::Estimate`, ...) live
//! with their users in `aerobat-convert`, so this crate depends on `aerobat-math` only
//! (and iceoryx2): the wire does not change when an algorithm does.
//!
//! ## Topics, QoS and schemas
//! [`TOPICS`] lists every topic once: iceoryx2 service name, payload type name, nominal
//! rate, [`Qos`] and a ROS 2 `.msg` schema (`ros2msg` encoding in MCAP) that describes
//! exactly the payload's fields in order. Because every field is naturally aligned and
//! there is no implicit padding, the payload bytes of a little-endian machine, preceded by
//! the 4-byte CDR encapsulation header [`CDR_HEADER`] (`[0, 1, 0, 0]`), *are* a valid
//! little-endian CDR message of that schema: the recorder writes them unchanged and
//! Foxglove, PlotJuggler or `mcap-ros2-support` decode them without plugins. Nested
//! message types are listed after the main definition in the usual
//! `================` / `MSG: aerobat_msgs/Name` sections. [`schema`] parses the text and
//! computes the CDR layout the tests compare against the Rust layout ([`Fields`]).
//!
//! **Typed dispatch.** Each message type is bound to its entry of [`TOPICS`] once (the
//! `BusMessage` impls); tools that handle every topic go from a topic to its type through
//! [`for_each_type`] (every type, in table order) or [`visit_topic`] (the type of one
//! service name) with a [`TypeVisitor`], not through a match of their own: the recorder's
//! taps and [`fields::of_topic`] do. Adding a topic is then its type, its `TOPICS` entry
//! and its line (with its index) in that binding; every tool that records, decodes or lists all topics
//! takes it up.
//!
//! The QoS numbers are sized so that the recorder (one more subscriber on every topic,
//! waking at least every 10 ms) and a replay tool (one more publisher on every topic)
//! fit next to the live stack, with room for a restarted process whose dead ports have not
//! been cleaned yet. Whoever creates a service first fixes its limits (iceoryx2 treats the
//! settings of later openers as minimums), so `aerobat-bus` opens every service from this
//! table and nothing else.

#![warn(missing_docs)]

pub mod autopilot;
mod error;
pub mod fields;
mod msgs;
pub mod schema;
mod topics;
mod validate;

pub use autopilot::*;
pub use error::{MessageError, Problem};
pub use fields::{Field, Fields, RosType};
pub use msgs::*;
pub use topics::{
    for_each_type, topic_by_service, topic_by_type_name, visit_topic, with_message, Message, Qos, Topic,
    TypeVisitor, CDR_HEADER, ESTIMATE_PERIOD_EVENT, MESSAGE_ENCODING, SCHEMA_ENCODING, TOPICS,
};
pub use validate::{arr3, quat, read_text, vec3, write_text};

/// Re-export of the derive and trait used by every payload (so that users need not depend
/// on iceoryx2 for it).
pub use iceoryx2::prelude::ZeroCopySend;

/// A payload type of Aerobat's bus.
///
/// # Safety
/// Implementors must be `#[repr(C)]` plain data without implicit padding for which every
/// bit pattern of all-zero bytes is a valid value (`aerobat-bus` zero-fills a loaned
/// shared-memory sample in place before handing it out), and [`BusMessage::TOPIC`] must
/// describe exactly this type (its `type_name` equal to the `#[type_name]` of the
/// `ZeroCopySend` derive). Every type of this crate is checked by its tests; a test-only
/// type elsewhere must keep the same rules.
pub unsafe trait BusMessage: ZeroCopySend + Copy + core::fmt::Debug + Send + 'static {
    /// The entry of [`TOPICS`] this payload is published on.
    const TOPIC: &'static Topic;

    /// The common header (stamp, sequence number).
    fn header(&self) -> &Header;

    /// The common header, mutable (publishers set the stamp and sequence number).
    fn header_mut(&mut self) -> &mut Header;

    /// Refuse NaN or infinite values, codes and flags out of range, non-unit quaternions
    /// and counts beyond their arrays; the error names the field. Allocates only when it
    /// fails.
    fn validate(&self) -> Result<(), MessageError>;
}

/// A payload's bytes as they travel on the bus and in recordings (the recorder writes
/// them after [`CDR_HEADER`]). Every byte is initialised: payloads have no padding
/// ([`BusMessage`]'s contract).
pub fn as_bytes<T: BusMessage>(m: &T) -> &[u8] {
    // SAFETY: T is repr(C) plain data without padding (BusMessage contract).
    unsafe { core::slice::from_raw_parts((m as *const T).cast::<u8>(), core::mem::size_of::<T>()) }
}

/// Decodes a payload of exactly `size_of::<T>()` bytes (as [`as_bytes`] gives them);
/// `None` for any other length.
pub fn decode<T: BusMessage>(b: &[u8]) -> Option<T> {
    (b.len() == core::mem::size_of::<T>()).then(|| {
        // SAFETY: the length matches, every bit pattern of these plain-data types is a
        // value (BusMessage contract), and read_unaligned copes with any alignment.
        unsafe { core::ptr::read_unaligned(b.as_ptr().cast::<T>()) }
    })
}

/// Nanoseconds per second.
pub const NS_PER_S: u64 = 1_000_000_000;

/// A stamp in ns to seconds (`f64`, correctly rounded below 2^53 ns, about 104 days:
/// `ns_to_s(s_to_ns(0.24)) == 0.24`).
#[inline]
pub fn ns_to_s(ns: u64) -> f64 {
    ns as f64 / 1e9
}

/// Seconds to a stamp in ns, rounded to the nearest ns; negative or NaN gives 0, values
/// beyond `u64::MAX` ns saturate.
#[inline]
pub fn s_to_ns(s: f64) -> u64 {
    if s.is_nan() || s <= 0.0 {
        0
    } else {
        // `as` saturates at u64::MAX.
        (s * 1e9).round() as u64
    }
}

/// Tolerance on the norm of a quaternion field: `| ||q|| - 1 | <=` this passes
/// `validate()`.
pub const QUAT_NORM_TOLERANCE: f64 = 1e-3;

#[cfg(test)]
mod tests;
