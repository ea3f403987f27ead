//! The `ros-adapter` executable refuses bad invocations with one line naming what is wrong.

#[test]
fn usage_and_bad_graph_files_are_named() {
    dlo_graph::process::assert_refuses_bad_invocations(
        std::path::Path::new(env!("CARGO_BIN_EXE_ros-adapter")),
        "ros-adapter",
    );
}
