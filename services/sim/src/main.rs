//! `aerobat-sim`: the sim service of the flight stack, started by `aerobat launch` or by hand.
use clap::Parser;

/// Counts the heap allocations of the 1 kHz path (reported at stop).
#[global_allocator]
static ALLOC: aerobat_runtime::CountingAllocator = aerobat_runtime::CountingAllocator;

/// The sim service of the Aerobat flight stack.
#[derive(Parser)]
#[command(name = "aerobat-sim", version)]
struct Cli {
    #[command(flatten)]
    service: aerobat_runtime::ServiceArgs,
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    match aerobat_service_sim::run(&cli.service) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("aerobat-sim: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
