//! The flight log (per tick), its summary, and the CSV / JSON writers.

use aerobat_control::AttitudeCommand;
use aerobat_math::{FlatOutput, Vec3};
use aerobat_model::{PlantState, VehicleParams};
use serde::{Deserialize, Serialize};
use std::io::{self, Write};
use std::path::Path;

/// One logged 1 kHz tick. Vectors are `[x, y, z]`, quaternions `[q0, q1, q2, q3]` in the
/// Eq. 1 convention (inertial to body); a value that does not exist at that tick is NaN
/// (`null` in JSON).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct LogRow {
    /// Simulated time, s.
    pub t: f64,
    /// True position, m.
    pub pos: [f64; 3],
    /// True velocity, m/s.
    pub vel: [f64; 3],
    /// True attitude.
    pub q: [f64; 4],
    /// True body rates, rad/s.
    pub omega: [f64; 3],
    /// Reference position, m.
    pub ref_pos: [f64; 3],
    /// Reference velocity, m/s.
    pub ref_vel: [f64; 3],
    /// Reference acceleration, m/s^2.
    pub ref_acc: [f64; 3],
    /// Reference yaw, rad.
    pub ref_yaw: f64,
    /// Reference upright (+1) / inverted (-1) command.
    pub ref_sigma: f64,
    /// Commanded attitude `q_d` (position loop).
    pub q_d: [f64; 4],
    /// Commanded body rates `Omega_d`, rad/s.
    pub omega_d: [f64; 3],
    /// Commanded signed total thrust, N.
    pub f_total: f64,
    /// The position loop held `q_d` / `Omega_d` (free fall).
    pub held: bool,
    /// Motor thrust commands (attitude loop), N.
    pub motor_cmd: [f64; 4],
    /// Thrust the motors actually produce (plant state), N.
    pub motor_thrust: [f64; 4],
    /// Open-loop motor thrusts of the reference by dynamics inversion
    /// (`flatness::invert`, what the planner predicts; Fig. 4(a)), N; NaN in free fall.
    pub motor_predicted: [f64; 4],
}

fn a3(v: &Vec3) -> [f64; 3] {
    [v.x, v.y, v.z]
}

impl LogRow {
    pub(crate) fn new(
        t: f64,
        s: &PlantState,
        r: &FlatOutput,
        cmd: Option<&AttitudeCommand>,
        motor_cmd: &[f64; 4],
        predicted: Option<[f64; 4]>,
    ) -> Self {
        let nan = f64::NAN;
        Self {
            t,
            pos: a3(&s.pos),
            vel: a3(&s.vel),
            q: s.q.to_array(),
            omega: a3(&s.omega),
            ref_pos: a3(&r.pos),
            ref_vel: a3(&r.vel),
            ref_acc: a3(&r.acc),
            ref_yaw: r.yaw,
            ref_sigma: r.sigma,
            q_d: cmd.map_or([nan; 4], |c| c.q_d.to_array()),
            omega_d: cmd.map_or([nan; 3], |c| a3(&c.omega_d)),
            f_total: cmd.map_or(nan, |c| c.f_total),
            held: cmd.is_some_and(|c| c.held),
            motor_cmd: *motor_cmd,
            motor_thrust: s.thrust,
            motor_predicted: predicted.unwrap_or([nan; 4]),
        }
    }
}

/// The CSV columns (with units), in the order [`FlightLog::write_csv`] writes them.
pub const CSV_HEADER: &str = "t_s,\
pos_x_m,pos_y_m,pos_z_m,vel_x_m_s,vel_y_m_s,vel_z_m_s,q0,q1,q2,q3,omega_x_rad_s,omega_y_rad_s,omega_z_rad_s,\
ref_pos_x_m,ref_pos_y_m,ref_pos_z_m,ref_vel_x_m_s,ref_vel_y_m_s,ref_vel_z_m_s,ref_acc_x_m_s2,ref_acc_y_m_s2,ref_acc_z_m_s2,ref_yaw_rad,ref_sigma,\
qd0,qd1,qd2,qd3,omegad_x_rad_s,omegad_y_rad_s,omegad_z_rad_s,f_total_N,held,\
cmd_f1_N,cmd_f2_N,cmd_f3_N,cmd_f4_N,thrust_f1_N,thrust_f2_N,thrust_f3_N,thrust_f4_N,pred_f1_N,pred_f2_N,pred_f3_N,pred_f4_N";

/// Summary of a flight.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FlightSummary {
    /// Simulated time flown (reference plus settle), s.
    pub flight_time: f64,
    /// RMS over all ticks of `||r - r_d||`, m.
    pub pos_err_rms: f64,
    /// Largest `||r - r_d||`, m.
    pub pos_err_max: f64,
    /// `||r - r_d||` at the last tick, m.
    pub pos_err_final: f64,
    /// Overshoot, %, for a reference whose final position differs from its start (by
    /// more than 1 mm): the largest excursion of the true position beyond the final
    /// reference position along the start-to-end direction,
    /// `max(0, max_t (r(t) - r_end) . u)` with `u = (r_end - r_start) / L`, relative to the
    /// start-to-end distance `L`. `None` when start and end coincide.
    pub overshoot_pct: Option<f64>,
    /// Time with at least one motor command at `f_min` or `f_max`, s.
    pub time_at_bound: f64,
    /// Controller steps that failed and were replaced by the last good command
    /// (`outer_failsafes + inner_failsafes`).
    pub failsafe_count: u64,
    /// Position-loop steps that failed.
    pub outer_failsafes: u64,
    /// Attitude-loop steps that failed (or had no attitude command yet).
    pub inner_failsafes: u64,
    /// Position-loop steps that held `q_d` / `Omega_d` (free fall).
    pub held_steps: u64,
    /// Lowest commanded thrust per motor, N.
    pub cmd_thrust_min: [f64; 4],
    /// Highest commanded thrust per motor, N.
    pub cmd_thrust_max: [f64; 4],
    /// Lowest actual thrust per motor, N.
    pub thrust_min: [f64; 4],
    /// Highest actual thrust per motor, N.
    pub thrust_max: [f64; 4],
}

/// A flown simulation: the rows and the summary.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FlightLog {
    /// Name of the vehicle flown.
    pub vehicle: String,
    /// Summary over every tick.
    pub summary: FlightSummary,
    /// The logged ticks.
    pub rows: Vec<LogRow>,
}

impl FlightLog {
    pub(crate) fn with_capacity(n: usize, vehicle: &str) -> Self {
        Self {
            vehicle: vehicle.to_string(),
            summary: SummaryBuilder::empty(),
            rows: Vec::with_capacity(n),
        }
    }

    /// Writes the rows as CSV: the header [`CSV_HEADER`] (units in the column names),
    /// then one line per row.
    pub fn write_csv<W: Write>(&self, mut w: W) -> io::Result<()> {
        writeln!(w, "{CSV_HEADER}")?;
        for r in &self.rows {
            let mut first = true;
            let mut put = |w: &mut W, x: f64| -> io::Result<()> {
                if !first {
                    w.write_all(b",")?;
                }
                first = false;
                write!(w, "{x}")
            };
            put(&mut w, r.t)?;
            for x in r.pos.iter().chain(&r.vel).chain(&r.q).chain(&r.omega) {
                put(&mut w, *x)?;
            }
            for x in r.ref_pos.iter().chain(&r.ref_vel).chain(&r.ref_acc) {
                put(&mut w, *x)?;
            }
            put(&mut w, r.ref_yaw)?;
            put(&mut w, r.ref_sigma)?;
            for x in r.q_d.iter().chain(&r.omega_d) {
                put(&mut w, *x)?;
            }
            put(&mut w, r.f_total)?;
            put(&mut w, if r.held { 1.0 } else { 0.0 })?;
            for x in r
                .motor_cmd
                .iter()
                .chain(&r.motor_thrust)
                .chain(&r.motor_predicted)
            {
                put(&mut w, *x)?;
            }
            writeln!(w)?;
        }
        Ok(())
    }

    /// Writes the whole log (vehicle, summary, rows) as JSON; NaN becomes `null`.
    pub fn write_json<W: Write>(&self, w: W) -> io::Result<()> {
        serde_json::to_writer(w, self).map_err(io::Error::other)
    }

    /// [`Self::write_csv`] to a file.
    pub fn save_csv(&self, path: impl AsRef<Path>) -> io::Result<()> {
        let mut w = io::BufWriter::new(std::fs::File::create(path)?);
        self.write_csv(&mut w)?;
        w.flush()
    }

    /// [`Self::write_json`] to a file.
    pub fn save_json(&self, path: impl AsRef<Path>) -> io::Result<()> {
        let mut w = io::BufWriter::new(std::fs::File::create(path)?);
        self.write_json(&mut w)?;
        w.flush()
    }
}

/// Accumulates the summary tick by tick.
pub(crate) struct SummaryBuilder {
    f_min: f64,
    f_max: f64,
    end: Vec3,
    /// Unit start-to-end direction and distance, when they differ.
    axis: Option<(Vec3, f64)>,
    ticks: u64,
    sum_sq: f64,
    max_err: f64,
    last_err: f64,
    excursion: f64,
    at_bound: u64,
    out: FlightSummary,
}

impl SummaryBuilder {
    fn empty() -> FlightSummary {
        FlightSummary {
            flight_time: 0.0,
            pos_err_rms: 0.0,
            pos_err_max: 0.0,
            pos_err_final: 0.0,
            overshoot_pct: None,
            time_at_bound: 0.0,
            failsafe_count: 0,
            outer_failsafes: 0,
            inner_failsafes: 0,
            held_steps: 0,
            cmd_thrust_min: [f64::INFINITY; 4],
            cmd_thrust_max: [f64::NEG_INFINITY; 4],
            thrust_min: [f64::INFINITY; 4],
            thrust_max: [f64::NEG_INFINITY; 4],
        }
    }

    pub(crate) fn new(p: &VehicleParams, start: Vec3, end: Vec3) -> Self {
        let d = end - start;
        let l = d.norm();
        Self {
            f_min: p.actuator.f_min,
            f_max: p.actuator.f_max,
            end,
            axis: (l > 1e-3).then(|| (d / l, l)),
            ticks: 0,
            sum_sq: 0.0,
            max_err: 0.0,
            last_err: 0.0,
            excursion: 0.0,
            at_bound: 0,
            out: Self::empty(),
        }
    }

    pub(crate) fn outer_step(&mut self, held: bool) {
        self.out.held_steps += held as u64;
    }

    pub(crate) fn outer_failsafe(&mut self) {
        self.out.outer_failsafes += 1;
    }

    pub(crate) fn inner_failsafe(&mut self) {
        self.out.inner_failsafes += 1;
    }

    #[allow(clippy::needless_range_loop)] // four motors, four parallel arrays
    pub(crate) fn tick(&mut self, s: &PlantState, r: &FlatOutput, cmd: &[f64; 4]) {
        let e = (s.pos - r.pos).norm();
        self.ticks += 1;
        self.sum_sq += e * e;
        self.max_err = self.max_err.max(e);
        self.last_err = e;
        if let Some((u, _)) = self.axis {
            self.excursion = self.excursion.max((s.pos - self.end).dot(&u));
        }
        let tol = 1e-9 * (1.0 + self.f_max.abs());
        if cmd
            .iter()
            .any(|f| (f - self.f_min).abs() <= tol || (f - self.f_max).abs() <= tol)
        {
            self.at_bound += 1;
        }
        let o = &mut self.out;
        for i in 0..4 {
            o.cmd_thrust_min[i] = o.cmd_thrust_min[i].min(cmd[i]);
            o.cmd_thrust_max[i] = o.cmd_thrust_max[i].max(cmd[i]);
            o.thrust_min[i] = o.thrust_min[i].min(s.thrust[i]);
            o.thrust_max[i] = o.thrust_max[i].max(s.thrust[i]);
        }
    }

    pub(crate) fn finish(mut self) -> FlightSummary {
        let period = crate::INNER_PERIOD;
        let o = &mut self.out;
        o.flight_time = self.ticks.saturating_sub(1) as f64 * period;
        o.pos_err_rms = if self.ticks > 0 {
            (self.sum_sq / self.ticks as f64).sqrt()
        } else {
            0.0
        };
        o.pos_err_max = self.max_err;
        o.pos_err_final = self.last_err;
        o.overshoot_pct = self.axis.map(|(_, l)| 100.0 * self.excursion / l);
        o.time_at_bound = self.at_bound as f64 * period;
        o.failsafe_count = o.outer_failsafes + o.inner_failsafes;
        self.out
    }
}
