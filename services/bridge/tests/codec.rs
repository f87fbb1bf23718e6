//! Codec interop with pymavlink (an independent MAVLink implementation), both ways:
//! random SET_ATTITUDE_TARGET (with thrust_body), HEARTBEAT, COMMAND_LONG and
//! HIL_ACTUATOR_CONTROLS frames encoded by the `mavlink` crate as the bridge uses it decode
//! bit for bit in pymavlink, and pymavlink's frames decode bit for bit here and re-encode
//! to the same bytes.

use mavlink::dialects::ardupilotmega::*;
use mavlink::MavHeader;
use serde_json::Value;
use std::process::Command;

const PEER: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/codec_peer.py");
const N: usize = 250;

mod common;
use common::have_pymavlink;

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn f(&mut self) -> f32 {
        ((self.next() % 2_000_001) as f32 - 1e6) / 997.0
    }
    fn u8(&mut self) -> u8 {
        self.next() as u8
    }
}

fn encode(h: MavHeader, m: &MavMessage) -> Vec<u8> {
    let mut buf = [0u8; 300];
    let mut w = &mut buf[..];
    let n = mavlink::write_v2_msg(&mut w, h, m).unwrap();
    buf[..n].to_vec()
}

fn bits(v: f32) -> Value {
    Value::from(v.to_bits())
}

/// The fields pymavlink should decode, floats as bit patterns.
fn expected(m: &MavMessage) -> Vec<(&'static str, Value)> {
    match m {
        MavMessage::SET_ATTITUDE_TARGET(d) => vec![
            ("time_boot_ms", d.time_boot_ms.into()),
            ("target_system", d.target_system.into()),
            ("target_component", d.target_component.into()),
            ("type_mask", d.type_mask.bits().into()),
            ("q", d.q.iter().map(|v| bits(*v)).collect()),
            ("body_roll_rate", bits(d.body_roll_rate)),
            ("body_pitch_rate", bits(d.body_pitch_rate)),
            ("body_yaw_rate", bits(d.body_yaw_rate)),
            ("thrust", bits(d.thrust)),
            ("thrust_body", d.thrust_body.iter().map(|v| bits(*v)).collect()),
        ],
        MavMessage::HEARTBEAT(d) => vec![
            ("type", (d.mavtype as u32).into()),
            ("autopilot", (d.autopilot as u32).into()),
            ("base_mode", d.base_mode.bits().into()),
            ("custom_mode", d.custom_mode.into()),
            ("system_status", (d.system_status as u32).into()),
        ],
        MavMessage::COMMAND_LONG(d) => vec![
            ("target_system", d.target_system.into()),
            ("target_component", d.target_component.into()),
            ("command", (d.command as u32).into()),
            ("confirmation", d.confirmation.into()),
            ("param1", bits(d.param1)),
            ("param4", bits(d.param4)),
            ("param7", bits(d.param7)),
        ],
        MavMessage::HIL_ACTUATOR_CONTROLS(d) => vec![
            ("time_usec", d.time_usec.into()),
            ("controls", d.controls.iter().map(|v| bits(*v)).collect()),
            ("mode", d.mode.bits().into()),
            ("flags", d.flags.bits().into()),
        ],
        _ => vec![],
    }
}

fn random_message(r: &mut Rng, k: usize) -> MavMessage {
    let cmds = [
        MavCmd::MAV_CMD_DO_SET_MODE,
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        MavCmd::MAV_CMD_NAV_LAND,
    ];
    match k % 4 {
        0 => MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
            time_boot_ms: r.next() as u32,
            q: [r.f(), r.f(), r.f(), r.f()],
            body_roll_rate: r.f(),
            body_pitch_rate: r.f(),
            body_yaw_rate: r.f(),
            thrust: r.f(),
            target_system: r.u8(),
            target_component: r.u8(),
            type_mask: AttitudeTargetTypemask::from_bits_truncate(r.u8()),
            // some all-zero: MAVLink 2 truncates trailing zero bytes
            thrust_body: if k.is_multiple_of(8) {
                [0.0; 3]
            } else {
                [r.f(), r.f(), r.f()]
            },
        }),
        1 => MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: r.next() as u32,
            mavtype: [
                MavType::MAV_TYPE_QUADROTOR,
                MavType::MAV_TYPE_ONBOARD_CONTROLLER,
                MavType::MAV_TYPE_GCS,
            ][(r.next() % 3) as usize],
            autopilot: [
                MavAutopilot::MAV_AUTOPILOT_PX4,
                MavAutopilot::MAV_AUTOPILOT_INVALID,
            ][(r.next() % 2) as usize],
            base_mode: MavModeFlag::from_bits_truncate(r.u8()),
            system_status: [MavState::MAV_STATE_ACTIVE, MavState::MAV_STATE_STANDBY][(r.next() % 2) as usize],
            mavlink_version: 3,
        }),
        2 => MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: r.f(),
            param2: r.f(),
            param3: r.f(),
            param4: r.f(),
            param5: r.f(),
            param6: r.f(),
            param7: r.f(),
            command: cmds[(r.next() % 4) as usize],
            target_system: r.u8(),
            target_component: r.u8(),
            confirmation: r.u8(),
        }),
        _ => MavMessage::HIL_ACTUATOR_CONTROLS(HIL_ACTUATOR_CONTROLS_DATA {
            time_usec: r.next(),
            flags: HilActuatorControlsFlags::from_bits_truncate(r.next() & 1),
            controls: std::array::from_fn(|_| r.f()),
            mode: MavModeFlag::from_bits_truncate(r.u8()),
        }),
    }
}

#[test]
fn rust_frames_decode_bit_for_bit_in_pymavlink() {
    if !have_pymavlink() {
        return;
    }
    // GIVEN 4 x 250 random frames encoded by the bridge's codec
    let mut r = Rng(0x9E37_79B9_7F4A_7C15);
    let dir = tempfile::tempdir().unwrap();
    let mut lines = String::new();
    let mut sent = Vec::new();
    for k in 0..4 * N {
        let m = random_message(&mut r, k);
        let h = MavHeader {
            system_id: u32::from(r.u8().max(1)),
            component_id: r.u8(),
            sequence: r.u8(),
        };
        lines.push_str(&hex(&encode(h, &m)));
        lines.push('\n');
        sent.push((h, m));
    }
    let (inp, outp) = (dir.path().join("rust.hex"), dir.path().join("py.json"));
    std::fs::write(&inp, lines).unwrap();
    // WHEN pymavlink decodes them
    let st = Command::new("python3")
        .arg(PEER)
        .arg("decode")
        .arg(&inp)
        .arg(&outp)
        .status()
        .unwrap();
    assert!(st.success());
    let got: Vec<Value> = serde_json::from_str(&std::fs::read_to_string(&outp).unwrap()).unwrap();
    // THEN every field is the same, bit for bit, headers too
    assert_eq!(got.len(), sent.len());
    for (i, ((h, m), g)) in sent.iter().zip(&got).enumerate() {
        assert_ne!(g["type"], "BAD", "frame {i} refused by pymavlink: {g}");
        assert_eq!(
            (g["sys"].as_u64(), g["comp"].as_u64(), g["seq"].as_u64()),
            (
                Some(h.system_id as u64),
                Some(h.component_id as u64),
                Some(h.sequence as u64)
            ),
            "frame {i}"
        );
        for (name, want) in expected(m) {
            assert_eq!(g[name], want, "frame {i} ({}) field {name}", g["type"]);
        }
    }
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

#[test]
fn pymavlink_frames_decode_bit_for_bit_here_and_reencode_to_the_same_bytes() {
    if !have_pymavlink() {
        return;
    }
    // GIVEN 4 x 250 random frames encoded by pymavlink
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("py.json");
    let st = Command::new("python3")
        .arg(PEER)
        .args(["encode", &N.to_string(), "7"])
        .arg(&out)
        .status()
        .unwrap();
    assert!(st.success());
    let frames: Vec<Value> = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(frames.len(), 4 * N);
    for (i, f) in frames.iter().enumerate() {
        let bytes: Vec<u8> = (0..f["hex"].as_str().unwrap().len() / 2)
            .map(|k| u8::from_str_radix(&f["hex"].as_str().unwrap()[2 * k..2 * k + 2], 16).unwrap())
            .collect();
        // WHEN the bridge's codec decodes each
        let mut reader = mavlink::MavlinkReader::new(&bytes[..]);
        let (h, m) = reader
            .read_any_message::<MavMessage>()
            .unwrap_or_else(|e| panic!("frame {i}: {e:?} {f}"));
        // THEN every field pymavlink encoded is there, bit for bit
        assert_eq!(
            (h.system_id as u64, h.component_id as u64, h.sequence as u64),
            (
                f["sys"].as_u64().unwrap(),
                f["comp"].as_u64().unwrap(),
                f["seq"].as_u64().unwrap()
            )
        );
        for (name, want) in expected(&m) {
            assert_eq!(f[name], want, "frame {i} ({}) field {name}", f["type"]);
        }
        // AND encoding it again gives pymavlink's bytes
        assert_eq!(
            hex(&encode(h, &m)),
            f["hex"].as_str().unwrap(),
            "frame {i} re-encoded"
        );
    }
}
