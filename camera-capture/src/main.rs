//! `camera-capture --graph FILE`: the camera of a run of the process graph.

fn main() -> std::process::ExitCode {
    dlo_graph::process::main("camera-capture", |config| {
        camera_capture::run(config).map(|_| 0)
    })
}
