#!/usr/bin/env python3
"""Codec interop peer (pymavlink): `decode IN OUT` decodes the Rust-encoded frames of IN
(one hex frame per line) and writes each message's fields as JSON (floats as their f32
bit patterns, so equality is bit for bit); `encode N SEED OUT` writes N random frames of
each type encoded by pymavlink, with their fields, for the Rust side to decode."""
import json
import os
import random
import struct
import sys

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402


def bits(v):
    return struct.unpack("<I", struct.pack("<f", v))[0]


def fields(msg):
    out = {"type": msg.get_type(), "sys": msg.get_srcSystem(), "comp": msg.get_srcComponent(), "seq": msg.get_seq()}
    for name in msg.get_fieldnames():
        v = getattr(msg, name)
        ty = msg.fieldtypes[msg.get_fieldnames().index(name)]
        if ty == "float":
            v = [bits(x) for x in v] if isinstance(v, (list, tuple)) else bits(v)
        out[name] = v
    if out["type"] == "SET_ATTITUDE_TARGET":
        # thrust_body: the extension pymavlink 2.4.50's definitions lack, from the raw payload
        buf = bytes(msg.get_msgbuf())
        payload = (buf[10:10 + buf[1]] + bytes(51))[:51]
        out["thrust_body"] = [bits(x) for x in struct.unpack("<3f", payload[39:51])]
    return out


def decode(inp, outp):
    m = mav.MAVLink(None)
    m.robust_parsing = True
    res = []
    for line in open(inp):
        frame = bytes.fromhex(line.strip())
        msgs = m.parse_buffer(frame) or []
        if len(msgs) != 1 or msgs[0].get_type() == "BAD_DATA":
            res.append({"type": "BAD", "hex": line.strip()})
        else:
            res.append(fields(msgs[0]))
    json.dump(res, open(outp, "w"))


def rf(r):
    return struct.unpack("<f", struct.pack("<f", r.uniform(-1e3, 1e3)))[0]


def encode(n, seed, outp):
    r = random.Random(seed)
    res = []
    for k in range(4 * n):
        m = mav.MAVLink(None, srcSystem=r.randint(1, 255), srcComponent=r.randint(0, 255))
        m.seq = r.randint(0, 255)
        kind = k % 4
        if kind == 0:
            msg = m.set_attitude_target_encode(r.getrandbits(32), r.randint(0, 255), r.randint(0, 255),
                                               r.getrandbits(8), [rf(r) for _ in range(4)], rf(r), rf(r), rf(r), rf(r))
        elif kind == 1:
            msg = m.heartbeat_encode(r.randint(0, 40), r.randint(0, 19), r.getrandbits(8), r.getrandbits(32),
                                     r.randint(0, 8))
        elif kind == 2:
            msg = m.command_long_encode(r.randint(0, 255), r.randint(0, 255), r.choice([176, 400, 511, 21]),
                                        r.randint(0, 255), *[rf(r) for _ in range(7)])
        else:
            msg = m.hil_actuator_controls_encode(r.getrandbits(64), [rf(r) for _ in range(16)], r.getrandbits(8), 1)
        frame = msg.pack(m)
        d = fields(msg)
        d["hex"] = frame.hex()
        res.append(d)
    json.dump(res, open(outp, "w"))


if __name__ == "__main__":
    if sys.argv[1] == "decode":
        decode(sys.argv[2], sys.argv[3])
    else:
        encode(int(sys.argv[2]), int(sys.argv[3]), sys.argv[4])
