//! `sim.hil = "ardupilot"`: the sim service (the real binary) against a double of
//! ArduPilot SITL's side of the JSON physics interface, which enforces the interface's
//! documented rules (`libraries/SITL/examples/JSON/readme.md`, `SIM_JSON.cpp`): servo
//! packets in, one JSON line with the mandatory fields back per packet, the timestamp the
//! absolute physics time advancing by `1 / frame_rate`, FRD specific force `-g` on z at
//! rest, NED position and FRD rates with the signs physics gives (a climb is negative
//! down; the left motor rolls right wing down), bad packets without a reply and without a
//! step, counted.

use std::io::Read;
use std::net::UdpSocket;

use std::process::{Child, Command, Stdio};
use std::time::Duration;

mod common;
use common::strip_ansi;

const G: f64 = 9.80665;
/// The stack's default vehicle (acl-variable-pitch): 0.58 kg, 3 N per motor.
const MASS: f64 = 0.58;
const F_MAX: f64 = 3.0;

/// The stack config with `sim.hil = "ardupilot"` on `port`, written into `dir`.
fn config(dir: &std::path::Path, port: u16) -> std::path::PathBuf {
    common::hil_config(dir, "ardupilot", "ardupilot_port", port)
}

struct Sim {
    child: Child,
}

impl Sim {
    fn start(cfg: &std::path::Path, prefix: &str) -> Self {
        let child = Command::new(env!("CARGO_BIN_EXE_aerobat-sim"))
            .args(["--config", &cfg.display().to_string(), "--prefix", prefix])
            .env("RUST_LOG", "info")
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        Self { child }
    }

    /// SIGTERM, then the service's log.
    fn stop(mut self) -> String {
        let _ = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status();
        let _ = self.child.wait();
        let mut log = String::new();
        if let Some(mut e) = self.child.stderr.take() {
            let _ = e.read_to_string(&mut log);
        }
        log
    }
}

impl Drop for Sim {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A servo packet as SITL writes it (16 channels), independent of the crate's encoder.
fn servo(frame_rate: u16, frame_count: u32, pwm4: [u16; 4]) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend_from_slice(&18458u16.to_le_bytes());
    b.extend_from_slice(&frame_rate.to_le_bytes());
    b.extend_from_slice(&frame_count.to_le_bytes());
    for i in 0..16 {
        let p = if i < 4 { pwm4[i] } else { 1500 };
        b.extend_from_slice(&p.to_le_bytes());
    }
    b
}

/// One parsed state line, with the fields SITL requires (it stops without them).
#[derive(Debug, Clone)]
struct Line {
    text: String,
    t: f64,
    gyro: [f64; 3],
    accel: [f64; 3],
    pos: [f64; 3],
    vel: [f64; 3],
    q: [f64; 4],
}

fn parse(text: &str) -> Line {
    assert!(
        text.starts_with('\n') && text.ends_with('\n'),
        "a state line is framed by newlines: {text:?}"
    );
    let v: serde_json::Value = serde_json::from_str(text.trim()).expect("one JSON object");
    let arr = |x: &serde_json::Value, n: usize| -> Vec<f64> {
        let a = x.as_array().unwrap_or_else(|| panic!("array expected in {text}"));
        assert_eq!(a.len(), n, "{text}");
        a.iter().map(|e| e.as_f64().expect("number")).collect()
    };
    let g = arr(&v["imu"]["gyro"], 3);
    let a = arr(&v["imu"]["accel_body"], 3);
    let p = arr(&v["position"], 3);
    let u = arr(&v["velocity"], 3);
    let q = arr(&v["quaternion"], 4);
    Line {
        text: text.to_string(),
        t: v["timestamp"].as_f64().expect("timestamp"),
        gyro: [g[0], g[1], g[2]],
        accel: [a[0], a[1], a[2]],
        pos: [p[0], p[1], p[2]],
        vel: [u[0], u[1], u[2]],
        q: [q[0], q[1], q[2], q[3]],
    }
}

/// The SITL double: sends packets, reads the replies.
struct Double {
    sock: UdpSocket,
    to: (std::net::Ipv4Addr, u16),
    count: u32,
}

impl Double {
    fn send_raw(&self, b: &[u8]) {
        self.sock.send_to(b, self.to).unwrap();
    }

    fn reply(&self, wait: Duration) -> Option<String> {
        self.sock.set_read_timeout(Some(wait)).unwrap();
        let mut buf = [0u8; 2048];
        match self.sock.recv(&mut buf) {
            Ok(n) => Some(String::from_utf8(buf[..n].to_vec()).expect("UTF-8 line")),
            Err(_) => None,
        }
    }

    /// The next frame with `pwm`; its reply (SITL blocks for it).
    fn frame(&mut self, rate: u16, pwm: [u16; 4]) -> Line {
        self.count += 1;
        self.send_raw(&servo(rate, self.count, pwm));
        parse(
            &self
                .reply(Duration::from_secs(5))
                .expect("a reply to every new frame"),
        )
    }
}

/// PWM of a thrust per motor (the documented 1000-2000 us = 0..f_max map).
fn pwm_of(f: f64) -> u16 {
    (1000.0 + 1000.0 * f / F_MAX).round() as u16
}

#[test]
fn json_physics_follows_the_interface_rules() {
    let dir = tempfile::tempdir().unwrap();
    let port = {
        // a free UDP port for this test (parallel tests and SITL use 9002)
        let s = UdpSocket::bind("127.0.0.1:0").unwrap();
        s.local_addr().unwrap().port()
    };
    let cfg = config(dir.path(), port);
    let prefix = aerobat_bus::unique_prefix("aptest");
    // owned: its last iceoryx2 files go when this test is done (dropped last)
    let _owned = aerobat_bus::PrivatePrefix::named(&prefix);
    let sim = Sim::start(&cfg, &prefix);
    let mut d = Double {
        sock: UdpSocket::bind("127.0.0.1:0").unwrap(),
        to: (std::net::Ipv4Addr::LOCALHOST, port),
        count: 0,
    };
    // the service binds its port after start-up: SITL re-sends until it is answered
    let first = (0..100)
        .find_map(|_| {
            d.send_raw(&servo(1000, 1, [1000; 4]));
            d.reply(Duration::from_millis(100))
        })
        .expect("the sim answers a servo packet");
    d.count = 1;
    // a re-send that crossed the first reply is answered too: drop those copies
    while d.reply(Duration::from_millis(200)).is_some() {}
    let first = parse(&first);

    // GIVEN motors off on the ground (1000 us) at 1 kHz
    // WHEN 200 frames are sent
    // THEN each timestamp is the last + 1 ms exactly (lock-step, absolute time), the
    // specific force reads -g on FRD z, the vehicle stays at NED down 0, level, facing
    // east (the stack's home yaw 0 is ENU x): q = (cos 45, 0, 0, sin 45)
    let h = std::f64::consts::FRAC_1_SQRT_2;
    let mut last = first.clone();
    let mut az = 0.0;
    for _ in 0..200 {
        let l = d.frame(1000, [1000; 4]);
        assert!((l.t - last.t - 1e-3).abs() < 1e-9, "{} after {}", l.t, last.t);
        az += l.accel[2] / 200.0;
        assert!(
            l.pos[2].abs() < 1e-9 && l.vel.iter().all(|v| v.abs() < 1e-9),
            "{l:?}"
        );
        for (a, b) in l.q.iter().zip([h, 0.0, 0.0, h]) {
            assert!((a - b).abs() < 1e-9, "{:?}", l.q);
        }
        last = l;
    }
    assert!((az + G).abs() < 0.2, "mean FRD accel z at rest {az}, want -g");

    // GIVEN frame_rate 500 Hz; THEN one packet is 2 ms of physics
    let l = d.frame(500, [1000; 4]);
    assert!((l.t - last.t - 2e-3).abs() < 1e-9, "{} after {}", l.t, last.t);
    last = l;

    // GIVEN a repeated frame_count (SITL's re-send); THEN the same line again, no step
    d.send_raw(&servo(1000, d.count, [1000; 4]));
    let again = d.reply(Duration::from_secs(2)).expect("the last line re-sent");
    assert_eq!(again, last.text);

    // GIVEN malformed packets (wrong magic, short, frame_rate 0) and a
    // frame_count going back; THEN no reply, and the next frame is one step on
    let mut bad = servo(1000, d.count + 1, [1000; 4]);
    bad[0] ^= 0xff;
    d.send_raw(&bad);
    d.send_raw(&servo(1000, d.count + 1, [1000; 4])[..20]);
    d.send_raw(&servo(0, d.count + 1, [1000; 4]));
    d.send_raw(&servo(1000, d.count - 5, [1000; 4]));
    assert_eq!(
        d.reply(Duration::from_millis(300)),
        None,
        "bad packets get no reply"
    );
    let l = d.frame(1000, [1000; 4]);
    assert!(
        (l.t - last.t - 1e-3).abs() < 1e-9,
        "bad packets stepped: {} after {}",
        l.t,
        last.t
    );

    // GIVEN the hover PWM on every motor (m g / 4 each); THEN it stays on the ground
    // (thrust = weight) with accel about -g
    let hover = pwm_of(MASS * G / 4.0);
    let mut az = 0.0;
    for _ in 0..100 {
        let l = d.frame(1000, [hover; 4]);
        az += l.accel[2] / 100.0;
        assert!(l.pos[2] > -0.01, "{l:?}");
    }
    assert!(
        (az + G).abs() < 0.3,
        "mean FRD accel z at hover thrust {az}, want -g"
    );

    // GIVEN full thrust (4 f_max = 12 N against 5.7 N of weight) for 0.5 s
    // THEN it climbs: NED down and down-velocity negative, the climb no more than the
    // free-body bound 1/2 (4 f_max / m - g) t^2 (the motors lag), and the specific
    // force near -4 f_max / m at the end
    let t0 = last.t;
    let mut l = last.clone();
    for _ in 0..500 {
        l = d.frame(1000, [2000; 4]);
    }
    let t = l.t - t0;
    let bound = 0.5 * (4.0 * F_MAX / MASS - G) * t * t;
    assert!(
        l.pos[2] < -0.2 * bound && l.pos[2] > -1.01 * bound,
        "down {} (bound {bound})",
        l.pos[2]
    );
    assert!(l.vel[2] < 0.0, "{l:?}");
    assert!((l.accel[2] + 4.0 * F_MAX / MASS).abs() < 2.0, "{l:?}");

    // GIVEN in the air, the left motor (output 2) up and the right (output 1) down;
    // THEN it rolls right wing down: FRD roll rate > 0; then the front motor (output 3)
    // up and the back (output 4) down: nose up, FRD pitch rate > 0
    for _ in 0..30 {
        l = d.frame(1000, [1700, 2000, 1850, 1850]);
    }
    assert!(
        l.gyro[0] > 0.5 && l.gyro[1].abs() < 0.5 * l.gyro[0],
        "{:?}",
        l.gyro
    );
    for _ in 0..60 {
        l = d.frame(1000, [1850, 1850, 2000, 1700]);
    }
    assert!(l.gyro[1] > 0.5, "{:?}", l.gyro);

    // THEN the service counted what it ignored
    let log = strip_ansi(&sim.stop());
    let line = log
        .lines()
        .find(|l| l.contains("ArduPilot JSON link"))
        .unwrap_or_else(|| panic!("no link report in the log:\n{log}"));
    for want in ["malformed=3", "back=1", "repeated=1"] {
        assert!(line.contains(want), "want {want} in: {line}");
    }
}
