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
//! # An announced publication
//! A spin after the previous publication does not help a reader whose publications come tens
//! of milliseconds apart (the graph's frames): it has blocked long before the next one, and the
//! kernel's wake-up (60–90 µs at the median on this project's 2-core VM after an idle pause,
//! 150–200 µs at the p99) lies inside every hand-off. A publisher that knows a publication is
//! coming *announces* it ([`Notify::announce`]) when its production starts: the camera before
//! it renders or copies a frame, the perception-worker when it has received the frame a mask
//! will come from (before inference). A reader
//! remembers, per port, how long its last five announcements took to be published, blocks
//! until the median of those delays less the port's announced spin ([`WakeOn::with_announced_spin`],
//! [`GraphNode::wake_announced_spin`], by default [`DEFAULT_ANNOUNCED_SPIN`], at most [`MAX_SPIN`])
//! and polls from then on until as long after it; a publication outside that window is seen as
//! before, by the kernel's wake-up. The blocking part waits in `ppoll` on the listener's socket,
//! whose timer is precise (iceoryx2's `timed_wait` rounds to whole timer ticks, milliseconds).
//! A reader that can tell from shared memory whether its sample is there ([`WakeOn::wait_for`]
//! with the subscriber's `has_samples`) polls that instead of the socket, so a publication is
//! seen within a poll of shared memory rather than of a system call.
//!
//! What it costs: at most twice the announced spin of polling per announced publication, none
//! for an idle graph (nothing is announced). An announcement whose publication never comes
//! stays pending until the next publication or announcement after its window. An
//! announcement and a publication taken by the same poll count as the publication.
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
    CallbackProgression, EventId, FileDescriptorBased, SignalHandlingMode, WaitSet, WaitSetBuilder,
    WaitSetGuard,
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

/// How long a reader polls for an announced publication unless its node or port says
/// otherwise (see the module docs, "An announced publication"): [`MAX_SPIN`], longer than the
/// camera's write of a 1280 × 960 frame (≈ 0.75 ms). The spin ends when the publication comes.
pub const DEFAULT_ANNOUNCED_SPIN: Duration = MAX_SPIN;

/// The event of a publication ([`Notify::notify`]).
const SENT: EventId = EventId::new(0);

/// The event of a publication to come ([`Notify::announce`]).
const ANNOUNCED: EventId = EventId::new(1);

/// What one look at a listener found.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct Seen {
    /// A publication was notified.
    sent: bool,
    /// A publication was announced.
    announced: bool,
    /// A signal interrupted the wait.
    interrupted: bool,
}

impl Seen {
    fn take(&mut self, id: EventId) {
        if id == ANNOUNCED {
            self.announced = true;
        } else {
            self.sent = true;
        }
    }
}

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
        let _ = self.notifier.notify_with_custom_event_id(SENT);
    }

    /// Tells the readers of the service that a publication follows within their announced
    /// spin (at most [`MAX_SPIN`]; call it right before writing a large sample into its loan),
    /// so that a blocked reader is awake and polling when it comes (the module docs, "An
    /// announced publication"). The publication is notified as always ([`Notify::notify`]).
    /// A failure is ignored, as [`Notify::notify`]'s is.
    pub fn announce(&self) {
        let _ = self.notifier.notify_with_custom_event_id(ANNOUNCED);
    }
}

/// The listener of one service's wake-up event: held by a reader of the service.
#[derive(Debug)]
pub struct WakeOn {
    listener: Listener<ipc::Service>,
    service: &'static str,
    /// How long a wait polls before it blocks (at most [`MAX_SPIN`]).
    spin: Duration,
    /// The half-width of the polling window around an announced publication (at most
    /// [`MAX_SPIN`]).
    announced_spin: Duration,
    /// Whether the last wait ended by a publication, so that the next one spins first.
    active: Cell<bool>,
    /// When the pending announcement was seen ([`monotonic_ns`]), while one is.
    announced_at: Cell<Option<u64>>,
    /// The last delays from an announcement to its publication, as seen here.
    delays: Cell<Delays>,
    /// Publications seen while polling and while blocked (the effect of the spins).
    polled: Cell<u64>,
    blocked: Cell<u64>,
    /// `ready` reported a publication whose notification had not come yet: that notification
    /// is not another publication.
    owed: Cell<bool>,
}

/// How many announcement → publication delays a port remembers for its prediction.
const DELAYS: usize = 5;

/// The last [`DELAYS`] announcement → publication delays of a port (ns), oldest overwritten.
#[derive(Debug, Clone, Copy, Default)]
struct Delays {
    values: [u64; DELAYS],
    /// How many of `values` hold a delay.
    len: usize,
    /// Where the next delay goes.
    next: usize,
}

impl Delays {
    fn push(&mut self, delay: u64) {
        self.values[self.next] = delay;
        self.next = (self.next + 1) % DELAYS;
        self.len = (self.len + 1).min(DELAYS);
    }

    /// The median of the delays held; `None` before the first.
    fn median(&self) -> Option<u64> {
        if self.len == 0 {
            return None;
        }
        let mut d = self.values;
        let d = &mut d[..self.len];
        d.sort_unstable();
        let half = self.len / 2;
        Some(if self.len % 2 == 1 {
            d[half]
        } else {
            d[half - 1] / 2 + d[half] / 2
        })
    }
}

/// With a `ready` check ([`WakeOn::wait_for`]), a poll looks at the listener's socket once in
/// this many polls (to consume notifications and see announcements).
pub const SOCKET_EVERY: u32 = 1024;

fn nanos(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

impl WakeOn {
    /// Opens (or creates) the wake-up event of `spec` on `node`'s prefix and its listener; its
    /// waits spin for the node's [`GraphNode::wake_spin`] before they block, and for its
    /// [`GraphNode::wake_announced_spin`] around an announced publication.
    pub fn new(node: &GraphNode, spec: &ServiceSpec) -> Result<Self, WakeError> {
        let listener = open(node, spec)?
            .listener_builder()
            .create()
            .map_err(|e| PortError::create(spec, "wake-up listener", e))?;
        Ok(WakeOn {
            listener,
            service: spec.name,
            spin: node.wake_spin(),
            announced_spin: node.wake_announced_spin(),
            active: Cell::new(true),
            announced_at: Cell::new(None),
            delays: Cell::new(Delays::default()),
            polled: Cell::new(0),
            blocked: Cell::new(0),
            owed: Cell::new(false),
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

    /// This port with its own polling window for an announced publication: it polls from
    /// `spin` before the predicted publication to `spin` after it (clamped to [`MAX_SPIN`];
    /// zero: an announcement changes nothing, the wait blocks until the publication).
    #[must_use]
    pub fn with_announced_spin(mut self, spin: Duration) -> Self {
        self.announced_spin = spin.min(MAX_SPIN);
        self
    }

    /// The half-width of this port's polling window around an announced publication.
    pub fn announced_spin(&self) -> Duration {
        self.announced_spin
    }

    /// How many publications this port's waits saw while polling (in the spin after a
    /// publication or in an announced publication's window), and how many while blocked (the
    /// kernel woke it): what the spins achieve on this port.
    pub fn publications_seen(&self) -> (u64, u64) {
        (self.polled.get(), self.blocked.get())
    }

    /// The delay from an announcement to its publication this port expects (ns): the median
    /// of the last [`DELAYS`]; `None` before the first.
    fn predicted_delay(&self) -> Option<u64> {
        self.delays.get().median()
    }

    /// The polling window (ns, from and until) of the pending announcement, if one is and the
    /// port has a window at all (a zero announced spin has none: the wait blocks through).
    fn window(&self) -> Option<(u64, u64)> {
        let at = self.announced_at.get()?;
        if self.announced_spin.is_zero() {
            return None;
        }
        let half = nanos(self.announced_spin);
        Some(match self.predicted_delay() {
            Some(d) => (
                at.saturating_add(d).saturating_sub(half),
                at.saturating_add(d).saturating_add(half),
            ),
            // No delay seen yet: poll at once, as long as the window is wide.
            None => (at, at.saturating_add(half)),
        })
    }

    /// Waits until a publisher of the service notifies, `timeout` passes, or [`TICK`] passes,
    /// whichever is first, and consumes every notification that has arrived. An interrupting
    /// signal ends the wait early (the caller looks at the stop flag). `true`: woken by a
    /// notification. The error is the listener's failure (building it allocates; the wait
    /// itself does not).
    ///
    /// It first polls for the port's [`spin`](Self::spin) (never beyond `timeout`), if the
    /// previous wait ended by a notification, and blocks only when nothing came meanwhile. After
    /// an announcement ([`Notify::announce`]) it blocks until shortly before the publication
    /// is due and polls from then on (see the module docs, "An announced publication").
    pub fn wait(&self, timeout: Duration) -> Result<bool, WakeError> {
        self.wait_spinning(timeout, self.spin)
    }

    /// [`WakeOn::wait`] with `spin` (clamped to [`MAX_SPIN`]) instead of the port's spin for
    /// this one wait.
    pub fn wait_spinning(&self, timeout: Duration, spin: Duration) -> Result<bool, WakeError> {
        self.wait_until_ready(timeout, spin, None)
    }

    /// [`WakeOn::wait`] for a reader that can tell cheaply whether its sample is there
    /// (`ready`, e.g. its subscriber's `has_samples`, which reads shared memory): while it
    /// polls, it asks `ready` instead of the listener's socket (a system call, 2–5 µs on a
    /// virtual machine) and looks at the socket only every [`SOCKET_EVERY`] polls, so that a
    /// publication is seen within a poll of shared memory. `ready` is the truth: when it says
    /// yes the wait returns `true`, whether or not the notification has come yet (the one
    /// still to come is then not taken for another publication).
    pub fn wait_for(
        &self,
        timeout: Duration,
        mut ready: impl FnMut() -> bool,
    ) -> Result<bool, WakeError> {
        self.wait_until_ready(timeout, self.spin, Some(&mut ready))
    }

    fn wait_until_ready(
        &self,
        timeout: Duration,
        spin: Duration,
        mut ready: Option<&mut dyn FnMut() -> bool>,
    ) -> Result<bool, WakeError> {
        let timeout = timeout.min(TICK);
        let start = monotonic_ns();
        let end = start.saturating_add(nanos(timeout));
        if self.active.get() && self.announced_at.get().is_none() {
            let spin = timeout.min(spin).min(MAX_SPIN);
            if !spin.is_zero() {
                let seen = self.poll_until(start.saturating_add(nanos(spin)), true, &mut ready)?;
                if self.saw(seen, true) {
                    return Ok(true);
                }
            }
        }
        loop {
            let now = monotonic_ns();
            if now >= end {
                self.active.set(false);
                return Ok(false);
            }
            let (seen, polling) = match self.window() {
                Some((from, until)) if now >= from && now < until => {
                    (self.poll_until(until.min(end), false, &mut ready)?, true)
                }
                Some((from, _)) if now < from => (self.block_until(from.min(end))?, false),
                _ => (self.block_until(end)?, false),
            };
            if self.saw(seen, polling) {
                return Ok(true);
            }
            if seen.interrupted {
                self.active.set(false);
                return Ok(false);
            }
        }
    }

    /// Takes what a look at the listener found: `true` for a publication (its delay from the
    /// pending announcement remembered); an announcement becomes the pending one unless one
    /// is pending whose window has not passed yet.
    fn saw(&self, seen: Seen, polling: bool) -> bool {
        let now = monotonic_ns();
        if seen.sent {
            if let Some(at) = self.announced_at.take() {
                let mut delays = self.delays.get();
                delays.push(now.saturating_sub(at));
                self.delays.set(delays);
            }
            let counter = if polling { &self.polled } else { &self.blocked };
            counter.set(counter.get() + 1);
            self.active.set(true);
            return true;
        }
        if seen.announced && self.window().is_none_or(|(_, until)| now >= until) {
            self.announced_at.set(Some(now));
        }
        false
    }

    /// Polls the listener until `until` ([`monotonic_ns`]; once at least), a publication, or
    /// — when `stop_on_announcement` — an announcement; what it saw (consumed). With `ready`,
    /// a poll asks it and the listener only every [`SOCKET_EVERY`] polls.
    fn poll_until(
        &self,
        until: u64,
        stop_on_announcement: bool,
        ready: &mut Option<&mut dyn FnMut() -> bool>,
    ) -> Result<Seen, WakeError> {
        let mut all = Seen::default();
        let mut polls = 0u32;
        loop {
            if let Some(ready) = ready.as_mut() {
                if ready() {
                    // Its notification (in the socket, or on its way) is taken by a later
                    // look, not for another publication; no system call before returning.
                    self.owed.set(true);
                    all.sent = true;
                    return Ok(all);
                }
            }
            if ready.is_none() || polls.is_multiple_of(SOCKET_EVERY) {
                let seen = self.drain()?;
                all.sent |= seen.sent;
                all.announced |= seen.announced;
                if all.sent || (all.announced && stop_on_announcement) {
                    return Ok(all);
                }
            }
            polls = polls.wrapping_add(1);
            if monotonic_ns() >= until {
                return Ok(all);
            }
            std::hint::spin_loop();
        }
    }

    /// Blocks until `until` ([`monotonic_ns`]) or a notification; what it saw (consumed).
    ///
    /// It waits in `ppoll` on the listener's socket rather than in iceoryx2's `timed_wait`,
    /// whose timeout is the socket's `SO_RCVTIMEO`: the kernel rounds that up to whole timer
    /// ticks (a 0.1 ms wait measured 7.5 ms here, a 4 ms one 8 ms), too coarse for a window
    /// around an announced publication. `ppoll`'s timeout is a high-resolution timer.
    fn block_until(&self, until: u64) -> Result<Seen, WakeError> {
        let left = until.saturating_sub(monotonic_ns());
        let timeout = libc::timespec {
            tv_sec: libc::time_t::try_from(left / 1_000_000_000).unwrap_or(libc::time_t::MAX),
            // Below 10⁹, so it fits any `c_long`.
            tv_nsec: (left % 1_000_000_000) as libc::c_long,
        };
        let mut fd = libc::pollfd {
            // SAFETY: the descriptor is only polled, never closed or read here; the listener
            // owns it and outlives this call.
            fd: unsafe { self.listener.file_descriptor().native_handle() },
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid `pollfd`, a valid timeout, no signal mask.
        let ready = unsafe { libc::ppoll(&mut fd, 1, &timeout, std::ptr::null()) };
        if ready < 0 {
            let error = std::io::Error::last_os_error();
            if error.kind() == std::io::ErrorKind::Interrupted {
                return Ok(Seen {
                    interrupted: true,
                    ..Seen::default()
                });
            }
            return Err(WakeError::Wait {
                service: self.service,
                source: Box::new(error),
            });
        }
        self.drain()
    }

    /// Consumes the notifications that have arrived, without blocking; what they were.
    fn drain(&self) -> Result<Seen, WakeError> {
        let mut seen = Seen::default();
        match self
            .listener
            .try_wait(|activation| seen.take(activation.id))
        {
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => Ok(self.settle(seen)),
            Err(e) => Err(self.failed(e)),
        }
    }

    /// `seen` less the notification of a publication that `ready` already reported.
    fn settle(&self, mut seen: Seen) -> Seen {
        if seen.sent && self.owed.replace(false) {
            seen.sent = false;
        }
        seen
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
    /// them. `true`: woken by a notification. An announcement ([`Notify::announce`]) ends the
    /// wait too, `false`: the caller polls, finds nothing yet and waits again, woken by the
    /// publication (a set of services is waited on by the recorder, which does not spin).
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
            woken |= l.drain()?.sent;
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
    fn an_announced_publication_is_awaited_and_an_announcement_alone_is_not_one() {
        let p = prefix("announce");
        let a = GraphNode::new(&p, "a").unwrap();
        let b = GraphNode::new(&p, "b").unwrap();
        assert_eq!(b.wake_announced_spin(), DEFAULT_ANNOUNCED_SPIN);
        let notify = Notify::new(&a, &MASKS).unwrap();
        let wake = WakeOn::new(&b, &MASKS)
            .unwrap()
            .with_announced_spin(Duration::from_micros(300));
        assert_eq!(wake.announced_spin(), Duration::from_micros(300));
        // Announced and sent before the wait: one publication, taken at once.
        notify.announce();
        notify.notify();
        assert!(wake.wait(Duration::from_secs(5)).unwrap());
        assert!(!wake.wait(Duration::from_millis(1)).unwrap(), "consumed");
        assert_eq!(wake.delays.get().len, 0, "no announcement was pending");
        // An announcement alone: polled for, then blocked for until the timeout — it is not a
        // publication, and it stays pending for the publication to come.
        notify.announce();
        let t0 = monotonic_ns();
        assert!(!wake.wait(Duration::from_millis(3)).unwrap());
        assert!(monotonic_ns() - t0 >= 3_000_000);
        assert!(wake.announced_at.get().is_some());
        // The publication: its delay from the announcement is remembered.
        notify.notify();
        assert!(wake.wait(Duration::from_secs(5)).unwrap());
        assert!(wake.announced_at.get().is_none());
        assert_eq!(wake.delays.get().len, 1);
        assert!(wake.predicted_delay().unwrap() >= 3_000_000);
        // Bounded like the spin.
        let wake = wake.with_announced_spin(Duration::from_secs(1));
        assert_eq!(wake.announced_spin(), MAX_SPIN);
        let c = GraphNode::new(&p, "c")
            .unwrap()
            .with_wake_announced_spin(Duration::from_secs(1));
        assert_eq!(c.wake_announced_spin(), MAX_SPIN);
        // A wait on several services ends on an announcement without calling it a publication.
        let set = WakeSet::new(&b, &[MASKS]).unwrap();
        let any = set.attach().unwrap();
        notify.announce();
        assert!(!any.wait(Duration::from_secs(5)).unwrap());
        notify.notify();
        assert!(any.wait(Duration::from_secs(5)).unwrap());
    }

    #[test]
    fn the_predicted_delay_is_the_median_of_the_last_five() {
        let p = prefix("median");
        let b = GraphNode::new(&p, "b").unwrap();
        let wake = WakeOn::new(&b, &MASKS).unwrap();
        assert_eq!(wake.predicted_delay(), None);
        assert_eq!(wake.window(), None, "nothing announced");
        let push = |d: u64| {
            wake.announced_at.set(Some(1_000_000_000));
            let mut delays = wake.delays.get();
            delays.push(d);
            wake.delays.set(delays);
        };
        push(10);
        assert_eq!(wake.predicted_delay(), Some(10));
        push(30);
        assert_eq!(wake.predicted_delay(), Some(20));
        for d in [1_000, 20, 5_000_000, 40] {
            push(d);
        }
        // The last five: 30, 1000, 20, 5e6, 40 → 40; the first is forgotten.
        assert_eq!(wake.predicted_delay(), Some(40));
        let half = nanos(DEFAULT_ANNOUNCED_SPIN);
        assert_eq!(
            wake.window(),
            Some((1_000_000_040 - half, 1_000_000_040 + half))
        );
        let wake = wake.with_announced_spin(Duration::ZERO);
        assert_eq!(wake.predicted_delay(), Some(40));
        assert_eq!(wake.window(), None, "a zero spin has no window");
    }

    /// A waiter (no spin after a publication; `announced_spin` around an announced one) and
    /// another thread that publishes `rounds` times: it announces, works `production`
    /// (busy, so that its time is exact), stamps and notifies. Every wait must return woken,
    /// never before the stamp; returns the publications seen (polling, blocked).
    fn announced_from_another_thread(
        name: &str,
        announced_spin: Duration,
        production: Duration,
        rounds: usize,
    ) -> (u64, u64) {
        use std::sync::atomic::{AtomicU64, Ordering};
        let p = prefix(name);
        let b = GraphNode::new(&p, "b").unwrap();
        let wake = WakeOn::new(&b, &CAMERA_FRAMES)
            .unwrap()
            .with_spin(Duration::ZERO)
            .with_announced_spin(announced_spin);
        let (ready_tx, ready_rx) = std::sync::mpsc::channel::<()>();
        let (next_tx, next_rx) = std::sync::mpsc::channel::<()>();
        let stamp = std::sync::Arc::new(AtomicU64::new(u64::MAX));
        let (p2, stamp2) = (p.clone(), stamp.clone());
        let publisher = std::thread::spawn(move || {
            let a = GraphNode::new(&p2, "a").unwrap();
            let notify = Notify::new(&a, &CAMERA_FRAMES).unwrap();
            ready_tx.send(()).unwrap();
            for _ in 0..rounds {
                if next_rx.recv().is_err() {
                    return;
                }
                // Long enough for the waiter to block.
                std::thread::sleep(Duration::from_millis(2));
                notify.announce();
                let t0 = monotonic_ns();
                while monotonic_ns() - t0 < nanos(production) {
                    std::hint::spin_loop();
                }
                stamp2.store(monotonic_ns(), Ordering::SeqCst);
                notify.notify();
            }
        });
        ready_rx.recv().unwrap();
        for round in 0..rounds {
            stamp.store(u64::MAX, Ordering::SeqCst);
            next_tx.send(()).unwrap();
            let deadline = monotonic_ns() + 5_000_000_000;
            let mut woken = false;
            while !woken && monotonic_ns() < deadline {
                woken = wake.wait(Duration::from_secs(1)).unwrap();
            }
            let returned = monotonic_ns();
            assert!(woken, "{name}: publication {round} was not seen");
            let stamped = stamp.load(Ordering::SeqCst);
            assert!(
                returned >= stamped,
                "{name}: a wait returned {} ns before publication {round}",
                stamped.saturating_sub(returned)
            );
        }
        publisher.join().unwrap();
        wake.publications_seen()
    }

    #[test]
    fn an_announced_publication_is_polled_for_when_it_is_due() {
        // 3 ms of production, a window of ±1 ms around it once one delay is known: the waiter
        // blocks, wakes before the publication and polls for it. On a loaded machine a wake-up
        // may come late, so some, not all, must be seen polling.
        let (polled, blocked) =
            announced_from_another_thread("announce_due", MAX_SPIN, Duration::from_millis(3), 12);
        assert_eq!(polled + blocked, 12);
        assert!(
            polled >= 1,
            "none of 12 was seen polling ({blocked} blocked)"
        );
        // Without a window an announcement changes nothing: every publication wakes a blocked
        // wait.
        let (polled, blocked) = announced_from_another_thread(
            "announce_none",
            Duration::ZERO,
            Duration::from_millis(1),
            4,
        );
        assert_eq!((polled, blocked), (0, 4));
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
