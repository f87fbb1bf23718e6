//! `aerobat fleet --vehicles N`: N whole stacks at once, each flying its mission as
//! `aerobat fly` does (its own simulator, prefix and recording), and a ground view over
//! Zenoh that sees all of them.
//!
//! The fleet command opens a Zenoh router (`--listen`, loopback by default) and starts
//! one `aerobat fly` process per vehicle `v1` ... `vN`, each with the stack config given,
//! changed only where a fleet needs it: prefix `<prefix>-vK`, the gateway in
//! `supervisor.services`, `gateway.vehicle = "vK"`, a Zenoh client of the router,
//! publishing health (2 Hz) and the estimate (10 Hz) unless the config says otherwise.
//! While they fly it prints, every [`VIEW_PERIOD`], the vehicles the ground view sees
//! on the router and their stack times; at the end each vehicle's flight summary. Every
//! vehicle's files go to `--out DIR` (`vK.mcap`, `vK.json`, `vK.stack.toml`, `vK.log`).
//! `--kill vK:SERVICE@WHEN` kills one service of one vehicle mid-flight (as `fly --kill`
//! does): only that vehicle's supervisor restarts it. Exit 0 when every vehicle's `fly`
//! succeeded, else 1 naming them.

use crate::error::CliError;
use aerobat_service_gateway::remote;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// How often the ground view is printed while the fleet flies (wall clock).
pub const VIEW_PERIOD: Duration = Duration::from_secs(2);
/// Most vehicles of one fleet.
pub const MAX_VEHICLES: usize = 16;

/// `aerobat fleet` arguments.
#[derive(Debug, clap::Args)]
pub struct FleetArgs {
    /// Vehicles, 1..=16 (named v1 ... vN).
    #[arg(long, default_value_t = 3)]
    pub vehicles: usize,
    /// The mission each vehicle flies (default: `stack.mission` of the config).
    #[arg(long, value_name = "FILE")]
    pub mission: Option<PathBuf>,
    /// The stack config every vehicle starts from.
    #[arg(long, value_name = "FILE", default_value = "config/stack.toml")]
    pub config: PathBuf,
    /// Where the fleet's Zenoh router listens (the ground connects there too).
    #[arg(long, value_name = "ENDPOINT", default_value = "tcp/127.0.0.1:7450")]
    pub listen: String,
    /// Folder of every vehicle's recording, summary, config and log.
    #[arg(long, value_name = "DIR", default_value = "recordings/fleet")]
    pub out: PathBuf,
    /// Fly on the wall clock instead of in lock-step.
    #[arg(long)]
    pub realtime: bool,
    /// Kill one service of one vehicle mid-flight: `vK:SERVICE@SECONDS` (repeatable).
    #[arg(long = "kill", value_name = "VEHICLE:SERVICE@WHEN")]
    pub kill: Vec<String>,
}

/// One vehicle of the fleet while it flies.
struct Member {
    name: String,
    child: Child,
    summary: PathBuf,
}

/// Runs the fleet; the text to print at the end (summaries), or the error.
pub fn run(a: &FleetArgs) -> Result<String, CliError> {
    if !(1..=MAX_VEHICLES).contains(&a.vehicles) {
        return Err(CliError::input(format!(
            "--vehicles {}: 1..={MAX_VEHICLES}",
            a.vehicles
        )));
    }
    let kills = kills_of(&a.kill, a.vehicles)?;
    let base = super::read_config(&a.config)?;
    std::fs::create_dir_all(&a.out)
        .map_err(|e| CliError::input(format!("--out `{}`: {e}", a.out.display())))?;
    let router = open_router(&a.listen)?;
    let health = remote::health_subscriber(&router, None).map_err(CliError::failure)?;
    let prefix = aerobat_bus::unique_prefix("fleet");
    let mut members = Vec::with_capacity(a.vehicles);
    // each vehicle's prefix is the fleet's own (a `fly` given one leaves it to its
    // caller): its last iceoryx2 files go once its processes are reaped
    let mut owned = Vec::with_capacity(a.vehicles);
    for k in 1..=a.vehicles {
        let name = format!("v{k}");
        let member_prefix = format!("{prefix}-{name}");
        let bus = aerobat_bus::BusConfig::new("fleet").with_prefix(member_prefix.clone());
        owned.push(aerobat_bus::PrivatePrefix::of(&bus).map_err(|e| CliError::failure(e.to_string()))?);
        let cfg_path = a.out.join(format!("{name}.stack.toml"));
        super::write_resolved(&member_config(&base, &name, &a.listen), &cfg_path)?;
        let kill = kills.get(&name).cloned().unwrap_or_default();
        members.push(start(a, &name, &member_prefix, &cfg_path, &kill)?);
    }
    let mut seen = BTreeMap::new();
    let mut last_view = Instant::now();
    while members.iter_mut().any(|m| matches!(m.child.try_wait(), Ok(None))) {
        let listen = VIEW_PERIOD
            .saturating_sub(last_view.elapsed())
            .max(Duration::from_millis(500));
        let h = remote::collect_health(&health, listen);
        eprintln!("ground view: {}", ground_view(&h));
        for (k, _, _) in h.keys() {
            *seen.entry(k.clone()).or_insert(0u32) += 1;
        }
        last_view = Instant::now();
    }
    drop(health);
    let _ = router.close().wait();
    let report = finish(members, &seen);
    drop(owned);
    report
}

/// `vK:SERVICE@WHEN` per vehicle, as `fly --kill` takes them.
fn kills_of(specs: &[String], n: usize) -> Result<BTreeMap<String, Vec<String>>, CliError> {
    let mut out: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for s in specs {
        let Some((v, kill)) = s.split_once(':') else {
            return Err(CliError::input(format!(
                "--kill `{s}`: expected VEHICLE:SERVICE@WHEN"
            )));
        };
        let known = v
            .strip_prefix('v')
            .and_then(|k| k.parse::<usize>().ok())
            .is_some_and(|k| (1..=n).contains(&k));
        if !known {
            return Err(CliError::input(format!(
                "--kill `{s}`: no vehicle `{v}` (v1 ... v{n})"
            )));
        }
        super::faults::parse_kill(kill).map_err(|e| CliError::input(format!("--kill {e}")))?;
        out.entry(v.to_string()).or_default().push(kill.to_string());
    }
    Ok(out)
}

/// The router every vehicle's gateway and the ground view meet at.
fn open_router(listen: &str) -> Result<zenoh::Session, CliError> {
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: String| {
        c.insert_json5(k, &v)
            .map_err(|e| CliError::input(format!("--listen `{listen}`: {e}")))
    };
    set(&mut c, "mode", "\"router\"".into())?;
    set(&mut c, "listen/endpoints", format!("[\"{listen}\"]"))?;
    set(&mut c, "scouting/multicast/enabled", "false".into())?;
    zenoh::open(c)
        .wait()
        .map_err(|e| CliError::failure(format!("cannot open the fleet's Zenoh router on `{listen}`: {e}")))
}

/// `base` as vehicle `name` of a fleet whose router is at `router`.
fn member_config(base: &aerobat_nodes::StackConfig, name: &str, router: &str) -> aerobat_nodes::StackConfig {
    let mut c = base.clone();
    if !c.supervisor.services.iter().any(|s| s == "gateway") {
        // after the recorder, like the shipped order's other readers
        let at = c
            .supervisor
            .services
            .iter()
            .position(|s| s == "recorder")
            .map_or(0, |i| i + 1);
        c.supervisor.services.insert(at, "gateway".into());
    }
    let g = &mut c.gateway;
    g.vehicle = name.to_string();
    g.mode = "client".into();
    g.zenoh_config = PathBuf::new();
    g.listen.clear();
    g.connect = vec![router.to_string()];
    g.publish.entry("aerobat/health".into()).or_insert(2.0);
    g.publish.entry("aerobat/estimate".into()).or_insert(10.0);
    c
}

/// Starts vehicle `name`'s `aerobat fly`.
fn start(a: &FleetArgs, name: &str, prefix: &str, cfg: &Path, kill: &[String]) -> Result<Member, CliError> {
    let exe = std::env::current_exe().map_err(|e| CliError::failure(e.to_string()))?;
    let log_path = a.out.join(format!("{name}.log"));
    let log = std::fs::File::create(&log_path)
        .map_err(|e| CliError::input(format!("`{}`: {e}", log_path.display())))?;
    let summary = a.out.join(format!("{name}.json"));
    let mut c = Command::new(exe);
    c.arg("fly")
        .arg("--config")
        .arg(cfg)
        .args(["--prefix", prefix])
        .arg("--out")
        .arg(a.out.join(format!("{name}.mcap")))
        .arg("--summary")
        .arg(&summary)
        .stdin(Stdio::null())
        .stdout(log.try_clone().map_err(|e| CliError::failure(e.to_string()))?)
        .stderr(log);
    if let Some(m) = &a.mission {
        c.arg("--mission").arg(m);
    }
    if a.realtime {
        c.arg("--realtime");
    }
    for k in kill {
        c.args(["--kill", k]);
    }
    let child = c
        .spawn()
        .map_err(|e| CliError::failure(format!("cannot start vehicle {name}: {e}")))?;
    Ok(Member {
        name: name.to_string(),
        child,
        summary,
    })
}

/// One line: each vehicle seen, its services and its newest stack time.
fn ground_view(h: &BTreeMap<(String, u32, u32), aerobat_messages::ServiceHealth>) -> String {
    let mut per: BTreeMap<&str, (usize, u64)> = BTreeMap::new();
    for ((v, _, _), s) in h {
        let e = per.entry(v.as_str()).or_insert((0, 0));
        e.0 += 1;
        e.1 = e.1.max(s.header.stamp_ns);
    }
    if per.is_empty() {
        return "no vehicle yet".into();
    }
    let parts: Vec<String> = per
        .iter()
        .map(|(v, (n, t))| format!("{v} ({n} services, t = {:.1} s)", *t as f64 * 1e-9))
        .collect();
    format!("{} vehicle(s): {}", per.len(), parts.join(", "))
}

/// Waits for every vehicle and reports each summary; an error names the vehicles whose
/// `fly` failed.
fn finish(members: Vec<Member>, seen: &BTreeMap<String, u32>) -> Result<String, CliError> {
    let mut out = format!(
        "ground view saw {} vehicle(s): {}\n",
        seen.len(),
        seen.keys().cloned().collect::<Vec<_>>().join(", ")
    );
    let mut failed = vec![];
    for mut m in members {
        let ok = m.child.wait().is_ok_and(|s| s.success());
        let s: serde_json::Value = std::fs::read_to_string(&m.summary)
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or(serde_json::Value::Null);
        out.push_str(&format!(
            "{}: {}, tracking max {} m, {} restart(s), {} failsafe episode(s), landed {}\n",
            m.name,
            if ok { "ok" } else { "FAILED" },
            s["tracking_max_m"],
            s["restarts"],
            s["failsafe_episodes"],
            s["landed"]
        ));
        if !ok {
            failed.push(m.name);
        }
    }
    if failed.is_empty() {
        Ok(out)
    } else {
        eprint!("{out}");
        Err(CliError::failure(format!(
            "vehicle(s) {} failed (their logs: --out DIR/vK.log)",
            failed.join(", ")
        )))
    }
}
