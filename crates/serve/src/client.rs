//! A blocking Rust client of the openpi protocol: what robot code and the benchmark's sim loop
//! use to talk to `stereopolicy serve` (or to any openpi server).

use std::net::TcpStream;

use rmpv::Value;
use tungstenite::client::IntoClientRequest;
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

use crate::msgpack::{decode, encode};
use crate::ndarray::NdArray;
use crate::{ServeError, WireError};

/// The server's answer to one observation.
#[derive(Debug, Clone, PartialEq)]
pub struct Reply {
    /// (n, Da) actions to execute, in data units.
    pub actions: Vec<Vec<f32>>,
    /// Server-side inference time.
    pub infer_ms: f64,
}

pub struct PolicyClient {
    socket: WebSocket<MaybeTlsStream<TcpStream>>,
    /// The map the server sent on connect.
    pub metadata: Value,
}

impl PolicyClient {
    /// Connects to `url` (`ws://host:port`), optionally with an API key, and reads the metadata.
    pub fn connect(url: &str, api_key: Option<&str>) -> Result<Self, ServeError> {
        let mut request = url.into_client_request()?;
        if let Some(key) = api_key {
            let value = format!("Api-Key {key}")
                .parse()
                .map_err(|_| WireError::Message("the API key is not a valid header value".into()))?;
            request.headers_mut().insert("authorization", value);
        }
        let (mut socket, _) = tungstenite::connect(request)?;
        if let MaybeTlsStream::Plain(stream) = socket.get_ref() {
            let _ = stream.set_nodelay(true);
        }
        let metadata = match socket.read()? {
            Message::Binary(bytes) => decode(&bytes)?,
            other => {
                return Err(ServeError::Server(format!(
                    "expected the metadata frame, got {other}"
                )));
            }
        };
        Ok(Self { socket, metadata })
    }

    /// Sends one raw message and returns the decoded reply map (an error frame becomes
    /// [`ServeError::Server`]).
    pub fn request(&mut self, message: &Value) -> Result<Value, ServeError> {
        self.send_bytes(encode(message))?;
        self.receive()
    }

    /// Sends bytes as one binary frame (tests use it for malformed messages).
    pub fn send_bytes(&mut self, bytes: Vec<u8>) -> Result<(), ServeError> {
        Ok(self.socket.send(Message::binary(bytes))?)
    }

    /// The next reply map.
    pub fn receive(&mut self) -> Result<Value, ServeError> {
        loop {
            match self.socket.read()? {
                Message::Binary(bytes) => return Ok(decode(&bytes)?),
                Message::Text(text) => return Err(ServeError::Server(text.to_string())),
                Message::Close(frame) => {
                    return Err(ServeError::Server(format!(
                        "connection closed{}",
                        frame.map(|f| format!(": {}", f.reason)).unwrap_or_default()
                    )));
                }
                _ => continue,
            }
        }
    }

    /// Sends an observation message and reads its action chunk.
    pub fn infer(&mut self, observation: &Value) -> Result<Reply, ServeError> {
        let reply = self.request(observation)?;
        parse_reply(&reply)
    }

    /// Starts a new episode on the server (clears this connection's observation history).
    pub fn reset(&mut self) -> Result<(), ServeError> {
        self.request(&Value::Map(vec![(Value::from("reset"), Value::Boolean(true))]))?;
        Ok(())
    }
}

/// `actions` (n, Da) and `server_timing.infer_ms` of a reply map.
pub fn parse_reply(reply: &Value) -> Result<Reply, ServeError> {
    let field = |name: &str| crate::msgpack::get(reply, name);
    let missing = |key: &str| WireError::Key {
        key: key.into(),
        reason: "is missing from the reply".into(),
    };
    let actions = NdArray::from_value(field("actions").ok_or_else(|| missing("actions"))?, "actions")?
        .ok_or_else(|| missing("actions"))?;
    let values = actions.to_f32().ok_or_else(|| WireError::Key {
        key: "actions".into(),
        reason: "is not a float array".into(),
    })?;
    let da = match actions.shape[..] {
        [_, da] if da > 0 => da,
        _ => {
            return Err(WireError::Key {
                key: "actions".into(),
                reason: format!("has shape {:?}, expected (n, Da)", actions.shape),
            }
            .into());
        }
    };
    let infer_ms = field("server_timing")
        .and_then(|timing| crate::msgpack::get(timing, "infer_ms"))
        .and_then(Value::as_f64)
        .unwrap_or(f64::NAN);
    Ok(Reply {
        actions: values.chunks(da).map(<[f32]>::to_vec).collect(),
        infer_ms,
    })
}
