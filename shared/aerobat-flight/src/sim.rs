//! The closed loop: plant, 1 kHz attitude loop, 100 Hz position loop, reference.

use crate::log::{FlightLog, LogRow, SummaryBuilder};
use crate::{VehicleConfig, DEFAULT_FEEDFORWARD_LEAD};
use aerobat_control::{AttitudeCommand, ControlError, InnerLoop, MotorCommand, OuterLoop, StateEstimate};
use aerobat_math::{FlatOutput, Vec3};
use aerobat_model::flatness;
use aerobat_model::{Plant, PlantState};

/// A reference trajectory: the four flat outputs and their derivatives in time (Sec. III).
/// The planner's trajectory implements it; so can any analytic path.
pub trait Reference {
    /// The reference at time `t` (s, from 0 to [`Reference::duration`]).
    fn sample(&self, t: f64) -> FlatOutput;
    /// Length of the reference, s.
    fn duration(&self) -> f64;
}

/// The planner's piecewise-polynomial trajectory (Sec. IV) is a reference as it is.
impl Reference for aerobat_planner::Trajectory {
    fn sample(&self, t: f64) -> FlatOutput {
        aerobat_planner::Trajectory::sample(self, t)
    }
    fn duration(&self) -> f64 {
        aerobat_planner::Trajectory::duration(self)
    }
}

/// Hovering at one sample's position, heading and sigma for a given time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hover {
    /// Where and how to hover (only `pos`, `yaw` and `sigma` are used).
    pub at: FlatOutput,
    /// How long, s.
    pub duration: f64,
}

impl Hover {
    /// Hover at `pos` (m), heading `yaw` (rad), upright (`sigma = 1`) or inverted (`-1`),
    /// for `duration` (s).
    pub fn new(pos: Vec3, yaw: f64, sigma: f64, duration: f64) -> Self {
        let mut at = FlatOutput::hover(pos, yaw);
        at.sigma = sigma;
        Self { at, duration }
    }
}

impl Reference for Hover {
    fn sample(&self, t: f64) -> FlatOutput {
        self.at.held_at(t)
    }
    fn duration(&self) -> f64 {
        self.duration
    }
}

/// Inner (attitude) loop period, s: 1 kHz (Sec. V).
pub const INNER_PERIOD: f64 = 1e-3;
/// Inner-loop ticks per outer (position) loop step: 100 Hz (Sec. V).
pub const OUTER_DIVIDER: u64 = 10;

/// How to run [`simulate`].
#[derive(Clone, Debug, PartialEq)]
pub struct SimOptions {
    /// Time flown after the reference ends, s (default 1). Past its end the reference is
    /// its final sample as a hover (all derivatives zero).
    pub settle_time: f64,
    /// Keep one log row every this many 1 kHz ticks (default 1: every tick). The
    /// summary always uses every tick.
    pub log_decimation: usize,
    /// Longest RK4 step of the plant, s (default and at most 1 ms).
    pub plant_max_step: f64,
    /// Start here instead of on the reference at `t = 0` (default `None`: the state that
    /// flies `reference.sample(0)` exactly, hover for a reference that starts at rest,
    /// upright or inverted by its sigma).
    pub initial_state: Option<PlantState>,
    /// Feed-forward lead, s (default [`DEFAULT_FEEDFORWARD_LEAD`], >= 0): the position
    /// loop gets the reference's acceleration, jerk, snap and sigma from this far ahead,
    /// its position and velocity from now. It makes up for the delays between the
    /// position loop and the rotor thrust (the actuator lag: the 15 ms servo lag of the
    /// variable-pitch reference vehicle; measured best among 0, 10, 15 and 20 ms on the
    /// reference missions).
    /// Position errors are always taken against the reference at the present time.
    pub feedforward_lead: f64,
}

impl Default for SimOptions {
    fn default() -> Self {
        Self {
            settle_time: 1.0,
            log_decimation: 1,
            plant_max_step: 1e-3,
            initial_state: None,
            feedforward_lead: DEFAULT_FEEDFORWARD_LEAD,
        }
    }
}

/// Why a simulation could not run.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The vehicle file's values are invalid (`field`, `reason`).
    #[error("vehicle configuration: `{0}`: {1}")]
    Config(String, String),
    /// The controller refused its construction.
    #[error("controller: {0}")]
    Control(#[from] ControlError),
    /// An option is out of range (named).
    #[error("simulation option `{0}`: {1}")]
    Options(&'static str, String),
    /// The reference has a non-finite or negative duration, or an invalid first sample.
    #[error("reference: {0}")]
    Reference(String),
    /// The simulated state stopped being finite at time `t` (s).
    #[error("the simulated vehicle state is not finite at t = {0} s")]
    Diverged(f64),
}

fn check_options(o: &SimOptions) -> Result<(), SimError> {
    if !(o.settle_time >= 0.0 && o.settle_time.is_finite()) {
        return Err(SimError::Options(
            "settle_time",
            format!("must be finite and >= 0 s, got {}", o.settle_time),
        ));
    }
    if o.log_decimation == 0 {
        return Err(SimError::Options("log_decimation", "must be >= 1".into()));
    }
    if !(o.plant_max_step > 0.0 && o.plant_max_step <= INNER_PERIOD) {
        return Err(SimError::Options(
            "plant_max_step",
            format!("must be in (0, 1e-3] s, got {}", o.plant_max_step),
        ));
    }
    if let Some(s) = &o.initial_state {
        if !s.is_finite() {
            return Err(SimError::Options("initial_state", "must be finite".into()));
        }
    }
    Ok(())
}

/// The state that flies `s` exactly (dynamics inversion), motors at the inverted thrusts
/// clamped to Eq. 5; plain hover (upright) when `s` cannot be inverted (free fall).
fn initial_state(cfg: &VehicleConfig, s: &FlatOutput) -> PlantState {
    let p = &cfg.vehicle;
    match flatness::invert(s, p, cfg.control.position.free_fall_force) {
        Ok(f) => PlantState {
            t: 0.0,
            pos: s.pos,
            vel: s.vel,
            q: f.q,
            omega: f.omega,
            thrust: f.motors.map(|m| p.clamp_thrust(m)),
        },
        Err(_) => PlantState {
            vel: s.vel,
            ..PlantState::hover(p, s.pos, s.yaw)
        },
    }
}

/// Flies `reference` in closed loop on the simulated plant.
///
/// * Plant: Eqs. 2-3 with the motor dynamics, RK4 at `plant_max_step` (<= 1 ms).
/// * Attitude loop ([`InnerLoop`]) every 1 ms tick; position loop ([`OuterLoop`]) on
///   every 10th tick (100 Hz), with the reference sampled at that tick's time and `dt`
///   the simulated time since the previous position step (the first uses the nominal
///   10 ms). The motor command is held for the tick (zero-order hold).
/// * Estimate = plant truth (no estimator yet).
/// * Flies `reference.duration()` plus `settle_time`.
/// * Failsafe: when a controller step returns `Err`, the last good command is kept (the
///   last attitude command for the position loop, the last motor command, clamped to
///   Eq. 5, for the attitude loop) and the event is counted in the summary.
///
/// The log has one row per tick (or per `log_decimation` ticks) with the predicted
/// (open-loop, [`flatness::invert`]) motor thrusts of the reference next to the
/// commanded and the actual ones (the comparison of Fig. 4).
pub fn simulate(
    config: &VehicleConfig,
    reference: &dyn Reference,
    opts: &SimOptions,
) -> Result<FlightLog, SimError> {
    config.validate().map_err(|(f, r)| SimError::Config(f, r))?;
    check_options(opts)?;
    let duration = reference.duration();
    if !(duration >= 0.0 && duration.is_finite()) {
        return Err(SimError::Reference(format!(
            "duration must be finite and >= 0 s, got {duration}"
        )));
    }
    let first = reference.sample(0.0);
    if !first.is_valid() {
        return Err(SimError::Reference(
            "the sample at t = 0 is not finite or its sigma is not +-1".into(),
        ));
    }
    let last = reference.sample(duration);
    let p = &config.vehicle;
    let mut outer = OuterLoop::new(p, &config.control.position)?;
    let mut inner = InnerLoop::new(p, &config.control.attitude)?;
    let start = opts
        .initial_state
        .unwrap_or_else(|| initial_state(config, &first));
    let mut plant = Plant::new(p.clone(), PlantState { t: 0.0, ..start }).with_max_step(opts.plant_max_step);

    let ticks = ((duration + opts.settle_time) / INNER_PERIOD).round() as u64;
    let mut log = FlightLog::with_capacity((ticks as usize) / opts.log_decimation + 1, &p.name);
    let mut summary = SummaryBuilder::new(p, first.pos, last.pos);
    let mut cmd: Option<AttitudeCommand> = None;
    let mut motors = MotorCommand {
        thrust: start.thrust.map(|f| p.clamp_thrust(f)),
        saturated: false,
    };
    let mut last_outer: Option<u64> = None;
    let min_force = config.control.position.free_fall_force;

    for k in 0..=ticks {
        let t = k as f64 * INNER_PERIOD;
        let s = *plant.state();
        if !s.is_finite() {
            return Err(SimError::Diverged(t));
        }
        let sample_at = |t: f64| FlatOutput::along(|t| reference.sample(t), duration, t);
        let r = sample_at(t);
        let est = StateEstimate {
            pos: s.pos,
            vel: s.vel,
            q: s.q,
            omega: s.omega,
        };
        if k % OUTER_DIVIDER == 0 {
            let dt = last_outer.map_or(OUTER_DIVIDER as f64 * INNER_PERIOD, |j| {
                (k - j) as f64 * INNER_PERIOD
            });
            let ahead = sample_at(t + opts.feedforward_lead.max(0.0));
            let r_cmd = r.with_feedforward_of(&ahead);
            match outer.update(&est, &r_cmd, dt) {
                Ok(c) => {
                    cmd = Some(c);
                    last_outer = Some(k);
                    summary.outer_step(c.held);
                }
                Err(_) => summary.outer_failsafe(),
            }
        }
        if let Some(c) = &cmd {
            match inner.update(c, &s.q, &s.omega) {
                Ok(m) => motors = m,
                Err(_) => {
                    motors.thrust = motors.thrust.map(|f| p.clamp_thrust(f));
                    summary.inner_failsafe();
                }
            }
        } else {
            // no attitude command yet (the very first position step failed): keep the
            // last good (initial) motor command
            summary.inner_failsafe();
        }
        let predicted = flatness::invert(&r, p, min_force).ok().map(|f| f.motors);
        summary.tick(&s, &r, &motors.thrust);
        if k % opts.log_decimation as u64 == 0 {
            log.rows
                .push(LogRow::new(t, &s, &r, cmd.as_ref(), &motors.thrust, predicted));
        }
        if k < ticks {
            plant.step(&motors.thrust, INNER_PERIOD);
        }
    }
    log.summary = summary.finish();
    Ok(log)
}
