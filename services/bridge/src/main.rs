//! `aerobat-bridge`: the bridge service of the flight stack, started by `aerobat launch` or by hand.
use clap::Parser;

/// Counts the heap allocations of the 1 kHz path (reported at stop).
#[global_allocator]
static ALLOC: aerobat_runtime::CountingAllocator = aerobat_runtime::CountingAllocator;

/// The bridge service of the Aerobat flight stack.
#[derive(Parser)]
#[command(name = "aerobat-bridge", version)]
struct Cli {
    #[command(flatten)]
    service: aerobat_runtime::ServiceArgs,
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    match aerobat_service_bridge::run(&cli.service) {
        Ok(()) | Err(aerobat_runtime::RuntimeError::Released) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("aerobat-bridge: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
