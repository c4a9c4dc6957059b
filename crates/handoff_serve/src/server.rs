//! The policy server: one tokio listener, one task per connection, one inference thread.
use crate::batch::{BatchConfig, InferenceThread, PolicyInfo, Submitter};
use crate::error::{Result, ServeError};
use crate::http::{self, Head, HeadError, Replayed};
use crate::protocol::{Metadata, Reply, Request, Response, ServerTiming};
use crate::resize;
use futures_util::{SinkExt, StreamExt};
use handoff_core::{grasp_state_from_previous, Action, Observation};
use std::future::Future;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::io::AsyncReadExt;
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::watch;
use tokio::task::JoinSet;
use tokio_tungstenite::tungstenite::protocol::frame::coding::CloseCode;
use tokio_tungstenite::tungstenite::protocol::{CloseFrame, WebSocketConfig};
use tokio_tungstenite::tungstenite::{Error as WsError, Message};
use tokio_tungstenite::WebSocketStream;

/// How long a client may take to send its request head.
const HEAD_TIMEOUT: Duration = Duration::from_secs(10);
/// How long a closed connection is drained for the client's close reply.
const DRAIN_TIMEOUT: Duration = Duration::from_secs(2);

/// An API key: printable ASCII without spaces, compared in constant time.
#[derive(Clone, PartialEq, Eq)]
pub struct ApiKey(String);

impl std::fmt::Debug for ApiKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("ApiKey(..)")
    }
}

impl ApiKey {
    /// `key` with surrounding whitespace removed; refuses an empty key or one with spaces or
    /// non-printable characters.
    pub fn new(key: &str) -> Result<Self, String> {
        let key = key.trim();
        if key.is_empty() {
            return Err("the key is empty".into());
        }
        if !key.bytes().all(|b| b.is_ascii_graphic()) {
            return Err("the key holds a space or a non-printable or non-ASCII character".into());
        }
        Ok(ApiKey(key.to_string()))
    }

    /// Reads the key from `path` (one line; surrounding whitespace is removed).
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| ServeError::ApiKey {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        ApiKey::new(&text).map_err(|reason| ServeError::ApiKey {
            path: path.to_path_buf(),
            reason,
        })
    }

    /// The key itself (for a client's `Authorization` header).
    pub fn expose(&self) -> &str {
        &self.0
    }

    /// Whether `authorization` is `Api-Key <this key>`.
    fn admits(&self, authorization: Option<&str>) -> bool {
        let given = authorization
            .and_then(|a| a.strip_prefix("Api-Key "))
            .unwrap_or("");
        let (a, b) = (given.trim().as_bytes(), self.0.as_bytes());
        a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
    }
}

/// Everything the server is told.
#[derive(Clone, Debug)]
pub struct ServeConfig {
    /// Where to listen (default `127.0.0.1:8000`; port 0 picks a free one).
    pub addr: SocketAddr,
    /// With a key, connections without `Authorization: Api-Key <key>` get HTTP 401.
    pub api_key: Option<ApiKey>,
    /// Batching of concurrent requests.
    pub batching: BatchConfig,
    /// The largest websocket message (and frame) accepted, in bytes.
    pub max_message_bytes: usize,
    /// Open websocket connections at most; more get HTTP 503.
    pub max_connections: usize,
    /// The control rate sent in the metadata, in Hz, for a policy whose run does not record the
    /// rate of its training data (runs do since `training_data.json` has `fps`).
    pub control_rate_hz: f64,
    /// How long shutdown waits for connections to finish their request.
    pub shutdown_grace: Duration,
    /// Print one line per connection and per refusal to stderr.
    pub log: bool,
}

impl ServeConfig {
    /// The defaults at `addr`, announcing `control_rate_hz` for a policy whose run does not
    /// record its data's rate: no key, batches of up
    /// to 8 within 2 ms, 8 MiB messages, 64 connections, 5 s grace, no log.
    pub fn new(addr: SocketAddr, control_rate_hz: f64) -> Self {
        ServeConfig {
            addr,
            api_key: None,
            batching: BatchConfig::default(),
            max_message_bytes: 8 << 20,
            max_connections: 64,
            control_rate_hz,
            shutdown_grace: Duration::from_secs(5),
            log: false,
        }
    }

    /// Refuses settings out of range.
    pub fn validated(self) -> Result<Self> {
        self.batching.validated()?;
        let refuse = |field, reason: String| Err(ServeError::Config { field, reason });
        if !(self.control_rate_hz.is_finite() && self.control_rate_hz > 0.0) {
            return refuse(
                "control_rate_hz",
                format!("{} is not positive", self.control_rate_hz),
            );
        }
        if self.max_message_bytes < 4096 {
            return refuse(
                "max_message_bytes",
                format!("{} is under 4096", self.max_message_bytes),
            );
        }
        if self.max_connections == 0 {
            return refuse("max_connections", "0 admits no client".into());
        }
        Ok(self)
    }
}

/// What a server did, counted when it stops.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ServeReport {
    /// Websocket connections accepted.
    pub connections: usize,
    /// Observations answered with an action.
    pub requests: usize,
    /// Messages refused (each closed its connection).
    pub refused_messages: usize,
    /// Connections refused before the upgrade (401, 503, 426 ...).
    pub refused_handshakes: usize,
}

#[derive(Default)]
struct Counters {
    connections: AtomicUsize,
    requests: AtomicUsize,
    refused_messages: AtomicUsize,
    refused_handshakes: AtomicUsize,
}

impl Counters {
    fn report(&self) -> ServeReport {
        let get = |c: &AtomicUsize| c.load(Ordering::Relaxed);
        ServeReport {
            connections: get(&self.connections),
            requests: get(&self.requests),
            refused_messages: get(&self.refused_messages),
            refused_handshakes: get(&self.refused_handshakes),
        }
    }
}

fn bump(counter: &AtomicUsize) {
    counter.fetch_add(1, Ordering::Relaxed);
}

/// What every connection task shares.
struct Shared {
    config: ServeConfig,
    metadata: Metadata,
    metadata_bytes: Vec<u8>,
    image_size: [u32; 2],
    submitter: Submitter,
    open: Arc<AtomicUsize>,
    counters: Counters,
    shutdown: watch::Receiver<bool>,
}

impl Shared {
    fn log(&self, line: impl FnOnce() -> String) {
        if self.config.log {
            eprintln!("handoff serve: {}", line());
        }
    }
}

/// A bound server, ready to [`Server::run`].
pub struct Server {
    listener: TcpListener,
    shared: Arc<Shared>,
    inference: InferenceThread,
    stop: watch::Sender<bool>,
}

impl Server {
    /// Loads the BC policy of `run_dir` (on its inference thread) and binds `config.addr`.
    pub async fn bind(run_dir: &Path, config: ServeConfig) -> Result<Server> {
        let config = config.validated()?;
        let open = Arc::new(AtomicUsize::new(0));
        let (inference, submitter, info) =
            InferenceThread::start(run_dir, config.batching, open.clone())?;
        let listener = TcpListener::bind(config.addr)
            .await
            .map_err(ServeError::io(format!("listening on {}", config.addr)))?;
        let metadata = metadata(&info, &config, run_dir)?;
        let image_size = metadata.image_size.map(|n| n as u32);
        let (stop, shutdown) = watch::channel(false);
        let shared = Shared {
            metadata_bytes: metadata.encode(),
            metadata,
            image_size,
            config,
            submitter,
            open,
            counters: Counters::default(),
            shutdown,
        };
        Ok(Server {
            listener,
            shared: Arc::new(shared),
            inference,
            stop,
        })
    }

    /// The address actually bound.
    pub fn local_addr(&self) -> Result<SocketAddr> {
        self.listener
            .local_addr()
            .map_err(ServeError::io("reading the bound address"))
    }

    /// The metadata sent to every client.
    pub fn metadata(&self) -> &Metadata {
        &self.shared.metadata
    }

    /// Serves until `shutdown` completes, then stops accepting, lets every connection finish
    /// the request it is handling (closing it with 1001 "going away"), waits up to
    /// [`ServeConfig::shutdown_grace`], and stops the inference thread.
    pub async fn run(self, shutdown: impl Future<Output = ()>) -> Result<ServeReport> {
        let Server {
            listener,
            shared,
            inference,
            stop,
        } = self;
        let mut tasks = JoinSet::new();
        tokio::pin!(shutdown);
        loop {
            tokio::select! {
                accepted = listener.accept() => match accepted {
                    Ok((stream, peer)) => {
                        tasks.spawn(connection(stream, peer, shared.clone()));
                    }
                    Err(e) => {
                        shared.log(|| format!("accept failed: {e}"));
                        tokio::time::sleep(Duration::from_millis(50)).await;
                    }
                },
                _ = &mut shutdown => break,
            }
            while tasks.try_join_next().is_some() {}
        }
        drop(listener);
        let _ = stop.send(true);
        let grace = shared.config.shutdown_grace;
        if tokio::time::timeout(grace, async { while tasks.join_next().await.is_some() {} })
            .await
            .is_err()
        {
            shared.log(|| {
                format!(
                    "{} connections still open after {grace:?}: dropped",
                    tasks.len()
                )
            });
            tasks.shutdown().await;
        }
        let report = shared.counters.report();
        drop(shared);
        tokio::task::spawn_blocking(move || inference.join())
            .await
            .map_err(|e| ServeError::Inference {
                reason: format!("joining the inference thread: {e}"),
            })?;
        Ok(report)
    }
}

fn metadata(info: &PolicyInfo, config: &ServeConfig, run_dir: &Path) -> Result<Metadata> {
    let card = &info.card;
    let policy = card.policy.as_ref().ok_or_else(|| ServeError::Inference {
        reason: format!("{run_dir:?}: model.toml has no [policy]"),
    })?;
    let model_card = serde_json::to_value(card).map_err(|e| ServeError::Inference {
        reason: format!("{run_dir:?}: model card as JSON: {e}"),
    })?;
    Ok(Metadata {
        server: "handoff".into(),
        action_space: card.action_space,
        action_names: card
            .action_space
            .names()
            .into_iter()
            .map(String::from)
            .collect(),
        action_horizon: 1,
        control_rate_hz: info.trained_hz.map_or(config.control_rate_hz, f64::from),
        image_size: policy.encoder.image_size,
        mask_top_fraction: card.mask.top_fraction as f64,
        grasp_state_input: policy.grasp_state,
        model_card,
        trained_tasks: info.trained_tasks.clone(),
        max_batch: config.batching.max_batch,
        max_wait_ms: config.batching.max_wait.as_secs_f64() * 1e3,
        max_message_bytes: config.max_message_bytes,
    })
}

/// Completes on the first SIGINT or SIGTERM (Ctrl-C elsewhere).
pub async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        match (
            signal(SignalKind::interrupt()),
            signal(SignalKind::terminate()),
        ) {
            (Ok(mut int), Ok(mut term)) => {
                tokio::select! {
                    _ = int.recv() => {},
                    _ = term.recv() => {},
                }
            }
            _ => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    let _ = tokio::signal::ctrl_c().await;
}

/// A tokio runtime for the server.
pub(crate) fn runtime() -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .thread_name("handoff-serve")
        .build()
        .map_err(ServeError::io("starting the tokio runtime"))
}

/// Serves the policy of `run_dir` until SIGINT or SIGTERM; `ready` is called once it listens.
pub fn serve(
    run_dir: &Path,
    config: ServeConfig,
    ready: impl FnOnce(&Server),
) -> Result<ServeReport> {
    runtime()?.block_on(async {
        let server = Server::bind(run_dir, config).await?;
        ready(&server);
        server.run(shutdown_signal()).await
    })
}

/// A server running on its own thread and runtime (tests, `handoff serve --check`, benchmarks);
/// dropping it stops it.
pub struct BackgroundServer {
    addr: SocketAddr,
    metadata: Metadata,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<Result<ServeReport>>>,
}

impl std::fmt::Debug for BackgroundServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "BackgroundServer({})", self.addr)
    }
}

impl BackgroundServer {
    /// Loads the policy, binds, and serves on a new thread.
    pub fn start(run_dir: &Path, config: ServeConfig) -> Result<Self> {
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let (ready, bound) = std::sync::mpsc::channel();
        let run: PathBuf = run_dir.to_path_buf();
        let thread = std::thread::Builder::new()
            .name("handoff-serve".into())
            .spawn(move || {
                runtime()?.block_on(async {
                    let server = match Server::bind(&run, config).await {
                        Ok(s) => s,
                        Err(e) => {
                            let _ = ready.send(Err(e));
                            return Ok(ServeReport::default());
                        }
                    };
                    let _ = ready.send(server.local_addr().map(|a| (a, server.metadata().clone())));
                    server
                        .run(async {
                            let _ = stopped.await;
                        })
                        .await
                })
            })
            .map_err(ServeError::io("starting the server thread"))?;
        let (addr, metadata) = bound.recv().map_err(|_| ServeError::Inference {
            reason: "the server thread stopped before listening".into(),
        })??;
        Ok(BackgroundServer {
            addr,
            metadata,
            stop: Some(stop),
            thread: Some(thread),
        })
    }

    /// Where it listens.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The metadata it sends.
    pub fn metadata(&self) -> &Metadata {
        &self.metadata
    }

    /// Shuts it down gracefully and returns what it did.
    pub fn stop(mut self) -> Result<ServeReport> {
        self.shut_down()
    }

    fn shut_down(&mut self) -> Result<ServeReport> {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        match self.thread.take() {
            Some(thread) => thread.join().map_err(|_| ServeError::Inference {
                reason: "the server thread panicked".into(),
            })?,
            None => Ok(ServeReport::default()),
        }
    }
}

impl Drop for BackgroundServer {
    fn drop(&mut self) {
        let _ = self.shut_down();
    }
}

/// A claimed connection slot, given back when dropped.
struct Slot(Arc<AtomicUsize>);

impl Slot {
    fn claim(open: &Arc<AtomicUsize>, max: usize) -> Option<Slot> {
        open.fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| {
            (n < max).then_some(n + 1)
        })
        .ok()
        .map(|_| Slot(open.clone()))
    }
}

impl Drop for Slot {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::AcqRel);
    }
}

enum Route {
    Health,
    Refuse {
        status: u16,
        headers: &'static str,
        body: String,
    },
    Upgrade(Slot),
}

fn route(head: &Head, shared: &Shared) -> Route {
    let refuse = |status, headers, body: &str| Route::Refuse {
        status,
        headers,
        body: format!("{body}\n"),
    };
    let path = head.path.split('?').next().unwrap_or_default();
    if path == "/healthz" && !head.upgrade_websocket {
        return match head.method.as_str() {
            "GET" | "HEAD" => Route::Health,
            _ => refuse(405, "Allow: GET\r\n", "GET /healthz"),
        };
    }
    if !head.upgrade_websocket {
        let body = "a websocket policy server (OpenPI protocol); GET /healthz for health";
        return refuse(426, "Upgrade: websocket\r\n", body);
    }
    if let Some(key) = &shared.config.api_key {
        if !key.admits(head.authorization.as_deref()) {
            let body = "missing or wrong API key (send `Authorization: Api-Key <key>`)";
            return refuse(401, "WWW-Authenticate: Api-Key\r\n", body);
        }
    }
    match Slot::claim(&shared.open, shared.config.max_connections) {
        Some(slot) => Route::Upgrade(slot),
        None => refuse(503, "Retry-After: 1\r\n", "too many open connections"),
    }
}

async fn connection(mut stream: TcpStream, peer: SocketAddr, shared: Arc<Shared>) {
    let _ = stream.set_nodelay(true);
    let (head, bytes) = match tokio::time::timeout(HEAD_TIMEOUT, http::read_head(&mut stream)).await
    {
        Ok(Ok(read)) => read,
        Ok(Err(HeadError::TooLarge)) => {
            let _ = http::respond(&mut stream, 431, "", "request head too large\n").await;
            return;
        }
        Ok(Err(HeadError::Malformed(e))) => {
            let _ =
                http::respond(&mut stream, 400, "", &format!("not an HTTP request: {e}\n")).await;
            return;
        }
        Ok(Err(HeadError::Closed)) | Err(_) => return,
    };
    match route(&head, &shared) {
        Route::Health => {
            let _ = http::respond(&mut stream, 200, "", "OK\n").await;
        }
        Route::Refuse {
            status,
            headers,
            body,
        } => {
            bump(&shared.counters.refused_handshakes);
            shared.log(|| format!("{peer}: refused with HTTP {status}: {}", body.trim()));
            let _ = http::respond(&mut stream, status, headers, &body).await;
        }
        Route::Upgrade(slot) => upgrade(Replayed::new(bytes, stream), peer, shared, slot).await,
    }
}

async fn upgrade(stream: Replayed, peer: SocketAddr, shared: Arc<Shared>, slot: Slot) {
    let limit = shared.config.max_message_bytes;
    let ws_config = WebSocketConfig::default()
        .max_message_size(Some(limit))
        .max_frame_size(Some(limit));
    match tokio_tungstenite::accept_async_with_config(stream, Some(ws_config)).await {
        Ok(ws) => {
            bump(&shared.counters.connections);
            let requests = session(ws, peer, &shared).await;
            shared.log(|| format!("{peer}: closed after {requests} requests"));
        }
        Err(e) => shared.log(|| format!("{peer}: websocket handshake failed: {e}")),
    }
    drop(slot);
}

/// Why a connection is closed by the server.
struct Closing {
    code: CloseCode,
    /// Sent as a text frame first (none for a plain shutdown).
    text: Option<String>,
    reason: &'static str,
}

impl Closing {
    fn refused(code: CloseCode, text: String) -> Self {
        Closing {
            code,
            text: Some(text),
            reason: "refused; the reason is in the previous frame",
        }
    }
}

/// Per-connection state.
#[derive(Default)]
struct Connection {
    previous: Option<Action>,
    prev_total_ms: Option<f64>,
    requests: usize,
}

/// Serves one websocket until it closes; returns the requests answered.
async fn session(mut ws: WebSocketStream<Replayed>, peer: SocketAddr, shared: &Shared) -> usize {
    let mut state = Connection::default();
    if ws
        .send(Message::Binary(shared.metadata_bytes.clone().into()))
        .await
        .is_err()
    {
        return 0;
    }
    let mut shutdown = shared.shutdown.clone();
    let closing = loop {
        // Biased: once shutdown has begun, a message already waiting is not taken up.
        let message = tokio::select! {
            biased;
            _ = shutdown.wait_for(|stop| *stop) => break Some(Closing {
                code: CloseCode::Away,
                text: None,
                reason: "the server is shutting down",
            }),
            m = ws.next() => m,
        };
        match step(message, &mut state, shared).await {
            Step::Reply(bytes) => {
                let started = Instant::now();
                if ws.send(Message::Binary(bytes.into())).await.is_err() {
                    break None;
                }
                if let Some(total) = state.prev_total_ms.as_mut() {
                    *total += started.elapsed().as_secs_f64() * 1e3;
                }
            }
            Step::Continue => {}
            Step::Close(closing) => break Some(closing),
            Step::Gone => break None,
        }
    };
    if let Some(closing) = closing {
        if let Some(text) = &closing.text {
            bump(&shared.counters.refused_messages);
            shared.log(|| format!("{peer}: {text}"));
        }
        close(&mut ws, closing).await;
    }
    state.requests
}

enum Step {
    Reply(Vec<u8>),
    Continue,
    Close(Closing),
    Gone,
}

async fn step(
    message: Option<Result<Message, WsError>>,
    state: &mut Connection,
    shared: &Shared,
) -> Step {
    match message {
        None => Step::Gone,
        Some(Ok(Message::Binary(bytes))) => match handle(&bytes, state, shared).await {
            Ok(response) => Step::Reply(response.encode()),
            Err(closing) => Step::Close(closing),
        },
        Some(Ok(Message::Text(_))) => Step::Close(Closing::refused(
            CloseCode::Unsupported,
            "text frames are not read: send each observation as a binary msgpack message".into(),
        )),
        Some(Ok(_)) => Step::Continue,
        Some(Err(WsError::Capacity(e))) => Step::Close(Closing::refused(
            CloseCode::Size,
            format!(
                "message too large ({e}); the limit is {} bytes",
                shared.config.max_message_bytes
            ),
        )),
        Some(Err(_)) => Step::Gone,
    }
}

/// Answers one binary message.
async fn handle(
    bytes: &[u8],
    state: &mut Connection,
    shared: &Shared,
) -> Result<Response, Closing> {
    let started = Instant::now();
    let request =
        Request::decode(bytes).map_err(|e| Closing::refused(CloseCode::Invalid, e.to_string()))?;
    let remote = match request {
        Request::Reset => {
            state.previous = None;
            return Ok(Response::Reset);
        }
        Request::Observe(remote) => remote,
    };
    let grasp_state = remote
        .grasp_state
        .unwrap_or_else(|| grasp_state_from_previous(state.previous.as_ref()));
    let image = resize::fit(remote.image, shared.image_size);
    let decoded = started.elapsed();
    let inferred = shared
        .submitter
        .infer(Observation { image, grasp_state })
        .await
        .map_err(|e| Closing::refused(CloseCode::Error, format!("inference failed: {e}")))?;
    state.previous = Some(inferred.action);
    state.requests += 1;
    bump(&shared.counters.requests);
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    let timing = ServerTiming {
        infer_ms: ms(inferred.forward),
        queue_ms: ms(inferred.queued),
        decode_ms: ms(decoded),
        batch_size: inferred.batch_size,
        prev_total_ms: state.prev_total_ms,
    };
    state.prev_total_ms = Some(ms(started.elapsed()));
    Ok(Response::Action(Reply {
        action: inferred.action.to_vec(),
        grasp_state,
        timing,
    }))
}

/// Sends the error text (if any) and the close frame, then reads what the client still sends
/// until it closes (so unread bytes do not turn the close into a reset that loses the text).
async fn close(ws: &mut WebSocketStream<Replayed>, closing: Closing) {
    if let Some(text) = closing.text {
        let _ = ws.send(Message::text(text)).await;
    }
    let frame = CloseFrame {
        code: closing.code,
        reason: closing.reason.into(),
    };
    let _ = ws.close(Some(frame)).await;
    let _ = tokio::time::timeout(DRAIN_TIMEOUT, drain(ws.get_mut())).await;
}

async fn drain(stream: &mut Replayed) {
    let mut scratch = vec![0u8; 64 * 1024];
    while let Ok(n) = stream.read(&mut scratch).await {
        if n == 0 {
            break;
        }
    }
}
