//! From Aerobat's attitude command to Betaflight's RC sticks, and the settings that make
//! the map exact.
//!
//! **Angles.** In ANGLE mode Betaflight 4.6 (`flight/pid.c`, `pidLevel`) flies the target
//! angle `angle_limit * setpoint / max_rate` per axis, where `setpoint` is the acro-rate
//! curve of the stick deflection `x = (rc - 1500) / 500`. With ACTUAL rates
//! (`fc/rc.c`, `applyActualRates`) the curve is `c x + (m - c) |x| x (1 - e) + ...`;
//! with the centre rate `c` equal to the maximum `m` and expo 0 it is `m x`, so the target
//! angle is `angle_limit * x`: linear. [`FirmwareProfile::cli_script`] sets exactly that. The angles are
//! Betaflight's roll and pitch (`imu.c`): the Z-Y-X Euler roll and pitch of the attitude
//! in forward-left-up axes (roll right, pitch nose down positive), so `x = angle /
//! angle_limit` for the Euler angles of the commanded attitude `q_d`.
//!
//! **Yaw.** ANGLE mode flies yaw as a rate: the stick asks `yaw_rate * x` (deg/s) with yaw
//! right (clockwise seen from above) positive, the opposite of Aerobat's. The bridge asks
//! for the commanded body rate plus [`YAW_GAIN_PER_S`] times the heading error.
//!
//! **Throttle** ([`ThrottleMap`]): from `fc/rc.c` and `flight/mixer.c` (no 3D mode),
//! the throttle stick `rc` becomes `t = (rc - min_check) / (2000 - min_check)` (with
//! `thr_mid = 50`, `thr_expo = 0`, `throttle_boost = 0`), the motor output is
//! `out_low + t (out_high - out_low)` with `out_low = min_command + motor_idle / 10`
//! (`drivers/pwm_output.c`, `motor_idle` in 0.01 %) and `out_high = max_throttle`, and
//! SITL sends `s = (output - min_command) / 1000` (`sitl.c`). In hover every motor gives
//! `F / 4`, a fraction `F / (4 f_full)` of the thrust at full output (`f_full`: the
//! vehicle's `f_max` in hardware in the loop, where the physics makes thrust linear in
//! `s`), which inverts to the stick. Check: the reference's 0.58 kg vehicle with 3 N
//! motors hovers at `s = 5.69 / 12 = 0.474`, stick 1471: 1472 was observed.
//!
//! **3D mode** ([`FirmwareProfile::three_d`]: reversible motors, `feature 3D`). The
//! throttle stick is signed about mid-stick (`fc/rc.c`: `rcCommand` is the stick itself,
//! no `min_check`). In `flight/mixer.c` (`calculateThrottleAndCurrentMotorEndpoints`,
//! not switched mode), with `d_t` = `3d_deadband_throttle`:
//! * a stick at or above `1500 + d_t` runs every motor forward, `out = db_high + t (2000
//!   - db_high)` with `t = (rc - 1500 - d_t) / (500 - d_t)`;
//! * at or below `1500 - d_t` every motor in reverse, `out = db_low - t (db_low - 1000)`
//!   with `t = (1500 - d_t - rc) / (500 - d_t)`, and the mix's sign flipped so that the
//!   moments keep their sense;
//! * between the two the motors keep the last direction at zero throttle.
//!
//! `drivers/pwm_output.c` (`analogInitEndpoints`) puts the outputs in `[3d_limit_low,
//! 3d_limit_high] = [1000, 2000]`, and the SITL packet carries `s = (out - 3d_neutral) /
//! 500` in [-1, 1]. [`FirmwareProfile::cli_script`] sets `3d_neutral = 1500` and the motor
//! deadband `db_low, db_high = 1500 -+ deadband_3d_us`, so the map is odd in the thrust:
//! a collective `F` gives every motor `s = F / (4 f_full)`, forward or reversed.
//! **Each motor runs in the collective's direction**: the mixer clips a motor that the
//! mix would turn the other way at the deadband, which a plan must respect
//! (`aerobat_nodes::autopilot::Capabilities::motors_follow_collective`).

use crate::WireError;
use aerobat_math::{Quat, Vec3};
use serde::{Deserialize, Serialize};

/// Gain of the heading loop around Betaflight's yaw-rate stick, 1/s: a heading error of
/// 0.1 rad asks 0.3 rad/s (well inside Betaflight's yaw loop bandwidth and the 200 deg/s
/// stick range of [`FirmwareProfile::default`]).
pub const YAW_GAIN_PER_S: f64 = 3.0;

/// Mid-stick, us (`rxConfig()->midrc`, default 1500).
pub const MID_RC: f64 = 1500.0;

/// `3d_deadband_throttle`: half the mid-stick band of 3D mode, us (sticks within
/// `1500 -+ 50` keep the motors' direction at zero throttle, and are "throttle low").
pub const THROTTLE_DEADBAND_3D_US: u16 = 50;

/// The Betaflight settings the maps rely on (all written by [`FirmwareProfile::cli_script`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FirmwareProfile {
    /// `angle_limit`: the angle at full roll or pitch stick, deg (10..=80).
    pub angle_limit_deg: u8,
    /// `roll_rc_rate` = `roll_srate` (and pitch): the roll/pitch rate at full stick in
    /// acro, 10 deg/s units.
    pub roll_pitch_rate: u8,
    /// `yaw_rc_rate` = `yaw_srate`: the yaw rate at full stick, 10 deg/s units.
    pub yaw_rate: u8,
    /// `min_check`: throttle sticks below it are "throttle low" (arming), us.
    pub min_check: u16,
    /// `min_command`: the motor output when disarmed, us.
    pub min_command: u16,
    /// `max_throttle`: the motor output at full throttle, us.
    pub max_throttle: u16,
    /// `motor_idle`: the armed idle output above `min_command`, 0.01 %.
    pub motor_idle: u16,
    /// `gyro_calib_noise_limit`: the gyro calibration at boot restarts while the gyro's
    /// standard deviation exceeds this (raw units, 16.4 per deg/s; 0: no check). The
    /// firmware default 48 (about 3 deg/s) suits a vehicle at rest with motors off; a
    /// simulated IMU with in-flight vibration at rest needs 0 or the calibration never
    /// settles.
    pub gyro_calib_noise_limit: u8,
    /// `angle_p_gain`: ANGLE mode's angle loop, rate asked per angle error in 0.1 1/s
    /// (0..=200; 150 asks 15 deg/s per deg). Betaflight's 50 (5 1/s, a 0.2 s lag) is
    /// slower than Aerobat's 100 Hz position loop expects of the attitude (its
    /// `control.position` gains, kp 16 1/s^2 and kd 7 1/s, assume an attitude loop of
    /// 15 1/s or more).
    pub angle_p_gain: u8,
    /// `p_roll, i_roll, d_roll` (and `d_max_roll = d_roll`: no dynamic D boost), the
    /// roll rate loop in Betaflight's units (0..=250 each). See [`FirmwareProfile::rate_bandwidth`]
    /// for what the P gain gives on a vehicle.
    pub pid_roll: [u8; 3],
    /// `p_pitch, i_pitch, d_pitch` (and `d_max_pitch = d_pitch`), as [`FirmwareProfile::pid_roll`].
    pub pid_pitch: [u8; 3],
    /// `p_yaw, i_yaw, d_yaw`, as [`FirmwareProfile::pid_roll`].
    pub pid_yaw: [u8; 3],
    /// Betaflight's 3D mode (`feature 3D`): reversible motors, the throttle stick signed
    /// about mid-stick (module docs). Needs motors that reverse (variable pitch, or
    /// bidirectional ESCs); in hardware in the loop `sim.hil_reversible` must match.
    pub three_d: bool,
    /// 3D mode: the motor outputs `1500 -+ deadband_3d_us` next to neutral that the
    /// mixer does not go inside (`3d_deadband_low`, `3d_deadband_high`), us (0..=100): the
    /// least output, as a fraction `deadband_3d_us / 500` of full thrust, in either
    /// direction.
    pub deadband_3d_us: u16,
}

impl Default for FirmwareProfile {
    fn default() -> Self {
        Self {
            angle_limit_deg: 60,
            roll_pitch_rate: 67,
            yaw_rate: 20,
            min_check: 1050,
            min_command: 1000,
            max_throttle: 2000,
            motor_idle: 550,
            gyro_calib_noise_limit: 48,
            angle_p_gain: 150,
            pid_roll: [120, 120, 60],
            pid_pitch: [120, 120, 60],
            pid_yaw: [250, 120, 0],
            three_d: false,
            deadband_3d_us: 25,
        }
    }
}

impl FirmwareProfile {
    /// Checks the ranges the firmware accepts and the maps need; the error is
    /// `(field, reason)`.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let bad = |f: &str, r: String| Err((format!("bridge.betaflight.profile.{f}"), r));
        if !(10..=80).contains(&self.angle_limit_deg) {
            return bad(
                "angle_limit_deg",
                format!("{}: 10..=80 deg", self.angle_limit_deg),
            );
        }
        if self.roll_pitch_rate == 0 || self.yaw_rate == 0 {
            return bad("roll_pitch_rate", "rates must be > 0".into());
        }
        if !(1..=200).contains(&self.angle_p_gain) {
            return bad(
                "angle_p_gain",
                format!("{}: 1..=200 (Betaflight's range)", self.angle_p_gain),
            );
        }
        for (field, pid) in [
            ("pid_roll", self.pid_roll),
            ("pid_pitch", self.pid_pitch),
            ("pid_yaw", self.pid_yaw),
        ] {
            if pid[0] == 0 || pid.iter().any(|&g| g > 250) {
                return bad(field, format!("{pid:?}: P in 1..=250, I and D in 0..=250"));
            }
        }
        if !(self.min_command < self.max_throttle && self.max_throttle <= 2000) {
            return bad(
                "max_throttle",
                format!(
                    "min_command {} < max_throttle {} <= 2000",
                    self.min_command, self.max_throttle
                ),
            );
        }
        if !(1000..2000).contains(&self.min_check) {
            return bad("min_check", format!("{}: 1000..2000 us", self.min_check));
        }
        if self.deadband_3d_us > 100 {
            return bad("deadband_3d_us", format!("{}: 0..=100 us", self.deadband_3d_us));
        }
        if self.out_low() >= f64::from(self.max_throttle) {
            return bad(
                "motor_idle",
                format!("{}: idle above full throttle", self.motor_idle),
            );
        }
        Ok(())
    }

    /// The closed-loop bandwidth (rad/s) of Betaflight's roll or pitch rate loop with
    /// proportional gain `p` on a plus vehicle: arm `arm_m` (m), motors of `full_thrust_n`
    /// (N) at full output, axis inertia `inertia` (kg m^2). From `flight/pid.c` (P term
    /// `0.032029 p` per deg/s) and `flight/mixer.c` (PID sum / 1000 is the motor mix, one
    /// motor up and the opposite one down, over the output range `max_throttle -
    /// out_low` of 1000 us): the torque per rad/s of rate error over the inertia.
    pub fn rate_bandwidth(&self, p: u8, arm_m: f64, full_thrust_n: f64, inertia: f64) -> f64 {
        self.mix_per_rad_s(p) * 2.0 * arm_m * full_thrust_n / inertia
    }

    /// As [`FirmwareProfile::rate_bandwidth`] for yaw: all four motors, `yaw_coefficient_m`
    /// (m) of yaw moment per newton of thrust (Eq. 4).
    pub fn yaw_rate_bandwidth(&self, p: u8, yaw_coefficient_m: f64, full_thrust_n: f64, inertia: f64) -> f64 {
        self.mix_per_rad_s(p) * 4.0 * yaw_coefficient_m * full_thrust_n / inertia
    }

    /// Motor output fraction per rad/s of rate error for P gain `p`.
    fn mix_per_rad_s(&self, p: u8) -> f64 {
        let range = (f64::from(self.max_throttle) - self.out_low()) / 1000.0;
        f64::from(p) * 0.032029 * 180.0 / std::f64::consts::PI / 1000.0 * range
    }

    /// The armed idle output, us.
    pub fn out_low(&self) -> f64 {
        f64::from(self.min_command) + f64::from(self.motor_idle) * 0.1
    }

    /// The CLI lines of this profile (without `save`), in order: the arm switch on AUX1
    /// (1700..2100 us), ANGLE mode always on (AUX2 900..2100), the plus mixer, the
    /// linear rates, the throttle path, and the craft name as a marker of this script
    /// ([`FirmwareProfile::marker`]).
    pub fn cli_script(&self) -> Vec<String> {
        let mut v: Vec<String> = vec![
            "aux 0 0 0 1700 2100 0 0".into(),
            "aux 1 1 1 900 2100 0 0".into(),
            "mixer QUADP".into(),
            "set rates_type = ACTUAL".into(),
        ];
        for axis in ["roll", "pitch"] {
            v.push(format!("set {axis}_rc_rate = {}", self.roll_pitch_rate));
            v.push(format!("set {axis}_srate = {}", self.roll_pitch_rate));
            v.push(format!("set {axis}_expo = 0"));
        }
        v.push(format!("set yaw_rc_rate = {}", self.yaw_rate));
        v.push(format!("set yaw_srate = {}", self.yaw_rate));
        v.push("set yaw_expo = 0".into());
        v.push(format!("set angle_limit = {}", self.angle_limit_deg));
        v.push(format!("set min_check = {}", self.min_check));
        v.push(format!("set min_command = {}", self.min_command));
        v.push(format!("set max_throttle = {}", self.max_throttle));
        v.push(format!("set motor_idle = {}", self.motor_idle));
        v.push(format!(
            "set gyro_calib_noise_limit = {}",
            self.gyro_calib_noise_limit
        ));
        v.push(format!("set angle_p_gain = {}", self.angle_p_gain));
        for (axis, [p, i, d]) in [
            ("roll", self.pid_roll),
            ("pitch", self.pid_pitch),
            ("yaw", self.pid_yaw),
        ] {
            v.push(format!("set p_{axis} = {p}"));
            v.push(format!("set i_{axis} = {i}"));
            v.push(format!("set d_{axis} = {d}"));
            v.push(format!("set d_max_{axis} = {d}"));
        }
        for line in [
            "set thr_mid = 50",
            "set thr_expo = 0",
            "set throttle_boost = 0",
            "set thrust_linear = 0",
            "set motor_output_limit = 100",
            "set deadband = 0",
            "set yaw_deadband = 0",
            // MSP is answered one command per run of the serial task: at its default
            // 100 Hz (about 20 Hz observed in SITL) the bridge's status, attitude and
            // IMU polls would queue; 1000 Hz answers each within a millisecond
            "set serial_update_rate_hz = 1000",
            // the accelerometer read over MSP_RAW_IMU unfiltered: its low-pass is tuned
            // at the nominal task rate, and where the task runs slower (SITL) it
            // delays the reading by 60 ms, too late for an estimator on it; the
            // firmware's own attitude fusion weighs the accelerometer over seconds
            "set acc_lpf_hz = 0",
        ] {
            v.push(line.into());
        }
        v.extend(self.three_d_lines());
        v.push(format!("set craft_name = {}", self.marker_of(&v)));
        v
    }

    /// The 3D-mode lines: `feature 3D` with a neutral of 1500 us and the deadbands of
    /// [`FirmwareProfile::deadband_3d_us`] and [`THROTTLE_DEADBAND_3D_US`], or `feature
    /// -3D` (a flight controller left in 3D mode by hand gets the one-way map back).
    fn three_d_lines(&self) -> Vec<String> {
        if !self.three_d {
            return vec!["feature -3D".into()];
        }
        let d = self.deadband_3d_us;
        vec![
            "feature 3D".into(),
            "set 3d_neutral = 1500".into(),
            format!("set 3d_deadband_low = {}", 1500 - d),
            format!("set 3d_deadband_high = {}", 1500 + d),
            format!("set 3d_deadband_throttle = {THROTTLE_DEADBAND_3D_US}"),
            "set 3d_limit_low = 1000".into(),
            "set 3d_limit_high = 2000".into(),
            "set 3d_switched_mode = OFF".into(),
        ]
    }

    /// The craft name that marks a flight controller configured with this profile:
    /// `AB` and the FNV-1a hash of the script's lines, 10 characters (Betaflight keeps
    /// up to 16). The bridge reads it with `MSP_NAME` to know whether it must write the
    /// settings (which reboots the flight controller).
    pub fn marker(&self) -> String {
        let s = self.cli_script();
        s.last()
            .and_then(|l| l.strip_prefix("set craft_name = "))
            .unwrap_or("")
            .to_string()
    }

    fn marker_of(&self, lines: &[String]) -> String {
        let mut h: u32 = 0x811c_9dc5;
        for b in lines.iter().flat_map(|l| l.bytes().chain(std::iter::once(b'\n'))) {
            h = (h ^ u32::from(b)).wrapping_mul(0x0100_0193);
        }
        format!("AB{h:08X}")
    }
}

/// Collective thrust (N) to throttle stick (us) through Betaflight's throttle path and
/// mixer (module docs), for motors that give `full_thrust_n` each at full output.
#[derive(Clone, Debug, PartialEq)]
pub struct ThrottleMap {
    profile: FirmwareProfile,
    full_thrust_n: f64,
}

impl ThrottleMap {
    /// A map for `profile` and motors of `full_thrust_n` (N, > 0) at full output.
    pub fn new(profile: &FirmwareProfile, full_thrust_n: f64) -> Result<Self, WireError> {
        if !(full_thrust_n > 0.0 && full_thrust_n.is_finite()) {
            return Err(WireError::Field {
                what: "throttle map",
                field: "full_thrust_n",
                value: full_thrust_n,
                why: "must be finite and > 0",
            });
        }
        Ok(Self {
            profile: profile.clone(),
            full_thrust_n,
        })
    }

    /// The throttle stick for a collective thrust `f` (N; below the armed idle or NaN:
    /// `min_check`, which keeps the idle; above full: 2000), us. In 3D mode the stick is
    /// signed about mid-stick, full reverse at 1000 ([`ThrottleMap::stick_3d`]).
    pub fn stick(&self, f: f64) -> u16 {
        if self.profile.three_d {
            return self.stick_3d(f);
        }
        let p = &self.profile;
        let s = if f.is_finite() {
            (f / (4.0 * self.full_thrust_n)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let output = f64::from(p.min_command) + 1000.0 * s;
        let t = ((output - p.out_low()) / (f64::from(p.max_throttle) - p.out_low())).clamp(0.0, 1.0);
        let mc = f64::from(p.min_check);
        (mc + t * (2000.0 - mc)).round().clamp(1000.0, 2000.0) as u16
    }

    /// 3D mode (module docs): every motor at `s = f / (4 f_full)` of full thrust, forward
    /// for `f > 0` and reversed for `f < 0`, through the motor deadband; 0 or NaN: mid-stick
    /// (zero throttle, the motors keep their direction; "throttle low" for arming).
    fn stick_3d(&self, f: f64) -> u16 {
        if !f.is_finite() || f == 0.0 {
            return MID_RC as u16;
        }
        let s = (f.abs() / (4.0 * self.full_thrust_n)).min(1.0);
        let d = f64::from(self.profile.deadband_3d_us);
        let dt = f64::from(THROTTLE_DEADBAND_3D_US);
        // |out - 1500| = 500 s, above the motor deadband d
        let t = ((500.0 * s - d) / (500.0 - d)).clamp(0.0, 1.0);
        let offset = dt + t * (500.0 - dt);
        let rc = if f > 0.0 { MID_RC + offset } else { MID_RC - offset };
        // the band's edges belong to their direction (the firmware's `>=` and `<=`)
        rc.round().clamp(1000.0, 2000.0) as u16
    }

    /// The stick of no thrust, us: `min_check`'s side of the idle (1000), or mid-stick
    /// in 3D mode. What a disarmed or arming vehicle gets.
    pub fn idle_stick(&self) -> u16 {
        if self.profile.three_d {
            MID_RC as u16
        } else {
            1000
        }
    }

    /// The collective thrust of a throttle stick (the forward map, N; in 3D mode signed,
    /// 0 inside the mid-stick band).
    pub fn thrust(&self, rc: u16) -> f64 {
        let p = &self.profile;
        if p.three_d {
            let x = f64::from(rc) - MID_RC;
            let dt = f64::from(THROTTLE_DEADBAND_3D_US);
            if x.abs() < dt {
                return 0.0;
            }
            let t = ((x.abs() - dt) / (500.0 - dt)).clamp(0.0, 1.0);
            let d = f64::from(p.deadband_3d_us);
            let s = (d + t * (500.0 - d)) / 500.0;
            return x.signum() * 4.0 * self.full_thrust_n * s;
        }
        let mc = f64::from(p.min_check);
        let t = ((f64::from(rc) - mc) / (2000.0 - mc)).clamp(0.0, 1.0);
        let output = p.out_low() + t * (f64::from(p.max_throttle) - p.out_low());
        4.0 * self.full_thrust_n * ((output - f64::from(p.min_command)) / 1000.0).clamp(0.0, 1.0)
    }
}

/// The four sticks, us: roll, pitch, yaw, throttle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Sticks {
    /// Roll (right positive above 1500).
    pub roll: u16,
    /// Pitch (nose down above 1500).
    pub pitch: u16,
    /// Yaw (clockwise above 1500).
    pub yaw: u16,
    /// Throttle.
    pub throttle: u16,
}

impl Sticks {
    /// Centred sticks, throttle low (`1000`): what a disarmed or arming vehicle gets
    /// without 3D mode ([`StickMap::idle`] for either).
    pub const IDLE: Sticks = Sticks {
        roll: 1500,
        pitch: 1500,
        yaw: 1500,
        throttle: 1000,
    };

    /// The RC channels in Betaflight's default order `AETR1234`: roll, pitch, throttle,
    /// yaw, AUX1 (the arm switch: 1800 armed, 1000 not), AUX2 (1500: ANGLE, whose range
    /// covers the whole stick), the rest centred.
    pub fn channels(&self, arm: bool) -> [u16; crate::sitl::RC_CHANNELS] {
        let mut c = [1500u16; crate::sitl::RC_CHANNELS];
        c[0] = self.roll;
        c[1] = self.pitch;
        c[2] = self.throttle;
        c[3] = self.yaw;
        c[4] = if arm { 1800 } else { 1000 };
        c
    }
}

/// Attitude commands to sticks for one [`FirmwareProfile`].
#[derive(Clone, Debug, PartialEq)]
pub struct StickMap {
    profile: FirmwareProfile,
    throttle: ThrottleMap,
}

fn stick(x: f64) -> u16 {
    (MID_RC + 500.0 * x.clamp(-1.0, 1.0)).round() as u16
}

fn wrap_pi(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    a - t * ((a + std::f64::consts::PI) / t).floor()
}

impl StickMap {
    /// A map for `profile` and motors of `full_thrust_n` at full output (N).
    pub fn new(profile: &FirmwareProfile, full_thrust_n: f64) -> Result<Self, WireError> {
        profile
            .validate()
            .map_err(|(_, why)| WireError::Msp(format!("firmware profile: {why}")))?;
        Ok(Self {
            profile: profile.clone(),
            throttle: ThrottleMap::new(profile, full_thrust_n)?,
        })
    }

    /// The throttle map.
    pub fn throttle(&self) -> &ThrottleMap {
        &self.throttle
    }

    /// Centred sticks at the throttle of no thrust ([`ThrottleMap::idle_stick`]): what a
    /// disarmed or arming vehicle gets.
    pub fn idle(&self) -> Sticks {
        Sticks {
            throttle: self.throttle.idle_stick(),
            ..Sticks::IDLE
        }
    }

    /// The sticks for the attitude `q_d` (Eq. 1), the body rate `omega_d` (rad/s, its z
    /// component is the yaw-rate feed-forward) and the collective `f_total` (N), with the
    /// vehicle's current attitude `q` for the heading loop. Refuses non-finite input.
    pub fn sticks(&self, q_d: &Quat, omega_d: &Vec3, f_total: f64, q: &Quat) -> Result<Sticks, WireError> {
        let finite = q_d.is_finite() && q.is_finite() && omega_d.iter().all(|v| v.is_finite());
        if !(finite && f_total.is_finite()) {
            return Err(WireError::Field {
                what: "attitude command",
                field: "q_d/omega_d/f_total",
                value: f64::NAN,
                why: "must be finite",
            });
        }
        let (roll, pitch, yaw_d) = q_d.normalized().to_euler();
        let (_, _, yaw) = q.normalized().to_euler();
        let lim = f64::from(self.profile.angle_limit_deg);
        let r = omega_d.z + YAW_GAIN_PER_S * wrap_pi(yaw_d - yaw);
        let yaw_max = f64::from(self.profile.yaw_rate) * 10.0;
        Ok(Sticks {
            roll: stick(roll.to_degrees() / lim),
            pitch: stick(pitch.to_degrees() / lim),
            yaw: stick(-r.to_degrees() / yaw_max),
            throttle: self.throttle.stick(f_total),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The throttle path transcribed from the firmware (rc.c `rcLookupThrottle` is the
    /// identity with thr_mid 50 / expo 0; mixer.c; pwm_output.c; sitl.c): stick to
    /// the SITL motor output `s`.
    fn firmware_motor_output(p: &FirmwareProfile, rc: u16) -> f64 {
        let mc = f64::from(p.min_check);
        let tmp = (f64::from(rc).clamp(mc, 2000.0) - mc) * 1000.0 / (2000.0 - mc);
        let rc_command = 1000.0 + tmp;
        let t = ((rc_command - 1000.0) / 1000.0).clamp(0.0, 1.0);
        let low = f64::from(p.min_command) + f64::from(p.motor_idle) * 0.1;
        let out = low + (f64::from(p.max_throttle) - low) * t;
        (out - f64::from(p.min_command)) / 1000.0
    }

    /// The 3D throttle path transcribed from the firmware (rc.c: `rcCommand` is the
    /// stick; mixer.c `calculateThrottleAndCurrentMotorEndpoints`, not switched mode, and
    /// `applyMixToMotors` with no mix; pwm_output.c `analogInitEndpoints`; sitl.c's 3D
    /// scale): stick to the SITL motor output `s`, or None inside the mid-stick band
    /// (zero throttle in the last direction).
    fn firmware_motor_output_3d(p: &FirmwareProfile, rc: u16) -> Option<f64> {
        let rc = f64::from(rc).clamp(1000.0, 2000.0);
        let dt = f64::from(THROTTLE_DEADBAND_3D_US);
        let (band_low, band_high) = (1500.0 - dt, 1500.0 + dt);
        let d = f64::from(p.deadband_3d_us);
        let (db_low, db_high) = (1500.0 - d, 1500.0 + d);
        let out = if rc <= band_low {
            let t = (band_low - rc) / (band_low - 1000.0);
            db_low + (1000.0 - db_low) * t
        } else if rc >= band_high {
            let t = (rc - band_high) / (2000.0 - band_high);
            db_high + (2000.0 - db_high) * t
        } else {
            return None;
        };
        Some((out - 1500.0) / 500.0)
    }

    fn three_d() -> FirmwareProfile {
        FirmwareProfile {
            three_d: true,
            ..FirmwareProfile::default()
        }
    }

    #[test]
    fn three_d_mode_hovers_forward_and_pushes_down_reversed() {
        // GIVEN 3D mode and the reference's 3 N motors
        let p = three_d();
        let m = ThrottleMap::new(&p, 3.0).unwrap();
        // WHEN its weight is asked for: THEN every motor forward at 5.69 / 12 of full
        let s = firmware_motor_output_3d(&p, m.stick(0.58 * 9.81)).unwrap();
        assert!((s - 0.58 * 9.81 / 12.0).abs() < 0.0015, "s {s}");
        // AND a negative collective reverses every motor by as much
        let s = firmware_motor_output_3d(&p, m.stick(-4.0)).unwrap();
        assert!((s + 4.0 / 12.0).abs() < 0.0015, "s {s}");
        // AND no thrust (and NaN) is mid-stick: throttle low, the arming position
        assert_eq!(
            (m.stick(0.0), m.stick(f64::NAN), m.idle_stick()),
            (1500, 1500, 1500)
        );
        assert!(firmware_motor_output_3d(&p, 1500).is_none());
        // AND a collective too small to leave the motor deadband sits on its band edge
        assert_eq!(m.stick(0.1), 1550);
        assert_eq!(m.stick(-0.1), 1450);
        // AND without 3D mode the idle stick stays 1000
        let one_way = ThrottleMap::new(&FirmwareProfile::default(), 3.0).unwrap();
        assert_eq!(one_way.idle_stick(), 1000);
    }

    #[test]
    fn three_d_script_sets_the_deadbands_the_map_assumes() {
        // GIVEN 3D mode with a 25 us motor deadband; WHEN scripted
        let s = three_d().cli_script();
        // THEN 3D on, neutral 1500, the deadbands about it, not switched
        for want in [
            "feature 3D",
            "set 3d_neutral = 1500",
            "set 3d_deadband_low = 1475",
            "set 3d_deadband_high = 1525",
            "set 3d_deadband_throttle = 50",
            "set 3d_switched_mode = OFF",
        ] {
            assert!(s.iter().any(|l| l == want), "{want}");
        }
        // AND the one-way profile turns 3D off, with another marker
        let one_way = FirmwareProfile::default();
        assert!(one_way.cli_script().iter().any(|l| l == "feature -3D"));
        assert_ne!(one_way.marker(), three_d().marker());
        // AND a deadband beyond 100 us is refused, naming the field
        let wide = FirmwareProfile {
            deadband_3d_us: 150,
            ..three_d()
        };
        assert!(wide.validate().unwrap_err().0.ends_with("deadband_3d_us"));
    }

    #[test]
    fn hover_of_the_reference_vehicle() {
        // GIVEN the reference's vehicle: 0.58 kg, 3 N per motor, default settings
        let p = FirmwareProfile::default();
        let m = ThrottleMap::new(&p, 3.0).unwrap();
        // WHEN its weight is asked for
        let rc = m.stick(0.58 * 9.81);
        // THEN the stick observed in hover (1472, motor 0.475), within a count
        assert!((i32::from(rc) - 1472).abs() <= 1, "rc {rc}");
        assert!((firmware_motor_output(&p, rc) - 0.475).abs() < 0.002);
        // AND throttle low gives the idle output 0.055 observed when armed
        assert!((firmware_motor_output(&p, 1000) - 0.055).abs() < 1e-12);
    }

    proptest! {
        #[test]
        fn stick_inverts_the_firmware_path(f in 0.7f64..11.5) {
            // GIVEN a collective between the idle and full thrust of 3 N motors
            let p = FirmwareProfile::default();
            let m = ThrottleMap::new(&p, 3.0).unwrap();
            // WHEN mapped to a stick and run through the firmware's path
            let s = firmware_motor_output(&p, m.stick(f));
            // THEN every motor gives F / 4 within one stick count (0.001 of 12 N)
            prop_assert!((4.0 * 3.0 * s - f).abs() < 0.012, "f {} -> {}", f, 12.0 * s);
            prop_assert!((m.thrust(m.stick(f)) - f).abs() < 0.012);
        }

        #[test]
        fn three_d_stick_inverts_the_firmware_path(mag in 0.7f64..11.5, up in any::<bool>()) {
            // GIVEN a collective of either sign beyond the motor deadband (4 x 0.15 N)
            let f = if up { mag } else { -mag };
            let p = three_d();
            let m = ThrottleMap::new(&p, 3.0).unwrap();
            // WHEN mapped to a stick and run through the firmware's 3D path
            let s = firmware_motor_output_3d(&p, m.stick(f));
            // THEN every motor gives F / 4 with F's sign, within half a stick count
            // (475 us of output over 450 counts of stick: 0.0127 N of 12 N)
            let s = s.unwrap_or(f64::NAN);
            prop_assert!((12.0 * s - f).abs() < 0.015, "f {} -> {}", f, 12.0 * s);
            prop_assert!((m.thrust(m.stick(f)) - f).abs() < 0.015);
        }

        #[test]
        fn sticks_are_always_on_the_wire_range(
            r in -3.2f64..3.2, pi in -1.5f64..1.5, y in -3.2f64..3.2, wz in -50.0f64..50.0,
            f in -100.0f64..100.0
        ) {
            // GIVEN any attitude command; WHEN mapped; THEN every stick in [1000, 2000]
            let m = StickMap::new(&FirmwareProfile::default(), 3.0).unwrap();
            let s = m.sticks(&Quat::from_euler(r, pi, y), &Vec3::new(0.0, 0.0, wz), f, &Quat::IDENTITY).unwrap();
            for v in [s.roll, s.pitch, s.yaw, s.throttle] {
                prop_assert!((1000..=2000).contains(&v));
            }
        }
    }

    #[test]
    fn angles_and_yaw_follow_betaflight_signs() {
        let m = StickMap::new(&FirmwareProfile::default(), 3.0).unwrap();
        let z = Vec3::zeros();
        // GIVEN a 12 deg right roll: WHEN mapped; THEN roll stick 1500 + 500 * 12 / 60
        let s = m
            .sticks(
                &Quat::from_euler(12f64.to_radians(), 0.0, 0.0),
                &z,
                5.0,
                &Quat::IDENTITY,
            )
            .unwrap();
        assert_eq!((s.roll, s.pitch, s.yaw), (1600, 1500, 1500));
        // GIVEN 6 deg nose down (positive pitch about +y in FLU): pitch stick 1550
        let s = m
            .sticks(
                &Quat::from_euler(0.0, 6f64.to_radians(), 0.0),
                &z,
                5.0,
                &Quat::IDENTITY,
            )
            .unwrap();
        assert_eq!(s.pitch, 1550);
        // GIVEN a yaw rate of +20 deg/s (counter-clockwise): stick below mid (Betaflight's
        // positive yaw is clockwise), 20 / 200 of the range
        let s = m
            .sticks(
                &Quat::IDENTITY,
                &Vec3::new(0.0, 0.0, 20f64.to_radians()),
                5.0,
                &Quat::IDENTITY,
            )
            .unwrap();
        assert_eq!(s.yaw, 1450);
        // GIVEN a heading 0.1 rad left of the vehicle's: the heading loop asks a left turn
        let s = m.sticks(&Quat::from_yaw(0.1), &z, 5.0, &Quat::IDENTITY).unwrap();
        assert!(s.yaw < 1500);
        // AND a NaN is refused, never sent
        assert!(m.sticks(&Quat::IDENTITY, &z, f64::NAN, &Quat::IDENTITY).is_err());
    }

    #[test]
    fn channels_are_aetr_with_the_arm_switch_on_aux1() {
        // GIVEN sticks; WHEN laid out; THEN roll, pitch, throttle, yaw, AUX1, AUX2
        let s = Sticks {
            roll: 1400,
            pitch: 1450,
            yaw: 1550,
            throttle: 1200,
        };
        let c = s.channels(true);
        assert_eq!(&c[..6], &[1400, 1450, 1200, 1550, 1800, 1500]);
        assert_eq!(s.channels(false)[4], 1000);
    }

    #[test]
    fn cli_script_sets_what_the_maps_assume() {
        // GIVEN the default profile; WHEN scripted
        let p = FirmwareProfile::default();
        let s = p.cli_script();
        // THEN ARM on AUX1, ANGLE always, linear rates, and the marker last
        for want in [
            "aux 0 0 0 1700 2100 0 0",
            "aux 1 1 1 900 2100 0 0",
            "mixer QUADP",
            "set roll_expo = 0",
            "set angle_p_gain = 150",
            "set p_roll = 120",
            "set d_max_pitch = 60",
            "set p_yaw = 250",
        ] {
            assert!(s.iter().any(|l| l == want), "{want}");
        }
        assert!(
            s.iter().any(|l| l == "set roll_rc_rate = 67") && s.iter().any(|l| l == "set roll_srate = 67")
        );
        let marker = p.marker();
        assert_eq!(marker.len(), 10);
        assert!(marker.starts_with("AB"));
        // AND another profile has another marker
        let q = FirmwareProfile {
            angle_limit_deg: 45,
            ..p.clone()
        };
        assert_ne!(q.marker(), marker);
        assert!(FirmwareProfile {
            angle_limit_deg: 90,
            ..p
        }
        .validate()
        .is_err());
    }
}
