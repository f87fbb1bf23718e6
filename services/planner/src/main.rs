//! `aerobat-planner`: the planner service of the flight stack, started by `aerobat launch` or by hand.
use clap::Parser;

/// The planner service of the Aerobat flight stack.
#[derive(Parser)]
#[command(name = "aerobat-planner", version)]
struct Cli {
    #[command(flatten)]
    service: aerobat_runtime::ServiceArgs,
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    match aerobat_service_planner::run(&cli.service) {
        Ok(()) | Err(aerobat_runtime::RuntimeError::Released) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("aerobat-planner: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
