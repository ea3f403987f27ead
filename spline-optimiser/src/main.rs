//! `spline-optimiser --graph FILE`: the spline of a run of the process graph.

fn main() -> std::process::ExitCode {
    dlo_graph::process::main("spline-optimiser", |config| {
        spline_optimiser::run(config).map(|_| 0)
    })
}
