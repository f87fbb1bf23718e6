//! The stack config: the shipped file loads, and bad files are refused with the file and
//! the field named.

use aerobat_nodes::{ClockMode, ConfigError, StackConfig};
use std::path::Path;

fn shipped() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/stack.toml")
}

#[test]
fn shipped_stack_config_loads_with_its_vehicle_and_mission() {
    // GIVEN the shipped config/stack.toml
    // WHEN it is loaded
    let s = StackConfig::load(shipped()).expect("config/stack.toml loads");
    // THEN its clock, vehicle and start mission are those the file names
    assert_eq!(s.config.stack.clock, ClockMode::Lockstep);
    assert_eq!(s.vehicle.vehicle.name, "acl-variable-pitch");
    assert_eq!(s.mission.as_ref().unwrap().name.as_deref(), Some("climb-1m"));
    assert!(s.config.stack.recordings.ends_with("recordings"));
    // and every key of the file is one the defaults also have (the file documents them all)
    let defaults = StackConfig::default();
    assert_eq!(s.config.supervisor, defaults.supervisor);
    assert_eq!(s.config.bridge, defaults.bridge);
    assert_eq!(s.config.lockstep, defaults.lockstep);
}

fn parse_err(text: &str) -> String {
    match StackConfig::parse(text, "bad/stack.toml") {
        Ok(_) => panic!("accepted: {text}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn bad_stack_configs_name_the_file_and_the_field() {
    // GIVEN configs with one mistake each, WHEN parsed, THEN the error names file and field
    let cases = [
        ("[bridge]\ncommand_timeout_s = -1.0\n", "bridge.command_timeout_s"),
        ("[bridge]\ncomand_timeout_s = 0.1\n", "comand_timeout_s"),
        ("[stack]\nclock = \"sometimes\"\n", "clock"),
        ("[stack]\nprefix = \"a b\"\n", "stack.prefix"),
        (
            "[supervisor]\nservices = [\"sim\", \"autopilot\"]\n",
            "supervisor.services[1]",
        ),
        ("[supervisor]\nstandby = [\"sim\"]\n", "supervisor.standby[0]"),
        (
            "[supervisor]\nstandby = [\"estimator\", \"gateway\"]\n",
            "supervisor.standby[1]",
        ),
        (
            "[recorder]\nflush_interval_s = 5.0\n",
            "recorder.flush_interval_s",
        ),
        ("[planner]\nplan_delay_s = 0.0\n", "planner.plan_delay_s"),
        ("[controller]\nperiod_ms = 0\n", "controller.period_ms"),
        ("[sim]\nmocap_dropouts = [[1.0, -2.0]]\n", "sim.mocap_dropouts[0]"),
        ("[lockstep]\nstep_timeout_ms = 0\n", "lockstep.step_timeout_ms"),
        ("[sim]\nhil = \"betaflight\"\n", "sim.hil"),
        (
            "[bridge]\nbackend = \"betaflight\"\n[bridge.betaflight]\nmsp = \"serial:/dev/ttyACM0\"\n",
            "bridge.betaflight.msp",
        ),
        (
            "[bridge]\nbackend = \"betaflight\"\n[bridge.betaflight]\nmsp = \"serial:/dev/ttyACM0:0\"\n",
            "bridge.betaflight.msp",
        ),
        (
            "[bridge]\nbackend = \"betaflight\"\n[bridge.betaflight]\nmsp = \"serial::115200\"\n",
            "bridge.betaflight.msp",
        ),
        (
            "[bridge]\nbackend = \"betaflight\"\n[bridge.betaflight]\nmsp = \"udp:127.0.0.1:5761\"\n",
            "bridge.betaflight.msp",
        ),
        ("[sim]\nhil = \"px5\"\n", "hil"),
        (
            "[stack]\nclock = \"realtime\"\n[sim]\nhil = \"betaflight\"\n[bridge]\nbackend = \"betaflight\"\n\
             [bridge.betaflight.profile]\nthree_d = true\n",
            "sim.hil_reversible",
        ),
        (
            "[bridge]\nbackend = \"betaflight\"\n[bridge.betaflight.profile]\ndeadband_3d_us = 101\n",
            "bridge.betaflight.profile.deadband_3d_us",
        ),
        ("[stack]\nrealtime_priority = 120\n", "stack.realtime_priority"),
        (
            "[recorder.keep_every]\n\"aerobat/imu\" = 10\n",
            "recorder.keep_every.\"aerobat/imu\"",
        ),
        (
            "[recorder.keep_every]\n\"aerobat/estimate\" = 0\n",
            "recorder.keep_every.\"aerobat/estimate\"",
        ),
        ("[recorder]\nmax_file_mb = -1.0\n", "recorder.max_file_mb"),
        ("[recorder]\nmax_file_mb = nan\n", "recorder.max_file_mb"),
        ("[recorder]\nmax_file_mb = 0.01\n", "recorder.max_file_mb"),
        ("[recorder]\nmax_file_s = inf\n", "recorder.max_file_s"),
        ("[recorder]\nmax_file_s = 0.5\n", "recorder.max_file_s"),
        ("[recorder]\nmin_free_mb = -5.0\n", "recorder.min_free_mb"),
        ("[recorder]\nmin_free_mb = nan\n", "recorder.min_free_mb"),
        ("[recorder]\nkeep_files = -1\n", "keep_files"),
        ("[recorder]\nkeep_files = 4\n", "recorder.keep_files"),
        (
            "[recorder]\nmax_file_mb = 512.0\nkeep_files = 1\n",
            "recorder.keep_files",
        ),
        ("[viewer]\nlisten = \"localhost:8765\"\n", "viewer.listen"),
        ("[viewer]\nlisten = \"127.0.0.1\"\n", "viewer.listen"),
        ("[viewer]\nlisten = \"127.0.0.1:99999\"\n", "viewer.listen"),
        ("[viewer]\nlisen = \"127.0.0.1:8765\"\n", "lisen"),
        ("[gateway]\nvehicle = \"a/b\"\n", "gateway.vehicle"),
        ("[gateway]\nmode = \"server\"\n", "gateway.mode"),
        ("[gateway]\nlisten = [\"127.0.0.1:7447\"]\n", "gateway.listen[0]"),
        (
            "[gateway]\nconnect = [\"tcp/1.2.3.4:1\", \"tcp/\"]\n",
            "gateway.connect[1]",
        ),
        ("[gateway]\nqueue = 0\n", "gateway.queue"),
        ("[gateway]\ncomands = true\n", "comands"),
        (
            "[gateway.publish]\n\"aerobat/estimat\" = 20.0\n",
            "gateway.publish.\"aerobat/estimat\"",
        ),
        (
            "[gateway.publish]\n\"aerobat/estimate\" = -1.0\n",
            "gateway.publish.\"aerobat/estimate\"",
        ),
        // a 1 kHz stream at every message only when asked at its own rate
        (
            "[gateway.publish]\n\"aerobat/imu\" = 0.0\n",
            "gateway.publish.\"aerobat/imu\"",
        ),
        // the autopilot's IMU needs an autopilot
        (
            "[estimator]\nimu_source = \"autopilot\"\n",
            "estimator.imu_source",
        ),
        ("[estimator]\nimu_source = \"gps\"\n", "imu_source"),
        ("[estimator]\ngate_chi2 = -1.0\n", "estimator.gate_chi2"),
        (
            "[bridge]\nbackend = \"betaflight\"\n[bridge.betaflight]\nacc_1g = 0.0\n",
            "bridge.betaflight.acc_1g",
        ),
        (
            "[bridge]\nbackend = \"betaflight\"\n[bridge.betaflight]\ngyro_per_dps = nan\n",
            "bridge.betaflight.gyro_per_dps",
        ),
    ];
    for (text, field) in cases {
        let e = parse_err(text);
        assert!(e.contains("bad/stack.toml"), "{e}");
        assert!(e.contains(field), "`{field}` not in: {e}");
    }
}

#[test]
fn the_viewer_is_off_by_default_and_takes_an_address() {
    // GIVEN the default config and one with `[viewer] listen`
    // WHEN parsed, THEN the default serves nothing and the address is the one written
    let off = StackConfig::parse("", "s.toml").unwrap();
    assert_eq!(off.viewer.address(), Ok(None));
    let on = StackConfig::parse("[viewer]\nlisten = \"127.0.0.1:8765\"\n", "s.toml").unwrap();
    let addr = on.viewer.address().unwrap().unwrap();
    assert!(addr.ip().is_loopback());
    assert_eq!(addr.port(), 8765);
}

#[test]
fn a_missing_vehicle_file_is_named_with_the_field_that_names_it() {
    // GIVEN a config naming a vehicle file that does not exist
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("stack.toml");
    std::fs::write(&p, "[stack]\nvehicle = \"nowhere.toml\"\n").unwrap();
    // WHEN loaded THEN the error names the stack file, the field and the missing file
    let e = StackConfig::load(&p).unwrap_err();
    assert!(matches!(
        e,
        ConfigError::Referenced {
            field: "stack.vehicle",
            ..
        }
    ));
    let m = e.to_string();
    assert!(m.contains("stack.toml") && m.contains("nowhere.toml"), "{m}");
}

#[test]
fn the_resolved_config_round_trips_through_toml() {
    // GIVEN the shipped config, resolved
    let s = StackConfig::load(shipped()).unwrap();
    // WHEN written as TOML and read back
    let text = s.config.to_toml();
    let back = StackConfig::parse(&text, "resolved.toml").unwrap();
    // THEN nothing changed (the supervisor hands this text to its services)
    assert_eq!(back, s.config);
}

#[test]
fn resolved_paths_read_as_the_layout() {
    // GIVEN the shipped config, whose recordings folder is `../recordings`
    // WHEN loaded THEN the paths are the folders themselves, without `config/..`
    let s = StackConfig::load(shipped()).unwrap();
    let rec = s.config.stack.recordings.display().to_string();
    assert!(rec.ends_with("recordings") && !rec.contains(".."), "{rec}");
    let parent = s.config.stack.recordings.parent().unwrap();
    assert!(parent.join("config/stack.toml").exists(), "{rec}");
    assert!(
        !s.config.stack.vehicle.display().to_string().contains(".."),
        "{}",
        s.config.stack.vehicle.display()
    );
}

#[test]
fn the_estimator_noise_model_is_its_own_section_and_old_files_keep_theirs() {
    use aerobat_estimator::EstimatorParams;
    // GIVEN a file written before `[estimator.noise]` existed, with its own sim sensors
    let old = "[sim.imu]\ngyro_noise_density = 0.002\n[sim.mocap]\nposition_sigma = 0.004\n";
    // WHEN parsed
    let c = StackConfig::parse(old, "old/stack.toml").unwrap();
    // THEN the estimator is matched to those sensors, as the file meant when written
    let noise = c.estimator.noise.clone().expect("filled from [sim]");
    assert_eq!((noise.imu, noise.mocap), (c.sim.imu.clone(), c.sim.mocap.clone()));
    assert_eq!(
        c.estimator.params(),
        EstimatorParams::matched(&c.sim.imu, &c.sim.mocap)
    );
    assert_eq!(c.estimator.params().mocap_position_sigma, 0.004);

    // GIVEN a file with `[estimator.noise]` (a real vehicle's datasheet) and other sim sensors
    let own = "[sim.mocap]\nposition_sigma = 0.004\n[estimator.noise.mocap]\nposition_sigma = 0.002\n";
    // WHEN parsed, THEN the estimator takes its own section and the sim keeps its own
    let c = StackConfig::parse(own, "own/stack.toml").unwrap();
    assert_eq!(c.estimator.params().mocap_position_sigma, 0.002);
    assert_eq!(c.sim.mocap.position_sigma, 0.004);
    // AND the section survives the round trip the supervisor makes (the recorded config)
    let again = StackConfig::parse(&c.to_toml(), "again/stack.toml").unwrap();
    assert_eq!(again.estimator, c.estimator);

    // GIVEN a bad value in it, WHEN parsed, THEN the error names the estimator's field
    let e = parse_err("[estimator.noise.imu]\ngyro_noise_density = -1.0\n");
    assert!(e.contains("estimator.noise.imu.gyro_noise_density"), "{e}");
    let e = parse_err("[estimator.noise.mocap]\nposition_sigma = -1.0\n");
    assert!(e.contains("estimator.noise.mocap.position_sigma"), "{e}");
    assert!(parse_err("[estimator.noise]\nimu_x = 1\n").contains("imu_x"));
    // GIVEN a bad sensor value in [sim] of a file without the section (so the estimator
    // is given it too), WHEN parsed, THEN the error names [sim], where it was written
    let e = parse_err("[sim.mocap]\nattitude_sigma = -0.1\n");
    assert!(e.contains("sim.mocap.attitude_sigma"), "{e}");
    assert!(!e.contains("estimator"), "{e}");

    // GIVEN a config built in code (no file, nothing filled in)
    let built = StackConfig::default();
    // THEN the estimator's default noise model is [sim]'s default sensors, so in-process
    // flights built from defaults are matched as before the section existed
    assert_eq!(built.estimator.noise, None);
    assert_eq!(
        built.estimator.params(),
        EstimatorParams::matched(&built.sim.imu, &built.sim.mocap)
    );
    // AND `[estimator.filter]`, when given, wins over any noise model
    let f = "[sim.mocap]\nposition_sigma = 0.004\n[estimator.filter]\n";
    let text = format!(
        "{f}{}",
        toml::to_string(&EstimatorParams::matched(&built.sim.imu, &built.sim.mocap,)).unwrap()
    );
    let c = StackConfig::parse(&text, "filter/stack.toml").unwrap();
    assert_eq!(
        c.estimator.noise, None,
        "nothing filled in when the filter is given"
    );
    assert_eq!(
        c.estimator.params().mocap_position_sigma,
        built.sim.mocap.position_sigma
    );
}

#[test]
fn the_betaflight_msp_link_is_a_tcp_address_or_a_serial_device_with_its_baud() {
    use aerobat_nodes::betaflight::MspLink;
    // GIVEN the two forms, WHEN parsed, THEN each gives its parts
    assert_eq!(
        MspLink::parse("tcp:127.0.0.1:5761"),
        Ok(MspLink::Tcp("127.0.0.1:5761".into()))
    );
    assert_eq!(
        MspLink::parse("serial:/dev/serial/by-id/usb-Betaflight_STM32F405:921600"),
        Ok(MspLink::Serial {
            device: "/dev/serial/by-id/usb-Betaflight_STM32F405".into(),
            baud: 921_600
        })
    );
    // AND a wrong one says what was expected
    let e = MspLink::parse("serial:/dev/ttyUSB0:fast").unwrap_err();
    assert!(e.contains("serial:DEVICE:BAUD") && e.contains("fast"), "{e}");
}
