//! Extraction, step 1: the recorded messages decoded into a [`Flight`] (no drawing here).
//!
//! Every payload is checked for the exact size of its type before it is copied out
//! (`read_unaligned`, as the replay does); a payload of the wrong size is counted in
//! [`Flight::problems`] and left out. Messages are kept per topic in stamp order
//! (`header.stamp_ns`): time always comes from the stamps, never from message counts, so a
//! topic recorded at a lower rate (a decimated estimate or truth) or with holes (a
//! recovered, truncated file) plots at the right times.

use aerobat_convert::prelude::*;
use aerobat_math::{FlatOutput, Quat, Vec3};
use aerobat_messages::{
    topic_by_service, with_message, AttitudeCommand, BusMessage, Message, MotorCommand, SimTruth,
    StateEstimate, Trajectory,
};
use std::collections::BTreeMap;

/// Most reference samples per flown span ([`Flight::reference_samples`]).
pub const MAX_REFERENCE_SAMPLES: u64 = 200_000;

/// A trajectory message of the recording, converted for sampling.
#[derive(Clone, Debug, PartialEq)]
pub struct PlannedTrajectory {
    /// Stamp of the trajectory message, ns.
    pub stamp_ns: u64,
    /// [`Trajectory::trajectory_id`].
    pub trajectory_id: u64,
    /// Stack time at which trajectory time 0 is flown, ns.
    pub start_ns: u64,
    /// The polynomial pieces (`Trajectory::to_planner`).
    pub trajectory: aerobat_planner::Trajectory,
}

impl PlannedTrajectory {
    /// Length of the trajectory, s.
    pub fn duration(&self) -> f64 {
        self.trajectory.duration()
    }

    /// End of the trajectory on the stack clock, ns.
    pub fn end_ns(&self) -> u64 {
        let d = self.duration();
        let d_ns = if d.is_finite() && d > 0.0 {
            (d * 1e9).round() as u64
        } else {
            0
        };
        self.start_ns.saturating_add(d_ns)
    }

    /// The planned sample (position, derivatives 1-4, yaw, sigma) at stack time
    /// `stamp_ns` (ns); `None` outside `[start_ns, end_ns]`.
    pub fn sample_at(&self, stamp_ns: u64) -> Option<FlatOutput> {
        if stamp_ns < self.start_ns || stamp_ns > self.end_ns() {
            return None;
        }
        Some(self.trajectory.sample((stamp_ns - self.start_ns) as f64 * 1e-9))
    }
}

/// One state sample (sim truth or estimate), the fields the figures use.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct State {
    /// Stamp, ns.
    pub stamp_ns: u64,
    /// Position `r^i`, m (inertial, z up).
    pub pos: Vec3,
    /// Velocity, m/s (inertial).
    pub vel: Vec3,
    /// Attitude, Eq. 1 convention (normalised).
    pub q: Quat,
    /// Body rates `Omega^b`, rad/s.
    pub omega: Vec3,
}

impl State {
    /// From a message's stamp (ns), position (m), velocity (m/s), attitude (normalised
    /// here) and body rates (rad/s).
    fn new(stamp_ns: u64, pos: [f64; 3], vel: [f64; 3], q: [f64; 4], omega: [f64; 3]) -> Self {
        Self {
            stamp_ns,
            pos: Vec3::from(pos),
            vel: Vec3::from(vel),
            q: norm_q(q),
            omega: Vec3::from(omega),
        }
    }
}

/// A decoded flight recording: the topics the figures use, each in stamp order.
#[derive(Clone, Debug, Default)]
pub struct Flight {
    /// `aerobat/sim/truth` (empty when the recording has no simulator truth).
    pub truth: Vec<SimTruth>,
    /// `aerobat/estimate`.
    pub estimates: Vec<StateEstimate>,
    /// `aerobat/attitude_command`.
    pub attitude_commands: Vec<AttitudeCommand>,
    /// `aerobat/motor_command`.
    pub motor_commands: Vec<MotorCommand>,
    /// `aerobat/trajectory`, the valid ones, in the order of their start.
    pub trajectories: Vec<PlannedTrajectory>,
    /// Stamp of time zero of every figure, ns: the earliest stamp of the messages above.
    pub t0_ns: u64,
    /// What could not be used, one sentence each (payloads of the wrong size, invalid
    /// trajectories), for the caller to print.
    pub problems: Vec<String>,
    /// The stamps kept by [`Flight::clip`], ns (inclusive); `None`: everything.
    pub window_ns: Option<(u64, u64)>,
}

fn norm_q(q: [f64; 4]) -> Quat {
    Quat::from_array(q).normalized()
}

impl Flight {
    /// Decodes `(topic, payload)` pairs (payload without the CDR header, as
    /// `aerobat_recording::RecordedMessage::payload`). Topics the figures do not use are
    /// ignored; payloads of the wrong size (on any topic of the table) and invalid
    /// trajectories are counted in [`Flight::problems`].
    pub fn from_messages<'a, I>(messages: I) -> Flight
    where
        I: IntoIterator<Item = (&'a str, &'a [u8])>,
    {
        let mut f = Flight::default();
        let mut bad_size: BTreeMap<&'static str, (usize, usize, usize)> = BTreeMap::new();
        let mut bad = |topic: &'static str, got: usize, want: usize| {
            let e = bad_size.entry(topic).or_insert((0, got, want));
            e.0 += 1;
        };
        let mut trajectories: Vec<Trajectory> = Vec::new();
        for (topic, bytes) in messages {
            let taken = with_message(topic, bytes, |m| match m {
                Message::SimTruth(t) => f.truth.push(*t),
                Message::StateEstimate(e) => f.estimates.push(*e),
                Message::AttitudeCommand(c) => f.attitude_commands.push(*c),
                Message::MotorCommand(c) => f.motor_commands.push(*c),
                Message::Trajectory(t) => trajectories.push(*t),
                _ => {}
            });
            if let (None, Some(t)) = (taken, topic_by_service(topic)) {
                bad(t.service, bytes.len(), t.size);
            }
        }
        for (topic, (n, got, want)) in bad_size {
            f.problems.push(format!(
                "`{topic}`: {n} message(s) of {got} bytes where {want} are expected, left out"
            ));
        }
        for t in &trajectories {
            match t.to_planner() {
                Ok(trajectory) => f.trajectories.push(PlannedTrajectory {
                    stamp_ns: t.header.stamp_ns,
                    trajectory_id: t.trajectory_id,
                    start_ns: t.start_ns,
                    trajectory,
                }),
                Err(e) => f.problems.push(format!(
                    "`{}` message stamped {} ns is invalid ({e}), left out",
                    Trajectory::TOPIC.service,
                    t.header.stamp_ns
                )),
            }
        }
        f.truth.sort_by_key(|m| m.header.stamp_ns);
        f.estimates.sort_by_key(|m| m.header.stamp_ns);
        f.attitude_commands.sort_by_key(|m| m.header.stamp_ns);
        f.motor_commands.sort_by_key(|m| m.header.stamp_ns);
        f.trajectories.sort_by_key(|p| (p.start_ns, p.stamp_ns));
        f.t0_ns = [
            f.truth.first().map(|m| m.header.stamp_ns),
            f.estimates.first().map(|m| m.header.stamp_ns),
            f.attitude_commands.first().map(|m| m.header.stamp_ns),
            f.motor_commands.first().map(|m| m.header.stamp_ns),
            f.trajectories.iter().map(|p| p.stamp_ns.min(p.start_ns)).min(),
        ]
        .into_iter()
        .flatten()
        .min()
        .unwrap_or(0);
        f
    }

    /// Decodes every message of a recording (see [`Flight::from_messages`]).
    pub fn from_recording(rec: &aerobat_recording::Recording) -> Flight {
        Flight::from_messages(rec.messages().iter().map(|m| (&*m.topic, m.payload.as_slice())))
    }

    /// Keeps only the messages stamped within figure times `[from_s, to_s]` (s since
    /// [`Flight::t0_ns`]; `None`: open on that side), and the reference within them too.
    /// Time zero is unchanged, so a clipped figure's times match the whole flight's.
    pub fn clip(&mut self, from_s: Option<f64>, to_s: Option<f64>) {
        let stamp = |s: f64| -> u64 {
            let ns = self.t0_ns as f64 + s * 1e9;
            if ns <= 0.0 {
                0
            } else if ns >= u64::MAX as f64 {
                u64::MAX
            } else {
                ns.round() as u64
            }
        };
        let lo = from_s.filter(|s| s.is_finite()).map_or(0, stamp);
        let hi = to_s.filter(|s| s.is_finite()).map_or(u64::MAX, stamp);
        let (lo, hi) = match self.window_ns {
            Some((a, b)) => (lo.max(a), hi.min(b)),
            None => (lo, hi),
        };
        let keep = |s: u64| s >= lo && s <= hi;
        self.truth.retain(|m| keep(m.header.stamp_ns));
        self.estimates.retain(|m| keep(m.header.stamp_ns));
        self.attitude_commands.retain(|m| keep(m.header.stamp_ns));
        self.motor_commands.retain(|m| keep(m.header.stamp_ns));
        self.window_ns = Some((lo, hi));
    }

    /// Figure time of a stamp, s since [`Flight::t0_ns`] (negative before it).
    pub fn time_s(&self, stamp_ns: u64) -> f64 {
        (stamp_ns as i128 - self.t0_ns as i128) as f64 * 1e-9
    }

    /// The latest stamp of the measured and commanded messages (truth, estimates,
    /// commands), ns; `None` when there is none.
    pub fn last_stamp_ns(&self) -> Option<u64> {
        [
            self.truth.last().map(|m| m.header.stamp_ns),
            self.estimates.last().map(|m| m.header.stamp_ns),
            self.attitude_commands.last().map(|m| m.header.stamp_ns),
            self.motor_commands.last().map(|m| m.header.stamp_ns),
        ]
        .into_iter()
        .flatten()
        .max()
    }

    /// The simulator's true states, in stamp order.
    pub fn truth_states(&self) -> Vec<State> {
        self.truth
            .iter()
            .map(|m| State::new(m.header.stamp_ns, m.pos, m.vel, m.q, m.omega))
            .collect()
    }

    /// The usable estimates (status OK or coasting; an uninitialised or diverged filter's
    /// numbers are left out), in stamp order.
    pub fn estimate_states(&self) -> Vec<State> {
        self.estimates
            .iter()
            .filter(|m| m.is_usable())
            .map(|m| State::new(m.header.stamp_ns, m.pos, m.vel, m.q, m.omega))
            .collect()
    }

    /// When each trajectory is flown: `(index into trajectories, from_ns, to_ns)`, from its
    /// start to its end or to the start of the next one, whichever comes first (the
    /// controller switches to a new trajectory at its start; past the end of the last one
    /// it holds the final point, which is not drawn), within [`Flight::window_ns`] and not
    /// past [`Flight::last_stamp_ns`] (a cut recording's plan is drawn as far as its data).
    pub fn flown_spans(&self) -> Vec<(usize, u64, u64)> {
        let n = self.trajectories.len();
        (0..n)
            .filter_map(|i| {
                let p = &self.trajectories[i];
                let mut to = p.end_ns();
                if let Some(next) = self.trajectories.get(i + 1) {
                    to = to.min(next.start_ns);
                }
                let mut from = p.start_ns;
                if let Some((lo, hi)) = self.window_ns {
                    from = from.max(lo);
                    to = to.min(hi);
                }
                if let Some(last) = self.last_stamp_ns() {
                    to = to.min(last);
                }
                (to > from).then_some((i, from, to))
            })
            .collect()
    }

    /// The reference of the flown trajectories sampled every `step_ns` (ns) within
    /// [`Flight::flown_spans`]: one list of samples (stamp, sample) per span.
    /// At most [`MAX_REFERENCE_SAMPLES`] per span (the step grows for a longer span).
    pub fn reference_samples(&self, step_ns: u64) -> Vec<Vec<(u64, FlatOutput)>> {
        self.flown_spans()
            .into_iter()
            .map(|(i, from, to)| {
                let step = step_ns.max(1).max((to - from) / MAX_REFERENCE_SAMPLES);
                let p = &self.trajectories[i];
                let mut out = Vec::new();
                let mut t = from;
                loop {
                    if let Some(s) = p.sample_at(t) {
                        out.push((t, s));
                    }
                    if t >= to {
                        break;
                    }
                    t = (t + step).min(to);
                }
                out
            })
            .collect()
    }
}

/// Linear interpolation weights of `stamp` in the sorted `stamps`: `(i, j, w)` with the
/// value `(1 - w) v[i] + w v[j]`; `None` outside the data or where the two neighbours are
/// more than `max_gap_ns` apart.
pub fn bracket(stamps: &[u64], stamp: u64, max_gap_ns: u64) -> Option<(usize, usize, f64)> {
    let j = stamps.partition_point(|&s| s < stamp);
    if j < stamps.len() && stamps[j] == stamp {
        return Some((j, j, 0.0));
    }
    if j == 0 || j >= stamps.len() {
        return None;
    }
    let i = j - 1;
    let span = stamps[j] - stamps[i];
    if span > max_gap_ns {
        return None;
    }
    Some((i, j, (stamp - stamps[i]) as f64 / span as f64))
}

/// The state in `states` (sorted by stamp) at `stamp`: exact, or interpolated between
/// neighbours at most `max_gap_ns` apart (linear for vectors, normalised linear for the
/// attitude, on the same hemisphere).
pub fn state_at(states: &[State], stamps: &[u64], stamp: u64, max_gap_ns: u64) -> Option<State> {
    let (i, j, w) = bracket(stamps, stamp, max_gap_ns)?;
    let (a, b) = (&states[i], &states[j]);
    if i == j {
        return Some(*a);
    }
    let lerp = |x: &Vec3, y: &Vec3| x * (1.0 - w) + y * w;
    let qb = b.q.same_hemisphere_as(&a.q);
    let q = Quat::new(
        a.q.w * (1.0 - w) + qb.w * w,
        a.q.x * (1.0 - w) + qb.x * w,
        a.q.y * (1.0 - w) + qb.y * w,
        a.q.z * (1.0 - w) + qb.z * w,
    )
    .normalized();
    Some(State {
        stamp_ns: stamp,
        pos: lerp(&a.pos, &b.pos),
        vel: lerp(&a.vel, &b.vel),
        q,
        omega: lerp(&a.omega, &b.omega),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use aerobat_messages::{as_bytes, Header};

    #[test]
    fn decodes_sorts_and_counts_bad_sizes() {
        // GIVEN two truth messages out of stamp order and one cut payload
        let a = SimTruth {
            header: Header::new(2_000_000, 1),
            q: [1.0, 0.0, 0.0, 0.0],
            ..SimTruth::default()
        };
        let mut b = a;
        b.header = Header::new(1_000_000, 0);
        let cut = &as_bytes(&a)[..10];
        let msgs = [
            ("aerobat/sim/truth", as_bytes(&a)),
            ("aerobat/sim/truth", cut),
            ("aerobat/sim/truth", as_bytes(&b)),
            ("aerobat/other", cut),
        ];
        // WHEN they are decoded
        let f = Flight::from_messages(msgs);
        // THEN the two whole ones are kept in stamp order, time zero is the first stamp,
        // and the cut one is reported with its topic and sizes
        assert_eq!(f.truth.len(), 2);
        assert_eq!(f.truth[0].header.stamp_ns, 1_000_000);
        assert_eq!(f.t0_ns, 1_000_000);
        assert!((f.time_s(2_000_000) - 1e-3).abs() < 1e-15);
        assert_eq!(f.problems.len(), 1, "{:?}", f.problems);
        assert!(f.problems[0].contains("aerobat/sim/truth") && f.problems[0].contains("10 bytes"));
    }

    #[test]
    fn clip_keeps_a_time_window_of_messages_and_reference() {
        // GIVEN truth at 0, 1, 2, 3 s and a trajectory flown from 0.5 s for 2 s
        let mut msgs: Vec<SimTruth> = Vec::new();
        for k in 0..4u64 {
            msgs.push(SimTruth {
                header: Header::new(k * 1_000_000_000, k),
                ..SimTruth::default()
            });
        }
        let mut f = Flight::from_messages(msgs.iter().map(|m| ("aerobat/sim/truth", as_bytes(m))));
        let mut coeffs = [[0.0; 10]; 4];
        coeffs[2][0] = 1.0;
        f.trajectories.push(PlannedTrajectory {
            stamp_ns: 0,
            trajectory_id: 1,
            start_ns: 500_000_000,
            trajectory: aerobat_planner::Trajectory {
                segments: vec![aerobat_planner::Segment {
                    start: 0.0,
                    duration: 2.0,
                    coeffs,
                    sigma: 1.0,
                }],
            },
        });
        // WHEN clipped to 0.9 .. 2 s
        f.clip(Some(0.9), Some(2.0));
        // THEN the truth at 1 and 2 s stays, and the reference spans 0.9 .. 2 s
        let t: Vec<f64> = f.truth.iter().map(|m| f.time_s(m.header.stamp_ns)).collect();
        assert_eq!(t, [1.0, 2.0]);
        assert_eq!(f.flown_spans(), vec![(0, 900_000_000, 2_000_000_000)]);
    }

    #[test]
    fn bracket_interpolates_within_gaps_only() {
        // GIVEN stamps at 0, 10 and 100 ns
        let s = [0u64, 10, 100];
        // WHEN / THEN exact, interpolated, and refused across a gap or outside the data
        assert_eq!(bracket(&s, 10, 20), Some((1, 1, 0.0)));
        assert_eq!(bracket(&s, 5, 20), Some((0, 1, 0.5)));
        assert_eq!(bracket(&s, 50, 20), None);
        assert_eq!(bracket(&s, 101, 1000), None);
    }
}
