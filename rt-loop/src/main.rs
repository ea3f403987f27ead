//! `rt-loop --graph FILE`: the scheduler of a run of the process graph. Exit status 0: the
//! grasp was executed; 2: the episode ended in the safe state (reason on stdout); 1: error.

fn main() -> std::process::ExitCode {
    dlo_graph::process::main("rt-loop", |config| {
        rt_loop::run(config).map(|verdict| if verdict.is_grasp() { 0 } else { 2 })
    })
}
