//! The service's one error type.

/// What can go wrong starting the service or reading a request.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// A request the service cannot use (answered 400): which part of it, and why.
    #[error("{part}: {msg}")]
    BadRequest {
        /// The form part (`intensity`, `cloud`, ...), or `body`, `content-type`.
        part: String,
        /// What is wrong with it.
        msg: String,
    },
    /// The listening address cannot be bound.
    #[error("cannot listen on {addr}: {source}")]
    Bind {
        /// The address asked for.
        addr: std::net::SocketAddr,
        /// The OS's reason.
        source: std::io::Error,
    },
    /// Settings that cannot work (no workers, a zero body limit, ...).
    #[error("serve: {0}")]
    Config(String),
    /// The runtime or a signal handler could not start.
    #[error("serve: {0}")]
    Io(#[from] std::io::Error),
}

impl ServeError {
    /// A 400 about `part`.
    pub(crate) fn bad(part: impl Into<String>, msg: impl Into<String>) -> ServeError {
        ServeError::BadRequest {
            part: part.into(),
            msg: msg.into(),
        }
    }
}

/// The service's results.
pub type Result<T> = std::result::Result<T, ServeError>;
