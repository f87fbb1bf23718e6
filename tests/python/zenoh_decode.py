"""An independent Zenoh subscriber for the gateway test (tests/gateway.rs).

Connects to the gateway with the `eclipse-zenoh` package (Zenoh's own Python binding),
subscribes to `aerobat/<vehicle>/<topic>` for each topic given, and decodes every payload
with `rosbags` (an independent CDR implementation) from the ROS 2 `.msg` schema text the
test hands over. Prints `ready` once subscribed, then one JSON line per decoded message
({"topic", "key", "encoding", "fields"}) until it has `count` of each topic, then exits 0.
Exit 1 with a message on stderr on a timeout or a payload rosbags cannot decode.

usage: zenoh_decode.py ENDPOINT VEHICLE SCHEMAS.json COUNT TIMEOUT_S
SCHEMAS.json: {"aerobat/estimate": {"name": "aerobat_msgs/msg/StateEstimate", "text": "..."}}
"""

import json
import queue
import sys
import time

import zenoh
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

SEPARATOR = "=" * 80


def register(store, name, text):
    """Registers the main type and every `MSG: pkg/Type` section of a .msg schema."""
    types = {}
    sections = text.split(SEPARATOR + "\n")
    types.update(get_types_from_msg(sections[0], name))
    for section in sections[1:]:
        first, _, rest = section.partition("\n")
        assert first.startswith("MSG: "), first
        pkg, typ = first[len("MSG: "):].strip().split("/")
        types.update(get_types_from_msg(rest, f"{pkg}/msg/{typ}"))
    store.register(types)


def plain(value):
    """A decoded rosbags message as JSON-able data."""
    if hasattr(value, "__dataclass_fields__"):
        return {k: plain(getattr(value, k)) for k in value.__dataclass_fields__ if k != "__msgtype__"}
    if hasattr(value, "tolist"):
        return value.tolist()
    return value


def main():
    endpoint, vehicle, schemas_path, count, timeout = sys.argv[1:6]
    count, timeout = int(count), float(timeout)
    with open(schemas_path) as f:
        schemas = json.load(f)
    store = get_typestore(Stores.EMPTY)
    for schema in schemas.values():
        register(store, schema["name"], schema["text"])
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    inbox = queue.Queue()
    subs = []
    for topic in schemas:
        key = f"aerobat/{vehicle}/{topic[len('aerobat/'):]}"
        subs.append(session.declare_subscriber(key, lambda s, t=topic: inbox.put((t, s))))
    print("ready", flush=True)
    got = {t: 0 for t in schemas}
    deadline = time.monotonic() + timeout
    while min(got.values()) < count:
        left = deadline - time.monotonic()
        if left <= 0:
            print(f"timeout: decoded {got}", file=sys.stderr)
            return 1
        try:
            topic, sample = inbox.get(timeout=left)
        except queue.Empty:
            continue
        raw = bytes(sample.payload.to_bytes())
        msg = store.deserialize_cdr(raw, schemas[topic]["name"])
        got[topic] += 1
        print(json.dumps({
            "topic": topic,
            "key": str(sample.key_expr),
            "encoding": str(sample.encoding),
            "fields": plain(msg),
        }), flush=True)
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
