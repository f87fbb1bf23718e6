//! Warm restarts: a node's whole memory saved after every step and taken back by the
//! process that replaces it.
//!
//! A service killed mid-flight (kill -9, the watchdog) is restarted by the supervisor
//! within tens of milliseconds; a cold node would then start from nothing (an estimator
//! with no velocity, a planner that forgot the flight it planned). A [`Checkpointed`] node
//! writes its memory after each step through [`Checkpointed::checkpoint`], a borrowed
//! view that serialises exactly as its [`crate::Node::State`] would but builds nothing on
//! the heap, so a service can afford it at 1 kHz; the restarted node deserialises the
//! newest one into its `State` and continues with [`Checkpointed::resume`], which
//! validates it like any input (the node's `restore`). Where the bytes live (a
//! shared-memory file per service, written without allocating) is the runtime's business
//! (`aerobat_runtime::checkpoint`); this crate stays free of IPC.
//!
//! The oracle for every implementation: serialising the view and serialising the node's
//! `state()` give the same bytes (tests), so what a restart resumes is what a replay's
//! saved state ([`crate::replay::Snapshot`]) would hold.

use crate::NodeError;
use serde::{Serialize, Serializer};

/// A node whose memory a restarted process can resume from (module docs).
pub trait Checkpointed: crate::Node {
    /// The node's memory as a view that serialises like its [`crate::Node::State`]
    /// without allocating.
    fn checkpoint(&self) -> impl Serialize + '_;

    /// Continues from a saved state (of a node built from the same config): refused,
    /// leaving the node as it was, when the state does not validate.
    fn resume(&mut self, state: Self::State) -> Result<(), NodeError>;
}

/// Serialises the items of an iterator as a sequence (as a `Vec` of them would), without
/// collecting them: for views over fixed arrays with a fill count. The length is counted
/// first (a second pass over the clone), as formats with a length prefix need it.
pub(crate) struct SeqView<I>(pub I);

impl<I> Serialize for SeqView<I>
where
    I: Iterator + Clone,
    I::Item: Serialize,
{
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeSeq;
        let mut seq = s.serialize_seq(Some(self.0.clone().count()))?;
        for item in self.0.clone() {
            seq.serialize_element(&item)?;
        }
        seq.end()
    }
}
