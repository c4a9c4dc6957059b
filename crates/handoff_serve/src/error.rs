//! The one error type of handoff_serve.
use std::path::PathBuf;

/// Everything that can go wrong serving a policy or talking to a server.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// The run folder could not be loaded as a BC policy.
    #[error("loading the policy of run folder {run:?}: {source}")]
    Policy {
        /// The run folder.
        run: PathBuf,
        /// Why.
        source: handoff_learn::LearnError,
    },
    /// A setting is out of range.
    #[error("serve setting `{field}`: {reason}")]
    Config {
        /// The setting.
        field: &'static str,
        /// Why it is refused.
        reason: String,
    },
    /// The API key file could not be read or holds no usable key.
    #[error("API key file {path:?}: {reason}")]
    ApiKey {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// A socket, file or thread operation failed.
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A message does not follow the protocol (a field is missing, of the wrong type, dtype or
    /// shape, or not finite).
    #[error("message field `{field}`: {reason}")]
    Message {
        /// The key, or `message` for the whole message.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The forward pass failed.
    #[error("inference: {reason}")]
    Inference {
        /// Why.
        reason: String,
    },
    /// A websocket operation failed (client side).
    #[error("websocket, {what}: {source}")]
    WebSocket {
        /// What was being done.
        what: String,
        /// The websocket error.
        source: Box<tungstenite::Error>,
    },
    /// The server refused the connection before the upgrade (HTTP status and body).
    #[error("the server refused the connection with HTTP {status}: {body}")]
    Handshake {
        /// The HTTP status.
        status: u16,
        /// The response body.
        body: String,
    },
    /// The server answered with an error text frame (and closed the connection with `close_code`).
    #[error("the server refused the message (close code {close_code:?}): {text}")]
    Refused {
        /// The error text the server sent.
        text: String,
        /// The close code that followed, where one came.
        close_code: Option<u16>,
    },
    /// The self-check of `handoff serve --check` found a difference.
    #[error("check `{what}` failed: {reason}")]
    Check {
        /// Which check.
        what: &'static str,
        /// What was found.
        reason: String,
    },
}

impl ServeError {
    pub(crate) fn message(field: impl Into<String>, reason: impl Into<String>) -> Self {
        ServeError::Message {
            field: field.into(),
            reason: reason.into(),
        }
    }

    pub(crate) fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> Self {
        let what = what.into();
        move |source| ServeError::Io { what, source }
    }

    pub(crate) fn ws(what: impl Into<String>) -> impl FnOnce(tungstenite::Error) -> Self {
        let what = what.into();
        move |source| ServeError::WebSocket {
            what,
            source: Box::new(source),
        }
    }
}

/// `Result` with [`ServeError`].
pub type Result<T, E = ServeError> = std::result::Result<T, E>;
