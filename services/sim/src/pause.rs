//! When a lock-step simulation has nothing to simulate (issue: `aerobat launch` with a
//! lock-step config kept simulating the landed vehicle as fast as the machine went,
//! recording about 50 GB an hour).
//!
//! Lock-step simulated time pauses while the flight is over: the vehicle is on the
//! ground (the sim's own ground contact), the motors are disarmed (the newest command
//! applied) and no plan is pending: the newest trajectory ended [`SETTLE_S`] ago or
//! more, or none came in the first [`NO_PLAN_S`] of simulated time. A new trajectory
//! that ends later resumes it. Pure: time is the sim's step stamp, never the wall clock.

/// Simulated time after the newest trajectory's end before the pause, s (`fly` has
/// ended by then: 0.3 s after the trajectory when landed, 3 s at the latest).
pub const SETTLE_S: f64 = 3.5;
/// Simulated time without any trajectory before the pause, s (the start mission is
/// planned long before: the controller waits for it in lock-step).
pub const NO_PLAN_S: f64 = 10.0;

/// The pause rule (module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Pause {
    /// End of the newest trajectory on the stack clock, ns; `None` before any.
    end_ns: Option<u64>,
}

impl Pause {
    /// A trajectory flown from `start_ns` (stack clock, ns) for `duration_s` seconds came;
    /// the newest one decides (a re-plan may end earlier than the plan it replaces).
    pub fn plan(&mut self, start_ns: u64, duration_s: f64) {
        let d = if duration_s.is_finite() {
            duration_s.max(0.0)
        } else {
            0.0
        };
        self.end_ns = Some(start_ns.saturating_add((d * 1e9) as u64));
    }

    /// Whether simulated time should stop at `now_ns` (stack clock) with the vehicle
    /// `landed` and the newest applied command `armed`.
    pub fn over(&self, now_ns: u64, landed: bool, armed: bool) -> bool {
        if !landed || armed {
            return false;
        }
        let from = match self.end_ns {
            Some(end) => end.saturating_add((SETTLE_S * 1e9) as u64),
            None => (NO_PLAN_S * 1e9) as u64,
        };
        now_ns >= from
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    #[test]
    fn pauses_only_landed_disarmed_and_settled_after_the_plan() {
        // GIVEN a 5 s trajectory from t = 0.5 s (it ends at 5.5 s)
        let mut p = Pause::default();
        p.plan(S / 2, 5.0);
        // THEN no pause before 9 s, nor in the air, nor armed
        assert!(!p.over(8 * S, true, false));
        assert!(p.over(9 * S, true, false));
        assert!(!p.over(100 * S, false, false));
        assert!(!p.over(100 * S, true, true));
        // WHEN a new plan comes that ends later THEN it resumes until that one settles
        p.plan(50 * S, 2.0);
        assert!(!p.over(55 * S, true, false));
        assert!(p.over(55 * S + S / 2, true, false));
    }

    #[test]
    fn without_a_plan_it_waits_ten_seconds_and_bad_durations_end_at_the_start() {
        let mut p = Pause::default();
        assert!(!p.over(9 * S, true, false));
        assert!(p.over(10 * S, true, false));
        p.plan(20 * S, f64::NAN);
        assert!(!p.over(23 * S, true, false));
        assert!(p.over(23 * S + S / 2, true, false));
    }
}
