//! The one error type of the crate.

/// What can go wrong when building, reading or transporting a message of this schema.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SchemaError {
    /// A `u32` field holds a value that is not one of its enum's values. The writer uses another
    /// schema version or the memory is corrupt: check `schema_version` and rebuild both sides.
    #[error("invalid {enum_name} value {value}: the writer uses another schema version or wrote garbage; rebuild both processes from the same version of shm-schema")]
    InvalidEnumValue {
        /// The enum the field holds, e.g. `MotionKind`.
        enum_name: &'static str,
        /// The value found.
        value: u32,
    },
    /// More elements than a fixed-capacity field can hold: reduce the input (for example fewer
    /// control points) or raise the capacity, which changes the schema version.
    #[error("field `{field}` holds at most {capacity} elements, got {len}")]
    Capacity {
        /// The field, e.g. `SplineState::control_points`.
        field: &'static str,
        /// The number of elements given.
        len: usize,
        /// The capacity of the field.
        capacity: usize,
    },
    /// The knot vector does not fit the control points of a clamped spline of degree
    /// [`crate::SPLINE_DEGREE`] (knots = control points + degree + 1): pass the full knot vector.
    #[error("a clamped cubic spline with {control_points} control points needs {} knots, got {knots}", control_points + crate::SPLINE_DEGREE as usize + 1)]
    KnotCount {
        /// Number of knots given.
        knots: usize,
        /// Number of control points given.
        control_points: usize,
    },
    /// A service name or attribute could not be formed (too long or invalid characters): fix the
    /// name in [`crate::services`].
    #[error("invalid service name or attribute for `{service}`: {detail}")]
    InvalidName {
        /// The service.
        service: &'static str,
        /// What iceoryx2 said.
        detail: String,
    },
    /// The service exists but was created from another schema: another payload or header type
    /// (type name, size or alignment) or another `schema_version` attribute.
    #[error("service `{service}` has an incompatible schema (this process expects schema version {expected_version}): {detail}; rebuild both processes from the same version of shm-schema")]
    IncompatibleSchema {
        /// The service.
        service: &'static str,
        /// The schema version this process was built with.
        expected_version: u32,
        /// What differs.
        detail: String,
    },
    /// The service does not exist (yet): start the process that creates it first, or retry.
    #[error(
        "service `{service}` does not exist: start the process that creates it first, or retry"
    )]
    NotFound {
        /// The service.
        service: &'static str,
    },
    /// The service exists but was created with a smaller quality of service (fewer ports, a
    /// smaller buffer or history) than this process requires: both sides must use the
    /// definitions of the same shm-schema version.
    #[error("service `{service}` cannot be opened with the QoS of shm-schema: {detail}; rebuild both processes from the same version of shm-schema")]
    IncompatibleQos {
        /// The service.
        service: &'static str,
        /// What iceoryx2 said.
        detail: String,
    },
    /// Any other failure of iceoryx2 to open or create the service (permissions, a stale or
    /// corrupt service after a crash, resources): see the detail; `iox2 service` lists services
    /// and stale ones are removed when their nodes are cleaned up.
    #[error("cannot {action} service `{service}`: {detail}")]
    Service {
        /// `open` or `create`.
        action: &'static str,
        /// The service.
        service: &'static str,
        /// What iceoryx2 said.
        detail: String,
    },
}
