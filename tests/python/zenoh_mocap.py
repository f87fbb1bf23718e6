"""A lab's motion-capture computer on Zenoh, for the network motion-capture test
(tests/netmocap.rs).

Subscribes to the simulator's true state the gateway puts on `aerobat/<vehicle>/sim/truth`
(decoded with `rosbags`, an independent CDR implementation, from the ROS 2 schema text the
test hands over) and publishes each as a motion-capture pose on `aerobat/<vehicle>/mocap`
(encoded with `rosbags`), as a mocap computer whose clock runs `OFFSET_MS` ahead of the
stack's would: `measured_ns` is the frame's time on that clock, and the pose goes out
`LATENCY_MS` after the truth came in, stamped (`header.stamp_ns`) with that clock's time
of sending. The stack's time is followed as the least-delayed truth stamp against this
process's monotonic clock. Prints `ready` once subscribed, then after `DURATION_S` prints
one JSON line {"sent": N} and exits 0 (exit 1 when no truth came).

usage: zenoh_mocap.py ENDPOINT VEHICLE SCHEMAS.json OFFSET_MS LATENCY_MS DURATION_S
SCHEMAS.json: {"aerobat/sim/truth": {...}, "aerobat/mocap": {...}} (name, text)
"""

import heapq
import json
import sys
import threading
import time

import numpy as np
import zenoh
from rosbags.typesys import Stores, get_typestore

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from zenoh_decode import register  # noqa: E402


def main():
    endpoint, vehicle, schemas_path, offset_ms, latency_ms, duration = sys.argv[1:7]
    offset_ns = int(float(offset_ms) * 1e6)
    latency_s = float(latency_ms) * 1e-3
    duration = float(duration)
    with open(schemas_path) as f:
        schemas = json.load(f)
    store = get_typestore(Stores.EMPTY)
    for schema in schemas.values():
        register(store, schema["name"], schema["text"])
    truth_name = schemas["aerobat/sim/truth"]["name"]
    pose_name = schemas["aerobat/mocap"]["name"]
    Pose = store.types[pose_name]
    Header = store.types["aerobat_msgs/msg/Header"]

    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    pub = session.declare_publisher(f"aerobat/{vehicle}/mocap")
    lock = threading.Lock()
    due = []  # (send time, monotonic s; counter; measured_ns on the mocap clock, truth)
    state = {"offset": None, "n": 0, "sent": 0}

    def on_truth(sample):
        now = time.monotonic_ns()
        t = store.deserialize_cdr(bytes(sample.payload.to_bytes()), truth_name)
        stamp = t.header.stamp_ns
        with lock:
            # the stack's clock minus ours, least delayed
            o = stamp - now
            state["offset"] = o if state["offset"] is None else max(state["offset"], o)
            state["n"] += 1
            heapq.heappush(due, (now * 1e-9 + latency_s, state["n"], stamp + offset_ns, t))

    sub = session.declare_subscriber(f"aerobat/{vehicle}/sim/truth", on_truth)
    print("ready", flush=True)
    end = time.monotonic() + duration
    seq = 0
    while time.monotonic() < end:
        with lock:
            ready = []
            while due and due[0][0] <= time.monotonic():
                ready.append(heapq.heappop(due))
            offset = state["offset"]
        for _, _, measured_ns, t in ready:
            sent_ns = time.monotonic_ns() + offset + offset_ns
            pose = Pose(
                header=Header(stamp_ns=sent_ns, seq=seq),
                measured_ns=measured_ns,
                position=np.array(t.pos, dtype=np.float64),
                q=np.array(t.q, dtype=np.float64),
            )
            pub.put(bytes(store.serialize_cdr(pose, pose_name)))
            seq += 1
        time.sleep(0.0005)
    del sub
    session.close()
    print(json.dumps({"sent": seq}), flush=True)
    return 0 if seq > 0 else 1


if __name__ == "__main__":
    sys.exit(main())
