//! `aerobat-recorder`: the recorder service of the flight stack, started by `aerobat launch` or by hand.
use clap::Parser;

/// The recorder service of the Aerobat flight stack.
#[derive(Parser)]
#[command(name = "aerobat-recorder", version)]
struct Cli {
    #[command(flatten)]
    service: aerobat_runtime::ServiceArgs,
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    match aerobat_service_recorder::run(&cli.service) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("aerobat-recorder: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
