#!/usr/bin/env python3
"""A MAVLink autopilot double on pymavlink (an independent MAVLink implementation) that
enforces the documented PX4 and ArduPilot offboard rules (see
shared/reference/autopilot-protocols.md, sections 1, 2, 11, 12):

PX4 (main 2026, mavlink_receiver.cpp:1624, offboardCheck.cpp:46, commander_params.c):
  * SET_ATTITUDE_TARGET counts as proof of life only for target 1/1 (or 0), a finite q of
    norm >= 0.001, and not THROTTLE_IGNORE without thrust_body;
  * OFFBOARD (DO_SET_MODE 1, 6) while armed without a live stream is TEMPORARILY_REJECTED
    (PX4#20371); a request is also recorded with how long the stream had run;
  * in OFFBOARD, no proof of life for COM_OF_LOSS_T -> COM_OBL_RC_ACT (4: AUTO.LAND);
  * HEARTBEAT custom_mode = main << 16 | sub << 24; integer parameters sent byte-wise.
ArduPilot Copter (GCS_MAVLink_Copter.cpp:953-1027, mode_guided.cpp):
  * SET_ATTITUDE_TARGET dropped outside guided modes; THROTTLE_IGNORE, |q| not unit within
    1e-3, mixed rate-ignore bits are refused;
  * GUID_TIMEOUT without a setpoint -> level attitude, climb rate 0 (stays in the mode);
  * HEARTBEAT custom_mode = mode number (GUIDED_NOGPS 20, LAND 9); float parameters cast.
Both: COMMAND_ACK for every COMMAND_LONG; SET_MESSAGE_INTERVAL streams ATTITUDE_QUATERNION,
HIGHRES_IMU and LOCAL_POSITION_NED. Every setpoint that breaks the "never on the wire"
rules (non-finite field, |q| off unit by > 1e-3, thrust outside [0, 1], THROTTLE_IGNORE,
mixed rate bits, thrust != -thrust_body[2]) is reported as a VIOLATION event.

Events go to stdout as JSON lines; the first line is {"event": "port", "port": N}.
Loopback only; ends after --duration seconds or when stdin closes. A line "blackout S" on
stdin drops every packet both ways for S seconds from then (event "blackout" with
`last_sent_mono`, CLOCK_MONOTONIC s of the last packet sent before it).

--arrivals FILE (for benches/mavlink.rs): every SET_ATTITUDE_TARGET's arrival, stamped by
the kernel when the datagram reached the socket (SO_TIMESTAMPNS, moved onto
CLOCK_MONOTONIC), with its q, body rates and thrust, one JSON line each, written at the end:
the double's own Python scheduling does not enter the stamps.
"""
import argparse
import json
import math
import os
import select
import socket
import struct
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

T0 = time.monotonic()
# Linux's SO_TIMESTAMPNS (= SCM_TIMESTAMPNS); Python's socket module does not name it
SO_TIMESTAMPNS = 35


def now():
    return time.monotonic() - T0


def event(ev, **kw):
    kw["event"] = ev
    kw["t"] = round(now(), 4)
    sys.stdout.write(json.dumps(kw) + "\n")
    sys.stdout.flush()


class Double:
    def __init__(self, a):
        self.a = a
        self.px4 = a.autopilot == "px4"
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", a.port))
        self.sock.setblocking(False)
        self.peer = None
        self.m = mav.MAVLink(None, srcSystem=1, srcComponent=1)
        self.m.robust_parsing = True
        self.armed = a.armed
        self.main, self.sub = (a.mode, 0) if self.px4 else (a.mode, 0)
        self.params = self.make_params()
        self.intervals = {}
        self.next_send = {}
        self.last_valid_sp = None  # time of the last counted setpoint
        self.stream_start = None
        self.failsafe = False
        self.counted = 0
        self.last_hb = -1.0
        self.blackout = (a.blackout_at, a.blackout_at + a.blackout_s) if a.blackout_s > 0 else None
        self.garbage_done = False
        self.rx_start = None
        self.rx_last = None
        self.last_sent_mono = None
        self.arrivals = [] if a.arrivals else None
        self.arrival_mono = None
        if a.arrivals:
            self.sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
            # CLOCK_REALTIME -> CLOCK_MONOTONIC, taken once (a 2-minute run: no drift that matters)
            self.rt_minus_mono = time.clock_gettime_ns(time.CLOCK_REALTIME) - time.monotonic_ns()

    def make_params(self):
        if self.px4:
            return {
                "COM_OF_LOSS_T": (self.a.loss_timeout, mav.MAV_PARAM_TYPE_REAL32),
                "COM_OBL_RC_ACT": (self.a.loss_action, mav.MAV_PARAM_TYPE_INT32),
            }
        return {
            "GUID_TIMEOUT": (self.a.loss_timeout, mav.MAV_PARAM_TYPE_REAL32),
            "GUID_OPTIONS": (self.a.guid_options, mav.MAV_PARAM_TYPE_INT16),
        }

    def in_blackout(self):
        return self.blackout is not None and self.blackout[0] <= now() < self.blackout[1]

    def send(self, msg):
        if self.peer is None or self.in_blackout():
            return
        self.sock.sendto(msg.pack(self.m), self.peer)
        self.last_sent_mono = time.monotonic()

    def start_blackout(self, seconds):
        self.blackout = (now(), now() + seconds)
        event("blackout", seconds=seconds, last_sent_mono=self.last_sent_mono,
              start_mono=time.monotonic())

    def custom_mode(self):
        if self.px4:
            return (self.main << 16) | (self.sub << 24)
        return self.main

    def in_control_mode(self):
        return self.main == (6 if self.px4 else 20)

    def heartbeat(self):
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        ap = mav.MAV_AUTOPILOT_PX4 if self.px4 else mav.MAV_AUTOPILOT_ARDUPILOTMEGA
        self.send(self.m.heartbeat_encode(mav.MAV_TYPE_QUADROTOR, ap, base, self.custom_mode(), mav.MAV_STATE_ACTIVE))

    def ack(self, cmd, result):
        self.send(self.m.command_ack_encode(cmd, result))

    def set_mode(self, main, sub=0):
        if (main, sub) != (self.main, self.sub):
            self.main, self.sub = main, sub
            event("mode", main=main, sub=sub, custom_mode=self.custom_mode())
            self.heartbeat()

    def stream_live(self):
        return self.last_valid_sp is not None and now() - self.last_valid_sp <= self.a.loss_timeout

    def on_command(self, c):
        cmd = c.command
        if cmd == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            self.intervals[int(c.param1)] = c.param2 / 1e6
            event("interval", msg=int(c.param1), us=c.param2)
            return self.ack(cmd, mav.MAV_RESULT_ACCEPTED)
        if cmd == mav.MAV_CMD_DO_SET_MODE:
            return self.on_set_mode(c)
        if cmd == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            return self.on_arm(c)
        event("unknown_command", command=cmd)
        self.ack(cmd, mav.MAV_RESULT_UNSUPPORTED)

    def on_set_mode(self, c):
        cmd = c.command
        main, sub = int(c.param2), int(c.param3)
        live = self.rx_last is not None and now() - self.rx_last <= 0.1
        streamed = now() - self.rx_start if live else 0.0
        event("mode_request", main=main, sub=sub, streamed_s=round(streamed, 4), armed=self.armed,
              confirmation=c.confirmation)
        wanted = 6 if self.px4 else 20
        if main == wanted and self.px4 and self.armed and not self.stream_live():
            event("mode_rejected", why="no offboard signal while armed (PX4#20371)")
            return self.ack(cmd, mav.MAV_RESULT_TEMPORARILY_REJECTED)
        if not self.a.drop_first_mode or getattr(self, "dropped", False):
            self.ack(cmd, mav.MAV_RESULT_ACCEPTED)
            self.failsafe = False
            self.set_mode(main, sub if self.px4 else 0)
        else:
            self.dropped = True
            event("dropped_command", command=cmd)

    def on_arm(self, c):
        cmd = c.command
        want = c.param1 == 1.0
        if want and self.px4 and self.in_control_mode() and not self.stream_live():
            event("arm_rejected", why="offboard without signal")
            return self.ack(cmd, mav.MAV_RESULT_DENIED)
        self.ack(cmd, mav.MAV_RESULT_ACCEPTED)
        if self.armed != want:
            self.armed = want
            event("armed" if want else "disarmed")
            self.heartbeat()

    def on_param_read(self, p):
        name = p.param_id if isinstance(p.param_id, str) else p.param_id.decode()
        name = name.rstrip("\x00")
        if name not in self.params:
            return
        value, ty = self.params[name]
        if self.px4 and ty != mav.MAV_PARAM_TYPE_REAL32:
            # PX4 sends integers byte-wise in the float
            wire = struct.unpack("<f", struct.pack("<i", int(value)))[0]
        else:
            wire = float(value)
        event("param_read", name=name)
        self.send(self.m.param_value_encode(name.encode(), wire, ty, len(self.params), 0))

    def violation(self, why, sp):
        event("VIOLATION", why=why, q=list(sp.q), thrust=sp.thrust, mask=sp.type_mask)

    @staticmethod
    def thrust_body(sp):
        """The thrust_body extension (pymavlink 2.4.50's definitions predate it): read from
        the raw MAVLink 2 payload, bytes 39..51, zero-truncation undone."""
        buf = bytes(sp.get_msgbuf())
        n = buf[1]
        payload = (buf[10:10 + n] + bytes(51))[:51]
        return list(struct.unpack("<3f", payload[39:51]))

    def on_setpoint(self, sp):
        sp.thrust_body = self.thrust_body(sp)
        if sp.target_system not in (0, 1) or sp.target_component not in (0, 1):
            return event("ignored_target", system=sp.target_system)
        vals = list(sp.q) + [sp.body_roll_rate, sp.body_pitch_rate, sp.body_yaw_rate, sp.thrust] + list(sp.thrust_body)
        norm = math.sqrt(sum(v * v for v in sp.q)) if all(math.isfinite(v) for v in sp.q) else float("nan")
        mask = sp.type_mask
        rate_bits = mask & 7
        bad = None
        if not all(math.isfinite(v) for v in vals):
            bad = "non-finite field"
        elif not abs(norm - 1.0) <= 1e-3:
            bad = "non-unit quaternion"
        elif mask & 64:
            bad = "THROTTLE_IGNORE"
        elif rate_bits not in (0, 7):
            bad = "mixed rate-ignore bits"
        elif not (self.a.thrust_min - 1e-6 <= sp.thrust <= 1.0 + 1e-6):
            bad = "thrust outside [%g, 1]" % self.a.thrust_min
        elif abs(sp.thrust + sp.thrust_body[2]) > 1e-6 and not mask & 32:
            bad = "thrust != -thrust_body[2]"
        if bad:
            self.violation(bad, sp)
        # the stream as received (ArduPilot drops setpoints outside guided: still a stream)
        t = now()
        if bad is None:
            if self.rx_last is None or t - self.rx_last > 0.1:
                self.rx_start = t
            self.rx_last = t
        if self.px4:
            counts = math.isfinite(norm) and norm >= 1e-3 and not (mask & 64 and not mask & 32)
        else:
            counts = bad is None and self.in_control_mode()
        if not counts:
            return
        t = now()
        if self.last_valid_sp is None or t - self.last_valid_sp > self.a.loss_timeout:
            self.stream_start = t
        self.last_valid_sp = t
        self.counted += 1
        if self.counted == 1 or self.counted % 100 == 0:
            event("setpoint", n=self.counted, thrust=sp.thrust, q=[round(v, 6) for v in sp.q],
                  rates=[sp.body_roll_rate, sp.body_pitch_rate, sp.body_yaw_rate], mode=self.main)
        if self.a.log_setpoints:
            event("sp", thrust=sp.thrust, q=[round(v, 6) for v in sp.q])

    def note_arrival(self, sp):
        if self.arrivals is not None and self.arrival_mono is not None:
            self.arrivals.append((self.arrival_mono, list(sp.q), sp.body_roll_rate, sp.body_pitch_rate,
                                  sp.body_yaw_rate, sp.thrust))

    def check_loss(self):
        if not (self.in_control_mode() and self.armed) or self.failsafe:
            return
        if self.last_valid_sp is None or now() - self.last_valid_sp <= self.a.loss_timeout:
            return
        self.failsafe = True
        lost = now() - self.last_valid_sp
        if self.px4:
            event("failsafe", why="offboard lost", after_s=round(lost, 4), action=self.a.loss_action)
            if self.a.loss_action == 4:
                self.set_mode(4, 6)
        else:
            event("failsafe", why="guided timeout: level, climb rate 0", after_s=round(lost, 4))

    def telemetry(self):
        t = now()
        for msg_id, period in self.intervals.items():
            if period <= 0 or t < self.next_send.get(msg_id, 0.0):
                continue
            self.next_send[msg_id] = t + period
            ms = int(t * 1000) & 0xFFFFFFFF
            if msg_id == 31:
                self.send(self.m.attitude_quaternion_encode(ms, 1.0, 0.0, 0.0, 0.0, 0.01, -0.02, 0.03))
            elif msg_id == 105:
                self.send(self.m.highres_imu_encode(int(t * 1e6), 0.1, -0.2, -9.81, 0.01, -0.02, 0.03,
                                                    0, 0, 0, 1013.0, 0, 0, 20.0, 0x3F))
            elif msg_id == 32:
                self.send(self.m.local_position_ned_encode(ms, 1.0, 2.0, -3.0, 0.1, 0.2, -0.3))

    def garbage(self):
        if self.a.garbage <= 0 or self.garbage_done or self.peer is None or now() < self.a.garbage_at:
            return
        self.garbage_done = True
        good = self.m.heartbeat_encode(2, 12, 0, 0, 4).pack(self.m)
        for k in range(self.a.garbage):
            if k % 3 == 0:
                junk = os.urandom(17 + k % 40)
            elif k % 3 == 1:
                junk = good[: len(good) // 2]  # truncated
            else:
                b = bytearray(good)
                b[-1] ^= 0xFF  # bad CRC
                junk = bytes(b)
            self.sock.sendto(junk, self.peer)
        event("garbage_sent", n=self.a.garbage)

    def receive(self):
        while True:
            try:
                if self.arrivals is None:
                    data, peer = self.sock.recvfrom(4096)
                else:
                    data, anc, _, peer = self.sock.recvmsg(4096, socket.CMSG_SPACE(16))
                    self.arrival_mono = None
                    for level, kind, raw in anc:
                        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(raw) >= 16:
                            sec, nsec = struct.unpack("<qq", raw[:16])
                            self.arrival_mono = (sec * 1_000_000_000 + nsec - self.rt_minus_mono) * 1e-9
            except BlockingIOError:
                return
            if self.in_blackout():
                # lost on the link; the arrival log still shows the bridge's stream timing
                if self.arrivals is not None:
                    for msg in self.m.parse_buffer(data) or []:
                        if msg.get_type() == "SET_ATTITUDE_TARGET":
                            self.note_arrival(msg)
                continue
            if self.peer is None:
                event("peer", port=peer[1])
            self.peer = peer
            for msg in self.m.parse_buffer(data) or []:
                self.dispatch(msg)

    def dispatch(self, msg):
        ty = msg.get_type()
        if ty == "BAD_DATA":
            return event("bad_data")
        if ty == "HEARTBEAT":
            if not getattr(self, "seen_hb", False):
                self.seen_hb = True
                event("bridge_heartbeat", type=msg.type, autopilot=msg.autopilot,
                      sysid=msg.get_srcSystem(), compid=msg.get_srcComponent())
        elif ty == "COMMAND_LONG":
            self.on_command(msg)
        elif ty == "PARAM_REQUEST_READ":
            self.on_param_read(msg)
        elif ty == "SET_ATTITUDE_TARGET":
            self.note_arrival(msg)
            self.on_setpoint(msg)
        elif ty == "ODOMETRY":
            if not getattr(self, "seen_odo", False):
                self.seen_odo = True
                event("odometry", estimator_type=msg.estimator_type, x=msg.x, y=msg.y, z=msg.z)

    def run(self):
        event("port", port=self.sock.getsockname()[1])
        end = time.monotonic() + self.a.duration
        while time.monotonic() < end:
            r, _, _ = select.select([self.sock, sys.stdin], [], [], 0.002)
            if sys.stdin in r:
                line = sys.stdin.readline()
                if not line:
                    break
                words = line.split()
                if len(words) == 2 and words[0] == "blackout":
                    self.start_blackout(float(words[1]))
            self.receive()
            if now() - self.last_hb >= 1.0 / self.a.heartbeat_hz:
                self.last_hb = now()
                self.heartbeat()
            self.check_loss()
            self.telemetry()
            self.garbage()
        if self.arrivals is not None:
            with open(self.a.arrivals, "w") as f:
                for t, q, p, qq, r, thrust in self.arrivals:
                    f.write(json.dumps({"mono_s": t, "q": q, "rates": [p, qq, r], "thrust": thrust}) + "\n")
        event("end", counted=self.counted)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--autopilot", choices=["px4", "ardupilot"], default="px4")
    p.add_argument("--port", type=int, default=0)
    p.add_argument("--duration", type=float, default=30.0)
    p.add_argument("--loss-timeout", type=float, default=0.3)
    p.add_argument("--loss-action", type=int, default=4)
    p.add_argument("--guid-options", type=int, default=8)
    p.add_argument("--mode", type=int, default=None, help="start mode (PX4 main, AP number)")
    p.add_argument("--armed", action="store_true")
    p.add_argument("--heartbeat-hz", type=float, default=5.0)
    p.add_argument("--thrust-min", type=float, default=0.0)
    p.add_argument("--blackout-at", type=float, default=0.0)
    p.add_argument("--blackout-s", type=float, default=0.0)
    p.add_argument("--garbage", type=int, default=0)
    p.add_argument("--garbage-at", type=float, default=1.0)
    p.add_argument("--drop-first-mode", action="store_true", help="never ACK the first DO_SET_MODE")
    p.add_argument("--log-setpoints", action="store_true")
    p.add_argument("--arrivals", default=None, help="write every setpoint's kernel arrival stamp here")
    a = p.parse_args()
    if a.mode is None:
        a.mode = 3 if a.autopilot == "px4" else 0  # PX4 POSCTL, ArduCopter STABILIZE
    Double(a).run()


if __name__ == "__main__":
    main()
