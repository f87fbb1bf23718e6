//! `sim.hil = "px4"`: the sim as the physics of PX4 SITL, through PX4's simulator
//! MAVLink interface ([`crate::px4_hil`]).
//!
//! The sim listens on TCP `sim.px4_port` and serves one PX4 at a time (a restarted PX4
//! connects again; the world goes on from where it was). Lock-step with the firmware:
//! each frame sends the `HIL_SENSOR` of the current step (and `HIL_GPS` every 100 ms),
//! waits up to [`REPLY_TIMEOUT`] of the wall clock for the `HIL_ACTUATOR_CONTROLS`
//! carrying that sensor's time, then takes [`px4_hil::SENSOR_STEPS`] 1 ms steps with the
//! newest outputs PX4 sent (held when it sent none), publishing truth, motion capture,
//! IMU and the firmware's outputs as `aerobat/motor_command` at each step, as in every
//! mode. PX4's clock is the sensors' stamps, so its time follows the physics, never the
//! wall clock; the timeout only keeps the physics going where PX4 does not answer (its
//! first packets; OFFBOARD without a setpoint stream). A frame PX4 cannot decode and an
//! actuator message out of range are counted and ignored (never a panic, never a NaN
//! into the plant); the counts are logged at stop.

use crate::px4_hil::{self as hil, Actuators, Lockstep};
use crate::Shell;
use aerobat_bus::Control;
use aerobat_bus::{Bus, Publisher};
use aerobat_messages::MotorCommand;
use aerobat_runtime::{serve_clocked, RuntimeError};
use mavlink::dialects::ardupilotmega::{
    GpsFixType, HilSensorUpdatedFlags, MavMessage, HIL_GPS_DATA, HIL_SENSOR_DATA,
};
use mavlink::{MAVLinkMessageRaw, MavHeader, MavlinkVersion, Message};
use std::io::ErrorKind;
use std::net::{Ipv4Addr, TcpListener, TcpStream};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

/// How long a frame waits for PX4's answer (wall clock) before going on with the held
/// outputs; well inside the supervisor's 50 ms heartbeat deadline.
pub const REPLY_TIMEOUT: Duration = Duration::from_millis(20);
/// How long an accept waits before the loop checks for termination.
const POLL: Duration = Duration::from_millis(10);
/// MAVLink ids of the physics (PX4's simulator ignores them; gazebo's are these).
const HEADER: MavHeader = MavHeader {
    system_id: 1,
    component_id: 51,
    sequence: 0,
};

/// What the reader thread hands the sim loop.
enum FromPx4 {
    Actuators(Actuators),
    Refused(String),
}

/// The TCP side of the simulator interface.
pub(crate) struct Link {
    listener: TcpListener,
    reversible: bool,
    motor_seq: u64,
    lockstep: Lockstep,
    /// The newest outputs PX4 sent (`None`: none yet: idle, disarmed).
    held: Option<Actuators>,
    sequence: u8,
}

impl Link {
    /// Listens on `127.0.0.1:port` (PX4 connects to the simulator's address and port).
    pub(crate) fn open(port: u16, reversible: bool) -> Result<Self, RuntimeError> {
        let listener = TcpListener::bind((Ipv4Addr::LOCALHOST, port)).map_err(|e| {
            RuntimeError::Other(format!(
                "sim.hil = \"px4\": cannot listen on TCP 127.0.0.1:{port} (sim.px4_port) for PX4 \
                 SITL: {e} (another simulator on it?)"
            ))
        })?;
        listener
            .set_nonblocking(true)
            .map_err(|e| RuntimeError::Other(format!("TCP {port}: {e}")))?;
        Ok(Self {
            listener,
            reversible,
            motor_seq: 0,
            lockstep: Lockstep::default(),
            held: None,
            sequence: 0,
        })
    }

    fn write(&mut self, stream: &mut TcpStream, msg: &MavMessage) -> std::io::Result<()> {
        let header = MavHeader {
            sequence: self.sequence,
            ..HEADER
        };
        self.sequence = self.sequence.wrapping_add(1);
        mavlink::write_v2_msg(stream, header, msg)
            .map(|_| ())
            .map_err(|e| std::io::Error::other(e.to_string()))
    }
}

/// The stream as PX4 wrote it, counting the bytes read: the bytes outside valid frames
/// (garbage, bad CRC) are the difference, which the crate's reader skips silently.
struct Counted {
    stream: TcpStream,
    read: u64,
}

impl std::io::Read for Counted {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.stream.read(buf)?;
        self.read += n as u64;
        Ok(n)
    }
}

/// The length of a frame on the wire, bytes.
fn frame_len(raw: &MAVLinkMessageRaw) -> u64 {
    match raw {
        MAVLinkMessageRaw::V1(m) => m.raw_bytes().len() as u64,
        MAVLinkMessageRaw::V2(m) => m.raw_bytes().len() as u64,
    }
}

/// Reads PX4's messages until the connection ends; hands actuator messages over. Returns
/// the bytes read outside valid frames.
fn reader(stream: TcpStream, reversible: bool, tx: mpsc::Sender<FromPx4>) -> u64 {
    let mut r = mavlink::MavlinkReader::new(Counted { stream, read: 0 });
    let mut framed = 0u64;
    loop {
        let raw = match r.read_any_raw_message::<MavMessage>() {
            Ok(raw) => raw,
            Err(mavlink::error::MessageReadError::Io(e)) if e.kind() != ErrorKind::InvalidData => break,
            Err(_) => continue,
        };
        framed += frame_len(&raw);
        let version = match raw {
            MAVLinkMessageRaw::V1(_) => MavlinkVersion::V1,
            MAVLinkMessageRaw::V2(_) => MavlinkVersion::V2,
        };
        let item = match MavMessage::parse(version, raw.message_id(), raw.payload()) {
            Ok(MavMessage::HIL_ACTUATOR_CONTROLS(d)) => {
                match Actuators::decode(d.time_usec, &d.controls, d.mode.bits(), reversible) {
                    Ok(a) => FromPx4::Actuators(a),
                    Err(e) => FromPx4::Refused(e.to_string()),
                }
            }
            Ok(_) => continue,
            Err(e) => FromPx4::Refused(format!("undecodable MAVLink message {}: {e}", raw.message_id())),
        };
        if tx.send(item).is_err() {
            break;
        }
    }
    r.into_inner().read.saturating_sub(framed)
}

impl Shell<'_> {
    /// The sensor (and, on the GPS grid, GPS) messages of the current step.
    fn px4_sensors(&mut self, link: &mut Link, stream: &mut TcpStream) -> Result<u64, String> {
        let (k, now) = (self.node.step_index(), self.node.time_ns());
        let o = self.node.outputs();
        let (t, imu) = (o.truth, o.imu);
        let s = hil::sensor(now, imu.gyro, imu.accel, t.q, t.pos[2]).map_err(|e| e.to_string())?;
        let msg = MavMessage::HIL_SENSOR(HIL_SENSOR_DATA {
            time_usec: s.time_usec,
            xacc: s.accel[0],
            yacc: s.accel[1],
            zacc: s.accel[2],
            xgyro: s.gyro[0],
            ygyro: s.gyro[1],
            zgyro: s.gyro[2],
            xmag: s.mag[0],
            ymag: s.mag[1],
            zmag: s.mag[2],
            abs_pressure: s.abs_pressure,
            diff_pressure: 0.0,
            pressure_alt: s.pressure_alt,
            temperature: s.temperature,
            fields_updated: HilSensorUpdatedFlags::from_bits_truncate(hil::ALL_FIELDS),
            id: 0,
        });
        link.write(stream, &msg).map_err(|e| format!("HIL_SENSOR: {e}"))?;
        if k % hil::GPS_STEPS == 0 {
            let g = hil::gps(now, t.pos, t.vel).map_err(|e| e.to_string())?;
            let msg = MavMessage::HIL_GPS(HIL_GPS_DATA {
                time_usec: g.time_usec,
                lat: g.lat,
                lon: g.lon,
                alt: g.alt,
                eph: 30,
                epv: 40,
                vel: g.vel,
                vn: g.vel_ned[0],
                ve: g.vel_ned[1],
                vd: g.vel_ned[2],
                cog: g.cog,
                fix_type: GpsFixType::GPS_FIX_TYPE_3D_FIX as u8,
                satellites_visible: 12,
                id: 0,
                yaw: 0,
            });
            link.write(stream, &msg).map_err(|e| format!("HIL_GPS: {e}"))?;
        }
        Ok(s.time_usec)
    }

    /// Waits for the answer to the sensor message just sent; `false` when PX4 is gone.
    fn px4_wait(&mut self, link: &mut Link, rx: &Receiver<FromPx4>) -> bool {
        let deadline = Instant::now() + REPLY_TIMEOUT;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match rx.recv_timeout(left) {
                Ok(FromPx4::Actuators(a)) => {
                    link.held = Some(a);
                    if link.lockstep.answer(&a) {
                        return true;
                    }
                }
                Ok(FromPx4::Refused(why)) => {
                    link.lockstep.counts.refused += 1;
                    self.health.rejected();
                    let n = link.lockstep.counts.refused;
                    if n.is_power_of_two() {
                        tracing::warn!("PX4 message refused ({n} so far): {why}");
                    }
                }
                Err(RecvTimeoutError::Timeout) => {
                    link.lockstep.timed_out();
                    return true;
                }
                Err(RecvTimeoutError::Disconnected) => return false,
            }
        }
    }

    /// One connection: frames until PX4 disconnects or termination.
    fn px4_session(
        &mut self,
        bus: &Bus,
        link: &mut Link,
        motors: &Publisher<MotorCommand>,
        mut stream: TcpStream,
    ) {
        let _ = stream.set_nodelay(true);
        let _ = stream.set_nonblocking(false);
        let (tx, rx) = mpsc::channel();
        let reading = match stream.try_clone() {
            Ok(s) => s,
            Err(e) => {
                self.warn(format_args!("PX4 connection: {e}"));
                return;
            }
        };
        let reversible = link.reversible;
        let thread = std::thread::spawn(move || reader(reading, reversible, tx));
        while !bus.termination_requested() {
            match self.px4_sensors(link, &mut stream) {
                Ok(t) => link.lockstep.sent(t),
                Err(e) => {
                    self.health.error();
                    self.warn(format_args!("to PX4: {e}"));
                    break;
                }
            }
            if !self.px4_wait(link, &rx) {
                break;
            }
            self.health.received(self.node.time_ns());
            for _ in 0..hil::SENSOR_STEPS {
                let fractions = link.held.filter(|a| a.armed).map(|a| a.fractions);
                let cmd = self.hil_command(fractions, link.reversible, &mut link.motor_seq);
                self.step(Some(&cmd));
                let r = motors.publish(&cmd);
                self.sent(r);
                self.publish();
            }
            // a session is one turn of serve_clocked: its heartbeat goes from here
            self.health.maybe_publish();
        }
        let _ = stream.shutdown(std::net::Shutdown::Both);
        let discarded = thread.join().unwrap_or(0);
        if discarded > 0 {
            self.health.rejected();
            tracing::warn!(
                bytes = discarded,
                "PX4 sent bytes outside valid MAVLink frames: ignored"
            );
        }
        link.lockstep.counts.discarded_bytes += discarded;
    }

    /// Serves PX4 until termination (module docs).
    pub(crate) fn px4(
        &mut self,
        bus: &Bus,
        link: &mut Link,
        motors: &Publisher<MotorCommand>,
    ) -> Result<(), RuntimeError> {
        self.publish();
        let served = serve_clocked(bus, self, Shell::health, |s| {
            match link.listener.accept() {
                Ok((stream, from)) => {
                    tracing::info!(%from, step = s.node.step_index(), "PX4 connected");
                    s.px4_session(bus, link, motors, stream);
                    tracing::info!(step = s.node.step_index(), "PX4 disconnected: the world holds");
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => {
                    std::thread::sleep(POLL);
                }
                Err(e) => {
                    s.health.error();
                    s.warn(format_args!("TCP accept: {e}"));
                    std::thread::sleep(POLL);
                }
            }
            Ok(Control::Continue)
        });
        let c = link.lockstep.counts;
        tracing::info!(
            sensors = c.sensors,
            answered = c.answered,
            late = c.late,
            timeouts = c.timeouts,
            refused = c.refused,
            discarded_bytes = c.discarded_bytes,
            "PX4 simulator link"
        );
        served
    }
}
