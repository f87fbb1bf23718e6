//! `sim.hil = "ardupilot"`: the sim as the physics of ArduPilot SITL (`--model
//! JSON:127.0.0.1`), through its JSON interface ([`crate::ardupilot_json`]).
//!
//! Lock-step with the firmware: SITL sends one servo packet per physics frame to UDP
//! `sim.ardupilot_port` and blocks until the reply. For each packet whose `frame_count`
//! is the next one (or a skip forwards), the sim maps its first four outputs to
//! per-motor thrust (ArduCopter quad-plus order, [`PwmMap`], the vehicle's actuator
//! model), advances the physics time by `1 / frame_rate` and takes the 1 ms steps that
//! fit into it ([`PhysicsClock`]: one per packet at 1000 Hz), publishing truth, motion capture,
//! IMU and the firmware's outputs as `aerobat/motor_command` at each (the recording
//! holds the flight as in every mode), and replies with the state line of the new step:
//! its seeded IMU sample and the true pose and velocity, stamped with the physics time. Time is the packets' count,
//! never the wall clock, so the same packets give the same flight at any SITL
//! `--speedup`. A repeated count gets the last reply again without a step; a count going
//! back and a malformed packet are counted and ignored (never a panic).

use crate::ardupilot_json::{self as json, Frame, JsonState, PhysicsClock, PwmMap, Sequencer, ServoPacket};
use crate::Shell;
use aerobat_bus::Control;
use aerobat_bus::{Bus, Publisher};
use aerobat_messages::MotorCommand;
use aerobat_runtime::{serve_clocked, RuntimeError};
use std::net::{Ipv4Addr, SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

/// How long one receive waits before the loop checks for termination and publishes its
/// health (well inside the supervisor's 50 ms heartbeat deadline while SITL pauses).
const POLL: Duration = Duration::from_millis(10);

/// The UDP side of the JSON interface.
pub(crate) struct Link {
    sock: UdpSocket,
    seq: Sequencer,
    map: PwmMap,
    /// The last reply and where it went (re-sent on a repeated count).
    last: Option<(String, SocketAddr)>,
    motor_seq: u64,
    clock: PhysicsClock,
}

impl Link {
    /// Binds `127.0.0.1:port` (SITL sends to the physics' address and port).
    pub(crate) fn open(port: u16, reversible: bool) -> Result<Self, RuntimeError> {
        let sock = UdpSocket::bind((Ipv4Addr::LOCALHOST, port)).map_err(|e| {
            RuntimeError::Other(format!(
                "sim.hil = \"ardupilot\": cannot bind UDP 127.0.0.1:{port} (sim.ardupilot_port) for \
                 the firmware's servo packets: {e} (another simulator or SITL physics on it?)"
            ))
        })?;
        sock.set_read_timeout(Some(POLL))
            .map_err(|e| RuntimeError::Other(format!("UDP {port}: {e}")))?;
        Ok(Self {
            sock,
            seq: Sequencer::default(),
            map: PwmMap {
                reversible,
                ..PwmMap::default()
            },
            last: None,
            motor_seq: 0,
            clock: PhysicsClock::default(),
        })
    }

    fn send(&mut self, line: String, to: SocketAddr) -> std::io::Result<()> {
        let r = self.sock.send_to(line.as_bytes(), to).map(|_| ());
        self.last = Some((line, to));
        r
    }
}

impl Shell<'_> {
    /// The motor command of a packet's outputs, stamped at the current step (SITL
    /// drives the outputs at MOT_PWM_MIN while disarmed: no thrust, disarmed).
    fn json_command(&self, link: &mut Link, p: &ServoPacket) -> MotorCommand {
        let fractions = json::aerobat_motor_order(&p.pwm).map(|x| link.map.fraction(x));
        self.hil_command(Some(fractions), link.map.reversible, &mut link.motor_seq)
    }

    /// The state line of the current step (its IMU sample, the true pose) at physics
    /// time `t_s`.
    fn json_state(&mut self, t_s: f64) -> Result<String, json::StateError> {
        let o = self.node.outputs();
        let t = &o.truth;
        JsonState::from_aerobat(t_s, t.q, o.imu.gyro, o.imu.accel, t.pos, t.vel).map(|s| s.to_line())
    }

    /// One datagram from the firmware.
    fn json_packet(&mut self, link: &mut Link, motors: &Publisher<MotorCommand>, b: &[u8], from: SocketAddr) {
        let p = match ServoPacket::decode(b) {
            Ok(p) => p,
            Err(e) => {
                link.seq.malformed();
                self.health.rejected();
                let n = link.seq.counts.malformed;
                if n.is_power_of_two() {
                    tracing::warn!("firmware servo packet refused ({n} so far): {e}");
                }
                return;
            }
        };
        match link.seq.classify(p.frame_count) {
            Frame::Back => {
                let n = link.seq.counts.back;
                if n.is_power_of_two() {
                    tracing::warn!(
                        frame_count = p.frame_count,
                        "servo packet older than the last one ignored ({n} so far; a restarted SITL?)"
                    );
                }
            }
            Frame::Repeat => {
                if let Some((line, to)) = link.last.clone() {
                    if let Err(e) = link.sock.send_to(line.as_bytes(), to) {
                        self.warn(format_args!("state line to {to}: {e}"));
                    }
                }
            }
            Frame::Step => {
                self.health.received(self.node.time_ns());
                self.commands_missing(false);
                let steps = link.clock.advance(p.frame_rate, self.node.step_index());
                for _ in 0..steps {
                    let cmd = self.json_command(link, &p);
                    self.step(Some(&cmd));
                    let r = motors.publish(&cmd);
                    self.sent(r);
                    self.publish();
                }
                match self.json_state(link.clock.t_s) {
                    Ok(line) => {
                        if let Err(e) = link.send(line, from) {
                            self.health.error();
                            self.warn(format_args!("state line to {from}: {e}"));
                        }
                    }
                    Err(e) => {
                        self.health.error();
                        self.warn(format_args!("{e}"));
                    }
                }
            }
        }
    }

    /// Serves the firmware until termination (module docs).
    pub(crate) fn ardupilot(
        &mut self,
        bus: &Bus,
        link: &mut Link,
        motors: &Publisher<MotorCommand>,
    ) -> Result<(), RuntimeError> {
        let mut buf = [0u8; 256];
        let mut last_packet = Instant::now();
        self.publish();
        let served = serve_clocked(bus, self, Shell::health, |s| {
            match link.sock.recv_from(&mut buf) {
                Ok((n, from)) => {
                    last_packet = Instant::now();
                    s.json_packet(link, motors, &buf[..n], from);
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) =>
                {
                    // the firmware pauses (boot, waiting for its MAVLink link): no step;
                    // the health heartbeat still goes (serve_clocked, after the turn)
                    if link.seq.counts.stepped > 0 && last_packet.elapsed() >= s.timeout {
                        s.commands_missing(true);
                    }
                }
                Err(e) => {
                    s.health.error();
                    s.warn(format_args!("UDP servo packets: {e}"));
                    std::thread::sleep(POLL);
                }
            }
            Ok(Control::Continue)
        });
        let c = link.seq.counts;
        tracing::info!(
            stepped = c.stepped,
            repeated = c.repeated,
            back = c.back,
            skipped = c.skipped,
            malformed = c.malformed,
            "ArduPilot JSON link"
        );
        served
    }
}
