//! `aerobat-controller`: the controller service of the flight stack, started by `aerobat launch` or by hand.
use clap::Parser;

/// The controller service of the Aerobat flight stack.
#[derive(Parser)]
#[command(name = "aerobat-controller", version)]
struct Cli {
    #[command(flatten)]
    service: aerobat_runtime::ServiceArgs,
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    match aerobat_service_controller::run(&cli.service) {
        Ok(()) | Err(aerobat_runtime::RuntimeError::Released) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("aerobat-controller: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
