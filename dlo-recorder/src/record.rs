//! The record loop: one subscriber per service of the graph, every sample into the recording.
//!
//! The loop polls all subscribers in turn and writes what each holds; when a whole pass found
//! nothing it waits on the wake-up events of all of them ([`dlo_ipc::wake`]), which their
//! publishers notify, for [`TICK`] at most. The recorder stays passive: it never notifies, it
//! does not depend on being notified (a publisher that does not notify is recorded a tick
//! later), and it cannot slow a publisher down.
//! The camera service buffers only two frames per subscriber, so the loop must return to it
//! within two frame periods (66 ms at 30 Hz); writing one 640×480 RGB frame takes about a
//! millisecond (1.1 ms measured in a debug build), and a pass takes at most each service's buffer
//! of samples, so a burst on one service cannot starve the others.

use std::path::Path;

use core::fmt::Debug;

use dlo_ipc::wake::TICK;
use dlo_ipc::{monotonic_ns, stop, GraphNode, PortError, WakeSet};
use iceoryx2::node::Node;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::ReceiveError;
use iceoryx2::prelude::ZeroCopySend;
use iceoryx2::service::ipc;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use shm_schema::services::{
    self, ServiceSpec, ALL, CAMERA_FRAMES, CYCLE_EVENTS, DEPTH, MASKS, MOTION_COMMANDS,
    ROBOT_STATE, SIM_CAMERA_TRUTH, SIM_ROBOT_TRUTH, SPLINE_STATES,
};
use shm_schema::Payload;

use crate::catalog::{Gaps, PublishStamp};
use crate::{RecordError, RecordSummary, RecordingWriter};

/// Passes over all subscribers after a stop request, to take what was already sent; bounded so
/// that a publisher that keeps sending cannot hold the recorder.
const DRAIN_PASSES: usize = 8;

/// A slice element type and how its values become the recording's bytes.
trait SliceBytes: Debug + ZeroCopySend + Copy + 'static {
    /// Appends the raw little-endian bytes of `values`.
    fn extend_bytes(values: &[Self], out: &mut Vec<u8>);
}

impl SliceBytes for u8 {
    fn extend_bytes(values: &[u8], out: &mut Vec<u8>) {
        out.extend_from_slice(values);
    }
}

impl SliceBytes for f32 {
    fn extend_bytes(values: &[f32], out: &mut Vec<u8>) {
        out.reserve(values.len() * 4);
        for v in values {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
}

/// One service's subscriber.
trait Tap {
    /// Writes the samples waiting (at most one buffer's worth); returns how many.
    fn drain(&mut self, writer: &mut RecordingWriter) -> Result<usize, RecordError>;

    /// The service.
    fn spec(&self) -> &ServiceSpec;

    /// Messages missing between the numbered ones received (0 for a service whose messages
    /// are not numbered).
    fn missing(&self) -> u64;
}

/// Counts a numbered message's gap and says at once when there is one.
fn check_sequence(spec: &ServiceSpec, gaps: &mut Gaps, n: Option<u64>) {
    let Some(n) = n else {
        return;
    };
    let gap = gaps.see(n);
    if gap > 0 {
        eprintln!(
            "recorder: warning: {}: {gap} message(s) before number {n} were not received \
             (the subscriber's buffer of {} overflowed); they are not in the recording",
            spec.name, spec.subscriber_max_buffer_size
        );
    }
}

struct FixedTap<P: Debug + ZeroCopySend + 'static> {
    spec: ServiceSpec,
    subscriber: Subscriber<ipc::Service, P, ()>,
    gaps: Gaps,
}

/// Writes the samples waiting on one subscriber, one buffer's worth at most: `receive` takes
/// the next, `stamped` gives what it is published under (its [`PublishStamp`]), `write` puts it
/// into the file at the receive stamp. Returns how many.
fn drain_samples<S, M: PublishStamp + ?Sized>(
    spec: &ServiceSpec,
    gaps: &mut Gaps,
    writer: &mut RecordingWriter,
    mut receive: impl FnMut() -> Result<Option<S>, ReceiveError>,
    stamped: impl Fn(&S) -> &M,
    mut write: impl FnMut(&mut RecordingWriter, &S, u64) -> Result<(), RecordError>,
) -> Result<usize, RecordError> {
    let mut n = 0;
    while n < spec.subscriber_max_buffer_size {
        let Some(sample) = receive().map_err(|e| PortError::transfer(spec, "receive", e))? else {
            break;
        };
        let received_ns = monotonic_ns();
        check_sequence(spec, gaps, stamped(&sample).sequence());
        write(writer, &sample, received_ns)?;
        n += 1;
    }
    Ok(n)
}

impl<P: Payload + PublishStamp + Debug> Tap for FixedTap<P> {
    fn drain(&mut self, writer: &mut RecordingWriter) -> Result<usize, RecordError> {
        let spec = self.spec;
        drain_samples(
            &spec,
            &mut self.gaps,
            writer,
            || self.subscriber.receive(),
            |sample| sample.payload(),
            |writer, sample, received_ns| {
                let payload = sample.payload();
                writer.write(
                    &spec,
                    received_ns,
                    payload.publish_stamp_ns(),
                    payload.as_bytes(),
                )
            },
        )
    }

    fn spec(&self) -> &ServiceSpec {
        &self.spec
    }

    fn missing(&self) -> u64 {
        self.gaps.missing
    }
}

struct SliceTap<E: SliceBytes, H: Debug + ZeroCopySend + 'static> {
    spec: ServiceSpec,
    subscriber: Subscriber<ipc::Service, [E], H>,
    gaps: Gaps,
}

impl<E: SliceBytes, H: Payload + PublishStamp + Debug> Tap for SliceTap<E, H> {
    fn drain(&mut self, writer: &mut RecordingWriter) -> Result<usize, RecordError> {
        let spec = self.spec;
        drain_samples(
            &spec,
            &mut self.gaps,
            writer,
            || self.subscriber.receive(),
            |sample| sample.user_header(),
            |writer, sample, received_ns| {
                let header = sample.user_header();
                writer.write_with(&spec, received_ns, header.publish_stamp_ns(), |out| {
                    out.extend_from_slice(header.as_bytes());
                    E::extend_bytes(sample.payload(), out);
                })
            },
        )
    }

    fn spec(&self) -> &ServiceSpec {
        &self.spec
    }

    fn missing(&self) -> u64 {
        self.gaps.missing
    }
}

fn fixed<P: Payload + PublishStamp + Debug>(
    spec: ServiceSpec,
    factory: PortFactory<ipc::Service, P, ()>,
) -> Result<Box<dyn Tap>, RecordError> {
    let subscriber = factory
        .subscriber_builder()
        .create()
        .map_err(|e| PortError::create(&spec, "subscriber", e))?;
    Ok(Box::new(FixedTap {
        spec,
        subscriber,
        gaps: Gaps::default(),
    }))
}

fn slice<E: SliceBytes, H: Payload + PublishStamp + Debug>(
    spec: ServiceSpec,
    factory: PortFactory<ipc::Service, [E], H>,
) -> Result<Box<dyn Tap>, RecordError> {
    let subscriber = factory
        .subscriber_builder()
        .create()
        .map_err(|e| PortError::create(&spec, "subscriber", e))?;
    Ok(Box::new(SliceTap {
        spec,
        subscriber,
        gaps: Gaps::default(),
    }))
}

/// Opens (or creates) every service of [`ALL`] and subscribes to it.
fn subscribe_all(node: &Node<ipc::Service>) -> Result<Vec<Box<dyn Tap>>, RecordError> {
    let taps = vec![
        slice(CAMERA_FRAMES, services::open_or_create_camera_frames(node)?)?,
        slice(MASKS, services::open_or_create_masks(node)?)?,
        slice(DEPTH, services::open_or_create_depth(node)?)?,
        fixed(SPLINE_STATES, services::open_or_create_spline_states(node)?)?,
        fixed(
            MOTION_COMMANDS,
            services::open_or_create_motion_commands(node)?,
        )?,
        fixed(ROBOT_STATE, services::open_or_create_robot_state(node)?)?,
        fixed(CYCLE_EVENTS, services::open_or_create_cycle_events(node)?)?,
        fixed(
            SIM_ROBOT_TRUTH,
            services::open_or_create_sim_robot_truth(node)?,
        )?,
        fixed(
            SIM_CAMERA_TRUTH,
            services::open_or_create_sim_camera_truth(node)?,
        )?,
    ];
    if let Some(missing) = ALL
        .iter()
        .find(|spec| !taps.iter().any(|t| t.spec().name == spec.name))
    {
        return Err(RecordError::UnknownService {
            service: missing.name.to_string(),
        });
    }
    Ok(taps)
}

fn drain_all(
    taps: &mut [Box<dyn Tap>],
    writer: &mut RecordingWriter,
) -> Result<usize, RecordError> {
    let mut got = 0;
    for tap in taps.iter_mut() {
        got += tap.drain(writer)?;
    }
    Ok(got)
}

/// Records every service of the graph on `prefix` into `path` until a stop is requested
/// ([`dlo_ipc::stop::requested`]: SIGINT/SIGTERM once [`dlo_ipc::stop::install`]ed, or
/// [`dlo_ipc::stop::request`]).
///
/// Creates the node `recorder`, opens or creates every service of [`ALL`] (so it may start
/// before or after the publishers), subscribes to each, creates the file and then calls
/// `ready`. Each sample is written as it is received (see [`RecordingWriter`] for why a killed
/// recorder loses nothing). After the stop it takes what is still buffered and finishes the
/// file.
///
/// On an error the file keeps every message written before it (and the footer, which the MCAP
/// writer adds when it is dropped).
pub fn record(
    prefix: &str,
    path: &Path,
    ready: impl FnOnce(),
) -> Result<RecordSummary, RecordError> {
    let graph = GraphNode::new(prefix, "recorder")?;
    let mut taps = subscribe_all(&graph.node)?;
    let listeners = WakeSet::new(&graph, ALL)?;
    let wake = listeners.attach()?;
    let mut writer = RecordingWriter::create(path)?;
    ready();
    while !stop::requested() {
        if drain_all(&mut taps, &mut writer)? == 0 {
            wake.wait(TICK)?;
        }
    }
    for _ in 0..DRAIN_PASSES {
        if drain_all(&mut taps, &mut writer)? == 0 {
            break;
        }
    }
    let mut summary = writer.finish()?;
    summary.missing = taps
        .iter()
        .filter(|t| t.missing() > 0)
        .map(|t| (t.spec().name, t.missing()))
        .collect();
    Ok(summary)
}
