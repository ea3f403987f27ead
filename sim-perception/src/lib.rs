//! sim-perception: the simulator's stand-in for the perception of the process graph.
//!
//! The robot's perception is `perception-worker` with the ONNX models; in simulation this
//! process takes its place. It runs perception-worker's own loop ([`perception_worker::serve`])
//! with the simulator's perception emulation ([`Emulated`]) as its backend, so the frames are
//! received and the masks and depth published exactly as on the robot, while the simulator
//! stays out of the robot's processes (`cargo tree -p perception-worker` holds no `hsr-sim`).
//!
//! Its node is `sim-perception`; the launcher starts it for `[perception] backend = "emulated"`.
#![warn(missing_docs)]

mod emulated;

pub use emulated::{Emulated, EmulatedError};

use dlo_graph::{GraphConfig, MissingSim, Role};
use dlo_ipc::GraphError;
use perception_worker::{PerceptionSummary, ServeError};

/// sim-perception could not run.
#[derive(Debug, thiserror::Error)]
pub enum SimPerceptionError {
    /// The emulation needs the `[sim]` section (scene and perception model).
    #[error(transparent)]
    MissingSim(#[from] MissingSim),
    /// The node could not be created.
    #[error(transparent)]
    Node(#[from] GraphError),
    /// The emulation could not be set up (see the cause).
    #[error("cannot set up the emulated perception")]
    Setup(#[source] EmulatedError),
    /// Serving it failed.
    #[error(transparent)]
    Serve(#[from] ServeError),
}

/// Runs the emulated perception of `config`'s `[sim]` until a stop is requested.
pub fn run(config: &GraphConfig) -> Result<PerceptionSummary, SimPerceptionError> {
    let sim = config.sim("sim-perception")?;
    let node = config.graph.node(Role::SimPerception.name())?;
    let backend = Emulated::new(
        &node,
        &sim.scene,
        &sim.perception,
        &sim.robot,
        sim.image_divisor,
    )
    .map_err(SimPerceptionError::Setup)?;
    Ok(perception_worker::serve(
        &node,
        backend,
        config.graph.episode,
    )?)
}
