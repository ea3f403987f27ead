//! `sim-perception --graph FILE`: the simulator's perception emulation for a run of the graph.

fn main() -> std::process::ExitCode {
    dlo_graph::process::main("sim-perception", |config| {
        sim_perception::run(config).map(|_| 0)
    })
}
