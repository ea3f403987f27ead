//! The process graph of DLOGrasp: its configuration and its launcher.
//!
//! One TOML file ([`GraphConfig`]) configures a whole run: the iceoryx2 prefix the processes
//! meet on, the method configuration, the rt-loop's deadlines and safety limits, the camera
//! source, the perception backend, the simulated scene and the recording. Every process reads
//! the same file (`--graph FILE`) and takes its section; the launcher ([`launch`]) writes it,
//! starts the processes in dependency order, waits for each to announce that its ports exist,
//! supervises them, and stops them cleanly.
#![warn(missing_docs)]

pub mod config;
pub mod launch;
pub mod role;
pub mod ros;

pub use config::{ConfigError, Deadlines, GraphConfig, MethodError, MissingSim, RobotSection};
pub use role::Role;
pub mod process;
