"""The ground side's watch of one key for the two-host test (tests/twohosts.rs): a
Zenoh client (`eclipse-zenoh`) subscribed to KEY that prints, for each sample, one JSON
line {"t": its arrival, CLOCK_MONOTONIC s, "stamp": the payload's header stamp, ns} until
DURATION_S has passed. Prints `ready` once subscribed.

usage: zenoh_watch.py ENDPOINT KEY DURATION_S
"""

import json
import struct
import sys
import time

import zenoh


def main():
    endpoint, key, duration = sys.argv[1], sys.argv[2], float(sys.argv[3])
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)

    def on_sample(sample):
        t = time.clock_gettime(time.CLOCK_MONOTONIC)
        raw = bytes(sample.payload.to_bytes())
        # the CDR encapsulation header, then the message header's stamp (uint64, LE)
        (stamp,) = struct.unpack_from("<Q", raw, 4)
        print(json.dumps({"t": t, "stamp": stamp}), flush=True)

    sub = session.declare_subscriber(key, on_sample)
    print("ready", flush=True)
    time.sleep(duration)
    del sub
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
