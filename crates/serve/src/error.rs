use std::path::PathBuf;

use sp_policy::PolicyError;

/// A message that cannot be served; the text goes back to the client in an error frame.
#[derive(Debug, thiserror::Error)]
pub enum WireError {
    #[error("message is not valid msgpack: {0}")]
    Decode(String),
    #[error("{0}")]
    Message(String),
    #[error("array `{key}` {reason}")]
    Array { key: String, reason: String },
    #[error("key `{key}`: {reason}")]
    Key { key: String, reason: String },
}

#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error("{what}: {source}")]
    Io {
        what: String,
        #[source]
        source: std::io::Error,
    },
    #[error("checkpoint {path}: {source}")]
    Checkpoint {
        path: PathBuf,
        #[source]
        source: PolicyError,
    },
    #[error(transparent)]
    Policy(#[from] PolicyError),
    #[error(transparent)]
    Wire(#[from] WireError),
    #[error("websocket: {0}")]
    Websocket(#[from] tungstenite::Error),
    #[error("the server answered with an error: {0}")]
    Server(String),
    #[error("the inference worker has stopped")]
    WorkerGone,
    #[error("invalid config: {0}")]
    Config(String),
}
