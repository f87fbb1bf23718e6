//! `aerobat`: the command line of the Aerobat flight stack.
//!
//! * `aerobat plan MISSION.toml` plans a mission (Sec. IV: closed form for fixed segment
//!   times, Sec. IV.A minimum time), prints the timing and the extreme motor thrusts,
//!   and with `--out` writes the trajectory (JSON or CSV).
//! * `aerobat sim MISSION.toml` plans, then flies the trajectory in the in-process
//!   closed-loop simulator (Sec. III controller, RK4 plant) and prints the tracking
//!   summary; `--out` writes the flight log.
//!
//! * `aerobat launch` starts the flight stack of `config/stack.toml` (one process per
//!   service, supervised and restarted), `aerobat fly` flies one mission on the built-in
//!   simulator in lock-step and prints a flight summary, `aerobat status` lists the
//!   running services, `aerobat mission FILE` sends a mission to a running stack, `aerobat land`, `hold`
//!   and `disarm` an operator's command.
//! * `aerobat replay FILE.mcap` replays a recording through the services (processes or
//!   in-process) and compares every output; `aerobat references` does it for the
//!   reference flights of `recordings/` (`--remake`: fly them again).
//! * `aerobat info FILE.mcap` says what a recording holds and what a replay of it needs.
//! * `aerobat graph` prints the stack's dataflow (service -> topic -> service) from the
//!   services' one declaration of their topics, as a table or Graphviz DOT.
//! * `aerobat plot FILE.mcap --out DIR` draws the paper's figures from a recording (SVG, PNG).
//!
//! Results go to stdout, logs and progress to stderr (`RUST_LOG` filters them). Exit codes:
//! 0 success, 2 bad usage or input (a file that is missing or invalid), 1 the planner or
//! the simulation failed on valid input.

mod embedded;
mod error;
mod graph;
mod info;
mod load;
mod output;
mod plan;
mod plot;
mod references;
mod references_embed;
mod sim;
mod stack;

use clap::{Parser, Subcommand};
use error::CliError;
use std::path::PathBuf;
use std::process::ExitCode;

/// Counts the heap allocations of the services' 1 kHz paths (`aerobat service NAME` is
/// how the supervisor starts them; each reports its count at stop).
#[global_allocator]
static ALLOC: aerobat_runtime::CountingAllocator = aerobat_runtime::CountingAllocator;

/// Aerobat: trajectory generation and control for variable- and fixed-pitch quadrotors
/// (Cutler & How, AIAA GNC 2012).
#[derive(Debug, Parser)]
#[command(name = "aerobat", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Plan a mission: segment times, extreme motor thrusts, optionally the trajectory
    /// (`--out`: `.json` with segment times, coefficients and samples, or `.csv` samples).
    Plan(Files),
    /// Plan a mission, then fly it in the closed-loop simulator and summarise the flight
    /// (`--out`: the flight log, `.json` or `.csv`).
    Sim(Files),
    /// Start the flight stack (every service as its own process), restart a service that
    /// exits, stop in order on Ctrl-C or SIGTERM.
    Launch(stack::StackArgs),
    /// Fly one mission on the whole stack with the simulator in lock-step (take-off,
    /// mission, landing), record it to MCAP and print a flight summary.
    Fly(stack::fly::FlyArgs),
    /// Fly N whole stacks at once (vehicles v1 ... vN, each its own simulator and
    /// recording) with a ground view over Zenoh that sees them all.
    Fleet(stack::fleet::FleetArgs),
    /// The running services of a stack: status, rates, message ages, counters (of this
    /// host, or `--connect` over Zenoh).
    Status {
        #[command(flatten)]
        stack: stack::StackArgs,
        #[command(flatten)]
        remote: stack::remote::RemoteArgs,
    },
    /// Feed a recording's inputs to services (their processes over iceoryx2, or
    /// in-process) and compare every output with the recorded one, bit for bit; exit 1 at
    /// the first divergence.
    Replay(stack::replay::ReplayArgs),
    /// Draw figures like the paper's from a recording (x-z path, motors, z, roll,
    /// estimator error) as SVG and PNG files in `--out`.
    Plot(plot::PlotArgs),
    /// What a recording holds: duration, topics with counts, rates and gaps, the
    /// embedded stack config, vehicle, mission and version, and what a replay needs.
    Info(info::InfoArgs),
    /// The stack's dataflow: which service writes and reads which topic (the one
    /// declaration, `aerobat_nodes::dataflow`), for a config or `--all`, as a table or
    /// Graphviz DOT (`--format dot`).
    Graph(graph::GraphArgs),
    /// Replay the reference flights of `recordings/` (`--remake`: fly them again, print
    /// what changed, replace the files).
    References(references::ReferencesArgs),
    /// Send a mission to a running stack (of this host, or `--connect` over Zenoh);
    /// prints the planner's answer.
    Mission {
        /// The mission file (TOML).
        file: PathBuf,
        #[command(flatten)]
        stack: stack::StackArgs,
        #[command(flatten)]
        remote: stack::remote::RemoteArgs,
    },
    /// Stop where the vehicle can and land straight down (rolling upright first when
    /// inverted); prints the planner's answer.
    Land(CommandArgs),
    /// Stop where the vehicle can and hover there; prints the planner's answer.
    Hold(CommandArgs),
    /// Motors idle and disarmed: on the ground, or with `--force` in the air (an
    /// emergency stop: the vehicle falls).
    Disarm {
        /// Disarm even in the air.
        #[arg(long)]
        force: bool,
        #[command(flatten)]
        args: CommandArgs,
    },
    /// Run one service of the stack in this process (what `launch` starts).
    #[command(hide = true)]
    Service {
        /// sim, estimator, planner, controller, bridge, recorder or gateway.
        name: String,
        #[command(flatten)]
        args: aerobat_runtime::ServiceArgs,
    },
}

/// Where an operator's command goes: a stack of this host, or over Zenoh.
#[derive(Debug, clap::Args)]
struct CommandArgs {
    #[command(flatten)]
    stack: stack::StackArgs,
    #[command(flatten)]
    remote: stack::remote::RemoteArgs,
}

impl CommandArgs {
    /// Sends command `command` (`COMMAND_*`); the answer as text.
    fn send(&self, command: u8, force: bool) -> Result<String, CliError> {
        match &self.remote.connect {
            Some(c) => stack::remote::command(command, force, c, &self.remote),
            None => stack::mission::command(command, force, &self.stack.prefix()),
        }
    }
}

#[derive(Debug, clap::Args)]
struct Files {
    /// The mission file (TOML).
    mission: PathBuf,
    /// Vehicle file (TOML). Default: the mission's `vehicle`, else
    /// config/vehicles/acl-variable-pitch.toml.
    #[arg(long, value_name = "FILE")]
    vehicle: Option<PathBuf>,
    /// Output file, `.json` or `.csv`.
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
}

fn init_logging() {
    use std::io::IsTerminal;
    use tracing_subscriber::EnvFilter;
    // Zenoh's own session notes and connection retries repeat what `--connect`'s error says
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info,zenoh=error"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .with_target(false)
        .without_time()
        .try_init();
}

fn run(cli: Cli) -> Result<(), CliError> {
    let (files, fly) = match cli.command {
        Command::Plan(f) => (f, false),
        Command::Sim(f) => (f, true),
        Command::Launch(a) => return stack::launch(&a.config, a.prefix.as_deref()),
        Command::Fly(a) => {
            let s = stack::fly::run(&a)?;
            print!("{}", stack::fly::report(&s));
            return Ok(());
        }
        Command::Fleet(a) => return stack::fleet::run(&a).map(|t| print!("{t}")),
        Command::Replay(a) => return stack::replay::run(&a).map(|t| print!("{t}")),
        Command::Plot(a) => return plot::run(&a).map(|t| print!("{t}")),
        Command::Info(a) => return info::run(&a).map(|t| print!("{t}")),
        Command::Graph(a) => return graph::run(&a).map(|t| print!("{t}")),
        Command::References(a) => return references::run(&a).map(|_| ()),
        Command::Status { stack: a, remote } => {
            let t = match &remote.connect {
                Some(c) => stack::remote::status(c, &remote)?,
                None => stack::status::run(&a.prefix())?,
            };
            print!("{t}");
            return Ok(());
        }
        Command::Mission {
            file,
            stack: a,
            remote,
        } => {
            let t = match &remote.connect {
                Some(c) => stack::remote::mission(&file, c, &remote)?,
                None => stack::mission::run(&file, &a.prefix())?,
            };
            print!("{t}");
            return Ok(());
        }
        Command::Land(a) => {
            return a
                .send(aerobat_messages::COMMAND_LAND, false)
                .map(|t| print!("{t}"))
        }
        Command::Hold(a) => {
            return a
                .send(aerobat_messages::COMMAND_HOLD, false)
                .map(|t| print!("{t}"))
        }
        Command::Disarm { force, args } => {
            return args
                .send(aerobat_messages::COMMAND_DISARM, force)
                .map(|t| print!("{t}"))
        }
        Command::Service { name, args } => return stack::service(&name, &args),
    };
    if let Some(out) = &files.out {
        output::format_of(out)?; // refuse a bad extension before any work
    }
    let input = load::Input::load(&files.mission, files.vehicle.as_deref())?;
    let planned = plan::plan(&input)?;
    print!("{}", plan::report(&input, &planned));
    if fly {
        return sim::run(&input, &planned, files.out.as_deref());
    }
    if let Some(out) = files.out {
        output::write_plan(&out, &input, &planned)?;
        println!("wrote {}", out.display());
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            // --help and --version exit 0, usage errors 2
            let _ = e.print();
            return ExitCode::from(if e.use_stderr() { 2 } else { 0 });
        }
    };
    if matches!(&cli.command, Command::Service { name, .. } if name == "gateway") {
        // its log also counts the commands Zenoh's access control refuses
        aerobat_service_gateway::refusals::init_tracing();
    }
    init_logging();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(e.code())
        }
    }
}
