//! The robot of a replay.
//!
//! A recording holds the robot's state after every motion command (and its first state). This
//! process publishes the first recorded state when it starts and then, for the k-th motion
//! command it receives, the state the robot published after the k-th recorded command — with a
//! fresh stamp and otherwise bit for bit as recorded. It also checks each command it receives
//! against the recorded one (everything but the stamps): a replay that commands something else
//! has diverged, which it reports (exit status 3).

use dlo_graph::config::RobotSection;
use dlo_graph::GraphConfig;
use dlo_ipc::wake::TICK;
use dlo_ipc::{monotonic_ns, GraphError, Notify, PortError, WakeError, WakeOn};
use dlo_recorder::{DecodeError, RecordError, Recording};
use shm_schema::services::{self, MOTION_COMMANDS, ROBOT_STATE};
use shm_schema::{MotionCommand, Payload, RobotState, SchemaError};

/// The replayed robot could not run.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The graph's `[robot]` is not a recording: robot-replay serves `source = "recording"`
    /// only (the launcher starts sim-robot for `sim`).
    #[error("robot-replay needs [robot] source = \"recording\" in the graph file")]
    NotARecording,
    /// The recording cannot be opened: check `[robot] path`.
    #[error("cannot read the robot's recording")]
    Recording(#[source] RecordError),
    /// A recorded robot state or command does not decode (a recording of another schema
    /// version: record it again with this build).
    #[error("a message of the robot's recording does not decode")]
    Decode(#[source] DecodeError),
    /// The recording holds no robot state: replay a run that recorded its robot.
    #[error("{}: no robot state recorded", path.display())]
    NoStates {
        /// The recording.
        path: std::path::PathBuf,
    },
    /// The node could not be created.
    #[error(transparent)]
    Node(#[from] GraphError),
    /// A service could not be opened.
    #[error(transparent)]
    Schema(#[from] SchemaError),
    /// A port could not be created or used.
    #[error(transparent)]
    Port(#[from] PortError),
    /// A wake-up event could not be set up or waited on.
    #[error(transparent)]
    Wake(#[from] WakeError),
}

/// What the replayed robot did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReplaySummary {
    /// Commands received.
    pub commands: u64,
    /// Commands that differ from the recorded ones (stamps aside).
    pub diverged: u64,
}

/// The recorded robot states and motion commands of `recording`, in order.
pub fn recorded(
    recording: &Recording,
) -> Result<(Vec<RobotState>, Vec<MotionCommand>), ReplayError> {
    let states = recording
        .messages_on(ROBOT_STATE.name)
        .map(|m| m.decode::<RobotState>().map_err(ReplayError::Decode))
        .collect::<Result<Vec<_>, _>>()?;
    let commands = recording
        .messages_on(MOTION_COMMANDS.name)
        .map(|m| m.decode::<MotionCommand>().map_err(ReplayError::Decode))
        .collect::<Result<Vec<_>, _>>()?;
    if states.is_empty() {
        return Err(ReplayError::NoStates {
            path: recording.path.clone(),
        });
    }
    Ok((states, commands))
}

/// Replays the robot of `config`'s `[robot]` recording until a stop is requested.
pub fn run(config: &GraphConfig) -> Result<ReplaySummary, ReplayError> {
    let Some(RobotSection::Recording { path }) = &config.robot else {
        return Err(ReplayError::NotARecording);
    };
    let recording = Recording::open(path).map_err(ReplayError::Recording)?;
    if let Some(damage) = &recording.damage {
        eprintln!("robot-replay: warning: {damage}; replaying what was read before it");
    }
    let (states, commands) = recorded(&recording)?;
    let node = config.graph.node("robot-replay")?;
    let publisher = services::open_or_create_robot_state(&node.node)?
        .publisher_builder()
        .create()
        .map_err(|e| PortError::create(&ROBOT_STATE, "publisher", e))?;
    let subscriber = services::open_or_create_motion_commands(&node.node)?
        .subscriber_builder()
        .create()
        .map_err(|e| PortError::create(&MOTION_COMMANDS, "subscriber", e))?;
    let on_commands = WakeOn::new(&node, &MOTION_COMMANDS)?;
    let states_sent = Notify::new(&node, &ROBOT_STATE)?;
    dlo_ipc::graph::announce_ready("robot-replay");

    let send = |state: &RobotState| {
        let mut s = *state;
        s.stamp_ns = monotonic_ns();
        publisher
            .send_copy(s)
            .map_err(|e| PortError::transfer(&ROBOT_STATE, "send", e))?;
        states_sent.notify();
        Ok::<(), PortError>(())
    };
    send(&states[0])?;
    let mut summary = ReplaySummary::default();
    while !dlo_ipc::stop::requested() {
        let Some(sample) = subscriber
            .receive()
            .map_err(|e| PortError::transfer(&MOTION_COMMANDS, "receive", e))?
        else {
            on_commands.wait(TICK)?;
            continue;
        };
        let command = *sample.payload();
        drop(sample);
        let k = summary.commands as usize;
        summary.commands += 1;
        match commands.get(k) {
            Some(recorded) if recorded.without_stamps() == command.without_stamps() => {}
            Some(_) => {
                summary.diverged += 1;
                eprintln!(
                    "robot-replay: command {} differs from the recording",
                    command.seq
                );
            }
            None => {
                summary.diverged += 1;
                eprintln!("robot-replay: command {} was not recorded", command.seq);
            }
        }
        match states.get(k + 1) {
            Some(state) => {
                send(state)?;
            }
            None => eprintln!(
                "robot-replay: the recording has no robot state after command {}; no answer",
                command.seq
            ),
        }
    }
    Ok(summary)
}
