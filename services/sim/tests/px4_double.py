"""PX4 SITL's side of its simulator MAVLink interface, on pymavlink (an independent
MAVLink implementation), for `px4_hil.rs`.

It plays what PX4's `simulator_mavlink` module does (PX4 `src/modules/simulation/
simulator_mavlink/SimulatorMavlink.cpp`, lock-step contract of PX4 PR #13442): connect to
the physics as a TCP client, take its clock from `HIL_SENSOR.time_usec`, answer each
sensor message with one `HIL_ACTUATOR_CONTROLS` carrying that time (except its first
packets), and checks what the physics sends against physics it computes itself:

* sensor stamps advance by exactly 4000 us (250 Hz), answered or not;
* at rest: FRD specific force (0, 0, -g), gyro zero, ISA static pressure at the home
  altitude (its own barometric formula), the home field rotated into a body facing east;
* GPS: a 3D fix at home (lat/lon 1e-7 deg, alt mm AMSL), every 100 ms of sensor time;
* disarmed (mode without the armed bit) outputs give no thrust;
* armed: a climb no further than the free body allows, 1/2 (F/m - g) t^2;
* the right motor (output 1) low and the left (output 2) high roll right wing down
  (FRD roll rate > 0); the front (output 3) high, the back (output 4) low pitch nose up;
* a NaN output and garbage bytes are refused (the physics goes on, no NaN in its state);
* a reconnect resumes the world where it was (the clock does not restart).

Prints one JSON line per check (`{"check": ..., "ok": ...}`) and exits 1 on the first
failure, naming it. Arguments: PORT MASS_KG F_MAX_N.
"""

import json
import math
import os
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

G = 9.80665
HOME = (47.397742, 8.545594, 488.0)
MAG_NED = (0.21, 0.015, 0.43)
ARMED = 128
CUSTOM = 1


def say(**kv):
    print(json.dumps(kv), flush=True)


def check(name, ok, **detail):
    say(check=name, ok=bool(ok), **detail)
    if not ok:
        sys.exit(1)


def isa_hpa(h):
    # the troposphere's barometric formula with the textbook constants
    return 1013.25 * (1.0 - 2.25577e-5 * h) ** 5.25588


def connect(port):
    # the physics binds its port after start-up: retry as PX4 does
    deadline = time.time() + 30
    while True:
        try:
            return mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=1, source_component=1, retries=0)
        except OSError:
            if time.time() > deadline:
                check("physics listens", False, port=port)
            time.sleep(0.05)


class Px4:
    def __init__(self, port):
        self.port = port
        self.m = connect(port)
        self.last = None
        self.gps = []

    def sensor(self):
        while True:
            msg = self.m.recv_match(type=["HIL_SENSOR", "HIL_GPS"], blocking=True, timeout=10)
            if msg is None:
                check("a sensor message within 10 s", False)
            if msg.get_type() == "HIL_GPS":
                self.gps.append(msg)
                continue
            if self.last is not None:
                d = msg.time_usec - self.last
                if d != 4000:
                    check("sensor stamps step by 4000 us", False, before=self.last, after=msg.time_usec)
            self.last = msg.time_usec
            return msg

    def answer(self, s, outputs, mode):
        controls = list(outputs) + [0.0] * (16 - len(outputs))
        self.m.mav.hil_actuator_controls_send(s.time_usec, controls, mode, 0)

    def frames(self, n, outputs, mode):
        out = []
        for _ in range(n):
            s = self.sensor()
            self.answer(s, outputs, mode)
            out.append(s)
        return out


def alt_m(gps):
    return gps.alt / 1000.0 - HOME[2]


def main():
    port, mass, f_max = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
    px4 = Px4(port)

    # GIVEN PX4 starting up: no answer to its first 13 sensor messages
    # THEN the physics goes on at the same 4 ms grid (it times out, it does not stall)
    for _ in range(13):
        px4.sensor()
    check("unanswered sensors keep the 4 ms grid", True, last=px4.last)

    # GIVEN disarmed answers (outputs high, armed bit clear) for 0.4 s
    rest = px4.frames(100, [0.9] * 4, CUSTOM)
    n = len(rest)
    az = sum(s.zacc for s in rest) / n
    ax = sum(s.xacc for s in rest) / n
    ay = sum(s.yacc for s in rest) / n
    # the mean: each sample carries the IMU model's noise and vibration
    gyro = max(abs(sum(getattr(s, k) for s in rest) / n) for k in ("xgyro", "ygyro", "zgyro"))
    # THEN at rest: -g on FRD z, nothing on x, y, no rotation
    check("at rest FRD accel is (0, 0, -g)", abs(az + G) < 0.2 and abs(ax) < 0.2 and abs(ay) < 0.2, mean=[ax, ay, az])
    check("at rest gyro reads zero on average", gyro < 0.05, max_mean=gyro)
    # AND the baro is ISA at home, the temperature ISA's
    p = rest[-1].abs_pressure
    check("baro is ISA at the home altitude", abs(p - isa_hpa(HOME[2])) < 0.05, hpa=p, want=isa_hpa(HOME[2]))
    t = rest[-1].temperature
    check("temperature is ISA", abs(t - (15.0 - 6.5e-3 * HOME[2])) < 0.05, degc=t)
    # AND the field of the home, seen from a level body whose nose points east
    mag = (rest[-1].xmag, rest[-1].ymag, rest[-1].zmag)
    want = (MAG_NED[1], -MAG_NED[0], MAG_NED[2])
    check("mag is the home field in FRD", all(abs(a - b) < 0.02 for a, b in zip(mag, want)), mag=mag, want=want)
    # AND GPS: a 3D fix at home, every 100 ms of sensor time
    g = px4.gps
    check("GPS at 10 Hz of sensor time", len(g) >= 3 and all(b.time_usec - a.time_usec == 100_000 for a, b in zip(g, g[1:])), n=len(g))
    last = g[-1]
    check(
        "GPS fix 3D at home",
        last.fix_type == 3 and abs(last.lat * 1e-7 - HOME[0]) < 1e-6 and abs(last.lon * 1e-7 - HOME[1]) < 1e-6 and abs(alt_m(last)) < 0.01,
        lat=last.lat, lon=last.lon, alt=last.alt,
    )

    # GIVEN armed, each output at 0.6 (0.6 f_max per motor) for 1.2 s
    frac = 0.6
    before = px4.gps[-1]
    climb = px4.frames(300, [frac] * 4, ARMED | CUSTOM)
    after = px4.gps[-1]
    dt = (after.time_usec - before.time_usec) * 1e-6
    # THEN it climbs by no more than the free body's 1/2 (F/m - g) t^2 (motors lag), and
    # by at least half of it; the specific force at the end is about -F/m
    bound = 0.5 * (4 * frac * f_max / mass - G) * dt * dt
    rise = alt_m(after) - alt_m(before)
    check("armed climb within the free-body bound", 0.5 * bound < rise < 1.01 * bound, rise=rise, bound=bound, dt=dt)
    check("climb pressure falls as ISA", abs(climb[-1].abs_pressure - isa_hpa(HOME[2] + alt_m(after))) < 0.05, hpa=climb[-1].abs_pressure)
    check("specific force of the thrust", abs(climb[-1].zacc + 4 * frac * f_max / mass) < 1.0, zacc=climb[-1].zacc)

    # GIVEN the right motor (output 1) low, the left (output 2) high: THEN roll right
    s = px4.frames(20, [0.5, 0.7, 0.6, 0.6], ARMED | CUSTOM)[-1]
    check("left motor high rolls right wing down", s.xgyro > 0.3 and abs(s.ygyro) < 0.5 * s.xgyro, gyro=[s.xgyro, s.ygyro, s.zgyro])
    # GIVEN the front (output 3) high, the back (output 4) low: THEN nose up
    s = px4.frames(40, [0.6, 0.6, 0.7, 0.5], ARMED | CUSTOM)[-1]
    check("front motor high pitches nose up", s.ygyro > 0.3, gyro=[s.xgyro, s.ygyro, s.zgyro])

    # GIVEN a NaN output and garbage bytes; THEN refused: the physics goes on, finite
    s = px4.sensor()
    px4.answer(s, [float("nan"), 0.6, 0.6, 0.6], ARMED | CUSTOM)
    px4.m.write(bytes([0xFD, 9, 0, 0, 0, 1, 1, 93, 0, 0]) + os.urandom(40))
    px4.m.write(os.urandom(64))
    after_bad = px4.frames(30, [0.6] * 4, ARMED | CUSTOM)
    fields = [v for s in after_bad for v in (s.xacc, s.yacc, s.zacc, s.xgyro, s.ygyro, s.zgyro, s.abs_pressure)]
    check("bad input refused, physics finite", all(math.isfinite(v) for v in fields), n=len(after_bad))

    # GIVEN PX4 restarting (the connection closed, a new one opened)
    t_before = px4.last
    alt_before = alt_m(px4.gps[-1])
    px4.m.close()
    time.sleep(0.3)
    px4 = Px4(port)
    s = px4.sensor()
    # THEN the world resumed: the clock goes on, the vehicle is where it was, not home
    check("reconnect resumes the clock", s.time_usec > t_before, before=t_before, after=s.time_usec)
    px4.frames(30, [0.6] * 4, ARMED | CUSTOM)
    check("reconnect resumes the world", abs(alt_m(px4.gps[-1])) > 0.5 * abs(alt_before) if px4.gps else False, alt=alt_m(px4.gps[-1]) if px4.gps else None, before=alt_before)
    say(done=True)


if __name__ == "__main__":
    main()
