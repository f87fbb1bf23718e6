//! `aerobat-gateway`: the Zenoh gateway of the flight stack, started by `aerobat launch` or by hand.
use clap::Parser;

/// The Zenoh gateway of the Aerobat flight stack.
#[derive(Parser)]
#[command(name = "aerobat-gateway", version)]
struct Cli {
    #[command(flatten)]
    service: aerobat_runtime::ServiceArgs,
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    aerobat_service_gateway::refusals::init_tracing();
    match aerobat_service_gateway::run(&cli.service) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("aerobat-gateway: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
