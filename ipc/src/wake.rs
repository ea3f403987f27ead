//! Waiting for the graph without spinning: the wake-up event.
//!
//! Every process of the graph holds one [`Wake`]: after it publishes, it calls
//! [`Wake::notify`]; where it used to sleep between polls of its subscribers, it calls
//! [`Wake::wait`], which returns as soon as any process of the graph has published (or after
//! the timeout). The wake-up carries no data and correctness never depends on it: a woken
//! process polls its subscribers as before, and a notification that is lost (or a publisher
//! that never notifies, such as a test harness) only delays a reader until its wait times out,
//! [`TICK`] at most. The stop flag is looked at once per wait, so Ctrl-C is seen within a tick.
//!
//! A wait consumes every notification that has arrived, and a notification sent between a
//! process's last poll and its wait is kept until that wait, so the pattern
//! `loop { poll; wait }` never misses a publication.

use std::time::Duration;

use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::service::ipc;

use crate::GraphNode;

/// The longest a [`Wake::wait`] blocks: the bound on how late a reader sees a publication that
/// was not notified, and on how late a loop sees a stop request.
pub const TICK: Duration = Duration::from_millis(10);

/// The wake-up event of a process: one notifier and one listener on
/// [`shm_schema::services::WAKE`].
#[derive(Debug)]
pub struct Wake {
    notifier: Notifier<ipc::Service>,
    listener: Listener<ipc::Service>,
}

impl Wake {
    /// Opens (or creates) the graph's wake-up service on `node`'s prefix, with one notifier and
    /// one listener.
    pub fn new(node: &GraphNode) -> Result<Self, String> {
        let service =
            shm_schema::services::open_or_create_wake(&node.node).map_err(|e| e.to_string())?;
        let name = shm_schema::services::WAKE.name;
        let notifier = service
            .notifier_builder()
            .create()
            .map_err(|e| format!("{name}: cannot create a notifier: {e:?}"))?;
        let listener = service
            .listener_builder()
            .create()
            .map_err(|e| format!("{name}: cannot create a listener: {e:?}"))?;
        Ok(Wake { notifier, listener })
    }

    /// Tells every process of the graph that something was published. A failure is not an
    /// error of the publication: readers see the sample at their next timeout instead.
    pub fn notify(&self) {
        // Ignored on purpose, see above: the wake-up is a latency hint, never the data path.
        let _ = self.notifier.notify();
    }

    /// Blocks until some process notifies, `timeout` passes, or [`TICK`] passes, whichever is
    /// first, and consumes every notification that has arrived. An interrupting signal ends the
    /// wait early (the caller looks at the stop flag). `true`: woken by a notification. The
    /// error is the listener's failure.
    pub fn wait(&self, timeout: Duration) -> Result<bool, String> {
        let timeout = timeout.min(TICK);
        match self.listener.timed_wait(|_| {}, timeout) {
            Ok(n) => Ok(n > 0),
            Err(ListenerWaitError::InterruptSignal) => Ok(false),
            Err(e) => Err(format!(
                "{}: waiting for a wake-up failed: {e:?}",
                shm_schema::services::WAKE.name
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::monotonic_ns;

    fn prefix(tag: &str) -> String {
        format!("dlo_wake_{tag}_{}_", std::process::id())
    }

    #[test]
    fn a_notification_is_kept_for_the_next_wait_and_consumed_by_it() {
        let p = prefix("notify");
        let a = GraphNode::new(&p, "a").unwrap();
        let b = GraphNode::new(&p, "b").unwrap();
        let wa = Wake::new(&a).unwrap();
        let wb = Wake::new(&b).unwrap();
        assert!(
            !wb.wait(Duration::from_millis(1)).unwrap(),
            "nothing was sent"
        );
        // Sent before the wait (between a poll and the wait, in a process's loop): kept.
        wa.notify();
        assert!(wb.wait(Duration::from_secs(5)).unwrap());
        // Consumed by that wait.
        assert!(!wb.wait(Duration::from_millis(1)).unwrap());
        // Several notifications before one wait are one wake-up.
        wa.notify();
        wa.notify();
        assert!(wb.wait(Duration::from_secs(5)).unwrap());
        assert!(!wb.wait(Duration::from_millis(1)).unwrap());
        // Every listener of the graph is woken, the notifier's own included.
        wb.notify();
        assert!(wa.wait(Duration::from_secs(5)).unwrap());
        assert!(wb.wait(Duration::from_secs(5)).unwrap());
    }

    #[test]
    fn a_wait_without_notification_lasts_the_shorter_of_timeout_and_tick() {
        let p = prefix("tick");
        let a = GraphNode::new(&p, "a").unwrap();
        let w = Wake::new(&a).unwrap();
        let t0 = monotonic_ns();
        assert!(!w.wait(Duration::from_secs(60)).unwrap());
        let waited = monotonic_ns() - t0;
        assert!(
            waited >= TICK.as_nanos() as u64,
            "returned after {waited} ns"
        );
        let t0 = monotonic_ns();
        assert!(!w.wait(Duration::from_millis(2)).unwrap());
        assert!(monotonic_ns() - t0 >= 2_000_000);
    }

    #[test]
    fn a_notification_from_another_thread_wakes_a_blocked_wait() {
        let p = prefix("thread");
        let b = GraphNode::new(&p, "b").unwrap();
        let wb = Wake::new(&b).unwrap();
        let (tx, rx) = std::sync::mpsc::channel::<()>();
        let p2 = p.clone();
        let notifier = std::thread::spawn(move || {
            let a = GraphNode::new(&p2, "a").unwrap();
            let wa = Wake::new(&a).unwrap();
            tx.send(()).unwrap();
            // Give the listener time to block, then wake it.
            std::thread::sleep(Duration::from_millis(3));
            wa.notify();
        });
        rx.recv().unwrap();
        let mut woken = false;
        for _ in 0..100 {
            if wb.wait(Duration::from_secs(1)).unwrap() {
                woken = true;
                break;
            }
        }
        notifier.join().unwrap();
        assert!(woken, "the notification never arrived");
    }
}
