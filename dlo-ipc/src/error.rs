//! The errors of the iceoryx2 ports every process creates and uses.
//!
//! iceoryx2 has one error type per port kind and operation (`SubscriberCreateError`,
//! `LoanError`, `ReceiveError`, …); a process reports them all the same way, so they are kept
//! as the boxed [`source`](std::error::Error::source) of one [`PortError`] that names the
//! service and what was attempted.

use shm_schema::ServiceSpec;

/// An iceoryx2 error of whichever port or operation failed, kept as the source of an error here.
pub type Iceoryx2Error = Box<dyn std::error::Error + Send + Sync + 'static>;

/// A port of a service could not be created, or an operation on it failed.
#[derive(Debug, thiserror::Error)]
pub enum PortError {
    /// A publisher, subscriber, notifier or listener could not be created. Most often the
    /// service already has as many ports of that kind as it allows: another process of the same
    /// role runs on the run's prefix (stop it, or give the run a prefix of its own).
    #[error("`{service}`: cannot create a {port} (is another process of this role running on the run's prefix?)")]
    Create {
        /// The service.
        service: &'static str,
        /// `publisher`, `subscriber`, `notifier`, `listener`.
        port: &'static str,
        /// iceoryx2's error.
        #[source]
        source: Iceoryx2Error,
    },
    /// A loan, send or receive failed: the shared memory of a peer is gone or damaged (a peer
    /// crashed) or a port holds too many samples; restart the run (the launcher cleans up).
    #[error("`{service}`: {operation} failed (restart the run; a peer may have crashed)")]
    Transfer {
        /// The service.
        service: &'static str,
        /// `loan`, `send`, `receive`.
        operation: &'static str,
        /// iceoryx2's error.
        #[source]
        source: Iceoryx2Error,
    },
}

impl PortError {
    /// Creating a `port` of `spec` failed with `source`.
    pub fn create(
        spec: &ServiceSpec,
        port: &'static str,
        source: impl std::error::Error + Send + Sync + 'static,
    ) -> Self {
        PortError::Create {
            service: spec.name,
            port,
            source: Box::new(source),
        }
    }

    /// The `operation` on a port of `spec` failed with `source`.
    pub fn transfer(
        spec: &ServiceSpec,
        operation: &'static str,
        source: impl std::error::Error + Send + Sync + 'static,
    ) -> Self {
        PortError::Transfer {
            service: spec.name,
            operation,
            source: Box::new(source),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_schema::services::MASKS;
    use std::error::Error as _;

    #[derive(Debug, thiserror::Error)]
    #[error("ExceedsMaxSupportedPublishers")]
    struct Full;

    #[test]
    fn the_message_names_the_service_and_keeps_the_cause() {
        let e = PortError::create(&MASKS, "publisher", Full);
        let text = e.to_string();
        assert!(text.contains("dlograsp/perception/masks") && text.contains("publisher"));
        assert!(
            !text.contains("ExceedsMax"),
            "the cause is the source: {text}"
        );
        assert_eq!(
            e.source().map(ToString::to_string).as_deref(),
            Some("ExceedsMaxSupportedPublishers")
        );
        let e = PortError::transfer(&MASKS, "loan", Full);
        assert!(e.to_string().contains("loan failed"), "{e}");
    }
}
