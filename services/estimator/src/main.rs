//! `aerobat-estimator`: the estimator service of the flight stack, started by `aerobat launch` or by hand.
use clap::Parser;

/// Counts the heap allocations of the 1 kHz path (reported at stop).
#[global_allocator]
static ALLOC: aerobat_runtime::CountingAllocator = aerobat_runtime::CountingAllocator;

/// The estimator service of the Aerobat flight stack.
#[derive(Parser)]
#[command(name = "aerobat-estimator", version)]
struct Cli {
    #[command(flatten)]
    service: aerobat_runtime::ServiceArgs,
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    match aerobat_service_estimator::run(&cli.service) {
        Ok(()) | Err(aerobat_runtime::RuntimeError::Released) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("aerobat-estimator: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
