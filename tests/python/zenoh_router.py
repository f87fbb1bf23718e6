"""A Zenoh router for the two-host test (tests/twohosts.rs): Zenoh's own Python binding
(`eclipse-zenoh`) opened in router mode on the endpoints given, nothing else. Prints
`ready` once listening and runs until its stdin closes (the test ends it).

usage: zenoh_router.py ENDPOINT...
"""

import json
import sys

import zenoh


def main():
    conf = zenoh.Config()
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("listen/endpoints", json.dumps(sys.argv[1:]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    print("ready", flush=True)
    sys.stdin.read()
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
