//! `robot-replay --graph FILE`: the robot of a replay.

fn main() -> std::process::ExitCode {
    dlo_graph::process::main("robot-replay", |config| {
        robot_replay::run(config).map(|s| u8::from(s.diverged > 0) * 3)
    })
}
