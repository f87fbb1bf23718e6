//! An independent decoder reads the payload bytes with the table's schemas: every field
//! of every topic gets a distinct value, written at the offset Rust gives it, and
//! Python's `mcap-ros2-support` (a ROS 2 `.msg` + CDR decoder that knows nothing of this
//! crate) must decode `CDR_HEADER + payload` to the same value for the same field path.
//! Skipped when python3 or the package is missing, except under CI (`CI` set), where
//! `.ci/run` installs it.

use aerobat_messages::*;
use std::fmt::Write as _;
use std::process::Command;

/// A field's element type and array length from its ROS type text.
fn split(ros: &str) -> (&str, Option<usize>) {
    match ros.find('[') {
        Some(i) => (&ros[..i], ros[i + 1..ros.len() - 1].parse().ok()),
        None => (ros, None),
    }
}

fn nested(ros: &str) -> (Vec<Field>, usize) {
    match ros {
        "aerobat_msgs/Header" => (Header::fields(), core::mem::size_of::<Header>()),
        "aerobat_msgs/TrajectorySegment" => (
            TrajectorySegment::fields(),
            core::mem::size_of::<TrajectorySegment>(),
        ),
        "aerobat_msgs/MissionWaypoint" => {
            (MissionWaypoint::fields(), core::mem::size_of::<MissionWaypoint>())
        }
        other => panic!("unknown nested type {other}"),
    }
}

fn prim_size(t: &str) -> usize {
    match t {
        "float64" | "uint64" => 8,
        "uint32" => 4,
        "uint8" | "int8" => 1,
        other => panic!("unexpected primitive {other}"),
    }
}

/// Every primitive of the struct, depth first: (path, type, absolute offset).
fn flatten(fields: &[Field], base: usize, prefix: &str, out: &mut Vec<(String, String, usize)>) {
    for f in fields {
        let (elem, count) = split(&f.ros_type);
        let name = format!("{prefix}{}", f.name);
        if elem.contains('/') {
            let (sub, size) = nested(elem);
            match count {
                Some(n) => {
                    for i in 0..n {
                        flatten(&sub, base + f.offset + i * size, &format!("{name}[{i}]."), out)
                    }
                }
                None => flatten(&sub, base + f.offset, &format!("{name}."), out),
            }
        } else {
            let sz = prim_size(elem);
            match count {
                Some(n) => {
                    for i in 0..n {
                        out.push((format!("{name}[{i}]"), elem.to_string(), base + f.offset + i * sz));
                    }
                }
                None => out.push((name, elem.to_string(), base + f.offset)),
            }
        }
    }
}

/// Payload bytes with a distinct value in every primitive, and the expected lines.
fn sample<T: BusMessage + Fields>(out: &mut String) {
    let topic = T::TOPIC;
    let mut bytes = vec![0u8; core::mem::size_of::<T>()];
    let mut prims = vec![];
    flatten(&T::fields(), 0, "", &mut prims);
    writeln!(out, "TOPIC\t{}", topic.schema_name).unwrap();
    writeln!(out, "SCHEMA\t{}", hex(topic.schema.as_bytes())).unwrap();
    let mut fields = String::new();
    for (k, (path, ty, off)) in prims.iter().enumerate() {
        let value = match ty.as_str() {
            "float64" => {
                let v = k as f64 + 0.25;
                bytes[*off..off + 8].copy_from_slice(&v.to_le_bytes());
                format!("{v:?}")
            }
            "uint64" => {
                let v = 1_000_000_007u64 * (k as u64 + 1);
                bytes[*off..off + 8].copy_from_slice(&v.to_le_bytes());
                v.to_string()
            }
            "uint32" => {
                let v = 70_000u32 + k as u32;
                bytes[*off..off + 4].copy_from_slice(&v.to_le_bytes());
                v.to_string()
            }
            "uint8" => {
                let v = (k % 250) as u8 + 1;
                bytes[*off] = v;
                v.to_string()
            }
            "int8" => {
                let v = (k % 100) as i8 - 50;
                bytes[*off] = v as u8;
                v.to_string()
            }
            other => panic!("{other}"),
        };
        writeln!(fields, "F\t{path}\t{value}").unwrap();
    }
    let mut data = CDR_HEADER.to_vec();
    data.extend_from_slice(&bytes);
    writeln!(out, "DATA\t{}", hex(&data)).unwrap();
    out.push_str(&fields);
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

const CHECK: &str = r#"
import sys
from mcap_ros2._dynamic import generate_dynamic

def flat(v, path, out):
    if hasattr(v, "__slots__"):
        for k in v.__slots__:
            flat(getattr(v, k), f"{path}.{k}" if path else k, out)
    elif isinstance(v, (list, tuple, bytes, bytearray)):
        for i, x in enumerate(v):
            flat(x, f"{path}[{i}]", out)
    else:
        out.append((path, repr(v) if isinstance(v, float) else str(v)))

topics, cur = [], None
for line in open(sys.argv[1]):
    kind, rest = line.rstrip("\n").split("\t", 1)
    if kind == "TOPIC":
        cur = {"name": rest, "fields": []}
        topics.append(cur)
    elif kind == "SCHEMA":
        cur["schema"] = bytes.fromhex(rest).decode()
    elif kind == "DATA":
        cur["data"] = bytes.fromhex(rest)
    else:
        path, value = rest.split("\t")
        cur["fields"].append((path, value))

bad = 0
for t in topics:
    msg = generate_dynamic(t["name"], t["schema"])[t["name"]](t["data"])
    got = []
    flat(msg, "", got)
    if got != t["fields"]:
        bad += 1
        for i, (g, e) in enumerate(zip(got, t["fields"])):
            if g != e:
                print(f"{t['name']}: field {i}: decoded {g}, expected {e}")
                break
        if len(got) != len(t["fields"]):
            print(f"{t['name']}: decoded {len(got)} fields, expected {len(t['fields'])}")
    else:
        print(f"{t['name']}: {len(got)} fields ok")
sys.exit(1 if bad else 0)
"#;

#[test]
fn mcap_ros2_support_decodes_every_field_of_every_topic() {
    let have = Command::new("python3")
        .args(["-c", "import mcap_ros2._dynamic"])
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    if !have {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must have python3 with mcap-ros2-support"
        );
        eprintln!("skipped: python3 with mcap-ros2-support is not installed");
        return;
    }
    let mut text = String::new();
    sample::<Imu>(&mut text);
    sample::<MocapPose>(&mut text);
    sample::<SimTruth>(&mut text);
    sample::<StateEstimate>(&mut text);
    sample::<Trajectory>(&mut text);
    sample::<MissionRequest>(&mut text);
    sample::<PlanStatus>(&mut text);
    sample::<AttitudeCommand>(&mut text);
    sample::<MotorCommand>(&mut text);
    sample::<ServiceHealth>(&mut text);
    sample::<AutopilotStatus>(&mut text);
    sample::<AutopilotState>(&mut text);
    sample::<VehicleCommand>(&mut text);
    let path = std::env::temp_dir().join(format!("aerobat-msgs-decode-{}.txt", std::process::id()));
    std::fs::write(&path, text).unwrap();
    let out = Command::new("python3")
        .args(["-c", CHECK])
        .arg(&path)
        .output()
        .unwrap();
    let _ = std::fs::remove_file(&path);
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(
        out.status.success(),
        "the independent decoder disagrees:\n{stdout}"
    );
    assert_eq!(
        stdout.lines().filter(|l| l.ends_with("fields ok")).count(),
        TOPICS.len()
    );
}
