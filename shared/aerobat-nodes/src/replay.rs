//! Replay: a recording's inputs fed to a service's node, its outputs compared with the
//! recorded ones, bit for bit (in-process, no IPC; the same library code the service
//! processes run). The recorded stack config (`FILE.mcap.stack.toml`, written by
//! `aerobat fly`) builds the node exactly as the service was built.
//!
//! Inputs are fed in the order of the step protocol (crate docs), whatever order the
//! recorder wrote them in: for each stamp the planner's messages, then the motion-capture
//! frames, the attitude commands, and last the IMU samples and estimates, so the node
//! meets every input at the same point of its stream as the service did.

use crate::bridge::BridgeNode;
use crate::config::LoadedStack;
use crate::controller::ControllerNode;
use crate::estimator::EstimatorNode;
use crate::planner::PlannerNode;
use crate::NodeError;
use aerobat_messages::fields::Fields;
use aerobat_messages::*;

/// A service whose node can be replayed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Service {
    /// IMU + motion capture -> estimates.
    Estimator,
    /// Estimates + trajectory + plan status + mission requests -> attitude commands.
    Controller,
    /// Estimates + attitude commands -> motor commands.
    Bridge,
    /// Mission requests (and the start mission of the config) -> trajectories + status.
    Planner,
}

impl Service {
    /// Every replayable service.
    pub const ALL: [Service; 4] = [Service::Estimator, Service::Controller, Service::Bridge, Service::Planner];

    /// By name (`estimator`, `controller`, `bridge`, `planner`).
    pub fn parse(s: &str) -> Option<Service> {
        Self::ALL.into_iter().find(|v| v.name() == s)
    }

    /// The name.
    pub fn name(self) -> &'static str {
        match self {
            Service::Estimator => "estimator",
            Service::Controller => "controller",
            Service::Bridge => "bridge",
            Service::Planner => "planner",
        }
    }

    fn outputs(self) -> Vec<&'static str> {
        match self {
            Service::Estimator => vec![StateEstimate::TOPIC.service],
            Service::Controller => vec![AttitudeCommand::TOPIC.service],
            Service::Bridge => vec![MotorCommand::TOPIC.service],
            Service::Planner => vec![Trajectory::TOPIC.service, PlanStatus::TOPIC.service],
        }
    }
}

/// The first output that differs from the recording.
#[derive(Clone, Debug, PartialEq)]
pub struct Divergence {
    /// Topic.
    pub topic: &'static str,
    /// Index of the message on that topic (0 = first), and its header sequence number.
    pub index: usize,
    /// The recorded message's header sequence number.
    pub seq: u64,
    /// The recorded message's stamp, ns.
    pub stamp_ns: u64,
    /// The field (with element index), e.g. `pos[2]`.
    pub field: String,
    /// The recorded value (decoded), or `missing`.
    pub recorded: String,
    /// The replayed value, or `missing`.
    pub replayed: String,
}

impl std::fmt::Display for Divergence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} message {} (seq {}, stamp {} ns): `{}` recorded {} replayed {}",
            self.topic, self.index, self.seq, self.stamp_ns, self.field, self.recorded, self.replayed
        )
    }
}

/// What one service's replay found.
#[derive(Clone, Debug, PartialEq)]
pub struct Report {
    /// The service.
    pub service: Service,
    /// Outputs compared (equal up to the divergence, if any).
    pub compared: usize,
    /// The first difference, if any.
    pub divergence: Option<Divergence>,
    /// Inputs the node refused (the service would have logged and counted them).
    pub refused: usize,
}

/// One recorded message: topic and payload bytes (without the CDR header).
#[derive(Clone, Copy, Debug)]
pub struct Recorded<'a> {
    /// Topic (service name).
    pub topic: &'a str,
    /// Payload bytes.
    pub bytes: &'a [u8],
}

fn decode<T: BusMessage>(b: &[u8]) -> Option<T> {
    (b.len() == size_of::<T>()).then(|| {
        // SAFETY: the length matches, every bit pattern of these plain-data types is a
        // value (BusMessage contract), and read_unaligned copes with any alignment.
        unsafe { core::ptr::read_unaligned(b.as_ptr().cast::<T>()) }
    })
}

fn stamp_of(b: &[u8]) -> u64 {
    b.get(..8).map_or(0, |s| u64::from_le_bytes(s.try_into().unwrap_or([0; 8])))
}

fn seq_of(b: &[u8]) -> u64 {
    b.get(8..16).map_or(0, |s| u64::from_le_bytes(s.try_into().unwrap_or([0; 8])))
}

/// Feeding priority within one stamp (see the module docs).
fn priority(topic: &str) -> u8 {
    if topic == Trajectory::TOPIC.service || topic == PlanStatus::TOPIC.service || topic == MissionRequest::TOPIC.service {
        0
    } else if topic == MocapPose::TOPIC.service {
        1
    } else if topic == AttitudeCommand::TOPIC.service {
        2
    } else {
        3
    }
}

/// The field of `T` holding byte `off`, with the decoded values of both messages.
fn field_at<T: Fields>(off: usize, a: &[u8], b: &[u8]) -> (String, String, String) {
    for f in T::fields() {
        if off >= f.offset && off < f.offset + f.size {
            let elem = if f.ros_type.starts_with("float64") || f.ros_type.starts_with("uint64") { 8 } else { 1 };
            let i = (off - f.offset) / elem;
            let start = f.offset + i * elem;
            let name = if f.size > elem { format!("{}[{i}]", f.name) } else { f.name.to_string() };
            let show = |x: &[u8]| -> String {
                let s = &x[start..start + elem];
                if f.ros_type.starts_with("float64") {
                    format!("{:?}", f64::from_le_bytes(s.try_into().unwrap_or([0; 8])))
                } else if elem == 8 {
                    u64::from_le_bytes(s.try_into().unwrap_or([0; 8])).to_string()
                } else {
                    s[0].to_string()
                }
            };
            let name = if f.ros_type.starts_with("aerobat_msgs/") {
                format!("{} (byte {} of the nested {})", f.name, off - f.offset, f.ros_type)
            } else {
                name
            };
            return (name, show(a), show(b));
        }
    }
    (format!("byte {off}"), "?".into(), "?".into())
}

fn diff(topic: &'static str, index: usize, rec: Option<&[u8]>, mine: Option<&[u8]>) -> Option<Divergence> {
    let stamp_ns = rec.or(mine).map_or(0, stamp_of);
    let seq = rec.map_or(0, seq_of);
    match (rec, mine) {
        (Some(a), Some(b)) if a == b => None,
        (Some(a), Some(b)) if a.len() == b.len() => {
            let off = a.iter().zip(b).position(|(x, y)| x != y).unwrap_or(0);
            let (field, recorded, replayed) = match topic {
                t if t == StateEstimate::TOPIC.service => field_at::<StateEstimate>(off, a, b),
                t if t == AttitudeCommand::TOPIC.service => field_at::<AttitudeCommand>(off, a, b),
                t if t == MotorCommand::TOPIC.service => field_at::<MotorCommand>(off, a, b),
                t if t == PlanStatus::TOPIC.service => field_at::<PlanStatus>(off, a, b),
                t if t == Trajectory::TOPIC.service => field_at::<Trajectory>(off, a, b),
                _ => (format!("byte {off}"), "?".into(), "?".into()),
            };
            Some(Divergence { topic, index, seq, stamp_ns, field, recorded, replayed })
        }
        (a, b) => Some(Divergence {
            topic,
            index,
            seq,
            stamp_ns,
            field: "(whole message)".into(),
            recorded: a.map_or("missing".into(), |x| format!("{} bytes", x.len())),
            replayed: b.map_or("missing".into(), |x| format!("{} bytes", x.len())),
        }),
    }
}

/// Replays `service` on the recorded messages (in recorded order; see the module docs
/// for the feeding order) with the nodes built from `stack`.
pub fn replay(stack: &LoadedStack, recorded: &[Recorded<'_>], service: Service) -> Result<Report, NodeError> {
    let c = &stack.config;
    let v = &stack.vehicle;
    // inputs in protocol order: by stamp, then priority, then recorded order
    let inputs: Vec<&str> = match service {
        Service::Estimator => vec![Imu::TOPIC.service, MocapPose::TOPIC.service],
        Service::Controller => vec![
            StateEstimate::TOPIC.service,
            Trajectory::TOPIC.service,
            PlanStatus::TOPIC.service,
            MissionRequest::TOPIC.service,
        ],
        Service::Bridge => vec![StateEstimate::TOPIC.service, AttitudeCommand::TOPIC.service],
        Service::Planner => vec![MissionRequest::TOPIC.service],
    };
    let mut feed: Vec<(u64, u8, usize, &Recorded<'_>)> = recorded
        .iter()
        .enumerate()
        .filter(|(_, r)| inputs.contains(&r.topic))
        .map(|(i, r)| (stamp_of(r.bytes), priority(r.topic), i, r))
        .collect();
    feed.sort_by_key(|(s, p, i, _)| (*s, *p, *i));
    let mut out: Vec<(&'static str, Vec<u8>)> = Vec::new();
    let mut refused = 0;
    match service {
        Service::Estimator => {
            let mut n = EstimatorNode::new(&c.estimator, &c.sim)?;
            for (_, _, _, r) in &feed {
                if r.topic == MocapPose::TOPIC.service {
                    match decode::<MocapPose>(r.bytes) {
                        Some(m) if n.on_mocap(&m).is_ok() => {}
                        _ => refused += 1,
                    }
                } else if let Some(m) = decode::<Imu>(r.bytes) {
                    match n.on_imu(&m) {
                        Ok(e) => out.push((StateEstimate::TOPIC.service, as_bytes(&e).to_vec())),
                        Err(_) => refused += 1,
                    }
                } else {
                    refused += 1;
                }
            }
        }
        Service::Controller => {
            let mut n = ControllerNode::new(v, &c.controller, c.planner.plan_delay_s, stack.mission.is_some())?
                .with_realtime(c.stack.clock == crate::ClockMode::Realtime);
            for (_, _, _, r) in &feed {
                let ok = match r.topic {
                    t if t == Trajectory::TOPIC.service => decode::<Trajectory>(r.bytes).map(|m| n.on_trajectory(&m).is_ok()),
                    t if t == PlanStatus::TOPIC.service => decode::<PlanStatus>(r.bytes).map(|m| n.on_plan_status(&m).is_ok()),
                    t if t == MissionRequest::TOPIC.service => decode::<MissionRequest>(r.bytes).map(|m| n.on_mission_request(&m).is_ok()),
                    _ => decode::<StateEstimate>(r.bytes).map(|m| match n.on_estimate(&m) {
                        Ok(Some(a)) => {
                            out.push((AttitudeCommand::TOPIC.service, as_bytes(&a).to_vec()));
                            true
                        }
                        Ok(None) => true,
                        Err(_) => false,
                    }),
                };
                if ok != Some(true) {
                    refused += 1;
                }
            }
        }
        Service::Bridge => {
            let mut n = BridgeNode::new(v, &c.bridge, c.controller.period_ms)?;
            for (_, _, _, r) in &feed {
                if r.topic == AttitudeCommand::TOPIC.service {
                    match decode::<AttitudeCommand>(r.bytes) {
                        Some(m) if n.on_attitude_command(&m).is_ok() => {}
                        _ => refused += 1,
                    }
                } else if let Some(m) = decode::<StateEstimate>(r.bytes) {
                    let m = n.on_estimate(&m);
                    out.push((MotorCommand::TOPIC.service, as_bytes(&m).to_vec()));
                } else {
                    refused += 1;
                }
            }
        }
        Service::Planner => {
            let mut n = PlannerNode::new(v, &c.planner, c.stack.home, c.stack.home_yaw_deg)?;
            let mut answer = |req: &MissionRequest, out: &mut Vec<(&'static str, Vec<u8>)>| {
                let o = n.on_request(req);
                if let Some(t) = &o.trajectory {
                    out.push((Trajectory::TOPIC.service, as_bytes(&**t).to_vec()));
                }
                out.push((PlanStatus::TOPIC.service, as_bytes(&o.status).to_vec()));
            };
            if let Some(m) = &stack.mission {
                answer(&PlannerNode::initial_request(m)?, &mut out);
            }
            for (_, _, _, r) in &feed {
                match decode::<MissionRequest>(r.bytes) {
                    Some(m) => answer(&m, &mut out),
                    None => refused += 1,
                }
            }
        }
    }
    // compare per output topic, in order
    let mut compared = 0;
    for topic in service.outputs() {
        let rec: Vec<&[u8]> = recorded.iter().filter(|r| r.topic == topic).map(|r| r.bytes).collect();
        let mine: Vec<&[u8]> = out.iter().filter(|(t, _)| *t == topic).map(|(_, b)| b.as_slice()).collect();
        // a recording that ends mid-step may hold a few inputs whose outputs were not
        // recorded: compare what the recording has
        for k in 0..rec.len() {
            if let Some(d) = diff(topic, k, Some(rec[k]), mine.get(k).copied()) {
                return Ok(Report { service, compared, divergence: Some(d), refused });
            }
            compared += 1;
        }
    }
    Ok(Report { service, compared, divergence: None, refused })
}
