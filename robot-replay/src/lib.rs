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
use dlo_ipc::{monotonic_ns, port_error as err, GraphNode, Notify, WakeOn};
use dlo_recorder::Recording;
use shm_schema::services::{self, MOTION_COMMANDS, ROBOT_STATE};
use shm_schema::{MotionCommand, Payload, RobotState};

/// What the replayed robot did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReplaySummary {
    /// Commands received.
    pub commands: u64,
    /// Commands that differ from the recorded ones (stamps aside).
    pub diverged: u64,
}

/// The recorded robot states and motion commands of `recording`, in order.
pub fn recorded(recording: &Recording) -> Result<(Vec<RobotState>, Vec<MotionCommand>), String> {
    let states = recording
        .messages_on(ROBOT_STATE.name)
        .map(|m| m.decode::<RobotState>().map_err(|e| e.to_string()))
        .collect::<Result<Vec<_>, _>>()?;
    let commands = recording
        .messages_on(MOTION_COMMANDS.name)
        .map(|m| m.decode::<MotionCommand>().map_err(|e| e.to_string()))
        .collect::<Result<Vec<_>, _>>()?;
    if states.is_empty() {
        return Err(format!(
            "{}: no robot state recorded",
            recording.path.display()
        ));
    }
    Ok((states, commands))
}

/// Replays the robot of `config`'s `[robot]` recording until a stop is requested.
pub fn run(config: &GraphConfig) -> Result<ReplaySummary, String> {
    let Some(RobotSection::Recording { path }) = &config.robot else {
        return Err("robot-replay needs [robot] source = \"recording\" in the graph file".into());
    };
    let recording = Recording::open(path).map_err(|e| e.to_string())?;
    if let Some(damage) = &recording.damage {
        eprintln!("robot-replay: warning: {damage}; replaying what was read before it");
    }
    let (states, commands) = recorded(&recording)?;
    let node = GraphNode::new(&config.graph.prefix, "robot-replay").map_err(|e| e.to_string())?;
    let publisher = services::open_or_create_robot_state(&node.node)
        .map_err(|e| e.to_string())?
        .publisher_builder()
        .create()
        .map_err(|e| err("robot state publisher", e))?;
    let subscriber = services::open_or_create_motion_commands(&node.node)
        .map_err(|e| e.to_string())?
        .subscriber_builder()
        .create()
        .map_err(|e| err("motion command subscriber", e))?;
    let on_commands = WakeOn::new(&node, &MOTION_COMMANDS)?;
    let states_sent = Notify::new(&node, &ROBOT_STATE)?;
    dlo_ipc::graph::announce_ready("robot-replay");

    let send = |state: &RobotState| {
        let mut s = *state;
        s.stamp_ns = monotonic_ns();
        publisher.send_copy(s).map_err(|e| err("robot state", e))?;
        states_sent.notify();
        Ok::<(), String>(())
    };
    send(&states[0])?;
    let mut summary = ReplaySummary::default();
    while !dlo_ipc::stop::requested() {
        let Some(sample) = subscriber
            .receive()
            .map_err(|e| err("motion commands", e))?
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
