//! Zenoh key expressions of the gateway: `aerobat/<vehicle>/<topic>` for a bus topic
//! (its service name without the leading `aerobat/`), `aerobat/<vehicle>/cmd/<command>`
//! for a remote command. Pure: the gateway and the remote command line both use it.

/// The first chunk of every key.
pub const ROOT: &str = "aerobat";

/// The remote mission command (query payload: CDR of a `MissionRequest`; reply: CDR of
/// the planner's `PlanStatus`, or an error reply with the reason in UTF-8).
pub const CMD_MISSION: &str = "mission";

/// The operator's commands, each on its own key so that access control can tell them
/// apart (query payload: CDR of a `VehicleCommand` whose `command` is the key's; reply as
/// for [`CMD_MISSION`]), indexed by `COMMAND_*` code: `land`, `hold`, `disarm`.
pub const CMD_VEHICLE: [(u8, &str); 3] = [
    (aerobat_messages::COMMAND_LAND, "land"),
    (aerobat_messages::COMMAND_HOLD, "hold"),
    (aerobat_messages::COMMAND_DISARM, "disarm"),
];

/// The key name of command code `command` (`COMMAND_*`), if it is one.
pub fn command_name(command: u8) -> Option<&'static str> {
    CMD_VEHICLE.iter().find(|(c, _)| *c == command).map(|(_, n)| *n)
}

/// The key of bus topic `service` (e.g. `"aerobat/estimate"`) for `vehicle`:
/// `aerobat/<vehicle>/estimate`.
pub fn topic_key(vehicle: &str, service: &str) -> String {
    let rest = service.strip_prefix("aerobat/").unwrap_or(service);
    format!("{ROOT}/{vehicle}/{rest}")
}

/// The key of command `cmd` for `vehicle`: `aerobat/<vehicle>/cmd/<cmd>`.
pub fn command_key(vehicle: &str, cmd: &str) -> String {
    format!("{ROOT}/{vehicle}/cmd/{cmd}")
}

/// The vehicle and bus topic (its service name) of a topic key, if it is one.
pub fn parse_topic_key(key: &str) -> Option<(&str, &'static aerobat_messages::Topic)> {
    let rest = key.strip_prefix(ROOT)?.strip_prefix('/')?;
    let (vehicle, topic) = rest.split_once('/')?;
    let t = aerobat_messages::TOPICS
        .iter()
        .find(|t| t.service.strip_prefix("aerobat/") == Some(topic))?;
    Some((vehicle, t))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_topic_key_parses_back_to_its_vehicle_and_topic() {
        // GIVEN every topic of the table and two vehicle names
        for vehicle in ["v1", "lab-quad_2"] {
            for t in aerobat_messages::TOPICS {
                // WHEN its key is made and parsed
                let key = topic_key(vehicle, t.service);
                // THEN the key has three or more chunks under the root, none empty, and it
                // parses back to the same vehicle and topic
                assert!(key.starts_with("aerobat/") && !key.contains("//"), "{key}");
                let (v, back) = parse_topic_key(&key).unwrap();
                assert_eq!((v, back.service), (vehicle, t.service));
            }
        }
    }

    #[test]
    fn command_keys_are_not_topic_keys() {
        // GIVEN the mission command's key; THEN no topic parses from it
        let key = command_key("v1", CMD_MISSION);
        assert_eq!(key, "aerobat/v1/cmd/mission");
        assert!(parse_topic_key(&key).is_none());
        // AND each operator's command has a key of its own, named as the message names it
        for (code, name) in CMD_VEHICLE {
            let c = aerobat_messages::VehicleCommand::new(Default::default(), 1, code, false);
            assert_eq!(c.name(), name);
            assert!(parse_topic_key(&command_key("v1", name)).is_none());
        }
        assert_eq!(command_name(9), None);
    }
}
