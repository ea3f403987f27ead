//! The errors of recording and reading, and the damage report of a recording that was read only
//! in part.

use std::path::{Path, PathBuf};

/// What can go wrong when writing, reading or recording a recording.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file could not be opened, created, read or written: check the path, its folder and
    /// the permissions (and, when writing, the free space).
    #[error("{}: {action}: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What was attempted (`cannot open`, `cannot create`, …).
        action: &'static str,
        /// The operating system's reason (in the message, not as a `source`, so that an error
        /// chain does not print it twice).
        error: std::io::Error,
    },
    /// The file is not an MCAP file at all (empty, or it does not start with the MCAP magic
    /// bytes): pass a recording written by the `recorder`.
    #[error("{}: not an MCAP recording: {reason}", path.display())]
    NotMcap {
        /// The file.
        path: PathBuf,
        /// Why not.
        reason: String,
    },
    /// The MCAP writer refused a record (a write after an earlier failure, or an I/O error while
    /// writing): the file holds every message written before; check the disk.
    #[error("{}: cannot write the recording: {detail}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The writer's reason.
        detail: String,
    },
    /// A message was written for a service the recording has no channel for (not in
    /// `shm_schema::services::ALL`): record only the graph's services.
    #[error("no channel for service `{service}` in the recording: it is not one of shm_schema::services::ALL")]
    UnknownService {
        /// The service name.
        service: String,
    },
    /// The bytes given for a message do not fit the service's payload type.
    #[error("message for `{topic}` has the wrong size: {detail}")]
    Payload {
        /// The topic (service name).
        topic: &'static str,
        /// What does not fit.
        detail: String,
    },
    /// The recorder's iceoryx2 node could not be created (bad prefix, resources).
    #[error(transparent)]
    Graph(#[from] dlo_ipc::GraphError),
    /// A service could not be opened or created: another schema version or QoS on the same
    /// prefix (rebuild all processes from one shm-schema), or iceoryx2 resources.
    #[error(transparent)]
    Schema(#[from] shm_schema::SchemaError),
    /// A subscriber could not be created or could not receive: too many subscribers on the
    /// service (its `max_subscribers`: is another recorder running on the prefix?), or a
    /// corrupt service; see the cause.
    #[error(transparent)]
    Port(#[from] dlo_ipc::PortError),
    /// The wake-up events of the services could not be listened or waited on (see the cause).
    #[error(transparent)]
    Wake(#[from] dlo_ipc::WakeError),
}

impl RecordError {
    pub(crate) fn io(path: &Path, action: &'static str, source: std::io::Error) -> Self {
        RecordError::Io {
            path: path.to_path_buf(),
            action,
            error: source,
        }
    }
}

/// Where and why reading a recording stopped before its regular end. Every message that was
/// completely written before [`Damage::offset`] has been read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{}: damaged at byte {offset}: {reason}", path.display())]
pub struct Damage {
    /// The file.
    pub path: PathBuf,
    /// Byte offset of the first record that could not be read (or of the end of the file when
    /// it ends between records).
    pub offset: u64,
    /// What is wrong there.
    pub reason: String,
}

/// A recorded message does not decode as the type asked for.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// The message holds another type (another service, or another schema version).
    #[error("topic `{topic}`, message {sequence}: holds `{found}`, not `{expected}`")]
    WrongType {
        /// The topic.
        topic: String,
        /// The message's sequence number on its channel.
        sequence: u32,
        /// The type asked for.
        expected: &'static str,
        /// The type recorded.
        found: String,
    },
    /// A fixed-size decode of a slice message, or a slice decode of a fixed-size one: use
    /// `decode_slice` for frames, masks and depth, `decode` for the others.
    #[error("topic `{topic}`, message {sequence}: {detail}")]
    Shape {
        /// The topic.
        topic: String,
        /// The message's sequence number on its channel.
        sequence: u32,
        /// What was asked and what the channel holds.
        detail: String,
    },
    /// The bytes do not have the length the type needs (a recording from another build).
    #[error("topic `{topic}`, message {sequence}: {detail}")]
    Length {
        /// The topic.
        topic: String,
        /// The message's sequence number on its channel.
        sequence: u32,
        /// Which length is wrong.
        detail: String,
    },
}
