//! Errors of the bus.

use aerobat_messages::MessageError;

/// Everything that can go wrong on the bus. Messages name the service, the payload type
/// and the iceoryx2 error.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// The prefix is not usable as a file-name prefix.
    #[error("invalid iceoryx2 prefix {prefix:?}: {why}")]
    InvalidPrefix {
        /// The prefix given.
        prefix: String,
        /// Why it is refused.
        why: String,
    },
    /// The iceoryx2 config file cannot be read or parsed, or a setting is invalid.
    #[error("iceoryx2 config {path}: {why}")]
    Config {
        /// File (or setting) at fault.
        path: String,
        /// What is wrong.
        why: String,
    },
    /// The node could not be created.
    #[error("cannot create the iceoryx2 node {name:?} (prefix {prefix:?}): {why}")]
    Node {
        /// Node name.
        name: String,
        /// Stack prefix.
        prefix: String,
        /// iceoryx2's error.
        why: String,
    },
    /// The service exists with another payload type: a process built from another
    /// version of `aerobat-messages`.
    #[error(
        "service {service} carries another payload type: this process has {ours}, the stack \
         has {theirs}; every process of a stack must be built from the same aerobat-messages"
    )]
    IncompatibleType {
        /// Service name.
        service: String,
        /// This process's type (name, size, alignment).
        ours: String,
        /// The existing service's type (name, size, alignment), when it could be read.
        theirs: String,
    },
    /// A service could not be opened or created.
    #[error("cannot open service {service} ({type_name}): {why}")]
    Open {
        /// Service name.
        service: String,
        /// Payload type name.
        type_name: String,
        /// iceoryx2's error (and a hint).
        why: String,
    },
    /// A port (publisher, subscriber, notifier, listener) could not be created.
    #[error("cannot create a {port} on {service}: {why}")]
    Port {
        /// Which port.
        port: &'static str,
        /// Service name.
        service: String,
        /// iceoryx2's error.
        why: String,
    },
    /// Loaning, sending, notifying, receiving or waiting failed.
    #[error("{service}: {op} failed: {why}")]
    Io {
        /// Service name (or `waitset`).
        service: String,
        /// The operation.
        op: &'static str,
        /// iceoryx2's error.
        why: String,
    },
    /// A signal (a termination request, or any other) interrupted a wait before anything
    /// arrived. Carries no text, so the 1 kHz paths do not allocate when a stop ends
    /// their wait.
    #[error("{service}: the wait was interrupted by a signal")]
    Interrupted {
        /// Service name.
        service: &'static str,
    },
    /// The message given to publish did not fill or validate.
    #[error(transparent)]
    Message(#[from] MessageError),
}
