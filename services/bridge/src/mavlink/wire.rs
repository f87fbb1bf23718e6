//! MAVLink messages out and in: SET_ATTITUDE_TARGET from a setpoint (frames, thrust map,
//! the last check before the wire), HEARTBEAT, COMMAND_LONG, PARAM_REQUEST_READ,
//! ODOMETRY from motion capture; telemetry in (ATTITUDE_QUATERNION, HIGHRES_IMU,
//! LOCAL_POSITION_NED) to `AutopilotState`; PX4's byte-wise integer parameters.

use crate::frames;
use aerobat_messages::{
    AutopilotState, MocapPose, AP_VALID_ATTITUDE, AP_VALID_IMU, AP_VALID_IMU_NEW, AP_VALID_POSITION,
    AP_VALID_RATES, AP_VALID_VELOCITY, QUAT_NORM_TOLERANCE,
};
use aerobat_nodes::autopilot::{AttitudeSetpoint, ThrustMap};
use aerobat_nodes::mavlink::AutopilotKind;
use mavlink::dialects::ardupilotmega::{
    AttitudeTargetTypemask, MavAutopilot, MavCmd, MavEstimatorType, MavFrame, MavMessage, MavModeFlag,
    MavParamType, MavState, MavType, COMMAND_LONG_DATA, HEARTBEAT_DATA, ODOMETRY_DATA,
    PARAM_REQUEST_READ_DATA, SET_ATTITUDE_TARGET_DATA,
};
use mavlink::types::CharArray;

/// Target ids of the autopilot.
#[derive(Clone, Copy, Debug)]
pub struct Target {
    /// System id.
    pub system: u8,
    /// Component id.
    pub component: u8,
}

/// Why a SET_ATTITUDE_TARGET was not sent (the rules of the issue: never on the wire).
pub fn check_attitude_target(m: &SET_ATTITUDE_TARGET_DATA, map: &ThrustMap) -> Result<(), &'static str> {
    let floats = [
        m.q[0],
        m.q[1],
        m.q[2],
        m.q[3],
        m.body_roll_rate,
        m.body_pitch_rate,
        m.body_yaw_rate,
        m.thrust,
        m.thrust_body[0],
        m.thrust_body[1],
        m.thrust_body[2],
    ];
    if floats.iter().any(|v| !v.is_finite()) {
        return Err("a non-finite field");
    }
    let n = m.q.iter().map(|v| (*v as f64) * (*v as f64)).sum::<f64>().sqrt();
    if (n - 1.0).abs() > QUAT_NORM_TOLERANCE {
        return Err("a non-unit quaternion");
    }
    let (lo, hi) = (map.normalised[0], map.normalised[map.normalised.len() - 1]);
    let t = m.thrust as f64;
    // f32 rounding of the map's own ends is inside
    if t < lo - 1e-6 || t > hi + 1e-6 {
        return Err("a thrust outside the map");
    }
    let bits = m.type_mask.bits();
    if bits & AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE.bits() != 0 {
        return Err("THROTTLE_IGNORE");
    }
    let rates = bits & 7;
    if rates != 0 && rates != 7 {
        return Err("mixed rate-ignore bits");
    }
    Ok(())
}

/// SET_ATTITUDE_TARGET for `sp`: attitude NED/FRD, body rates FRD, normalised thrust
/// from `map` (and `thrust_body = [0, 0, -thrust]`, not flagged: PX4 derives the same),
/// type mask 0 (attitude, rates and thrust all used).
pub fn attitude_target(
    sp: &AttitudeSetpoint,
    map: &ThrustMap,
    target: Target,
    time_boot_ms: u32,
) -> SET_ATTITUDE_TARGET_DATA {
    let q = frames::quat_to_ned_frd(sp.q);
    let w = frames::flu_to_frd(sp.omega);
    let u = map.normalise(sp.f_total);
    SET_ATTITUDE_TARGET_DATA {
        time_boot_ms,
        q: q.map(|v| v as f32),
        body_roll_rate: w[0] as f32,
        body_pitch_rate: w[1] as f32,
        body_yaw_rate: w[2] as f32,
        thrust: u as f32,
        target_system: target.system,
        target_component: target.component,
        type_mask: AttitudeTargetTypemask::empty(),
        thrust_body: [0.0, 0.0, -(u as f32)],
    }
}

/// Our HEARTBEAT: an onboard controller, not an autopilot.
pub fn heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// COMMAND_LONG `command` with `params` (1..7) to `target`; `confirmation` counts resends.
pub fn command_long(target: Target, command: MavCmd, params: [f32; 7], confirmation: u8) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: params[0],
        param2: params[1],
        param3: params[2],
        param4: params[3],
        param5: params[4],
        param6: params[5],
        param7: params[6],
        command,
        target_system: target.system,
        target_component: target.component,
        confirmation,
    })
}

/// PARAM_REQUEST_READ of `name` by id.
pub fn param_request(target: Target, name: &str) -> MavMessage {
    let mut id = [0u8; 16];
    let n = name.len().min(16);
    id[..n].copy_from_slice(&name.as_bytes()[..n]);
    MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: target.system,
        target_component: target.component,
        param_id: CharArray::new(id),
    })
}

/// A parameter's value as the autopilot means it: PX4 sends integer parameters
/// byte-wise in the float (the bits are the integer), ArduPilot casts them.
pub fn param_value(kind: AutopilotKind, value: f32, ty: MavParamType) -> f64 {
    let integer = matches!(
        ty,
        MavParamType::MAV_PARAM_TYPE_INT32
            | MavParamType::MAV_PARAM_TYPE_UINT32
            | MavParamType::MAV_PARAM_TYPE_INT16
            | MavParamType::MAV_PARAM_TYPE_UINT16
            | MavParamType::MAV_PARAM_TYPE_INT8
            | MavParamType::MAV_PARAM_TYPE_UINT8
    );
    if kind == AutopilotKind::Px4 && integer {
        value.to_bits() as i32 as f64
    } else {
        value as f64
    }
}

/// ODOMETRY (estimator MOCAP) from a motion-capture frame: position and attitude in
/// NED/FRD; velocity and rates not measured (zero with a huge variance: every field
/// finite).
pub fn odometry(pose: &MocapPose, time_usec: u64) -> Option<MavMessage> {
    let p = frames::enu_to_ned(pose.position);
    let q = frames::quat_to_ned_frd(pose.q);
    if !(p.iter().chain(q.iter()).all(|v| v.is_finite())) {
        return None;
    }
    let mut pose_cov = [0.0f32; 21];
    let mut vel_cov = [0.0f32; 21];
    // upper triangles, row-major: diagonal entries at 0, 6, 11, 15, 18, 20
    for (k, i) in [0usize, 6, 11, 15, 18, 20].into_iter().enumerate() {
        pose_cov[i] = if k < 3 { 1e-6 } else { 1e-4 };
        vel_cov[i] = 1e6;
    }
    Some(MavMessage::ODOMETRY(ODOMETRY_DATA {
        time_usec,
        x: p[0] as f32,
        y: p[1] as f32,
        z: p[2] as f32,
        q: q.map(|v| v as f32),
        vx: 0.0,
        vy: 0.0,
        vz: 0.0,
        rollspeed: 0.0,
        pitchspeed: 0.0,
        yawspeed: 0.0,
        pose_covariance: pose_cov,
        velocity_covariance: vel_cov,
        frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
        child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
        reset_counter: 0,
        estimator_type: MavEstimatorType::MAV_ESTIMATOR_TYPE_MOCAP,
        quality: 100,
    }))
}

/// Folds a telemetry message into `st` (Aerobat frames); true when it was telemetry.
pub fn fold_state(st: &mut AutopilotState, msg: &MavMessage) -> bool {
    let f3 = |a: f32, b: f32, c: f32| [a as f64, b as f64, c as f64];
    match msg {
        MavMessage::ATTITUDE_QUATERNION(a) => {
            let q = [a.q1 as f64, a.q2 as f64, a.q3 as f64, a.q4 as f64];
            let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
            if !(n.is_finite() && (n - 1.0).abs() <= QUAT_NORM_TOLERANCE) {
                return false;
            }
            let w = f3(a.rollspeed, a.pitchspeed, a.yawspeed);
            if !w.iter().all(|v| v.is_finite()) {
                return false;
            }
            st.q = frames::quat_from_ned_frd(q.map(|v| v / n));
            st.omega = frames::frd_to_flu(w);
            st.autopilot_time_us = a.time_boot_ms as u64 * 1000;
            st.valid |= AP_VALID_ATTITUDE | AP_VALID_RATES;
        }
        MavMessage::HIGHRES_IMU(m) => {
            let g = f3(m.xgyro, m.ygyro, m.zgyro);
            let a = f3(m.xacc, m.yacc, m.zacc);
            if !g.iter().chain(a.iter()).all(|v| v.is_finite()) {
                return false;
            }
            st.gyro = frames::frd_to_flu(g);
            st.accel = frames::frd_to_flu(a);
            st.autopilot_time_us = m.time_usec;
            // new until the state carrying it is published (the backend clears it)
            st.valid |= AP_VALID_IMU | AP_VALID_IMU_NEW;
        }
        MavMessage::LOCAL_POSITION_NED(m) => {
            let p = f3(m.x, m.y, m.z);
            let v = f3(m.vx, m.vy, m.vz);
            if !p.iter().chain(v.iter()).all(|x| x.is_finite()) {
                return false;
            }
            st.pos = frames::ned_to_enu(p);
            st.vel = frames::ned_to_enu(v);
            st.autopilot_time_us = m.time_boot_ms as u64 * 1000;
            st.valid |= AP_VALID_POSITION | AP_VALID_VELOCITY;
        }
        _ => return false,
    }
    true
}
