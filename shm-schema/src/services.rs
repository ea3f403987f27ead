//! Every service of the process graph, its quality of service, and the functions that open or
//! create it — in one place, so that all processes agree on names, types and QoS.
//!
//! Each service is created with the attribute [`SCHEMA_VERSION_KEY`] = [`SCHEMA_VERSION`], and
//! opened with that attribute required. Together with iceoryx2's own check of the payload and
//! user-header type (pinned type name, size, alignment), a process built from another schema
//! version cannot connect: opening fails with [`SchemaError::IncompatibleSchema`].
//!
//! The typed functions (`create_camera_frames`, `open_camera_frames`,
//! `open_or_create_camera_frames`, …) are what processes call once at start-up; the generic
//! [`create_fixed`], [`open_fixed`], [`create_slice`], [`open_slice`] take an explicit schema
//! version and exist for tools and tests.
//!
//! Slice services (frames, masks, depth) need the publisher's slice length: build publishers
//! with `.initial_max_slice_len(spec.max_slice_len)`.
//!
//! ```no_run
//! use iceoryx2::prelude::*;
//! use shm_schema::services;
//!
//! # fn main() -> Result<(), Box<dyn core::error::Error>> {
//! let node = NodeBuilder::new().create::<ipc::Service>()?;
//! let frames = services::open_or_create_camera_frames(&node)?;
//! let publisher = frames
//!     .publisher_builder()
//!     .initial_max_slice_len(services::CAMERA_FRAMES.max_slice_len)
//!     .create()?;
//! # Ok(())
//! # }
//! ```

use core::fmt::Debug;

use iceoryx2::node::Node;
use iceoryx2::prelude::{
    AttributeSpecifier, AttributeVerifier, IceoryxSend, ServiceName, ZeroCopySend,
};
use iceoryx2::service::attribute::{AttributeKey, AttributeValue};
use iceoryx2::service::builder::publish_subscribe::{
    Builder, PublishSubscribeCreateError, PublishSubscribeOpenError,
    PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use iceoryx2::service::Service;

use crate::cycle::CycleEvent;
use crate::image::{DepthHeader, FrameHeader, MaskHeader};
use crate::motion::{MotionCommand, RobotState};
use crate::sim::SimTruth;
use crate::spline::SplineState;
use crate::{SchemaError, SCHEMA_VERSION};

/// Key of the service attribute that holds the schema version (decimal).
pub const SCHEMA_VERSION_KEY: &str = "schema_version";

/// Name and quality of service of one service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServiceSpec {
    /// iceoryx2 service name.
    pub name: &'static str,
    /// Most publishers at a time.
    pub max_publishers: usize,
    /// Most subscribers at a time.
    pub max_subscribers: usize,
    /// Samples a subscriber that connects late receives from the past.
    pub history_size: usize,
    /// Samples a subscriber can queue before the oldest is overwritten.
    pub subscriber_max_buffer_size: usize,
    /// Largest slice a publisher loans, in *elements* of the slice (bytes for `[u8]`, `f32`s
    /// for depth), as iceoryx2's `initial_max_slice_len` counts; 0 for fixed-size payloads.
    pub max_slice_len: usize,
}

/// Width of the camera images the slice capacities are sized for (HSR hand camera).
pub const MAX_IMAGE_WIDTH: usize = 640;
/// Height of the camera images the slice capacities are sized for.
pub const MAX_IMAGE_HEIGHT: usize = 480;

/// Camera frames: [`FrameHeader`] + `[u8]` RGB pixels. One writer (camera capture or the
/// ros-adapter); readers: perception-worker, spline-optimiser (poses), recorder.
/// History 1 so a late reader gets the latest frame; buffer 2 so a slow reader never holds up
/// the camera with more than one old frame.
pub const CAMERA_FRAMES: ServiceSpec = ServiceSpec {
    name: "dlograsp/camera/frames",
    max_publishers: 1,
    max_subscribers: 4,
    history_size: 1,
    subscriber_max_buffer_size: 2,
    max_slice_len: MAX_IMAGE_WIDTH * MAX_IMAGE_HEIGHT * 3,
};

/// Masks and skeletons: [`MaskHeader`] + `[u8]` (0/255). Written by perception-worker, read by
/// the spline-optimiser (which needs every mask, hence the deeper buffer) and the recorder.
pub const MASKS: ServiceSpec = ServiceSpec {
    name: "dlograsp/perception/masks",
    max_publishers: 1,
    max_subscribers: 4,
    history_size: 1,
    subscriber_max_buffer_size: 4,
    max_slice_len: MAX_IMAGE_WIDTH * MAX_IMAGE_HEIGHT,
};

/// Relative depth of frame 0: [`DepthHeader`] + `[f32]`. Once per episode; history 1 so an
/// optimiser that starts late still gets it.
pub const DEPTH: ServiceSpec = ServiceSpec {
    name: "dlograsp/perception/depth",
    max_publishers: 1,
    max_subscribers: 4,
    history_size: 1,
    subscriber_max_buffer_size: 2,
    max_slice_len: MAX_IMAGE_WIDTH * MAX_IMAGE_HEIGHT,
};

/// Spline states ([`SplineState`]) from the spline-optimiser to the rt-loop, ros-adapter
/// (markers) and recorder. History 1: the latest estimate.
pub const SPLINE_STATES: ServiceSpec = ServiceSpec {
    name: "dlograsp/optimiser/spline_states",
    max_publishers: 1,
    max_subscribers: 4,
    history_size: 1,
    subscriber_max_buffer_size: 4,
    max_slice_len: 0,
};

/// Motion commands ([`MotionCommand`]) from the rt-loop to the robot. History 0 on purpose: a
/// robot side that (re)connects must never execute an old command.
pub const MOTION_COMMANDS: ServiceSpec = ServiceSpec {
    name: "dlograsp/rt_loop/motion_commands",
    max_publishers: 1,
    max_subscribers: 4,
    history_size: 0,
    subscriber_max_buffer_size: 4,
    max_slice_len: 0,
};

/// Robot state ([`RobotState`]) from the ros-adapter or simulator. History 1: the latest state.
pub const ROBOT_STATE: ServiceSpec = ServiceSpec {
    name: "dlograsp/robot/state",
    max_publishers: 1,
    max_subscribers: 4,
    history_size: 1,
    subscriber_max_buffer_size: 4,
    max_slice_len: 0,
};

/// Cycle events ([`CycleEvent`]) from the rt-loop (and workers) to the recorder and monitors.
/// Several writers; a deep buffer because events come in bursts and a recording should not lose
/// any.
pub const CYCLE_EVENTS: ServiceSpec = ServiceSpec {
    name: "dlograsp/rt_loop/cycle_events",
    max_publishers: 4,
    max_subscribers: 4,
    history_size: 0,
    subscriber_max_buffer_size: 64,
    max_slice_len: 0,
};

/// Simulator ground truth of the palm ([`SimTruth`], kinds `Palm` and `Grasp`), from the
/// simulated robot to the simulated camera and the recorder. Never read by the method.
pub const SIM_ROBOT_TRUTH: ServiceSpec = ServiceSpec {
    name: "dlograsp/sim/robot_truth",
    max_publishers: 2,
    max_subscribers: 4,
    history_size: 1,
    subscriber_max_buffer_size: 8,
    max_slice_len: 0,
};

/// Simulator ground truth of each frame's camera pose ([`SimTruth`], kind `Camera`), from the
/// simulated camera to the emulated segmenter and the recorder.
pub const SIM_CAMERA_TRUTH: ServiceSpec = ServiceSpec {
    name: "dlograsp/sim/camera_truth",
    max_publishers: 2,
    max_subscribers: 4,
    history_size: 1,
    subscriber_max_buffer_size: 8,
    max_slice_len: 0,
};

/// Every service.
pub const ALL: &[ServiceSpec] = &[
    CAMERA_FRAMES,
    MASKS,
    DEPTH,
    SPLINE_STATES,
    MOTION_COMMANDS,
    ROBOT_STATE,
    CYCLE_EVENTS,
    SIM_ROBOT_TRUTH,
    SIM_CAMERA_TRUTH,
];

/// Opens or creates the wake-up event of the data service `spec`: an iceoryx2 event service of
/// the same name (iceoryx2 tells services apart by name *and* messaging pattern), as many
/// notifiers as the service has publishers and as many listeners as it has subscribers. Its
/// publishers notify it after they send; a reader waits on it instead of sleeping between
/// polls. It carries no data: a woken reader polls its subscriber as before.
pub fn open_or_create_wake<S: Service>(
    node: &Node<S>,
    spec: &ServiceSpec,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<S>, SchemaError> {
    node.service_builder(&spec.service_name()?)
        .event()
        .max_notifiers(spec.max_publishers)
        .max_listeners(spec.max_subscribers)
        .open_or_create()
        .map_err(|e| SchemaError::Service {
            action: "open or create the wake-up event of",
            service: spec.name,
            detail: format!("{e:?}"),
        })
}

impl ServiceSpec {
    /// The iceoryx2 service name.
    pub fn service_name(&self) -> Result<ServiceName, SchemaError> {
        ServiceName::new(self.name).map_err(|e| SchemaError::InvalidName {
            service: self.name,
            detail: format!("{e:?}"),
        })
    }
}

fn attribute(
    spec: &ServiceSpec,
    version: u32,
) -> Result<(AttributeKey, AttributeValue), SchemaError> {
    let invalid = |e| SchemaError::InvalidName {
        service: spec.name,
        detail: format!("attribute {SCHEMA_VERSION_KEY}: {e:?}"),
    };
    let key = AttributeKey::try_from(SCHEMA_VERSION_KEY).map_err(invalid)?;
    let value = AttributeValue::try_from(version.to_string().as_str()).map_err(invalid)?;
    Ok((key, value))
}

fn specifier(spec: &ServiceSpec, version: u32) -> Result<AttributeSpecifier, SchemaError> {
    let (key, value) = attribute(spec, version)?;
    AttributeSpecifier::new()
        .define(&key, &value)
        .map_err(|e| SchemaError::InvalidName {
            service: spec.name,
            detail: format!("{e:?}"),
        })
}

fn verifier(spec: &ServiceSpec, version: u32) -> Result<AttributeVerifier, SchemaError> {
    let (key, value) = attribute(spec, version)?;
    AttributeVerifier::new()
        .require(&key, &value)
        .map_err(|e| SchemaError::InvalidName {
            service: spec.name,
            detail: format!("{e:?}"),
        })
}

fn with_qos<P, H, S>(builder: Builder<P, H, S>, spec: &ServiceSpec) -> Builder<P, H, S>
where
    P: Debug + IceoryxSend + ?Sized,
    H: Debug + ZeroCopySend,
    S: Service,
{
    builder
        .max_publishers(spec.max_publishers)
        .max_subscribers(spec.max_subscribers)
        .history_size(spec.history_size)
        .subscriber_max_buffer_size(spec.subscriber_max_buffer_size)
}

fn open_error<P: ?Sized, H>(
    spec: &ServiceSpec,
    version: u32,
    error: PublishSubscribeOpenError,
) -> SchemaError {
    use PublishSubscribeOpenError as E;
    match error {
        E::IncompatibleTypes => SchemaError::IncompatibleSchema {
            service: spec.name,
            expected_version: version,
            detail: format!(
                "its payload or user header differs from `{}` / `{}` (type name, size or alignment)",
                core::any::type_name::<P>(),
                core::any::type_name::<H>()
            ),
        },
        E::IncompatibleAttributes => SchemaError::IncompatibleSchema {
            service: spec.name,
            expected_version: version,
            detail: format!(
                "its attribute `{SCHEMA_VERSION_KEY}` is missing or not {version}"
            ),
        },
        E::IncompatibleMessagingPattern => SchemaError::IncompatibleSchema {
            service: spec.name,
            expected_version: version,
            detail: "it is not a publish-subscribe service".to_owned(),
        },
        E::DoesNotExist => SchemaError::NotFound { service: spec.name },
        E::DoesNotSupportRequestedMinBufferSize
        | E::DoesNotSupportRequestedMinHistorySize
        | E::DoesNotSupportRequestedMinSubscriberBorrowedSamples
        | E::DoesNotSupportRequestedAmountOfPublishers
        | E::DoesNotSupportRequestedAmountOfSubscribers
        | E::IncompatibleOverflowBehavior => SchemaError::IncompatibleQos {
            service: spec.name,
            detail: format!("{error:?}"),
        },
        other => SchemaError::Service {
            action: "open",
            service: spec.name,
            detail: format!("{other:?}"),
        },
    }
}

fn create_error(spec: &ServiceSpec, error: PublishSubscribeCreateError) -> SchemaError {
    SchemaError::Service {
        action: "create",
        service: spec.name,
        detail: format!("{error:?}"),
    }
}

fn open_or_create_error<P: ?Sized, H>(
    spec: &ServiceSpec,
    version: u32,
    error: PublishSubscribeOpenOrCreateError,
) -> SchemaError {
    match error {
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(e) => {
            open_error::<P, H>(spec, version, e)
        }
        PublishSubscribeOpenOrCreateError::PublishSubscribeCreateError(e) => create_error(spec, e),
        other => SchemaError::Service {
            action: "open or create",
            service: spec.name,
            detail: format!("{other:?}"),
        },
    }
}

/// Creates a service with a fixed-size payload `P`, the QoS of `spec` and the attribute
/// `schema_version = version`.
pub fn create_fixed<P, S>(
    node: &Node<S>,
    spec: &ServiceSpec,
    version: u32,
) -> Result<PortFactory<S, P, ()>, SchemaError>
where
    P: Debug + ZeroCopySend,
    S: Service,
{
    let attributes = specifier(spec, version)?;
    with_qos(
        node.service_builder(&spec.service_name()?)
            .publish_subscribe::<P>(),
        spec,
    )
    .create_with_attributes(&attributes)
    .map_err(|e| create_error(spec, e))
}

/// Opens a service with a fixed-size payload `P` and the QoS of `spec`, requiring the attribute
/// `schema_version = version`.
pub fn open_fixed<P, S>(
    node: &Node<S>,
    spec: &ServiceSpec,
    version: u32,
) -> Result<PortFactory<S, P, ()>, SchemaError>
where
    P: Debug + ZeroCopySend,
    S: Service,
{
    let required = verifier(spec, version)?;
    with_qos(
        node.service_builder(&spec.service_name()?)
            .publish_subscribe::<P>(),
        spec,
    )
    .open_with_attributes(&required)
    .map_err(|e| open_error::<P, ()>(spec, version, e))
}

/// Opens the service if it exists (with the checks of [`open_fixed`]), else creates it (as
/// [`create_fixed`]).
pub fn open_or_create_fixed<P, S>(
    node: &Node<S>,
    spec: &ServiceSpec,
    version: u32,
) -> Result<PortFactory<S, P, ()>, SchemaError>
where
    P: Debug + ZeroCopySend,
    S: Service,
{
    let required = verifier(spec, version)?;
    with_qos(
        node.service_builder(&spec.service_name()?)
            .publish_subscribe::<P>(),
        spec,
    )
    .open_or_create_with_attributes(&required)
    .map_err(|e| open_or_create_error::<P, ()>(spec, version, e))
}

/// Creates a service with a `[E]` slice payload behind the user header `H`, the QoS of `spec`
/// and the attribute `schema_version = version`.
pub fn create_slice<E, H, S>(
    node: &Node<S>,
    spec: &ServiceSpec,
    version: u32,
) -> Result<PortFactory<S, [E], H>, SchemaError>
where
    E: Debug + ZeroCopySend,
    H: Debug + ZeroCopySend,
    S: Service,
{
    let attributes = specifier(spec, version)?;
    with_qos(
        node.service_builder(&spec.service_name()?)
            .publish_subscribe::<[E]>()
            .user_header::<H>(),
        spec,
    )
    .create_with_attributes(&attributes)
    .map_err(|e| create_error(spec, e))
}

/// Opens a service with a `[E]` slice payload behind the user header `H` and the QoS of
/// `spec`, requiring the attribute `schema_version = version`.
pub fn open_slice<E, H, S>(
    node: &Node<S>,
    spec: &ServiceSpec,
    version: u32,
) -> Result<PortFactory<S, [E], H>, SchemaError>
where
    E: Debug + ZeroCopySend,
    H: Debug + ZeroCopySend,
    S: Service,
{
    let required = verifier(spec, version)?;
    with_qos(
        node.service_builder(&spec.service_name()?)
            .publish_subscribe::<[E]>()
            .user_header::<H>(),
        spec,
    )
    .open_with_attributes(&required)
    .map_err(|e| open_error::<[E], H>(spec, version, e))
}

/// Opens the slice service if it exists (with the checks of [`open_slice`]), else creates it
/// (as [`create_slice`]).
pub fn open_or_create_slice<E, H, S>(
    node: &Node<S>,
    spec: &ServiceSpec,
    version: u32,
) -> Result<PortFactory<S, [E], H>, SchemaError>
where
    E: Debug + ZeroCopySend,
    H: Debug + ZeroCopySend,
    S: Service,
{
    let required = verifier(spec, version)?;
    with_qos(
        node.service_builder(&spec.service_name()?)
            .publish_subscribe::<[E]>()
            .user_header::<H>(),
        spec,
    )
    .open_or_create_with_attributes(&required)
    .map_err(|e| open_or_create_error::<[E], H>(spec, version, e))
}

/// Port factory of [`CAMERA_FRAMES`].
pub type CameraFrames<S> = PortFactory<S, [u8], FrameHeader>;
/// Port factory of [`MASKS`].
pub type Masks<S> = PortFactory<S, [u8], MaskHeader>;
/// Port factory of [`DEPTH`].
pub type Depth<S> = PortFactory<S, [f32], DepthHeader>;
/// Port factory of [`SPLINE_STATES`].
pub type SplineStates<S> = PortFactory<S, SplineState, ()>;
/// Port factory of [`MOTION_COMMANDS`].
pub type MotionCommands<S> = PortFactory<S, MotionCommand, ()>;
/// Port factory of [`ROBOT_STATE`].
pub type RobotStates<S> = PortFactory<S, RobotState, ()>;
/// Port factory of [`CYCLE_EVENTS`].
pub type CycleEvents<S> = PortFactory<S, CycleEvent, ()>;
/// Port factory of [`SIM_ROBOT_TRUTH`] and [`SIM_CAMERA_TRUTH`].
pub type SimTruths<S> = PortFactory<S, SimTruth, ()>;

macro_rules! typed {
    (fixed $spec:ident, $factory:ident, $payload:ty, $create:ident, $open:ident, $open_or_create:ident) => {
        #[doc = concat!("Creates [`", stringify!($spec), "`] with the current [`SCHEMA_VERSION`].")]
        pub fn $create<S: Service>(node: &Node<S>) -> Result<$factory<S>, SchemaError> {
            create_fixed::<$payload, S>(node, &$spec, SCHEMA_VERSION)
        }
        #[doc = concat!("Opens [`", stringify!($spec), "`], requiring the current [`SCHEMA_VERSION`].")]
        pub fn $open<S: Service>(node: &Node<S>) -> Result<$factory<S>, SchemaError> {
            open_fixed::<$payload, S>(node, &$spec, SCHEMA_VERSION)
        }
        #[doc = concat!("Opens or creates [`", stringify!($spec), "`] with the current [`SCHEMA_VERSION`].")]
        pub fn $open_or_create<S: Service>(node: &Node<S>) -> Result<$factory<S>, SchemaError> {
            open_or_create_fixed::<$payload, S>(node, &$spec, SCHEMA_VERSION)
        }
    };
    (slice $spec:ident, $factory:ident, $elem:ty, $header:ty, $create:ident, $open:ident, $open_or_create:ident) => {
        #[doc = concat!("Creates [`", stringify!($spec), "`] with the current [`SCHEMA_VERSION`].")]
        pub fn $create<S: Service>(node: &Node<S>) -> Result<$factory<S>, SchemaError> {
            create_slice::<$elem, $header, S>(node, &$spec, SCHEMA_VERSION)
        }
        #[doc = concat!("Opens [`", stringify!($spec), "`], requiring the current [`SCHEMA_VERSION`].")]
        pub fn $open<S: Service>(node: &Node<S>) -> Result<$factory<S>, SchemaError> {
            open_slice::<$elem, $header, S>(node, &$spec, SCHEMA_VERSION)
        }
        #[doc = concat!("Opens or creates [`", stringify!($spec), "`] with the current [`SCHEMA_VERSION`].")]
        pub fn $open_or_create<S: Service>(node: &Node<S>) -> Result<$factory<S>, SchemaError> {
            open_or_create_slice::<$elem, $header, S>(node, &$spec, SCHEMA_VERSION)
        }
    };
}

typed!(slice CAMERA_FRAMES, CameraFrames, u8, FrameHeader,
    create_camera_frames, open_camera_frames, open_or_create_camera_frames);
typed!(slice MASKS, Masks, u8, MaskHeader, create_masks, open_masks, open_or_create_masks);
typed!(slice DEPTH, Depth, f32, DepthHeader, create_depth, open_depth, open_or_create_depth);
typed!(fixed SPLINE_STATES, SplineStates, SplineState,
    create_spline_states, open_spline_states, open_or_create_spline_states);
typed!(fixed MOTION_COMMANDS, MotionCommands, MotionCommand,
    create_motion_commands, open_motion_commands, open_or_create_motion_commands);
typed!(fixed ROBOT_STATE, RobotStates, RobotState,
    create_robot_state, open_robot_state, open_or_create_robot_state);
typed!(fixed CYCLE_EVENTS, CycleEvents, CycleEvent,
    create_cycle_events, open_cycle_events, open_or_create_cycle_events);
typed!(fixed SIM_ROBOT_TRUTH, SimTruths, SimTruth,
    create_sim_robot_truth, open_sim_robot_truth, open_or_create_sim_robot_truth);
typed!(fixed SIM_CAMERA_TRUTH, SimTruths, SimTruth,
    create_sim_camera_truth, open_sim_camera_truth, open_or_create_sim_camera_truth);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_and_valid() {
        for (i, a) in ALL.iter().enumerate() {
            assert!(a.service_name().is_ok(), "{}", a.name);
            assert!(a.name.starts_with("dlograsp/"), "{}", a.name);
            for b in &ALL[i + 1..] {
                assert_ne!(a.name, b.name);
            }
        }
        assert_eq!(ALL.len(), 9);
    }

    #[test]
    fn qos_is_consistent() {
        for spec in ALL {
            assert!(
                spec.max_publishers >= 1 && spec.max_subscribers >= 1,
                "{}",
                spec.name
            );
            assert!(
                spec.history_size <= spec.subscriber_max_buffer_size,
                "{}: a subscriber must hold its history",
                spec.name
            );
        }
        assert_eq!(CAMERA_FRAMES.max_slice_len, 640 * 480 * 3);
        assert_eq!(CAMERA_FRAMES.subscriber_max_buffer_size, 2);
        assert_eq!(MOTION_COMMANDS.history_size, 0, "no replay of old commands");
        for fixed in [SPLINE_STATES, MOTION_COMMANDS, ROBOT_STATE, CYCLE_EVENTS] {
            assert_eq!(fixed.max_slice_len, 0);
        }
    }
}
