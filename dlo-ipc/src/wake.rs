//! Waiting for a service without spinning: the wake-up events.
//!
//! Every data service of the graph has a wake-up event of the same name
//! ([`shm_schema::services::open_or_create_wake`]). A publisher calls [`Notify::notify`] after it
//! sends; a reader that found nothing calls [`WakeOn::wait`] (one service) or
//! [`WakeOnAny::wait`] (several, the recorder) instead of sleeping, and returns as soon as a
//! publisher of that service has sent (or after the timeout). Only the readers of a service
//! wake when it is published.
//!
//! The wake-up carries no data and correctness never depends on it: a woken reader polls its
//! subscribers as before, and a notification that is lost (or a publisher that never notifies,
//! such as a test harness) only delays a reader until its wait times out, [`TICK`] at most. The
//! stop flag is looked at once per wait, so Ctrl-C is seen within a tick.
//!
//! A wait consumes every notification that has arrived, and a notification sent between a
//! reader's last poll and its wait is kept until that wait, so the pattern
//! `loop { poll; wait }` never misses a publication. A process that reads a service only
//! after another (the optimiser reads a frame's pose before its mask) waits on the later one.
//!
//! Neither [`Notify::notify`] nor [`WakeOn::wait`] allocates (the rt-loop's no-allocation test
//! covers both); [`WakeOnAny::wait`] does (iceoryx2's `WaitSet` collects the ready descriptors in
//! a vector), which is why the rt-loop holds one [`WakeOn`] per phase instead.
//!
//! # A bounded spin before blocking
//! A reader blocked in the kernel is woken tens of microseconds after the notification (the
//! kernel, and on a virtual machine the hypervisor, has to wake its idle core). A publication
//! that comes soon after a reader started waiting need not pay that: [`WakeOn::wait`] first
//! polls its listener for the port's *spin* ([`WakeOn::with_spin`]; [`GraphNode::wake_spin`],
//! set from `graph.toml`'s `[graph] wake_spin_us`, by default [`DEFAULT_SPIN`]) and only then
//! blocks. The spin is bounded twice so that an idle graph keeps giving its CPU back: by the
//! port's spin (at most [`MAX_SPIN`]) and by a rule — a wait spins only when the previous wait
//! of the same port ended by a publication. A port whose wait timed out (nothing was published
//! for a [`TICK`]) blocks at once until its next publication, so a reader idling for seconds
//! costs no spinning at all, and a busy one at most one spin per publication.
//!
//! ```
//! use std::time::Duration;
//! use dlo_ipc::{GraphNode, Notify, WakeOn};
//! use shm_schema::services::MASKS;
//! let prefix = format!("dlo_wake_doc_{}_", std::process::id());
//! let node = GraphNode::new(&prefix, "doc")?.with_wake_spin(Duration::from_micros(100));
//! let notify = Notify::new(&node, &MASKS)?;
//! let wake = WakeOn::new(&node, &MASKS)?; // spins 100 µs, the node's spin
//! assert_eq!(wake.spin(), Duration::from_micros(100));
//! notify.notify();
//! assert!(wake.wait(Duration::from_secs(1))?); // seen while spinning, without blocking
//! let wake = wake.with_spin(Duration::ZERO); // this port: block at once
//! assert!(!wake.wait(Duration::from_millis(1))?);
//! # drop((notify, wake, node));
//! # dlo_ipc::graph::cleanup(&prefix)?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::cell::Cell;
use std::time::Duration;

use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::{
    CallbackProgression, SignalHandlingMode, WaitSet, WaitSetBuilder, WaitSetGuard,
};
use iceoryx2::service::ipc;
use shm_schema::services::{self, ServiceSpec};
use shm_schema::SchemaError;

use crate::{monotonic_ns, GraphNode, Iceoryx2Error, PortError};

/// A wake-up event could not be set up or waited on.
#[derive(Debug, thiserror::Error)]
pub enum WakeError {
    /// The wake-up event service could not be opened or created (see the cause: another
    /// schema version on the prefix, or iceoryx2 resources).
    #[error("`{service}`: cannot open its wake-up event")]
    Service {
        /// The data service whose wake-up event it is.
        service: &'static str,
        /// Why.
        #[source]
        source: SchemaError,
    },
    /// Its notifier or listener could not be created.
    #[error(transparent)]
    Port(#[from] PortError),
    /// Waiting failed (iceoryx2 could not read the event): restart the run.
    #[error("`{service}`: waiting for its wake-up event failed (restart the run)")]
    Wait {
        /// The data service (or `every service` for a [`WakeOnAny`]).
        service: &'static str,
        /// iceoryx2's error.
        #[source]
        source: Iceoryx2Error,
    },
    /// The wait set of a [`WakeSet`] could not be created or its listeners attached (iceoryx2
    /// resources: too many open file descriptors?).
    #[error("cannot set up the wait set of the wake-up events (iceoryx2 resources)")]
    WaitSet {
        /// iceoryx2's error.
        #[source]
        source: Iceoryx2Error,
    },
}

fn open(node: &GraphNode, spec: &ServiceSpec) -> Result<WakeService, WakeError> {
    services::open_or_create_wake(&node.node, spec).map_err(|source| WakeError::Service {
        service: spec.name,
        source,
    })
}

type WakeService = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;

/// The longest a wait blocks: the bound on how late a reader sees a publication that was not
/// notified, and on how late a loop sees a stop request.
pub const TICK: Duration = Duration::from_millis(10);

/// How long a [`WakeOn::wait`] polls before it blocks unless its node or port says otherwise
/// (see the module docs, "A bounded spin before blocking"). 50 µs: longer than the kernel's
/// wake-up takes (the `handoff` benchmark: p99 ≈ 100 µs on a loaded 2-core VM, ≈ 25 µs quiet),
/// short enough that a port costs at most 0.5 % of a core per [`TICK`] of publications.
pub const DEFAULT_SPIN: Duration = Duration::from_micros(50);

/// The longest spin a port may be given (a tenth of a [`TICK`]): beyond it a reader would spend
/// a noticeable share of a core polling, and a longer wait is what blocking is for.
pub const MAX_SPIN: Duration = Duration::from_millis(1);

/// The notifier of one service's wake-up event: held by a publisher of the service.
#[derive(Debug)]
pub struct Notify {
    notifier: Notifier<ipc::Service>,
}

impl Notify {
    /// Opens (or creates) the wake-up event of `spec` on `node`'s prefix and its notifier.
    pub fn new(node: &GraphNode, spec: &ServiceSpec) -> Result<Self, WakeError> {
        let notifier = open(node, spec)?
            .notifier_builder()
            .create()
            .map_err(|e| PortError::create(spec, "wake-up notifier", e))?;
        Ok(Notify { notifier })
    }

    /// Wakes the readers of the service. A failure is not an error of the publication: readers
    /// see the sample at their next timeout instead.
    pub fn notify(&self) {
        // Ignored on purpose, see above: the wake-up is a latency hint, never the data path.
        let _ = self.notifier.notify();
    }
}

/// The listener of one service's wake-up event: held by a reader of the service.
#[derive(Debug)]
pub struct WakeOn {
    listener: Listener<ipc::Service>,
    service: &'static str,
    /// How long a wait polls before it blocks (at most [`MAX_SPIN`]).
    spin: Duration,
    /// Whether the last wait ended by a publication, so that the next one spins first.
    active: Cell<bool>,
}

impl WakeOn {
    /// Opens (or creates) the wake-up event of `spec` on `node`'s prefix and its listener; its
    /// waits spin for the node's [`GraphNode::wake_spin`] before they block.
    pub fn new(node: &GraphNode, spec: &ServiceSpec) -> Result<Self, WakeError> {
        let listener = open(node, spec)?
            .listener_builder()
            .create()
            .map_err(|e| PortError::create(spec, "wake-up listener", e))?;
        Ok(WakeOn {
            listener,
            service: spec.name,
            spin: node.wake_spin(),
            active: Cell::new(true),
        })
    }

    /// This port with its own spin before blocking (clamped to [`MAX_SPIN`]; zero: block at
    /// once, as before the spin existed).
    #[must_use]
    pub fn with_spin(mut self, spin: Duration) -> Self {
        self.spin = spin.min(MAX_SPIN);
        self
    }

    /// How long a wait of this port polls before it blocks.
    pub fn spin(&self) -> Duration {
        self.spin
    }

    /// Waits until a publisher of the service notifies, `timeout` passes, or [`TICK`] passes,
    /// whichever is first, and consumes every notification that has arrived. An interrupting
    /// signal ends the wait early (the caller looks at the stop flag). `true`: woken by a
    /// notification. The error is the listener's failure (building it allocates; the wait
    /// itself does not).
    ///
    /// It first polls for the port's [`spin`](Self::spin) (never beyond `timeout`), if the
    /// previous wait ended by a notification, and blocks only when nothing came meanwhile (see
    /// the module docs).
    pub fn wait(&self, timeout: Duration) -> Result<bool, WakeError> {
        self.wait_spinning(timeout, self.spin)
    }

    /// [`WakeOn::wait`] with `spin` (clamped to [`MAX_SPIN`]) instead of the port's spin for
    /// this one wait.
    pub fn wait_spinning(&self, timeout: Duration, spin: Duration) -> Result<bool, WakeError> {
        let timeout = timeout.min(TICK);
        let spin = if self.active.get() {
            timeout.min(spin).min(MAX_SPIN)
        } else {
            Duration::ZERO
        };
        if self.spin_for(spin)? {
            return Ok(true);
        }
        let woken = match self.listener.timed_wait(|_| {}, timeout - spin) {
            Ok(n) => n > 0,
            Err(ListenerWaitError::InterruptSignal) => false,
            Err(e) => return Err(self.failed(e)),
        };
        self.active.set(woken);
        Ok(woken)
    }

    /// Polls the listener for up to `spin`; `true` when a notification came (consumed).
    fn spin_for(&self, spin: Duration) -> Result<bool, WakeError> {
        if spin.is_zero() {
            return Ok(false);
        }
        let spin_ns = u64::try_from(spin.as_nanos()).unwrap_or(u64::MAX);
        let start = monotonic_ns();
        loop {
            if self.drain()? {
                return Ok(true);
            }
            if monotonic_ns().saturating_sub(start) >= spin_ns {
                return Ok(false);
            }
            std::hint::spin_loop();
        }
    }

    /// Consumes the notifications that have arrived, without blocking; `true` if there were any.
    fn drain(&self) -> Result<bool, WakeError> {
        match self.listener.try_wait(|_| {}) {
            Ok(n) => Ok(n > 0),
            Err(ListenerWaitError::InterruptSignal) => Ok(false),
            Err(e) => Err(self.failed(e)),
        }
    }

    fn failed(&self, e: ListenerWaitError) -> WakeError {
        WakeError::Wait {
            service: self.service,
            source: Box::new(e),
        }
    }
}

/// The listeners of several services' wake-up events and the wait set they are waited on in;
/// [`WakeSet::attach`] gives the [`WakeOnAny`] that waits.
pub struct WakeSet {
    listeners: Vec<WakeOn>,
    waitset: WaitSet<ipc::Service>,
}

impl std::fmt::Debug for WakeSet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WakeSet")
            .field("listeners", &self.listeners)
            .finish_non_exhaustive()
    }
}

impl WakeSet {
    /// A listener on the wake-up event of each of `specs`, and a wait set.
    pub fn new(node: &GraphNode, specs: &[ServiceSpec]) -> Result<Self, WakeError> {
        let listeners = specs
            .iter()
            .map(|spec| WakeOn::new(node, spec))
            .collect::<Result<Vec<_>, _>>()?;
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| WakeError::WaitSet {
                source: Box::new(e),
            })?;
        Ok(WakeSet { listeners, waitset })
    }

    /// Attaches every listener to the wait set, for as long as the returned waiter lives.
    pub fn attach(&self) -> Result<WakeOnAny<'_>, WakeError> {
        let guards = self
            .listeners
            .iter()
            .map(|l| self.waitset.attach_notification(&l.listener))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| WakeError::WaitSet {
                source: Box::new(e),
            })?;
        Ok(WakeOnAny {
            set: self,
            _guards: guards,
        })
    }
}

/// Waits on the wake-up events of a [`WakeSet`] together.
pub struct WakeOnAny<'a> {
    set: &'a WakeSet,
    _guards: Vec<WaitSetGuard<'a, 'a, ipc::Service>>,
}

impl std::fmt::Debug for WakeOnAny<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WakeOnAny")
            .field("set", self.set)
            .finish_non_exhaustive()
    }
}

impl WakeOnAny<'_> {
    /// Blocks until a publisher of any of the services notifies, `timeout` passes, or [`TICK`]
    /// passes, whichever is first, and consumes every notification that has arrived on any of
    /// them. `true`: woken by a notification.
    pub fn wait(&self, timeout: Duration) -> Result<bool, WakeError> {
        self.set
            .waitset
            .wait_and_process_once_with_timeout(
                |_| CallbackProgression::Continue,
                timeout.min(TICK),
            )
            .map_err(|e| WakeError::Wait {
                service: "every service",
                source: Box::new(e),
            })?;
        let mut woken = false;
        for l in &self.set.listeners {
            woken |= l.drain()?;
        }
        Ok(woken)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::monotonic_ns;
    use shm_schema::services::{CAMERA_FRAMES, MASKS, SPLINE_STATES};

    fn prefix(tag: &str) -> String {
        format!("dlo_wake_{tag}_{}_", std::process::id())
    }

    #[test]
    fn a_notification_is_kept_for_the_next_wait_and_consumed_by_it() {
        let p = prefix("notify");
        let a = GraphNode::new(&p, "a").unwrap();
        let b = GraphNode::new(&p, "b").unwrap();
        let notify = Notify::new(&a, &CAMERA_FRAMES).unwrap();
        let wake = WakeOn::new(&b, &CAMERA_FRAMES).unwrap();
        assert!(
            !wake.wait(Duration::from_millis(1)).unwrap(),
            "nothing was sent"
        );
        // Sent before the wait (between a poll and the wait, in a process's loop): kept.
        notify.notify();
        assert!(wake.wait(Duration::from_secs(5)).unwrap());
        // Consumed by that wait.
        assert!(!wake.wait(Duration::from_millis(1)).unwrap());
        // Several notifications before one wait are one wake-up.
        notify.notify();
        notify.notify();
        assert!(wake.wait(Duration::from_secs(5)).unwrap());
        assert!(!wake.wait(Duration::from_millis(1)).unwrap());
    }

    #[test]
    fn only_the_readers_of_the_published_service_wake() {
        let p = prefix("only");
        let a = GraphNode::new(&p, "a").unwrap();
        let b = GraphNode::new(&p, "b").unwrap();
        let frames = Notify::new(&a, &CAMERA_FRAMES).unwrap();
        let on_frames = WakeOn::new(&b, &CAMERA_FRAMES).unwrap();
        let on_masks = WakeOn::new(&b, &MASKS).unwrap();
        let on_frames_too = WakeOn::new(&a, &CAMERA_FRAMES).unwrap();
        frames.notify();
        assert!(!on_masks.wait(Duration::from_millis(1)).unwrap());
        // Every reader of the service, in any node.
        assert!(on_frames.wait(Duration::from_secs(5)).unwrap());
        assert!(on_frames_too.wait(Duration::from_secs(5)).unwrap());
    }

    #[test]
    fn a_wait_without_notification_lasts_the_shorter_of_timeout_and_tick() {
        let p = prefix("tick");
        let a = GraphNode::new(&p, "a").unwrap();
        let w = WakeOn::new(&a, &CAMERA_FRAMES).unwrap();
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

        let set = WakeSet::new(&a, &[MASKS, SPLINE_STATES]).unwrap();
        let any = set.attach().unwrap();
        let t0 = monotonic_ns();
        assert!(!any.wait(Duration::from_secs(60)).unwrap());
        let waited = monotonic_ns() - t0;
        assert!(
            waited >= TICK.as_nanos() as u64,
            "returned after {waited} ns"
        );
    }

    #[test]
    fn a_wait_on_several_services_wakes_on_each_and_consumes_all() {
        let p = prefix("any");
        let a = GraphNode::new(&p, "a").unwrap();
        let b = GraphNode::new(&p, "b").unwrap();
        let masks = Notify::new(&a, &MASKS).unwrap();
        let splines = Notify::new(&a, &SPLINE_STATES).unwrap();
        let set = WakeSet::new(&b, &[CAMERA_FRAMES, MASKS, SPLINE_STATES]).unwrap();
        let any = set.attach().unwrap();
        assert!(!any.wait(Duration::from_millis(1)).unwrap());
        masks.notify();
        assert!(any.wait(Duration::from_secs(5)).unwrap());
        assert!(!any.wait(Duration::from_millis(1)).unwrap());
        splines.notify();
        assert!(any.wait(Duration::from_secs(5)).unwrap());
        // Both at once: one wait takes both.
        masks.notify();
        splines.notify();
        assert!(any.wait(Duration::from_secs(5)).unwrap());
        assert!(!any.wait(Duration::from_millis(1)).unwrap());
    }

    #[test]
    fn a_wait_spins_only_after_a_publication_and_the_spin_is_bounded() {
        let p = prefix("spin");
        let a = GraphNode::new(&p, "a").unwrap();
        assert_eq!(a.wake_spin(), DEFAULT_SPIN);
        let b = GraphNode::new(&p, "b")
            .unwrap()
            .with_wake_spin(Duration::from_micros(300));
        let notify = Notify::new(&a, &MASKS).unwrap();
        let wake = WakeOn::new(&b, &MASKS).unwrap();
        assert_eq!(wake.spin(), Duration::from_micros(300), "the node's spin");
        assert!(wake.active.get(), "a fresh port spins on its first wait");
        // Nothing published: the spin, then the block, then the timeout; the port goes idle.
        let t0 = monotonic_ns();
        assert!(!wake.wait(Duration::from_millis(2)).unwrap());
        assert!(monotonic_ns() - t0 >= 2_000_000);
        assert!(
            !wake.active.get(),
            "a timed-out port blocks at once next time"
        );
        // Idle: the notification is taken by the blocking wait, and the port is active again.
        notify.notify();
        assert!(wake.wait(Duration::from_secs(5)).unwrap());
        assert!(wake.active.get());
        // Active: a notification already there is taken while spinning.
        notify.notify();
        assert!(wake.wait(Duration::from_secs(5)).unwrap());
        assert!(wake.active.get());
        assert!(!wake.wait(Duration::from_millis(1)).unwrap(), "consumed");
        // Per port and per wait; never beyond MAX_SPIN.
        let wake = wake.with_spin(Duration::from_secs(1));
        assert_eq!(wake.spin(), MAX_SPIN);
        let t0 = monotonic_ns();
        assert!(!wake
            .wait_spinning(Duration::from_millis(1), Duration::ZERO)
            .unwrap());
        assert!(monotonic_ns() - t0 >= 1_000_000);
        let c = GraphNode::new(&p, "c")
            .unwrap()
            .with_wake_spin(Duration::from_secs(1));
        assert_eq!(c.wake_spin(), MAX_SPIN);
    }

    /// A waiter on `name`'s node spinning `spin`, notified from another thread `delay` after
    /// the notifier's node exists: whether the wait ever returned woken.
    fn woken_from_another_thread(name: &str, spin: Duration, delay: Duration) -> bool {
        let p = prefix(name);
        let b = GraphNode::new(&p, "b").unwrap();
        let wake = WakeOn::new(&b, &SPLINE_STATES).unwrap().with_spin(spin);
        let (tx, rx) = std::sync::mpsc::channel::<()>();
        let p2 = p.clone();
        let notifier = std::thread::spawn(move || {
            let a = GraphNode::new(&p2, "a").unwrap();
            let notify = Notify::new(&a, &SPLINE_STATES).unwrap();
            tx.send(()).unwrap();
            std::thread::sleep(delay);
            notify.notify();
        });
        rx.recv().unwrap();
        let woken = (0..100).any(|_| wake.wait(Duration::from_secs(1)).unwrap());
        notifier.join().unwrap();
        woken
    }

    #[test]
    fn a_spinning_wait_sees_a_notification_from_another_thread() {
        // Within the waiter's spin, most of the time (and woken by the kernel otherwise).
        assert!(
            woken_from_another_thread("spin_thread", MAX_SPIN, Duration::from_micros(200)),
            "the notification never arrived"
        );
    }

    #[test]
    fn a_notification_from_another_thread_wakes_a_blocked_wait() {
        // Time for the listener to block, then the wake-up.
        assert!(
            woken_from_another_thread("thread", Duration::ZERO, Duration::from_millis(3)),
            "the notification never arrived"
        );
    }
}
