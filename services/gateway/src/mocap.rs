//! Motion capture from the network (`gateway.mocap_in`): poses a lab's mocap computer
//! puts on `aerobat/<vehicle>/mocap`, stamped on its own clock, brought onto the stack's
//! clock and published on the bus for the estimator. Pure: times come as arguments.
//!
//! ## Clocks
//! Two offsets are followed, each as the least-delayed of the stamps seen in a window
//! (`aerobat_nodes::autopilot::StackClock`; [`REMOTE_WINDOW_NS`], [`STACK_WINDOW_NS`]): the mocap computer's clock against this
//! process's monotonic clock, from each pose's send stamp (`header.stamp_ns`) at its
//! arrival, and the stack's clock against the same monotonic clock, from the estimates'
//! stamps as the gateway drains them. A pose taken at `measured_ns` on the mocap clock
//! was then taken at `measured_ns - remote + stack` on the stack's, and is published
//! with that `measured_ns` and the stack's time of its arrival as its stamp, so the
//! estimator's own latency compensation (it rewinds to `measured_ns`) applies as to the
//! simulator's frames. One-way stamps cannot tell a clock offset from the network's
//! smallest delay: the offset reported ([`NetMocap::clock_offset_ns`]) includes it (on a
//! lab LAN, well under a millisecond), and so does the correction.
//!
//! A pose whose time on the stack's clock is more than `gateway.mocap_max_age_ms` old at
//! its arrival, or one from the future (taken after it was sent, on its own clock: with
//! the least-delayed offsets no other pose can land after its arrival), is refused and
//! counted ([`Refusal`]); so is one that fails `validate()`, or one that comes before
//! any stack time is known.

use aerobat_messages::{Header, MocapPose};
use aerobat_nodes::autopilot::StackClock;

/// Window of the mocap clock's least-delayed stamp, ns of this process's clock (two
/// windows are kept): long enough to hold some poses that came without delay, short
/// enough that a drift of 50 ppm between the hosts moves the offset by at most 1 ms.
pub const REMOTE_WINDOW_NS: u64 = 10_000_000_000;
/// Window of the stack clock's least-delayed stamp, ns. The real-time stack clock is
/// this host's monotonic clock (no drift), but a loaded machine can deliver every
/// estimate of a few seconds late (a sim that falls behind, then catches up): a long
/// window keeps the offset of the prompt ones.
pub const STACK_WINDOW_NS: u64 = 30_000_000_000;

/// Why a pose from the network was not published.
#[derive(Clone, Debug, PartialEq)]
pub enum Refusal {
    /// Older than the age limit at arrival, by this much, ns.
    Old(u64),
    /// Taken this long after it was sent (its own clock), ns.
    Future(u64),
    /// No estimate has told the stack's time yet.
    NoStackTime,
    /// It fails `validate()`: the reason.
    Invalid(String),
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Refusal::Old(ns) => write!(
                f,
                "taken {:.1} ms before it arrived, over the age limit",
                *ns as f64 * 1e-6
            ),
            Refusal::Future(ns) => write!(
                f,
                "taken {:.1} ms after it was sent: from the future",
                *ns as f64 * 1e-6
            ),
            Refusal::NoStackTime => write!(f, "no state estimate yet to tell the stack's time"),
            Refusal::Invalid(why) => write!(f, "{why}"),
        }
    }
}

/// Counters of [`NetMocap`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct NetMocapStats {
    /// Poses published on the bus.
    pub published: u64,
    /// Refused as too old.
    pub old: u64,
    /// Refused as from the future.
    pub future: u64,
    /// Refused otherwise (invalid, no stack time).
    pub other: u64,
}

/// The network side of motion capture on the bus side of the gateway (module docs).
#[derive(Clone, Debug)]
pub struct NetMocap {
    remote: StackClock,
    stack: StackClock,
    max_age_ns: u64,
    seq: u64,
    stats: NetMocapStats,
}

impl NetMocap {
    /// Poses older than `max_age_ms` at arrival refused (ms, `gateway.mocap_max_age_ms`).
    pub fn new(max_age_ms: f64) -> Self {
        Self {
            remote: StackClock::new(REMOTE_WINDOW_NS),
            stack: StackClock::new(STACK_WINDOW_NS),
            max_age_ns: (max_age_ms * 1e6) as u64,
            seq: 0,
            stats: NetMocapStats::default(),
        }
    }

    /// A stack stamp (an estimate's) seen at local monotonic time `local_ns`.
    pub fn observe_stack(&mut self, stamp_ns: u64, local_ns: u64) {
        self.stack.observe(stamp_ns, local_ns);
    }

    /// A pose from the network (stamps on the mocap clock) that arrived at local
    /// monotonic time `local_ns`: the pose to publish on the bus, or why not (counted).
    pub fn on_pose(&mut self, pose: &MocapPose, local_ns: u64) -> Result<MocapPose, Refusal> {
        let r = self.convert(pose, local_ns);
        match &r {
            Ok(_) => self.stats.published += 1,
            Err(Refusal::Old(_)) => self.stats.old += 1,
            Err(Refusal::Future(_)) => self.stats.future += 1,
            Err(_) => self.stats.other += 1,
        }
        r
    }

    fn convert(&mut self, pose: &MocapPose, local_ns: u64) -> Result<MocapPose, Refusal> {
        if pose.measured_ns > pose.header.stamp_ns {
            return Err(Refusal::Future(pose.measured_ns - pose.header.stamp_ns));
        }
        pose.validate().map_err(|e| Refusal::Invalid(e.to_string()))?;
        self.remote.observe(pose.header.stamp_ns, local_ns);
        let (Some(now), Some(shift)) = (self.stack.at(local_ns), self.remote_to_stack()) else {
            return Err(Refusal::NoStackTime);
        };
        // never after `now` (module docs); clamped against round-off all the same
        let measured = (i128::from(pose.measured_ns) + shift).clamp(0, i128::from(now)) as u64;
        if now - measured > self.max_age_ns {
            return Err(Refusal::Old(now - measured));
        }
        let out = MocapPose {
            header: Header::new(now, self.seq),
            measured_ns: measured,
            ..*pose
        };
        self.seq += 1;
        Ok(out)
    }

    /// What to add to a mocap-clock time to get the stack's, ns.
    fn remote_to_stack(&self) -> Option<i128> {
        Some(self.stack.offset_ns()? - self.remote.offset_ns()?)
    }

    /// The mocap computer's clock minus the stack's, ns (with the network's smallest
    /// delay in it; module docs); `None` before both are known.
    pub fn clock_offset_ns(&self) -> Option<i128> {
        self.remote_to_stack().map(|s| -s)
    }

    /// The counters.
    pub fn stats(&self) -> NetMocapStats {
        self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn pose(sent_ns: u64, measured_ns: u64) -> MocapPose {
        MocapPose {
            header: Header::new(sent_ns, 0),
            measured_ns,
            position: [1.0, 2.0, 3.0],
            q: [1.0, 0.0, 0.0, 0.0],
        }
    }

    #[test]
    fn a_pose_from_a_clock_20_ms_ahead_is_brought_onto_the_stack_clock() {
        // GIVEN a stack clock 5 s behind the local one (estimates delivered 1 ms late,
        // one of them at once) and a mocap clock 20 ms ahead of the stack's, its poses
        // taken 5 ms before they are sent and 2 ms on the wire (one of them 0.5 ms)
        let mut m = NetMocap::new(100.0);
        let stack = |local: u64| local - 5_000 * MS;
        for k in 0..10u64 {
            let local = 10_000 * MS + k * MS;
            m.observe_stack(stack(local) - if k == 3 { 0 } else { MS }, local);
        }
        let mut last = None;
        for k in 0..10u64 {
            let local = 10_010 * MS + k * 10 * MS;
            let wire = if k == 4 { MS / 2 } else { 2 * MS };
            let sent = stack(local - wire) + 20 * MS;
            last = Some((m.on_pose(&pose(sent, sent - 5 * MS), local).unwrap(), local, wire));
        }
        // THEN the last pose's measured time is its true one on the stack's clock, short
        // by the smallest wire delay (0.5 ms): the offset is 20 ms plus it
        let (out, local, wire) = last.unwrap();
        let truth = stack(local - wire) - 5 * MS;
        assert_eq!(out.measured_ns, truth + MS / 2);
        assert_eq!(m.clock_offset_ns(), Some(i128::from(20 * MS - MS / 2)));
        // AND it is stamped with the stack's time of its arrival; the position is kept
        assert_eq!(out.header.stamp_ns, stack(local));
        assert_eq!((out.position, out.header.seq), ([1.0, 2.0, 3.0], 9));
        assert_eq!(m.stats().published, 10);
    }

    #[test]
    fn old_future_invalid_and_early_poses_are_refused_and_counted() {
        // GIVEN no stack time yet WHEN a pose comes THEN refused for it
        let mut m = NetMocap::new(100.0);
        let local = 1_000 * MS;
        assert_eq!(m.on_pose(&pose(local, local), local), Err(Refusal::NoStackTime));
        // GIVEN the stack's clock equal to the local one, and the mocap clock too (a
        // first pose sent and measured at arrival)
        m.observe_stack(local, local);
        m.on_pose(&pose(local, local), local).unwrap();
        // WHEN a pose taken 150 ms before its arrival comes THEN it is too old
        let t = local + 200 * MS;
        assert_eq!(m.on_pose(&pose(t, t - 150 * MS), t), Err(Refusal::Old(150 * MS)));
        // WHEN one says it was taken 10 ms after it was sent THEN it is from the future
        assert_eq!(m.on_pose(&pose(t, t + 10 * MS), t), Err(Refusal::Future(10 * MS)));
        // WHEN one carries NaN THEN invalid, naming the field
        let mut bad = pose(t, t);
        bad.position[1] = f64::NAN;
        let Err(Refusal::Invalid(why)) = m.on_pose(&bad, t) else {
            panic!("a NaN pose passed")
        };
        assert!(why.contains("position"), "{why}");
        assert_eq!(
            m.stats(),
            NetMocapStats {
                published: 1,
                old: 1,
                future: 1,
                other: 2
            }
        );
    }
}
