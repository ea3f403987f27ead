//! The iceoryx2 node of a process on its graph's file prefix.
//!
//! Every run of the process graph gets its own iceoryx2 *prefix* (the start of every file
//! iceoryx2 creates in `/dev/shm` and `/tmp/iceoryx2`). Processes of one run find each other on
//! it; two runs, or a test beside a demo, never share a service; and a run that crashed leaves
//! nothing that a new run trips over. [`cleanup`] removes what dead processes left behind.

use std::io::Write;
use std::time::Duration;

use iceoryx2::config::Config;
use iceoryx2::node::{Node, NodeState, NodeView};
use iceoryx2::prelude::*;
use iceoryx2::service::ipc;

use crate::wake::{DEFAULT_ANNOUNCED_SPIN, DEFAULT_SPIN, MAX_SPIN};
use crate::Iceoryx2Error;

/// Setting up the node failed.
#[derive(Debug, thiserror::Error)]
pub enum GraphError {
    /// The prefix is not a valid file-name start: use letters, digits and `_`.
    #[error("iceoryx2 prefix `{prefix}` is not a valid file name: use letters, digits and `_`")]
    Prefix {
        /// The prefix.
        prefix: String,
        /// iceoryx2's reason.
        #[source]
        source: Iceoryx2Error,
    },
    /// iceoryx2 could not create the node: the name is not a valid node name, or resources
    /// (permissions or space in `/dev/shm` and `/tmp/iceoryx2`) are missing.
    #[error("cannot create the iceoryx2 node `{name}` on prefix `{prefix}` (check /dev/shm and /tmp/iceoryx2)")]
    Node {
        /// Node name.
        name: String,
        /// The prefix.
        prefix: String,
        /// iceoryx2's reason.
        #[source]
        source: Iceoryx2Error,
    },
}

/// The iceoryx2 configuration of a graph: the defaults with `prefix` as the global prefix.
pub fn config(prefix: &str) -> Result<Config, GraphError> {
    let mut config = Config::default();
    config.global.prefix = FileName::new(prefix.as_bytes()).map_err(|e| GraphError::Prefix {
        prefix: prefix.to_string(),
        source: Box::new(e),
    })?;
    Ok(config)
}

/// A process's node on a graph prefix.
#[derive(Debug)]
pub struct GraphNode {
    /// The iceoryx2 node (inter-process services).
    pub node: Node<ipc::Service>,
    /// The graph's prefix.
    pub prefix: String,
    /// The node's name (the process's role: `rt-loop`, `perception-worker`, …).
    pub name: String,
    /// How long the wake-up waits of its ports spin before they block ([`crate::wake`]).
    wake_spin: Duration,
    /// How long they poll for an announced publication ([`crate::wake`]).
    wake_announced_spin: Duration,
}

impl GraphNode {
    /// Creates the node `name` on `prefix`. iceoryx2's own signal handling is off: the process
    /// handles SIGINT/SIGTERM through [`crate::stop`].
    pub fn new(prefix: &str, name: &str) -> Result<Self, GraphError> {
        let config = config(prefix)?;
        let node_error = |source: Iceoryx2Error| GraphError::Node {
            name: name.to_string(),
            prefix: prefix.to_string(),
            source,
        };
        let node_name = NodeName::new(name).map_err(|e| node_error(Box::new(e)))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| node_error(Box::new(e)))?;
        Ok(GraphNode {
            node,
            prefix: prefix.to_string(),
            name: name.to_string(),
            wake_spin: DEFAULT_SPIN,
            wake_announced_spin: DEFAULT_ANNOUNCED_SPIN,
        })
    }

    /// This node with `spin` as the spin before blocking of the wake-up listeners made on it
    /// afterwards (clamped to [`MAX_SPIN`]; default [`DEFAULT_SPIN`]). A listener can still be
    /// given its own ([`crate::WakeOn::with_spin`]).
    #[must_use]
    pub fn with_wake_spin(mut self, spin: Duration) -> Self {
        self.wake_spin = spin.min(MAX_SPIN);
        self
    }

    /// The spin before blocking of the wake-up listeners made on this node.
    pub fn wake_spin(&self) -> Duration {
        self.wake_spin
    }

    /// This node with `spin` as the spin for an announced publication of the wake-up
    /// listeners made on it afterwards (clamped to [`MAX_SPIN`]; default
    /// [`DEFAULT_ANNOUNCED_SPIN`]). A listener can still be given its own
    /// ([`crate::WakeOn::with_announced_spin`]).
    #[must_use]
    pub fn with_wake_announced_spin(mut self, spin: Duration) -> Self {
        self.wake_announced_spin = spin.min(MAX_SPIN);
        self
    }

    /// The spin for an announced publication of the wake-up listeners made on this node.
    pub fn wake_announced_spin(&self) -> Duration {
        self.wake_announced_spin
    }
}

/// Prints the line a launcher waits for (`ready <name>`) once the process's ports exist.
pub fn announce_ready(name: &str) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "ready {name}");
    let _ = out.flush();
}

/// A node's name from its details (`?` when they cannot be read).
fn name_of(details: &Option<iceoryx2::node::NodeDetails>) -> String {
    details
        .as_ref()
        .map_or_else(|| "?".to_string(), |d| d.name().to_string())
}

/// What [`nodes`] found on a prefix.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct NodeCensus {
    /// Names of the live nodes.
    pub alive: Vec<String>,
    /// Names of the nodes whose process died without cleaning up.
    pub dead: Vec<String>,
}

/// The nodes on `prefix`, alive and dead (a dead node's process ended without dropping it:
/// crashed or killed).
pub fn nodes(prefix: &str) -> Result<NodeCensus, GraphError> {
    let config = config(prefix)?;
    let mut census = NodeCensus::default();
    let _ = Node::<ipc::Service>::list(&config, |state| {
        match state {
            NodeState::Alive(view) => census.alive.push(name_of(view.details())),
            NodeState::Dead(view) => census.dead.push(name_of(view.details())),
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => {}
        }
        CallbackProgression::Continue
    });
    census.alive.sort();
    census.dead.sort();
    Ok(census)
}

/// Removes what dead processes left on `prefix` (their nodes, ports and the services only they
/// held) and, when no live node remains, every file of the prefix in `/dev/shm` and
/// `/tmp/iceoryx2`. Returns the names of the dead nodes removed.
pub fn cleanup(prefix: &str) -> Result<Vec<String>, GraphError> {
    let config = config(prefix)?;
    let mut removed = Vec::new();
    let mut alive = 0usize;
    let _ = Node::<ipc::Service>::list(&config, |state| {
        match state {
            NodeState::Dead(view) => {
                let name = name_of(view.details());
                if view
                    .blocking_remove_stale_resources(std::time::Duration::from_secs(1))
                    .is_ok()
                {
                    removed.push(name);
                }
            }
            NodeState::Alive(_) => alive += 1,
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => {}
        }
        CallbackProgression::Continue
    });
    if alive == 0 && !prefix.is_empty() {
        for dir in ["/dev/shm", "/tmp/iceoryx2"] {
            remove_prefixed(std::path::Path::new(dir), prefix);
        }
    }
    removed.sort();
    Ok(removed)
}

/// Files and folders under `dir` (recursively) whose name starts with `prefix`.
pub fn leftovers(prefix: &str) -> Vec<std::path::PathBuf> {
    let mut found = Vec::new();
    for dir in ["/dev/shm", "/tmp/iceoryx2"] {
        collect_prefixed(std::path::Path::new(dir), prefix, &mut found);
    }
    found.sort();
    found
}

fn collect_prefixed(dir: &std::path::Path, prefix: &str, found: &mut Vec<std::path::PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        if entry.file_name().to_string_lossy().starts_with(prefix) {
            found.push(path);
        } else if path.is_dir() {
            collect_prefixed(&path, prefix, found);
        }
    }
}

fn remove_prefixed(dir: &std::path::Path, prefix: &str) {
    let mut found = Vec::new();
    collect_prefixed(dir, prefix, &mut found);
    for path in found {
        if path.is_dir() {
            let _ = std::fs::remove_dir_all(&path);
        } else {
            let _ = std::fs::remove_file(&path);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_node_lives_on_its_prefix_and_leaves_nothing() {
        let prefix = format!("dlot_{}_graphnode_", std::process::id());
        {
            let node = GraphNode::new(&prefix, "unit-test").unwrap();
            assert_eq!(node.name, "unit-test");
            let census = nodes(&prefix).unwrap();
            assert_eq!(census.alive, vec!["unit-test".to_string()]);
            assert!(census.dead.is_empty());
        }
        cleanup(&prefix).unwrap();
        assert!(nodes(&prefix).unwrap().alive.is_empty());
        assert_eq!(leftovers(&prefix), Vec::<std::path::PathBuf>::new());
    }

    #[test]
    fn a_bad_prefix_is_named() {
        let err = GraphNode::new("bad/prefix", "x").unwrap_err();
        assert!(err.to_string().contains("bad/prefix"), "{err}");
    }
}
