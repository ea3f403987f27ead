//! `sim-robot --graph FILE`: the simulated HSR of a run of the process graph.

fn main() -> std::process::ExitCode {
    dlo_graph::process::main("sim-robot", |config| sim_robot::run(config).map(|_| 0))
}
