//! `sim.hil = "betaflight"`: the sim as the physics of Betaflight SITL.
//!
//! Each 1 ms tick of the wall clock: take the newest `servo_packet` the firmware sent to
//! UDP 9002 (the firmware answers at most one state packet with one motor packet and
//! skips some, so the last one is held), turn its outputs into per-motor thrust commands
//! (`aerobat_betaflight::sitl`: Betaflight's motor order, fraction of `f_max`), step the
//! plant through the vehicle's actuator model, publish truth, motion capture and IMU as
//! in every mode (the recording holds the flight), publish the firmware's outputs as the
//! step's `aerobat/motor_command`, and send the `fdm_packet` of the new state to UDP
//! 9003: the seeded IMU sample (gyro, specific force), the true attitude (Betaflight SITL
//! takes the simulator's attitude; its own AHRS is off), ISA pressure. The firmware is
//! not lock-step: its clock is the wall clock, so the sim runs in real time here.
//!
//! State packets go only while the bridge reports the firmware's init over
//! (`aerobat/autopilot/status` past `AP_STEP_CONNECTED`: it answered MSP). SITL's UDP
//! threads run before its init: state packets that early left it without motor outputs
//! and with a boot-grace flag that never cleared (observed, at a start and at the restart
//! after the CLI's `save`).

use crate::Shell;
use aerobat_betaflight::sitl::{self, FdmPacket, ServoPacket};
use aerobat_bus::Control;
use aerobat_bus::{Bus, Publisher, Subscriber};
use aerobat_math::Vec3;
use aerobat_messages::{AutopilotStatus, MotorCommand, AP_STEP_CONNECTED, AP_STEP_DISCONNECTED};
use aerobat_runtime::{serve_clocked, RuntimeError};
use std::net::{Ipv4Addr, SocketAddr, UdpSocket};

/// The firmware's address (SITL sends to and listens on loopback).
const FIRMWARE: Ipv4Addr = Ipv4Addr::LOCALHOST;

/// The UDP side of the firmware link.
pub(crate) struct Link {
    motors: UdpSocket,
    state: UdpSocket,
    to: SocketAddr,
    /// The newest motor outputs, packet order.
    last: Option<ServoPacket>,
    /// Motor packets received / refused.
    received: u64,
    refused: u64,
    motor_seq: u64,
    /// The bridge reports the firmware's init over (`aerobat/autopilot/status` past
    /// `AP_STEP_CONNECTED`: it answered MSP).
    firmware_up: bool,
}

impl Link {
    /// Binds UDP 9002 (motor outputs in) and a socket for the state packets out.
    pub(crate) fn open() -> Result<Self, RuntimeError> {
        let bind = |port: u16| {
            UdpSocket::bind((FIRMWARE, port)).map_err(|e| {
                RuntimeError::Other(format!(
                    "sim.hil = \"betaflight\": cannot bind UDP {FIRMWARE}:{port} for the firmware's \
                     motor outputs: {e} (another simulator or firmware instance in this network namespace?)"
                ))
            })
        };
        let motors = bind(sitl::PORT_MOTORS)?;
        motors
            .set_nonblocking(true)
            .map_err(|e| RuntimeError::Other(format!("UDP {}: {e}", sitl::PORT_MOTORS)))?;
        let state = UdpSocket::bind((FIRMWARE, 0))
            .map_err(|e| RuntimeError::Other(format!("UDP socket for the state packets: {e}")))?;
        Ok(Self {
            motors,
            state,
            to: SocketAddr::from((FIRMWARE, sitl::PORT_STATE)),
            last: None,
            received: 0,
            refused: 0,
            motor_seq: 0,
            firmware_up: false,
        })
    }

    /// Reads every motor packet queued; keeps the newest valid one. True when one came.
    fn drain(&mut self) -> bool {
        let mut buf = [0u8; 64];
        let mut got = false;
        loop {
            match self.motors.recv(&mut buf) {
                Ok(n) => match ServoPacket::decode(&buf[..n]) {
                    Ok(p) => {
                        self.last = Some(p);
                        self.received += 1;
                        got = true;
                    }
                    Err(e) => {
                        self.refused += 1;
                        if self.refused.is_power_of_two() {
                            tracing::warn!("firmware motor packet refused ({} so far): {e}", self.refused);
                        }
                    }
                },
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return got,
                Err(e) => {
                    tracing::warn!("UDP {}: {e}", sitl::PORT_MOTORS);
                    return got;
                }
            }
        }
    }
}

impl Shell<'_> {
    /// The motor command of the firmware's newest outputs (before any: idle, disarmed).
    fn firmware_command(&self, link: &mut Link, reversible: bool) -> MotorCommand {
        let speeds = link.last.map(|p| p.aerobat_order());
        self.hil_command(speeds, reversible, &mut link.motor_seq)
    }

    /// Sends the state of the current step (its IMU sample and the true attitude).
    fn send_state(&mut self, link: &Link) {
        let o = self.node.outputs();
        let s = self.node.plant_state();
        let pkt = FdmPacket::from_state(
            &s.q,
            &Vec3::from(o.imu.gyro),
            &Vec3::from(o.imu.accel),
            &s.vel,
            &s.pos,
        );
        match pkt {
            Ok(p) => {
                if let Err(e) = link.state.send_to(&p.encode(), link.to) {
                    self.health.error();
                    self.warn(format_args!("state packet to {}: {e}", link.to));
                }
            }
            Err(e) => {
                self.health.error();
                self.warn(format_args!("state packet not sent: {e}"));
            }
        }
    }

    /// The wall-clock loop of hardware in the loop (module docs); as
    /// [`Shell::realtime`], a late tick makes up at most 5 steps.
    pub(crate) fn betaflight(
        &mut self,
        bus: &Bus,
        link: &mut Link,
        motors: &Publisher<MotorCommand>,
        status: &Subscriber<AutopilotStatus>,
    ) -> Result<(), RuntimeError> {
        aerobat_runtime::tight_timer_slack();
        let reversible = self.node.config().hil_reversible;
        let mut periods = aerobat_runtime::PeriodHistogram::new();
        let t0 = aerobat_runtime::monotonic_ns();
        let mut done = 1u64;
        let mut silent_steps = 0u64;
        self.publish();
        let served = serve_clocked(bus, self, Shell::health, |s| {
            aerobat_runtime::sleep_until_ns(t0 + done * aerobat_nodes::STEP_NS);
            periods.tick();
            let _ = status.drain(|s| {
                let up = !matches!(s.step, AP_STEP_DISCONNECTED | AP_STEP_CONNECTED);
                if up != link.firmware_up {
                    tracing::info!(
                        up,
                        "firmware {}",
                        if up {
                            "up: streaming state"
                        } else {
                            "down: state paused"
                        }
                    );
                }
                link.firmware_up = up;
            });
            if link.drain() {
                s.health.received(s.node.time_ns());
                silent_steps = 0;
                s.commands_missing(false);
            } else {
                silent_steps += 1;
                if silent_steps >= s.timeout.as_millis() as u64 {
                    s.commands_missing(true);
                }
            }
            let due = (aerobat_runtime::monotonic_ns() - t0) / aerobat_nodes::STEP_NS + 1;
            let behind = due.saturating_sub(done);
            for _ in 0..behind.min(5) {
                let cmd = s.firmware_command(link, reversible);
                s.step(Some(&cmd));
                let r = motors.publish(&cmd);
                s.sent(r);
                s.publish();
                if link.firmware_up {
                    s.send_state(link);
                }
            }
            done = if behind > 5 { due } else { done + behind.min(5) };
            Ok(Control::Continue)
        });
        tracing::info!(
            received = link.received,
            refused = link.refused,
            "1 kHz tick period: {}",
            periods.report()
        );
        served
    }
}
