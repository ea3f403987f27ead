//! What every rosrust process of the project shares (the ros-adapter, the simulated HSR):
//! joining the master, advertising, and subscribing into one bounded channel that the process's
//! main loop drains (rosrust calls each callback on a thread of its own).

use crossbeam_channel::{Sender, TrySendError};

/// A ROS operation failed.
#[derive(Debug, thiserror::Error)]
pub enum RosError {
    /// The ROS master cannot be reached or the node cannot register: is `roscore` running at
    /// `ROS_MASTER_URI`?
    #[error("cannot join the ROS master at {uri}: {detail}")]
    Master {
        /// `ROS_MASTER_URI`.
        uri: String,
        /// rosrust's reason.
        detail: String,
    },
    /// A topic could not be advertised or subscribed.
    #[error("{topic}: cannot {action}: {detail}")]
    Topic {
        /// The topic.
        topic: String,
        /// `advertise` or `subscribe`.
        action: &'static str,
        /// rosrust's reason.
        detail: String,
    },
}

/// Joins the master at `ROS_MASTER_URI` as the node `name` (rosrust's signal handling off: the
/// process's own stop flag ends it).
pub fn join(name: &str) -> Result<(), RosError> {
    rosrust::try_init_with_options(name, false).map_err(|e| RosError::Master {
        uri: std::env::var("ROS_MASTER_URI").unwrap_or_else(|_| "(ROS_MASTER_URI unset)".into()),
        detail: e.to_string(),
    })
}

/// A publisher on `topic` (queue of 4), latched or not.
pub fn advertise<T: rosrust::Message>(
    topic: &str,
    latched: bool,
) -> Result<rosrust::Publisher<T>, RosError> {
    let mut publisher = rosrust::publish(topic, 4).map_err(|e| RosError::Topic {
        topic: topic.into(),
        action: "advertise",
        detail: e.to_string(),
    })?;
    publisher.set_latching(latched);
    Ok(publisher)
}

/// Subscribes `topic` (rosrust queue `queue`); each message goes into `tx` as `wrap` makes it.
/// A full channel drops the message and says so on stderr, naming `node` and the topic.
pub fn subscribe<T: rosrust::Message, M: Send + 'static>(
    node: &'static str,
    topic: &str,
    queue: usize,
    tx: &Sender<M>,
    wrap: impl Fn(T) -> M + Send + 'static,
) -> Result<rosrust::Subscriber, RosError> {
    let tx = tx.clone();
    let name = topic.to_string();
    rosrust::subscribe(topic, queue, move |m: T| {
        if let Err(TrySendError::Full(_)) = tx.try_send(wrap(m)) {
            eprintln!("{node}: {name}: message dropped (the main loop is behind)");
        }
    })
    .map_err(|e| RosError::Topic {
        topic: topic.into(),
        action: "subscribe",
        detail: e.to_string(),
    })
}
