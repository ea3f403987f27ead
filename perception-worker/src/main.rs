//! `perception-worker --graph FILE`: masks and relative depth for a run of the process graph.

fn main() -> std::process::ExitCode {
    dlo_graph::process::main("perception-worker", |config| {
        perception_worker::run(config).map(|_| 0)
    })
}
