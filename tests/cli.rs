//! End-to-end tests of the `aerobat` binary: exit codes, error messages, `--out` files.
//! The trajectory checks read the mission file independently (plain TOML values), not
//! through the planner's types.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_aerobat");
const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// A half flip along x (Sec. IV.B, Fig. 2 layout) with fixed segment times.
const FLIP: &str = r#"
name = "test half flip"

[timing]
mode = "fixed"
segment_times = [0.6, 0.6]

[[waypoint]]
position = [0.0, 0.0, 1.0]
yaw_deg = 90.0

[[waypoint]]
position = [0.2, 0.0, 1.27]
free_fall = true
sigma = -1

[[waypoint]]
position = [0.4, 0.0, 1.0]
"#;

/// A fresh folder for one test.
fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("cli").join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn run(args: &[&str]) -> Output {
    Command::new(BIN)
        .args(args)
        .current_dir(ROOT)
        .env_remove("RUST_LOG")
        .output()
        .expect("the binary runs")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn code(o: &Output) -> i32 {
    o.status.code().expect("exited, not killed by a signal")
}

/// Positions of the first and last `[[waypoint]]` of a mission file, read as plain TOML.
fn end_positions(mission: &Path) -> ([f64; 3], [f64; 3]) {
    let v: toml::Value = toml::from_str(&std::fs::read_to_string(mission).unwrap()).unwrap();
    let wps = v["waypoint"].as_array().unwrap();
    let pos = |w: &toml::Value| -> [f64; 3] {
        let a = w["position"].as_array().unwrap();
        let f = |x: &toml::Value| x.as_float().or_else(|| x.as_integer().map(|i| i as f64)).unwrap();
        [f(&a[0]), f(&a[1]), f(&a[2])]
    };
    (pos(&wps[0]), pos(wps.last().unwrap()))
}

/// Runs `args`; expects exit code 2 and a message on stderr naming the file `name` and
/// `what` (nothing on stdout, no panic).
fn expect_input_error(args: &[&str], name: &str, what: &str) -> String {
    let o = run(args);
    let err = text(&o.stderr);
    assert_eq!(code(&o), 2, "{name}: {err}");
    assert!(err.contains(name), "{name}: names the file: {err}");
    assert!(err.contains(what), "{name}: names `{what}`: {err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(o.stdout.is_empty(), "{name}: {}", text(&o.stdout));
    err
}

fn close(a: &[f64; 3], b: &serde_json::Value, tol: f64) -> bool {
    (0..3).all(|i| (a[i] - b[i].as_f64().unwrap()).abs() < tol)
}

#[test]
fn plan_prints_the_timing_and_the_thrust_extremes() {
    let d = scratch("plan_prints");
    let m = write(&d, "flip.toml", FLIP);
    let o = run(&["plan", m.to_str().unwrap()]);
    let out = text(&o.stdout);
    assert_eq!(code(&o), 0, "{out}\n{}", text(&o.stderr));
    assert!(out.contains("total time  1.2000 s"), "{out}");
    assert!(out.contains("0.6000, 0.6000"), "{out}");
    assert!(
        out.contains("max thrust") && out.contains("min thrust") && out.contains("motor"),
        "{out}"
    );
}

#[test]
fn plan_json_samples_start_and_end_at_the_mission_end_waypoints() {
    let d = scratch("plan_json");
    let m = write(&d, "flip.toml", FLIP);
    let out = d.join("flip.json");
    let o = run(&["plan", m.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(code(&o), 0, "{}", text(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    let (first, last) = end_positions(&m);
    let s = j["samples"].as_array().unwrap();
    assert!(s.len() >= 120, "100 Hz over 1.2 s: {}", s.len());
    assert_eq!(s[0]["t"].as_f64(), Some(0.0));
    assert!((s.last().unwrap()["t"].as_f64().unwrap() - 1.2).abs() < 1e-9);
    assert!(close(&first, &s[0]["pos"], 1e-9), "{}", s[0]["pos"]);
    assert!(
        close(&last, &s.last().unwrap()["pos"], 1e-9),
        "{}",
        s.last().unwrap()["pos"]
    );
    assert_eq!(j["segment_times"], serde_json::json!([0.6, 0.6]));
    assert_eq!(j["segments"].as_array().unwrap().len(), 2);
    assert_eq!(j["segments"][0]["coeffs"]["x"].as_array().unwrap().len(), 10);
    // hover at the start: four equal motor thrusts m g / 4; ends inverted (sigma -1)
    let f0 = s[0]["motors"].as_array().unwrap();
    assert!(
        f0.iter()
            .all(|f| (f.as_f64().unwrap() - 0.58 * 9.81 / 4.0).abs() < 1e-6),
        "{f0:?}"
    );
    assert_eq!(s.last().unwrap()["sigma"].as_f64(), Some(-1.0));
}

#[test]
fn plan_csv_has_a_header_with_units_and_one_row_per_sample() {
    let d = scratch("plan_csv");
    let m = write(&d, "flip.toml", FLIP);
    let out = d.join("sub/flip.csv");
    let o = run(&["plan", m.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(code(&o), 0, "{}", text(&o.stderr));
    let csv = std::fs::read_to_string(&out).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert!(lines[0].starts_with("t_s,x_m,y_m,z_m,"), "{}", lines[0]);
    assert!(lines[0].ends_with("f4_N"), "{}", lines[0]);
    let ncol = lines[0].split(',').count();
    assert!(lines[1..].iter().all(|l| l.split(',').count() == ncol));
    // 100 Hz or faster, time increasing, every cell a number
    let t: Vec<f64> = lines[1..]
        .iter()
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert!(
        t.len() >= 121 && t.windows(2).all(|w| w[1] > w[0] && w[1] - w[0] <= 0.01 + 1e-9),
        "{t:?}"
    );
    assert!(lines[1..]
        .iter()
        .all(|l| l.split(',').all(|c| c.parse::<f64>().is_ok_and(f64::is_finite))));
    let last: Vec<f64> = lines
        .last()
        .unwrap()
        .split(',')
        .take(4)
        .map(|c| c.parse().unwrap())
        .collect();
    let (_, end) = end_positions(&m);
    assert!(
        (last[0] - 1.2).abs() < 1e-9 && (0..3).all(|i| (last[1 + i] - end[i]).abs() < 1e-9),
        "{last:?}"
    );
}

#[test]
fn a_bad_mission_file_names_the_file_and_the_field() {
    let d = scratch("bad_mission");
    for (name, text_, field) in [
        (
            "unknown.toml",
            FLIP.replace("free_fall = true", "freefall = true"),
            "freefall",
        ),
        (
            "type.toml",
            FLIP.replace("sigma = -1", "sigma = \"down\""),
            "sigma",
        ),
        (
            "missing.toml",
            FLIP.replace("position = [0.2, 0.0, 1.27]\n", ""),
            "position",
        ),
        (
            "times.toml",
            FLIP.replace("[0.6, 0.6]", "[0.6]"),
            "timing.segment_times",
        ),
        (
            "syntax.toml",
            FLIP.replace("yaw_deg = 90.0", "yaw_deg = "),
            "yaw_deg",
        ),
        // valid TOML, invalid flight: sigma may only switch at a free-fall waypoint
        ("sigma.toml", FLIP.replace("free_fall = true\n", ""), "sigma"),
    ] {
        let m = write(&d, name, &text_);
        let err = expect_input_error(&["plan", m.to_str().unwrap()], name, field);
        assert!(err.contains("line"), "{name}: gives the line: {err}");
    }
}

#[test]
fn missing_files_and_bad_usage_exit_2() {
    let d = scratch("usage");
    expect_input_error(
        &["plan", "no/such/mission.toml"],
        "no/such/mission.toml",
        "cannot read",
    );
    let m = write(&d, "flip.toml", FLIP);
    let m = m.to_str().unwrap();
    expect_input_error(
        &["plan", m, "--vehicle", "no/such/vehicle.toml"],
        "no/such/vehicle.toml",
        "cannot read",
    );
    let out = d.join("x.txt");
    expect_input_error(
        &["plan", m, "--out", out.to_str().unwrap()],
        "x.txt",
        ".json or .csv",
    );
    assert!(!out.exists());
    assert_eq!(code(&run(&[])), 2);
    assert_eq!(code(&run(&["plan"])), 2);
    assert_eq!(code(&run(&["fly", "x.toml"])), 2);
    assert_eq!(code(&run(&["--help"])), 0);
}

#[test]
fn a_bad_vehicle_file_names_the_file_and_the_field() {
    let d = scratch("bad_vehicle");
    let good =
        std::fs::read_to_string(Path::new(ROOT).join("config/vehicles/acl-variable-pitch.toml")).unwrap();
    let m = write(&d, "flip.toml", FLIP);
    for (name, text_, field) in [
        (
            "neg-mass.toml",
            good.replace("mass = 0.58", "mass = -0.58"),
            "vehicle.mass",
        ),
        (
            "unknown.toml",
            good.replace("arm = 0.175", "arms = 0.175"),
            "arms",
        ),
        ("weak.toml", good.replace("f_max = 3.0", "f_max = 1.0"), "hover"),
    ] {
        let v = write(&d, name, &text_);
        let args = ["plan", m.to_str().unwrap(), "--vehicle", v.to_str().unwrap()];
        expect_input_error(&args, name, field);
    }
}

#[test]
fn the_mission_vehicle_field_is_relative_to_the_mission_file() {
    let d = scratch("vehicle_field");
    let vdir = d.join("vehicles");
    std::fs::create_dir_all(&vdir).unwrap();
    let fixed =
        std::fs::read_to_string(Path::new(ROOT).join("config/vehicles/acl-fixed-pitch.toml")).unwrap();
    write(&vdir, "fp.toml", &fixed);
    let m = write(
        &d,
        "climb.toml",
        &format!(
            "vehicle = \"vehicles/fp.toml\"\n{}",
            FLIP.replace("sigma = -1\n", "").replace("free_fall = true\n", "")
        ),
    );
    let o = run(&["plan", m.to_str().unwrap()]);
    assert_eq!(code(&o), 0, "{}", text(&o.stderr));
    assert!(text(&o.stdout).contains("acl-fixed-pitch"), "{}", text(&o.stdout));
}

/// The shipped reference missions (config/missions/*.toml), sorted.
fn shipped_missions() -> Vec<PathBuf> {
    let dir = Path::new(ROOT).join("config/missions");
    let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|e| e == "toml"))
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

#[test]
fn every_shipped_mission_plans_and_its_samples_end_at_its_waypoints() {
    let d = scratch("shipped");
    for m in shipped_missions() {
        let name = m.file_stem().unwrap().to_str().unwrap().to_string();
        let out = d.join(format!("{name}.json"));
        let o = run(&["plan", m.to_str().unwrap(), "--out", out.to_str().unwrap()]);
        assert_eq!(code(&o), 0, "{name}: {}", text(&o.stderr));
        let j: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
        let s = j["samples"].as_array().unwrap();
        let (first, last) = end_positions(&m);
        assert!(close(&first, &s[0]["pos"], 1e-9), "{name}: {}", s[0]["pos"]);
        assert!(
            close(&last, &s.last().unwrap()["pos"], 1e-9),
            "{name}: {}",
            s.last().unwrap()["pos"]
        );
        let total = j["total_time"].as_f64().unwrap();
        assert!(
            (s.last().unwrap()["t"].as_f64().unwrap() - total).abs() < 1e-9,
            "{name}"
        );
        let sum: f64 = j["segment_times"]
            .as_array()
            .unwrap()
            .iter()
            .map(|t| t.as_f64().unwrap())
            .sum();
        assert!((sum - total).abs() < 1e-9, "{name}: {sum} vs {total}");
    }
}

#[test]
fn sim_flies_the_mission_and_writes_the_flight_log() {
    let d = scratch("sim");
    let m = write(&d, "flip.toml", FLIP);
    let out = d.join("flight.json");
    let o = run(&["sim", m.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    let stdout = text(&o.stdout);
    assert_eq!(code(&o), 0, "{stdout}\n{}", text(&o.stderr));
    for key in [
        "total time",
        "pos error",
        "RMS",
        "overshoot",
        "saturation",
        "failsafes",
    ] {
        assert!(stdout.contains(key), "{key}: {stdout}");
    }
    let j: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    let rows = j["rows"].as_array().unwrap();
    // 1.2 s of reference + settle, one row per 1 kHz tick
    assert!(rows.len() > 1200, "{}", rows.len());
    assert_eq!(rows[0]["t"].as_f64(), Some(0.0));
    let (first, last) = end_positions(&m);
    assert!(
        close(&first, &rows[0]["ref_pos"], 1e-9) && close(&first, &rows[0]["pos"], 1e-9),
        "{}",
        rows[0]
    );
    assert!(
        close(&last, &rows.last().unwrap()["ref_pos"], 1e-9),
        "{}",
        rows.last().unwrap()["ref_pos"]
    );
    let rms = j["summary"]["pos_err_rms"].as_f64().unwrap();
    assert!(rms.is_finite() && rms >= 0.0, "{rms}");
    let csv = d.join("flight.csv");
    let o = run(&["sim", m.to_str().unwrap(), "--out", csv.to_str().unwrap()]);
    assert_eq!(code(&o), 0, "{}", text(&o.stderr));
    let csv = std::fs::read_to_string(&csv).unwrap();
    assert!(csv.starts_with("t_s,pos_x_m,"), "{}", &csv[..80.min(csv.len())]);
    assert_eq!(csv.lines().count(), rows.len() + 1);
}

#[test]
fn sim_refuses_bad_gains_naming_the_vehicle_file_and_the_field() {
    let d = scratch("sim_bad_gains");
    let good =
        std::fs::read_to_string(Path::new(ROOT).join("config/vehicles/acl-variable-pitch.toml")).unwrap();
    let kp = good
        .lines()
        .find(|l| l.trim_start().starts_with("kp = [16"))
        .expect("the position gains line")
        .to_string();
    let v = write(&d, "gains.toml", &good.replace(&kp, "kp = [16.0, -1.0, 16.0]"));
    let m = write(&d, "flip.toml", FLIP);
    expect_input_error(
        &["sim", m.to_str().unwrap(), "--vehicle", v.to_str().unwrap()],
        "gains.toml",
        "control.position.kp",
    );
}

/// A 1 m hover-to-hover climb with free segment times (Fig. 5 layout).
const CLIMB: &str = r#"
name = "test climb"

[[waypoint]]
position = [0.0, 0.0, 0.5]

[[waypoint]]
position = [0.0, 0.0, 1.0]

[[waypoint]]
position = [0.0, 0.0, 1.5]
"#;

#[test]
fn minimum_time_reaches_a_motor_bound_and_variable_pitch_is_faster() {
    let d = scratch("mintime");
    let m = write(&d, "climb.toml", CLIMB);
    let mut totals = vec![];
    for v in ["acl-variable-pitch", "acl-fixed-pitch"] {
        let out = d.join(format!("{v}.json"));
        let vehicle = Path::new(ROOT).join(format!("config/vehicles/{v}.toml"));
        let args = [
            "plan",
            m.to_str().unwrap(),
            "--vehicle",
            vehicle.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        let o = run(&args);
        assert_eq!(code(&o), 0, "{v}: {}", text(&o.stderr));
        assert!(text(&o.stdout).contains("minimum time"), "{}", text(&o.stdout));
        let j: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
        assert_eq!(j["timing"], "minimum-time");
        // optimal: some predicted motor thrust sits on a bound, none beyond (1 mN)
        let (hi, lo) = (
            j["max_thrust"]["thrust"].as_f64().unwrap(),
            j["min_thrust"]["thrust"].as_f64().unwrap(),
        );
        let (f_max, f_min) = (j["f_max"].as_f64().unwrap(), j["f_min"].as_f64().unwrap());
        assert!(hi <= f_max + 1e-3 && lo >= f_min - 1e-3, "{v}: {lo} .. {hi}");
        assert!(
            hi > f_max - 1e-3 || lo < f_min + 1e-3,
            "{v}: no bound active: {lo} .. {hi}"
        );
        let (first, last) = end_positions(&m);
        let s = j["samples"].as_array().unwrap();
        assert!(close(&first, &s[0]["pos"], 1e-9) && close(&last, &s.last().unwrap()["pos"], 1e-9));
        totals.push(j["total_time"].as_f64().unwrap());
    }
    assert!(
        totals[0] < totals[1],
        "variable pitch {} s vs fixed pitch {} s",
        totals[0],
        totals[1]
    );
}

#[test]
fn an_infeasible_mission_exits_1_naming_the_file() {
    let d = scratch("infeasible");
    // inverted flight needs negative thrust: impossible for the fixed-pitch vehicle
    let flip = FLIP
        .replace("mode = \"fixed\"\n", "")
        .replace("segment_times = [0.6, 0.6]\n", "");
    let m = write(&d, "flip-min-time.toml", &flip);
    let vehicle = Path::new(ROOT).join("config/vehicles/acl-fixed-pitch.toml");
    let o = run(&[
        "plan",
        m.to_str().unwrap(),
        "--vehicle",
        vehicle.to_str().unwrap(),
    ]);
    let err = text(&o.stderr);
    assert_eq!(code(&o), 1, "{err}");
    assert!(
        err.contains("flip-min-time.toml") && err.contains("infeasible"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    // and an option out of range is an input error naming the key
    let m = write(
        &d,
        "bad-option.toml",
        &format!("{CLIMB}\n[timing]\nsamples_per_segment = 1\n"),
    );
    expect_input_error(
        &["plan", m.to_str().unwrap()],
        "bad-option.toml",
        "timing.samples_per_segment",
    );
}

#[test]
fn the_readme_examples_are_the_shipped_files_and_they_plan() {
    // GIVEN the ```toml blocks of README.md: the vehicle example (it opens with
    // `[vehicle]`) and the mission example (it has waypoints); other blocks show config
    let readme = std::fs::read_to_string(Path::new(ROOT).join("README.md")).unwrap();
    let blocks: Vec<&str> = readme
        .split("```toml\n")
        .skip(1)
        .map(|b| b.split("```").next().unwrap())
        .collect();
    let vehicles: Vec<&&str> = blocks.iter().filter(|b| b.starts_with("[vehicle]\n")).collect();
    let missions: Vec<&&str> = blocks.iter().filter(|b| b.contains("[[waypoint]]")).collect();
    assert_eq!(
        (vehicles.len(), missions.len()),
        (1, 1),
        "README has one vehicle and one mission example"
    );
    let d = scratch("readme");
    let v = write(&d, "vehicle.toml", vehicles[0]);
    let m = write(&d, "mission.toml", missions[0]);
    // THEN they hold the same values as the shipped files ...
    for (example, shipped) in [
        (&v, "config/vehicles/acl-variable-pitch.toml"),
        (&m, "config/missions/fig2-free-fall-inversion.toml"),
    ] {
        let parse = |p: &Path| toml::from_str::<toml::Value>(&std::fs::read_to_string(p).unwrap()).unwrap();
        assert_eq!(
            parse(example),
            parse(&Path::new(ROOT).join(shipped)),
            "README example vs {shipped}"
        );
    }
    // ... and the command line accepts them
    let o = run(&["plan", m.to_str().unwrap(), "--vehicle", v.to_str().unwrap()]);
    assert_eq!(code(&o), 0, "{}", text(&o.stderr));
}

/// `aerobat fly --mission MISSION --out OUT`.
fn fly_to(mission: &Path, out: &Path) -> Output {
    run(&[
        "fly",
        "--mission",
        mission.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ])
}

#[test]
fn fly_refuses_a_mission_the_stack_cannot_carry_before_starting_it() {
    // GIVEN a valid mission of 40 waypoints (a mission request carries at most 32)
    let dir = scratch("fly_40_waypoints");
    let mut text_of = String::from("name = \"forty\"\n[timing]\nmode = \"fixed\"\nsegment_times = [");
    text_of += &vec!["1.0"; 39].join(", ");
    text_of += "]\n";
    for i in 0..40 {
        text_of += &format!("[[waypoint]]\nposition = [{}, 0.0, 1.0]\n", 0.5 * f64::from(i));
    }
    let m = write(&dir, "forty.toml", &text_of);
    let out = dir.join("forty.mcap");
    // WHEN it is flown
    let o = fly_to(&m, &out);
    // THEN exit 2 naming the file and the limit, and no stack was started (no recording)
    let err = text(&o.stderr);
    assert_eq!(code(&o), 2, "{err}");
    assert!(err.contains("forty.toml") && err.contains("32"), "{err}");
    assert!(!out.exists(), "a recording was started");
    // AND `plan` still plans it offline but says the stack cannot fly it
    let p = run(&["plan", m.to_str().unwrap()]);
    assert_eq!(code(&p), 0, "{}", text(&p.stderr));
    assert!(
        text(&p.stdout).contains("NOT flyable by the stack: 40 waypoints"),
        "{}",
        text(&p.stdout)
    );
}

#[test]
fn fly_with_a_mission_the_planner_refuses_exits_2_with_the_planners_reason() {
    // GIVEN a mission whose second waypoint repeats the first (an empty segment)
    let dir = scratch("fly_repeated_waypoint");
    let m = write(
        &dir,
        "repeat.toml",
        "name = \"repeat\"\n[timing]\nmode = \"fixed\"\nsegment_times = [1.0]\n\
         [[waypoint]]\nposition = [0.0, 0.0, 1.0]\n[[waypoint]]\nposition = [0.0, 0.0, 1.0]\n",
    );
    let out = dir.join("repeat.mcap");
    // WHEN it is flown on the stack
    let o = fly_to(&m, &out);
    // THEN exit 2 (bad input) with the planner's reason naming the waypoint
    let err = text(&o.stderr);
    assert_eq!(code(&o), 2, "{err}");
    assert!(
        err.contains("planner refused") && err.contains("repeats waypoint 0"),
        "{err}"
    );
}

#[test]
fn replay_of_a_recording_without_the_stacks_topics_is_an_error() {
    // GIVEN an MCAP file written by the mcap crate with one foreign JSON topic
    let dir = scratch("replay_foreign");
    let path = dir.join("foreign.mcap");
    {
        let mut w =
            mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(&path).unwrap())).unwrap();
        let ch = w
            .add_channel(0, "/camera/info", "json", &Default::default())
            .unwrap();
        for i in 0..5u64 {
            let header = mcap::records::MessageHeader {
                channel_id: ch,
                sequence: i as u32,
                log_time: i * 1_000_000,
                publish_time: i * 1_000_000,
            };
            w.write_to_known_channel(&header, b"{}").unwrap();
        }
        w.finish().unwrap();
    }
    // WHEN it is replayed (with a config, so only the content can be wrong)
    let o = run(&[
        "replay",
        path.to_str().unwrap(),
        "--in-process",
        "--config",
        "config/stack.toml",
    ]);
    // THEN exit 2 naming the file and the topics it has, instead of "all 0 outputs matched"
    let err = text(&o.stderr);
    assert_eq!(code(&o), 2, "{err}\n{}", text(&o.stdout));
    assert!(
        err.contains("foreign.mcap") && err.contains("/camera/info"),
        "{err}"
    );
    assert!(!text(&o.stdout).contains("matched"), "{}", text(&o.stdout));
}
