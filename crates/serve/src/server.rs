//! The websocket server: accepts connections, answers `GET /healthz`, checks the API key,
//! sends the metadata, then serves each connection's request-reply loop, queueing inference on
//! the worker thread.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use futures_util::{SinkExt, StreamExt};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rmpv::Value;
use sp_policy::{DiffusionPolicy, ObsHistory};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{Semaphore, oneshot};
use tokio_tungstenite::WebSocketStream;
use tokio_tungstenite::tungstenite::protocol::WebSocketConfig;
use tokio_tungstenite::tungstenite::protocol::frame::CloseFrame;
use tokio_tungstenite::tungstenite::protocol::frame::coding::CloseCode;
use tokio_tungstenite::tungstenite::{self, Message};
use tungstenite::handshake::server::{ErrorResponse, Request as HttpRequest, Response as HttpResponse};

use crate::inference::{DEFAULT_MAX_BATCH, InferenceQueue, Workers, default_workers};
use crate::mapping::{ObservationMapping, Request};
use crate::metadata::metadata;
use crate::ndarray::NdArray;
use crate::{ServeError, msgpack};

/// Enough for four 480x640 stereo pairs (7.4 MB of pixels) with room to spare.
pub const DEFAULT_MAX_MESSAGE_BYTES: usize = 32 << 20;
/// Connections served at once; more are refused with a 503 naming the limit.
pub const DEFAULT_MAX_CONNECTIONS: usize = 64;

#[derive(Debug, Clone)]
pub struct ServerConfig {
    pub host: String,
    /// 0 picks a free port (see [`RunningServer::addr`]).
    pub port: u16,
    /// When set, connections must send `Authorization: Api-Key <key>`.
    pub api_key: Option<String>,
    pub max_message_bytes: usize,
    /// Seeds each connection's sampling noise (connection k uses stream k) unless a request
    /// carries its own `seed`.
    pub seed: u64,
    /// Connections served at once.
    pub max_connections: usize,
    /// The most memory all connections' partly received messages may hold together: the
    /// server refuses to start when `max_connections x max_message_bytes` exceeds it.
    pub memory_budget_bytes: usize,
    /// Time a new connection has to finish its websocket handshake (or health check).
    pub handshake_timeout: Duration,
    /// A connection that sends nothing for this long is closed.
    pub idle_timeout: Duration,
    /// Inference threads sharing the policy, and the most queued requests one inference
    /// answers together (see [`crate::inference`]).
    pub workers: Workers,
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            host: "127.0.0.1".into(),
            port: 8000,
            api_key: None,
            max_message_bytes: DEFAULT_MAX_MESSAGE_BYTES,
            seed: 0,
            max_connections: DEFAULT_MAX_CONNECTIONS,
            memory_budget_bytes: DEFAULT_MAX_CONNECTIONS * DEFAULT_MAX_MESSAGE_BYTES,
            handshake_timeout: Duration::from_secs(10),
            idle_timeout: Duration::from_secs(600),
            workers: Workers {
                threads: default_workers(),
                max_batch: DEFAULT_MAX_BATCH,
            },
        }
    }
}

/// A server running on its own threads.
pub struct RunningServer {
    pub addr: SocketAddr,
    stop: Option<oneshot::Sender<()>>,
    network: Option<JoinHandle<()>>,
}

impl RunningServer {
    /// Blocks until the server stops (it runs until the process ends).
    pub fn wait(mut self) {
        if let Some(network) = self.network.take() {
            let _ = network.join();
        }
    }
}

impl Drop for RunningServer {
    fn drop(&mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(network) = self.network.take() {
            let _ = network.join();
        }
    }
}

/// Everything a connection task needs.
struct Shared {
    queue: InferenceQueue,
    mapping: ObservationMapping,
    metadata: Vec<u8>,
    config: ServerConfig,
    /// To: the length of each connection's observation history.
    obs_steps: usize,
    connections: AtomicU64,
}

/// Refuses a configuration whose connections could buffer more than the memory budget.
fn check_budget(config: &ServerConfig) -> Result<(), ServeError> {
    if config.max_connections == 0 {
        return Err(ServeError::Config("max_connections must be at least 1".into()));
    }
    let worst_case = config.max_connections.saturating_mul(config.max_message_bytes);
    if worst_case > config.memory_budget_bytes {
        return Err(ServeError::Config(format!(
            "{} connections x {} MiB messages may buffer {} MiB, over the memory budget of {} MiB; \
             lower --max-connections or --max-message-mib, or raise --memory-budget-mib",
            config.max_connections,
            config.max_message_bytes >> 20,
            worst_case >> 20,
            config.memory_budget_bytes >> 20
        )));
    }
    Ok(())
}

/// Binds `config.host:config.port` and serves `policy` until the returned handle is dropped.
pub fn spawn(
    policy: DiffusionPolicy,
    mapping: ObservationMapping,
    config: ServerConfig,
) -> Result<RunningServer, ServeError> {
    check_budget(&config)?;
    let meta = msgpack::encode(&metadata(&policy, &mapping));
    let io = |what: String| move |source| ServeError::Io { what, source };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .thread_name("serve-net")
        .enable_all()
        .build()
        .map_err(io("starting the network runtime".into()))?;
    let address = format!("{}:{}", config.host, config.port);
    let listener = runtime
        .block_on(TcpListener::bind(&address))
        .map_err(io(format!("binding {address}")))?;
    let addr = listener.local_addr().map_err(io(format!("binding {address}")))?;
    let obs_steps = policy.config().obs_steps;
    let (queue, _workers) = InferenceQueue::start(policy, config.workers)?;
    let shared = Arc::new(Shared {
        queue,
        mapping,
        metadata: meta,
        config,
        obs_steps,
        connections: AtomicU64::new(0),
    });
    let (stop, stopped) = oneshot::channel::<()>();
    let network = std::thread::Builder::new()
        .name("serve-accept".into())
        .spawn(move || {
            runtime.block_on(async move {
                tokio::select! {
                    _ = accept_loop(listener, shared) => {}
                    _ = stopped => {}
                }
            });
            runtime.shutdown_timeout(Duration::from_secs(1));
        })
        .map_err(io("starting the network thread".into()))?;
    Ok(RunningServer {
        addr,
        stop: Some(stop),
        network: Some(network),
    })
}

async fn accept_loop(listener: TcpListener, shared: Arc<Shared>) {
    let slots = Arc::new(Semaphore::new(shared.config.max_connections));
    let mut backoff = ACCEPT_BACKOFF_MIN;
    loop {
        let mut stream = match listener.accept().await {
            Ok((stream, _peer)) => stream,
            Err(e) => {
                // Out of file descriptors and the like: wait instead of spinning.
                eprintln!("serve: accept failed ({e}); retrying in {backoff:?}");
                tokio::time::sleep(backoff).await;
                backoff = (backoff * 2).min(ACCEPT_BACKOFF_MAX);
                continue;
            }
        };
        backoff = ACCEPT_BACKOFF_MIN;
        let _ = stream.set_nodelay(true);
        let Ok(slot) = slots.clone().try_acquire_owned() else {
            let limit = shared.config.max_connections;
            tokio::spawn(async move {
                let body = format!("too many connections: this server serves at most {limit} at once");
                let response = format!(
                    "HTTP/1.1 503 Service Unavailable\r\nContent-Type: text/plain\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
                    body.len()
                );
                let _ =
                    tokio::time::timeout(Duration::from_secs(2), stream.write_all(response.as_bytes())).await;
                let _ = stream.shutdown().await;
            });
            continue;
        };
        let shared = shared.clone();
        tokio::spawn(async move {
            let _ = handle(stream, shared).await;
            drop(slot);
        });
    }
}

const ACCEPT_BACKOFF_MIN: Duration = Duration::from_millis(10);
const ACCEPT_BACKOFF_MAX: Duration = Duration::from_secs(1);

/// Answers `GET /healthz` itself; anything else is a websocket handshake, which must end
/// within the handshake timeout.
async fn handle(stream: TcpStream, shared: Arc<Shared>) -> Result<(), ServeError> {
    let timeout = shared.config.handshake_timeout;
    let Ok(socket) = tokio::time::timeout(timeout, open(stream, &shared)).await else {
        return Ok(()); // dropped: the client took too long
    };
    match socket? {
        Some(socket) => serve(socket, shared).await,
        None => Ok(()),
    }
}

/// The health check's answer (None), or the websocket after its handshake.
async fn open(stream: TcpStream, shared: &Shared) -> Result<Option<WebSocketStream<TcpStream>>, ServeError> {
    let mut stream = stream;
    if is_health_check(&stream).await {
        let mut buf = [0u8; 4096];
        let _ = tokio::time::timeout(Duration::from_secs(2), stream.read(&mut buf)).await;
        // 503 once the inference worker is gone: a load balancer stops sending to this server.
        let (status, body) = if shared.queue.is_alive() {
            ("200 OK", "OK")
        } else {
            ("503 Service Unavailable", "inference worker stopped")
        };
        let response = format!(
            "HTTP/1.1 {status}\r\nContent-Type: text/plain\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
            body.len()
        );
        let _ = stream.write_all(response.as_bytes()).await;
        let _ = stream.shutdown().await;
        return Ok(None);
    }
    let api_key = shared.config.api_key.clone();
    let authorize =
        move |request: &HttpRequest, response: HttpResponse| -> Result<HttpResponse, ErrorResponse> {
            let Some(key) = &api_key else {
                return Ok(response);
            };
            let given = request
                .headers()
                .get("authorization")
                .map_or(&[][..], |v| v.as_bytes());
            if constant_time_eq(given, format!("Api-Key {key}").as_bytes()) {
                return Ok(response);
            }
            let mut refusal = ErrorResponse::new(Some(
                "missing or wrong `Authorization: Api-Key <key>` header".into(),
            ));
            *refusal.status_mut() = tungstenite::http::StatusCode::UNAUTHORIZED;
            Err(refusal)
        };
    let limit = shared.config.max_message_bytes;
    let ws_config = WebSocketConfig::default()
        .max_message_size(Some(limit))
        .max_frame_size(Some(limit));
    let socket = tokio_tungstenite::accept_hdr_async_with_config(stream, authorize, Some(ws_config)).await?;
    Ok(Some(socket))
}

/// The request-reply loop of one connection.
async fn serve(mut socket: WebSocketStream<TcpStream>, shared: Arc<Shared>) -> Result<(), ServeError> {
    let limit = shared.config.max_message_bytes;
    let idle = shared.config.idle_timeout;
    let connection = shared.connections.fetch_add(1, Ordering::Relaxed);
    let mut rng = ChaCha8Rng::seed_from_u64(shared.config.seed);
    rng.set_stream(connection);
    socket.send(Message::binary(shared.metadata.clone())).await?;

    let mut history = ObsHistory::new(shared.obs_steps);
    let mut previous_total_ms = 0.0f64;
    loop {
        let message = match tokio::time::timeout(idle, socket.next()).await {
            Ok(Some(message)) => message,
            Ok(None) => break,
            Err(_) => {
                let reason = format!("idle for {} s; reconnect to go on", idle.as_secs());
                return refuse(&mut socket, CloseCode::Policy, &reason).await;
            }
        };
        let started = Instant::now();
        let bytes = match message {
            Ok(Message::Binary(bytes)) => bytes,
            Ok(Message::Close(_)) => break,
            Ok(Message::Ping(_) | Message::Pong(_) | Message::Frame(_)) => continue,
            Ok(Message::Text(_)) => {
                return refuse(
                    &mut socket,
                    CloseCode::Unsupported,
                    "send msgpack maps as binary frames, not text",
                )
                .await;
            }
            Err(tungstenite::Error::Capacity(e)) => {
                let reason = format!("{e} (the server's limit is {limit} bytes; see --max-message-mib)");
                return refuse(&mut socket, CloseCode::Size, &reason).await;
            }
            Err(e) => return Err(e.into()),
        };
        let request = msgpack::decode(&bytes).and_then(|v| shared.mapping.parse(&v));
        let reply = match request {
            Err(e) => return refuse(&mut socket, CloseCode::Invalid, &e.to_string()).await,
            Ok(Request::Reset) => {
                history.clear();
                Value::Map(vec![(Value::from("reset"), Value::Boolean(true))])
            }
            Ok(Request::Infer { steps, seed }) => {
                if steps.len() > 1 {
                    history.clear();
                }
                steps.into_iter().for_each(|step| history.push(step));
                let request_rng = seed.map(ChaCha8Rng::seed_from_u64);
                let used = request_rng.unwrap_or_else(|| rng.clone());
                let answer = shared
                    .queue
                    .infer(
                        std::mem::replace(&mut history, ObsHistory::new(shared.obs_steps)),
                        used,
                    )
                    .await?;
                history = answer.history;
                if seed.is_none() {
                    rng = answer.rng;
                }
                match answer.result {
                    Ok(inference) => reply_map(&inference.actions, inference.infer_ms, previous_total_ms),
                    Err(e) => {
                        return refuse(&mut socket, CloseCode::Error, &format!("inference failed: {e}"))
                            .await;
                    }
                }
            }
        };
        socket.send(Message::binary(msgpack::encode(&reply))).await?;
        previous_total_ms = started.elapsed().as_secs_f64() * 1e3;
    }
    Ok(())
}

/// The reply to an observation: `actions` (Ta, Da) float32 and `server_timing`.
pub fn reply_map(actions: &[Vec<f32>], infer_ms: f64, prev_total_ms: f64) -> Value {
    let da = actions.first().map_or(0, Vec::len);
    let flat: Vec<f32> = actions.iter().flatten().copied().collect();
    Value::Map(vec![
        (
            Value::from("actions"),
            NdArray::from_f32(vec![actions.len(), da], &flat).to_value(),
        ),
        (
            Value::from("server_timing"),
            Value::Map(vec![
                (Value::from("infer_ms"), Value::F64(infer_ms)),
                (Value::from("prev_total_ms"), Value::F64(prev_total_ms)),
            ]),
        ),
    ])
}

/// Sends the error text (the openpi client raises it) and closes with `code`.
async fn refuse(
    socket: &mut WebSocketStream<TcpStream>,
    code: CloseCode,
    reason: &str,
) -> Result<(), ServeError> {
    socket.send(Message::text(format!("error: {reason}"))).await?;
    let short: String = reason.chars().take(100).collect();
    let _ = socket
        .send(Message::Close(Some(CloseFrame {
            code,
            reason: short.into(),
        })))
        .await;
    let _ = socket.flush().await;
    Ok(())
}

/// Whether `a == b`, taking the same time whatever their first difference (the API key check
/// gives no timing hint of how much of a guess was right; only the length shows).
fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    let diff = (0..a.len().max(b.len())).fold(u8::from(a.len() != b.len()), |acc, i| {
        acc | (a.get(i).copied().unwrap_or(0) ^ b.get(i).copied().unwrap_or(0))
    });
    std::hint::black_box(diff) == 0
}

/// Whether the connection's first request line is `GET /healthz`.
async fn is_health_check(stream: &TcpStream) -> bool {
    let mut buf = [0u8; 64];
    let deadline = Instant::now() + Duration::from_secs(2);
    loop {
        let Ok(Ok(n)) = tokio::time::timeout(Duration::from_millis(200), stream.peek(&mut buf)).await else {
            if Instant::now() > deadline {
                return false;
            }
            continue;
        };
        let line = &buf[..n];
        if line.starts_with(b"GET /healthz ") || line.starts_with(b"GET /healthz?") {
            return true;
        }
        // Any other complete request line, or enough bytes to rule it out.
        if n >= 13 || line.contains(&b'\n') || n == 0 || Instant::now() > deadline {
            return false;
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
}

#[cfg(test)]
mod tests {
    use super::constant_time_eq;

    #[test]
    fn keys_compare_equal_only_when_equal() {
        assert!(constant_time_eq(b"Api-Key secret", b"Api-Key secret"));
        assert!(!constant_time_eq(b"Api-Key secreT", b"Api-Key secret"));
        assert!(!constant_time_eq(b"Api-Key secret", b"Api-Key secret2"));
        assert!(!constant_time_eq(b"", b"x"));
        assert!(constant_time_eq(b"", b""));
    }
}

#[cfg(test)]
mod budget_tests {
    use super::*;

    #[test]
    fn a_configuration_over_the_memory_budget_is_refused_by_name() {
        let config = ServerConfig {
            max_connections: 64,
            max_message_bytes: 32 << 20,
            memory_budget_bytes: 1 << 30,
            ..ServerConfig::default()
        };
        let err = check_budget(&config).unwrap_err().to_string();
        assert!(err.contains("2048 MiB") && err.contains("1024 MiB"), "{err}");
        let none = ServerConfig {
            max_connections: 0,
            ..ServerConfig::default()
        };
        assert!(check_budget(&none).is_err());
        assert!(check_budget(&ServerConfig::default()).is_ok());
    }
}
