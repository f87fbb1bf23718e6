//! The figures from synthetic flights with known answers (oracles: analytic roll,
//! velocity and hover thrust), the drawn files (an XML parser, a PNG decoder) and the
//! skips of missing topics.

use aerobat_convert::prelude::*;
use aerobat_math::{Quat, Vec3};
use aerobat_messages::{
    as_bytes, AttitudeCommand, Header, MotorCommand, SimTruth, StateEstimate, Trajectory, ATTITUDE_MODE_FLY,
    ESTIMATE_OK,
};
use aerobat_model::{ActuatorKind, ActuatorParams, VehicleParams};
use aerobat_plot::figures::{self, Figure, TimeFigure};
use aerobat_plot::{plot_flight, render, Flight, LineKind, Series};

const MS: u64 = 1_000_000;

fn vehicle() -> VehicleParams {
    VehicleParams {
        name: "test".into(),
        mass: 0.58,
        inertia: [0.006, 0.006, 0.011],
        arm: 0.175,
        yaw_coefficient: 0.01,
        gravity: 9.81,
        actuator: ActuatorParams {
            f_min: -3.0,
            f_max: 3.0,
            kind: ActuatorKind::VariablePitch {
                rate_limit: 85.0,
                lag: 0.015,
            },
        },
    }
}

fn truth(stamp_ns: u64, pos: Vec3, vel: Vec3, q: Quat, omega: Vec3) -> SimTruth {
    SimTruth {
        header: Header::new(stamp_ns, stamp_ns / MS),
        pos: pos.into(),
        vel: vel.into(),
        q: q.to_array(),
        omega: omega.into(),
        thrust: [1.4; 4],
        ..SimTruth::default()
    }
}

fn estimate(stamp_ns: u64, pos: Vec3, vel: Vec3, q: Quat, omega: Vec3) -> StateEstimate {
    StateEstimate {
        header: Header::new(stamp_ns, stamp_ns / MS),
        pos: pos.into(),
        vel: vel.into(),
        q: q.to_array(),
        omega: omega.into(),
        status: ESTIMATE_OK,
        ..StateEstimate::default()
    }
}

fn command(stamp_ns: u64, q: Quat, omega: Vec3) -> AttitudeCommand {
    AttitudeCommand {
        header: Header::new(stamp_ns, stamp_ns / (10 * MS)),
        q_d: q.to_array(),
        omega_d: omega.into(),
        f_total: 5.7,
        sigma: 1.0,
        mode: ATTITUDE_MODE_FLY,
        ..AttitudeCommand::default()
    }
}

/// Messages as the recording holds them: (topic, payload bytes).
#[derive(Default)]
struct Msgs(Vec<(&'static str, Vec<u8>)>);

impl Msgs {
    fn add<T: aerobat_messages::BusMessage>(&mut self, m: &T) {
        self.0.push((T::TOPIC.service, as_bytes(m).to_vec()));
    }
    fn flight(&self) -> Flight {
        Flight::from_messages(self.0.iter().map(|(t, b)| (*t, b.as_slice())))
    }
}

/// A roll at `rate` deg/s about body x from t = 0 (truth at 1 kHz, the estimate
/// decimated to 100 Hz, commands at 100 Hz), hovering at z = 1 m, over `secs` s.
fn rolling(rate_dps: f64, secs: f64) -> Msgs {
    let mut m = Msgs::default();
    let w = rate_dps.to_radians();
    let n = (secs * 1000.0) as u64;
    for k in 0..=n {
        let t = k as f64 * 1e-3;
        let q = Quat::from_euler(w * t, 0.0, 0.0);
        let (p, v, om) = (Vec3::new(0.0, 0.0, 1.0), Vec3::zeros(), Vec3::new(w, 0.0, 0.0));
        m.add(&truth(k * MS, p, v, q, om));
        if k % 10 == 0 {
            m.add(&estimate(k * MS, p, v, q, om));
            m.add(&command(k * MS, q, om));
        }
    }
    m
}

fn series(fig: &TimeFigure, panel: usize, kind: LineKind) -> &Series {
    fig.panels[panel]
        .series
        .iter()
        .find(|s| s.kind == kind)
        .unwrap_or_else(|| panic!("no {kind:?} line in panel {panel} of {}", fig.name))
}

#[test]
fn a_constant_rate_roll_is_a_straight_unwrapped_line_of_that_slope() {
    // GIVEN two turns at 720 deg/s, the estimate recorded at a tenth of the truth's rate
    let f = rolling(720.0, 1.0).flight();
    // WHEN the roll figure is extracted
    let fig = figures::roll(&f).unwrap();
    // THEN truth, estimate and command read roll = 720 t over 0 .. 720 deg (unwrapped,
    // at the stamps' times, not the message counts) and the rate 720 deg/s
    for kind in [LineKind::Truth, LineKind::Estimate, LineKind::Command] {
        let s = series(&fig, 0, kind);
        let expect = if kind == LineKind::Truth { 1001 } else { 101 };
        assert_eq!(s.len(), expect, "{kind:?}");
        assert_eq!(s.segments.len(), 1, "{kind:?}: one unbroken line");
        for (t, r) in s.points() {
            assert!((r - 720.0 * t).abs() < 1e-6, "{kind:?} at {t} s: {r} deg");
        }
        assert!((s.y_range().unwrap().1 - 720.0).abs() < 1e-6);
        for (_, r) in series(&fig, 1, kind).points() {
            assert!((r - 720.0).abs() < 1e-9, "{kind:?} rate {r}");
        }
    }
}

#[test]
fn z_acceleration_of_a_quadratic_climb_is_its_constant() {
    // GIVEN z = 0.2 + 0.4 t + 1.5 t^2 (acceleration 3 m/s^2), truth decimated to 100 Hz
    let mut m = Msgs::default();
    for k in 0..100u64 {
        let t = k as f64 * 0.01;
        let p = Vec3::new(0.0, 0.0, 0.2 + 0.4 * t + 1.5 * t * t);
        let v = Vec3::new(0.0, 0.0, 0.4 + 3.0 * t);
        m.add(&truth(k * 10 * MS, p, v, Quat::IDENTITY, Vec3::zeros()));
    }
    // WHEN the z figure is extracted
    let fig = figures::z(&m.flight()).unwrap();
    // THEN the finite-difference acceleration is 3 m/s^2 at every point, says how it was
    // made, and position and velocity are the recorded ones
    let a = series(&fig, 2, LineKind::Truth);
    assert!(a.len() > 90, "{}", a.len());
    for (t, y) in a.points() {
        assert!((y - 3.0).abs() < 1e-9, "{t}: {y}");
    }
    assert!(
        a.label.contains("central difference") && a.label.contains("20 ms"),
        "{}",
        a.label
    );
    let z = series(&fig, 0, LineKind::Truth);
    for (t, y) in z.points() {
        assert!((y - (0.2 + 0.4 * t + 1.5 * t * t)).abs() < 1e-9);
    }
    assert!(
        fig.notes.iter().any(|n| n.contains("aerobat/trajectory")),
        "{:?}",
        fig.notes
    );
}

#[test]
fn missing_topics_skip_their_figures_by_name() {
    // GIVEN a flight with estimates only
    let mut m = Msgs::default();
    for k in 0..50u64 {
        m.add(&estimate(
            k * MS,
            Vec3::new(0.0, 0.0, 1.0),
            Vec3::zeros(),
            Quat::IDENTITY,
            Vec3::zeros(),
        ));
    }
    let f = m.flight();
    // WHEN every figure is extracted
    let all = figures::all(&f, None);
    // THEN path and z are made from the estimate, the others skipped naming the topic
    let names: Vec<&str> = all
        .iter()
        .filter_map(|r| r.as_ref().ok())
        .map(Figure::name)
        .collect();
    assert_eq!(names, ["path-xz", "z"]);
    let skips: Vec<String> = all
        .iter()
        .filter_map(|r| r.as_ref().err())
        .map(|s| s.to_string())
        .collect();
    assert_eq!(skips.len(), 3, "{skips:?}");
    assert!(
        skips[0].starts_with("motors: skipped") && skips[0].contains("`aerobat/motor_command`"),
        "{}",
        skips[0]
    );
    assert!(
        skips[1].starts_with("roll: skipped") && skips[1].contains("`aerobat/attitude_command`"),
        "{}",
        skips[1]
    );
    assert!(
        skips[2].starts_with("estimator-error: skipped") && skips[2].contains("`aerobat/sim/truth`"),
        "{}",
        skips[2]
    );
    // and an empty recording makes nothing, without panicking
    assert!(figures::all(&Flight::default(), None).iter().all(Result::is_err));
}

#[test]
fn nominal_thrusts_of_a_hover_plan_are_the_hover_thrust_between_the_limits() {
    // GIVEN a 2 s plan hovering at z = 1 m from t = 0.5 s and motor commands
    let mut coeffs = [[0.0; 10]; 4];
    coeffs[2][0] = 1.0;
    let plan = aerobat_planner::Trajectory {
        segments: vec![aerobat_planner::Segment {
            start: 0.0,
            duration: 2.0,
            coeffs,
            sigma: 1.0,
        }],
    };
    let traj = Trajectory::from_planner(Header::new(0, 0), 1, 0, 500 * MS, &plan).unwrap();
    let mut m = Msgs::default();
    m.add(&traj);
    for k in 0..3000u64 {
        let armed = u8::from(k >= 500);
        m.add(&MotorCommand {
            header: Header::new(k * MS, k),
            thrust: [1.5, 1.4, 1.3, 1.2],
            armed,
            ..MotorCommand::default()
        });
    }
    let v = vehicle();
    // WHEN the motors figure is extracted
    let fig = figures::motors(&m.flight(), Some(&v)).unwrap();
    // THEN each motor's nominal thrust is m g / 4 from 0.5 s to 2.5 s, the commands are
    // drawn only while armed, and both limits are there
    let hover = 0.25 * 0.58 * 9.81;
    for (i, p) in fig.panels.iter().enumerate() {
        let n = series(&fig, i, LineKind::Nominal);
        let (t0, t1) = n.x_range().unwrap();
        assert!((t0 - 0.5).abs() < 1e-9 && (t1 - 2.5).abs() < 1e-9, "{t0} {t1}");
        assert!(n.points().all(|(_, f)| (f - hover).abs() < 1e-9));
        let c = series(&fig, i, LineKind::RawCommand);
        assert!(c.points().all(|(t, f)| t >= 0.5 && f == [1.5, 1.4, 1.3, 1.2][i]));
        let limits: Vec<f64> = p.limits.iter().map(|l| l.value).collect();
        assert_eq!(limits, [3.0, -3.0]);
    }
    assert!(
        fig.notes.iter().any(|n| n.contains("aerobat/sim/truth")),
        "{:?}",
        fig.notes
    );
}

/// 1 s along x at 1 m/s, upright with heading 0, then 1 s pitching at 3 rad/s in place
/// (truth only).
fn translating_then_pitching() -> Msgs {
    let mut m = Msgs::default();
    for k in 0..=2000u64 {
        let t = k as f64 * 1e-3;
        let (x, vx, pitch, rate) = if t <= 1.0 {
            (t, 1.0, 0.0, 0.0)
        } else {
            (1.0, 0.0, 3.0 * (t - 1.0), 3.0)
        };
        let q = Quat::from_euler(0.0, pitch, 0.0);
        m.add(&truth(
            k * MS,
            Vec3::new(x, 0.0, 1.0),
            Vec3::new(vx, 0.0, 0.0),
            q,
            Vec3::new(0.0, rate, 0.0),
        ));
    }
    m
}

#[test]
fn the_path_is_drawn_with_attitude_snapshots_along_it() {
    // GIVEN a flight along x, then pitching in place
    let m = translating_then_pitching();
    // WHEN the path figure is extracted
    let fig = figures::path_xz(&m.flight(), Some(&vehicle())).unwrap();
    // THEN snapshots are spread along the path, the arm bar is the body x axis (the one
    // in the x-z plane) drawn a twentieth of the 1 m path long (the vehicle's 0.175 m
    // would hide the path), the thrust tick is upright at first, consecutive snapshots
    // moved or turned, and the pitching part is drawn although the vehicle stays put
    assert!(fig.reference.is_none());
    assert!(
        (fig.glyph_scale - 0.05 / 0.175).abs() < 1e-3,
        "{}",
        fig.glyph_scale
    );
    let arm = 0.175 * fig.glyph_scale;
    assert!(fig.poses.len() >= 8, "{}", fig.poses.len());
    let first = fig.poses[0];
    assert!(
        (first.arm.0 - arm).abs() < 1e-9 && first.arm.1.abs() < 1e-9,
        "{first:?}"
    );
    assert!(
        first.thrust.0.abs() < 1e-9 && (first.thrust.1 - 0.8 * arm).abs() < 1e-9,
        "{first:?}"
    );
    for w in fig.poses.windows(2) {
        let moved = (w[1].x - w[0].x).hypot(w[1].z - w[0].z);
        let (a, b) = (w[0].arm, w[1].arm);
        let turned = ((a.0 * b.0 + a.1 * b.1) / (arm * arm))
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees();
        assert!(moved >= arm - 1e-9 || turned >= 30.0 - 1e-6, "{w:?}");
    }
    assert!(fig.poses.iter().filter(|p| p.t > 1.0).count() >= 3);
}

#[test]
fn estimator_error_is_estimate_minus_interpolated_truth() {
    // GIVEN truth moving along y at 2 m/s (stamps every 2 ms) and estimates 3 mm ahead in
    // x, 5 cm/s fast in z, rolled 1 deg more, on odd milliseconds between truth stamps
    let mut m = Msgs::default();
    for k in 0..500u64 {
        let t = k as f64 * 2e-3;
        m.add(&truth(
            2 * k * MS,
            Vec3::new(0.0, 2.0 * t, 1.0),
            Vec3::new(0.0, 2.0, 0.0),
            Quat::IDENTITY,
            Vec3::zeros(),
        ));
    }
    for k in 0..400u64 {
        let t = (2 * k + 1) as f64 * 1e-3;
        let q = Quat::from_euler(1f64.to_radians(), 0.0, 0.0);
        m.add(&estimate(
            (2 * k + 1) * MS,
            Vec3::new(0.003, 2.0 * t, 1.0),
            Vec3::new(0.0, 2.0, 0.05),
            q,
            Vec3::zeros(),
        ));
    }
    // WHEN the error figure is extracted
    let fig = figures::estimator_error(&m.flight()).unwrap();
    // THEN position x is 3 mm, y 0 (interpolated), velocity z 5 cm/s, attitude x 1 deg
    let check = |panel: usize, axis: u8, want: f64| {
        let s = series(&fig, panel, LineKind::Axis(axis));
        assert_eq!(s.len(), 400);
        for (t, y) in s.points() {
            assert!((y - want).abs() < 1e-6, "panel {panel} axis {axis} at {t}: {y}");
        }
    };
    check(0, 0, 3.0);
    check(0, 1, 0.0);
    check(1, 2, 5.0);
    check(2, 0, 1.0);
    check(2, 1, 0.0);
}

#[test]
fn non_finite_values_are_counted_and_never_drawn() {
    // GIVEN a climb whose truth has one NaN altitude
    let mut m = Msgs::default();
    for k in 0..100u64 {
        let z = if k == 50 { f64::NAN } else { k as f64 * 0.01 };
        m.add(&truth(
            k * MS,
            Vec3::new(0.0, 0.0, z),
            Vec3::new(0.0, 0.0, 10.0),
            Quat::IDENTITY,
            Vec3::zeros(),
        ));
    }
    // WHEN the z figure is extracted
    let fig = figures::z(&m.flight()).unwrap();
    // THEN the point is left out, the line broken there and a note says so
    let s = series(&fig, 0, LineKind::Truth);
    assert_eq!((s.len(), s.non_finite, s.segments.len()), (99, 1, 2));
    assert!(
        fig.notes.iter().any(|n| n.contains("1 non-finite")),
        "{:?}",
        fig.notes
    );
    let svg = render::svg(&Figure::Time(fig)).unwrap();
    assert!(!svg.contains("NaN"));
}

#[test]
fn svg_is_well_formed_with_title_axes_and_legend() {
    // GIVEN the roll figure of a rolling flight
    let fig = Figure::Time(figures::roll(&rolling(400.0, 1.0).flight()).unwrap());
    // WHEN drawn as SVG
    let svg = render::svg(&fig).unwrap();
    // THEN it parses as XML, is the figure's size and holds the title, the axis titles
    // with units and the legend entries
    let doc = roxmltree::Document::parse(&svg).expect("well-formed SVG");
    let root = doc.root_element();
    assert_eq!(root.tag_name().name(), "svg");
    let (w, h) = render::size(&fig);
    assert_eq!(root.attribute("width"), Some(w.to_string().as_str()));
    assert_eq!(root.attribute("height"), Some(h.to_string().as_str()));
    let text: Vec<String> = doc
        .descendants()
        .filter(|n| n.has_tag_name("text"))
        .map(|n| n.text().unwrap_or("").trim().to_string())
        .collect();
    for want in [
        "Roll angle and roll rate: commanded vs measured",
        "roll (deg)",
        "roll rate, body x (deg/s)",
        "time (s)",
        "sim truth",
        "estimate",
        "commanded (aerobat/attitude_command)",
    ] {
        assert!(text.iter().any(|t| t == want), "no text `{want}` in {text:?}");
    }
    assert!(doc.descendants().filter(|n| n.has_tag_name("polyline")).count() > 3);
}

fn decode_png(bytes: &[u8]) -> (u32, u32, Vec<u8>) {
    let dec = png::Decoder::new(std::io::Cursor::new(bytes));
    let mut reader = dec.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb);
    buf.truncate(info.buffer_size());
    (info.width, info.height, buf)
}

#[test]
fn png_has_the_figure_size_and_is_drawn_on() {
    // GIVEN the path figure of a flight (equal scaling) and the roll figure
    let path = Figure::Path(figures::path_xz(&translating_then_pitching().flight(), None).unwrap());
    let roll = Figure::Time(figures::roll(&rolling(300.0, 1.0).flight()).unwrap());
    for fig in [path, roll] {
        // WHEN drawn as PNG
        let bytes = render::png(&fig).unwrap();
        // THEN it decodes to the figure's size, and a good share of its pixels are not
        // the white background: coloured data lines, and dark (text, axes) pixels
        let (w, h, rgb) = decode_png(&bytes);
        assert_eq!((w, h), render::size(&fig), "{}", fig.name());
        let px: Vec<&[u8]> = rgb.chunks(3).collect();
        let not_white = px.iter().filter(|p| p.iter().any(|&c| c < 245)).count();
        let dark = px.iter().filter(|p| p.iter().all(|&c| c < 90)).count();
        let colour = px
            .iter()
            .filter(|p| p.iter().max().unwrap() - p.iter().min().unwrap() > 80)
            .count();
        assert!(
            not_white > px.len() / 50,
            "{}: {not_white} of {}",
            fig.name(),
            px.len()
        );
        assert!(dark > 500, "{}: {dark} dark pixels (text)", fig.name());
        assert!(colour > 1000, "{}: {colour} coloured pixels (data)", fig.name());
    }
}

#[test]
fn plot_flight_writes_each_figure_twice_and_reports_skips() {
    // GIVEN a flight with truth, estimates and commands but no motor commands
    let f = rolling(500.0, 0.5).flight();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("figs");
    // WHEN every figure is plotted into a folder that does not exist yet
    let r = plot_flight(&f, Some(&vehicle()), &out, &[]).unwrap();
    // THEN four figures are written as SVG and PNG, motors is skipped by name
    let names: Vec<String> = r
        .written
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        names,
        [
            "path-xz.svg",
            "path-xz.png",
            "z.svg",
            "z.png",
            "roll.svg",
            "roll.png",
            "estimator-error.svg",
            "estimator-error.png"
        ]
    );
    for p in &r.written {
        assert!(std::fs::metadata(p).unwrap().len() > 1000, "{}", p.display());
    }
    assert_eq!(r.skipped.len(), 1);
    assert_eq!(r.skipped[0].figure, "motors");
    assert!(
        r.notes
            .iter()
            .any(|n| n.starts_with("path-xz: ") && n.contains("aerobat/trajectory")),
        "{:?}",
        r.notes
    );
}

#[test]
fn nominal_thrusts_are_not_made_up_in_free_fall() {
    // GIVEN the vehicle and two samples: free fall (acceleration -g) and hover
    let v = vehicle();
    let hover = aerobat_math::FlatOutput::hover(Vec3::new(0.0, 0.0, 1.0), 0.3);
    let falling = aerobat_math::FlatOutput {
        acc: Vec3::new(0.0, 0.0, -9.81),
        ..hover
    };
    // WHEN their nominal thrusts are computed
    // THEN free fall has none (the line is bridged there), hover has m g / 4 per motor
    assert_eq!(figures::nominal_thrusts(&falling, &v), None);
    let m = figures::nominal_thrusts(&hover, &v).unwrap();
    assert!(m.iter().all(|f| (f - 0.25 * 0.58 * 9.81).abs() < 1e-12), "{m:?}");
}

#[test]
fn separately_unwrapped_rolls_agree_on_the_turn() {
    // GIVEN a roll from 170 deg at 100 deg/s (through 180), the truth from 0 s, the
    // commands only from 0.5 s (when the roll already reads -140 deg wrapped)
    let mut m = Msgs::default();
    let w = 100f64.to_radians();
    for k in 0..=1000u64 {
        let t = k as f64 * 1e-3;
        let q = Quat::from_euler(170f64.to_radians() + w * t, 0.0, 0.0);
        let om = Vec3::new(w, 0.0, 0.0);
        m.add(&truth(k * MS, Vec3::new(0.0, 0.0, 1.0), Vec3::zeros(), q, om));
        if k >= 500 && k % 10 == 0 {
            m.add(&command(k * MS, q, om));
        }
    }
    // WHEN the roll figure is extracted
    let fig = figures::roll(&m.flight()).unwrap();
    // THEN the command reads 220 .. 270 deg on the truth's turn, not 360 deg below it
    for kind in [LineKind::Truth, LineKind::Command] {
        for (t, r) in series(&fig, 0, kind).points() {
            assert!(
                (r - (170.0 + 100.0 * t)).abs() < 1e-6,
                "{kind:?} at {t} s: {r} deg"
            );
        }
    }
}

#[test]
fn plot_flight_writes_only_the_figures_asked_for() {
    // GIVEN a flight with truth, estimates and commands but no motor commands
    let f = rolling(500.0, 0.5).flight();
    let dir = tempfile::tempdir().unwrap();
    // WHEN only the roll figure and the (skipped) motors figure are asked for
    let only = ["roll".to_string(), "motors".to_string()];
    let r = plot_flight(&f, Some(&vehicle()), dir.path(), &only).unwrap();
    // THEN roll is written in both formats, motors is reported skipped, nothing else
    let names: Vec<String> = r
        .written
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, ["roll.svg", "roll.png"]);
    assert_eq!(r.skipped.iter().map(|s| s.figure).collect::<Vec<_>>(), ["motors"]);
    // AND every name of FIGURES is a figure the flight module draws
    for (fig, name) in aerobat_plot::figures::all(&f, Some(&vehicle()))
        .iter()
        .zip(aerobat_plot::FIGURES)
    {
        let drawn = match fig {
            Ok(fig) => fig.name(),
            Err(skip) => skip.figure,
        };
        assert_eq!(drawn, name);
    }
}
