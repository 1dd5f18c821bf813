//! The HTTP side: the accept loop (hyper's HTTP/1.1 connections on tokio), admission (a bounded
//! queue in front of a fixed number of pick workers), the routes and graceful shutdown.

use std::convert::Infallible;
use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use binpick::cloud::camera::CameraIntrinsics;
use binpick::pipeline::{Frame, PickResult, Pipeline, PipelineError};
use http_body_util::{BodyExt, Full};
use hyper::body::{Body, Bytes, Incoming};
use hyper::header::{CONTENT_LENGTH, CONTENT_TYPE, HeaderValue};
use hyper::server::conn::http1;
use hyper::service::service_fn;
use hyper::{Method, Request, Response, StatusCode};
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::server::graceful::GracefulShutdown;
use tokio::net::TcpListener;
use tokio::sync::Semaphore;

use crate::error::{Result, ServeError};
use crate::metrics::Metrics;
use crate::{multipart, upload};

/// What the service runs a frame through: the pipeline, or in tests anything that picks.
pub trait Picker: Send + Sync + 'static {
    /// One frame to one pick ([`Pipeline::pick`]).
    fn pick(&self, frame: &Frame) -> std::result::Result<PickResult, PipelineError>;
    /// The models' names, for `/v1/health`.
    fn models(&self) -> Vec<String>;
    /// The cell's camera, for depth uploads.
    fn camera(&self) -> Option<CameraIntrinsics>;
}

impl Picker for Pipeline {
    fn pick(&self, frame: &Frame) -> std::result::Result<PickResult, PipelineError> {
        Pipeline::pick(self, frame)
    }
    fn models(&self) -> Vec<String> {
        self.models.iter().map(|m| m.name.clone()).collect()
    }
    fn camera(&self) -> Option<CameraIntrinsics> {
        self.cell.file.camera
    }
}

/// The service's settings (`binpick serve`'s flags).
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// Where to listen (port 0: any free port, see [`Bound::local_addr`]).
    pub listen: SocketAddr,
    /// Picks run at once (each also uses the rayon pool inside).
    pub workers: usize,
    /// Picks that may wait for a worker beyond those running; one more is answered 429.
    pub queue: usize,
    /// The largest request body, in bytes (413 beyond).
    pub body_limit: usize,
    /// How long a request's body may take to arrive once its headers have (408 beyond).
    pub read_timeout: Duration,
    /// How long a connection may sit without sending a request's headers (closed beyond).
    pub idle_timeout: Duration,
    /// On shutdown, how long picks in flight may take to finish before the service exits.
    pub drain_timeout: Duration,
}

impl Default for Config {
    fn default() -> Config {
        Config {
            listen: SocketAddr::from(([127, 0, 0, 1], 7878)),
            workers: 2,
            queue: 8,
            body_limit: 64 << 20,
            read_timeout: Duration::from_secs(30),
            idle_timeout: Duration::from_secs(60),
            drain_timeout: Duration::from_secs(60),
        }
    }
}

impl Config {
    /// Refuses settings that cannot serve.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: &str| Err(ServeError::Config(m.to_string()));
        if self.workers == 0 || self.workers > 1024 {
            return bad("--workers must be 1 to 1024");
        }
        if self.queue > 1 << 20 {
            return bad("--queue must be at most 1048576");
        }
        if self.body_limit < 1024 {
            return bad("--body-limit must be at least 1 KiB");
        }
        for (name, d) in [
            ("--read-timeout", self.read_timeout),
            ("--idle-timeout", self.idle_timeout),
            ("--drain-timeout", self.drain_timeout),
        ] {
            if d.is_zero() || d > Duration::from_secs(86_400) {
                return Err(ServeError::Config(format!(
                    "{name} must be more than 0 s and at most a day"
                )));
            }
        }
        Ok(())
    }
}

/// What every connection shares.
struct State {
    picker: Arc<dyn Picker>,
    config: Config,
    metrics: Metrics,
    camera: Option<CameraIntrinsics>,
    models: Vec<String>,
    /// Picks admitted: uploading, queued or running.
    admitted: AtomicUsize,
    /// Picks running.
    running: AtomicUsize,
    workers: Arc<Semaphore>,
    closing: AtomicBool,
}

/// The service before it listens.
pub struct Server {
    state: Arc<State>,
}

/// The service bound to its address, ready to [`run`](Bound::run).
pub struct Bound {
    state: Arc<State>,
    listener: TcpListener,
    addr: SocketAddr,
}

impl Server {
    /// The service of `picker` (a [`Pipeline`] built once) with `config`.
    pub fn new(picker: impl Picker, config: Config) -> Result<Server> {
        config.validate()?;
        let camera = picker.camera();
        let models = picker.models();
        Ok(Server {
            state: Arc::new(State {
                workers: Arc::new(Semaphore::new(config.workers)),
                picker: Arc::new(picker),
                config,
                metrics: Metrics::default(),
                camera,
                models,
                admitted: AtomicUsize::new(0),
                running: AtomicUsize::new(0),
                closing: AtomicBool::new(false),
            }),
        })
    }

    /// Binds the listening socket (inside a tokio runtime).
    pub async fn bind(self) -> Result<Bound> {
        let want = self.state.config.listen;
        let listener = TcpListener::bind(want)
            .await
            .map_err(|source| ServeError::Bind { addr: want, source })?;
        let addr = listener
            .local_addr()
            .map_err(|source| ServeError::Bind { addr: want, source })?;
        Ok(Bound {
            state: self.state,
            listener,
            addr,
        })
    }
}

impl Bound {
    /// The address it listens on.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// Serves until `shutdown` resolves, then drains: the listener closes, new requests get
    /// 503, idle connections close, and the requests in flight are answered (up to the drain
    /// timeout). Returns how many requests were still unanswered when it gave up waiting (0
    /// after a clean drain).
    pub async fn run(self, shutdown: impl Future<Output = ()>) -> Result<usize> {
        let Bound {
            state, listener, ..
        } = self;
        let graceful = GracefulShutdown::new();
        let mut builder = http1::Builder::new();
        builder
            .timer(TokioTimer::new())
            .header_read_timeout(state.config.idle_timeout)
            .keep_alive(true);
        tokio::pin!(shutdown);
        loop {
            tokio::select! {
                accepted = listener.accept() => {
                    let Ok((stream, _peer)) = accepted else {
                        // Out of descriptors or a reset before accept: keep serving.
                        tokio::time::sleep(Duration::from_millis(10)).await;
                        continue;
                    };
                    let _ = stream.set_nodelay(true);
                    let st = state.clone();
                    let svc = service_fn(move |req| handle(st.clone(), req));
                    let conn = builder.serve_connection(TokioIo::new(stream), svc);
                    let watched = graceful.watch(conn);
                    tokio::spawn(async move {
                        // A client that resets or times out ends its own connection only.
                        let _ = watched.await;
                    });
                }
                () = &mut shutdown => break,
            }
        }
        state.closing.store(true, Ordering::SeqCst);
        drop(listener);
        // One deadline for the whole drain, as --drain-timeout promises.
        let deadline = Instant::now() + state.config.drain_timeout;
        let drained = tokio::time::timeout_at(deadline.into(), graceful.shutdown()).await;
        // Picks whose clients left still run on their worker thread; wait for them too.
        while state.admitted.load(Ordering::SeqCst) > 0 && Instant::now() < deadline {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        Ok(match drained {
            Ok(()) => state.admitted.load(Ordering::SeqCst),
            Err(_) => state.admitted.load(Ordering::SeqCst).max(1),
        })
    }
}

/// Runs `server` on its own tokio runtime until SIGTERM or Ctrl-C, calling `ready` with the
/// bound address first. Returns the requests left unanswered at exit (0 after a clean drain).
pub fn run_until_signal(server: Server, ready: impl FnOnce(SocketAddr)) -> Result<usize> {
    let workers = server.state.config.workers;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .max_blocking_threads(workers + 2)
        .enable_all()
        .build()?;
    let out = rt.block_on(async move {
        let bound = server.bind().await?;
        let stop = stop_signal()?;
        ready(bound.local_addr());
        bound.run(stop).await
    });
    // A pick still running past the drain timeout does not hold the exit.
    rt.shutdown_timeout(Duration::from_secs(1));
    out
}

/// SIGTERM or Ctrl-C.
#[cfg(unix)]
fn stop_signal() -> Result<impl Future<Output = ()>> {
    use tokio::signal::unix::{SignalKind, signal};
    let mut term = signal(SignalKind::terminate())?;
    let mut int = signal(SignalKind::interrupt())?;
    Ok(async move {
        tokio::select! {
            _ = term.recv() => {}
            _ = int.recv() => {}
        }
    })
}

#[cfg(not(unix))]
fn stop_signal() -> Result<impl Future<Output = ()>> {
    Ok(async move {
        let _ = tokio::signal::ctrl_c().await;
    })
}

type Answer = Response<Full<Bytes>>;

/// One request: route, answer, count.
async fn handle(
    state: Arc<State>,
    req: Request<Incoming>,
) -> std::result::Result<Answer, Infallible> {
    let t0 = Instant::now();
    if req.method() == Method::POST && req.uri().path() == "/v1/pick" {
        let answer = pick(&state, req).await;
        state
            .metrics
            .request("/v1/pick", answer.status().as_u16(), t0.elapsed());
        return Ok(answer);
    }
    let (route, answer) = match (req.method(), req.uri().path()) {
        (&Method::GET, "/v1/health") => ("/v1/health", health(&state)),
        (&Method::GET, "/metrics") => ("/metrics", metrics(&state)),
        (_, p @ ("/v1/pick" | "/v1/health" | "/metrics")) => {
            let allow = if p == "/v1/pick" { "POST" } else { "GET" };
            let mut a = error(
                StatusCode::METHOD_NOT_ALLOWED,
                &format!("{p} takes {allow} only"),
            );
            a.headers_mut()
                .insert(hyper::header::ALLOW, HeaderValue::from_static(allow));
            ("other", a)
        }
        (_, p) => (
            "other",
            error(
                StatusCode::NOT_FOUND,
                &format!(
                    "no route {}; the service has POST /v1/pick, GET /v1/health and GET /metrics",
                    multipart::clip(p)
                ),
            ),
        ),
    };
    let answer = if req.body().is_end_stream() {
        answer
    } else {
        unread(answer, req.into_body())
    };
    state
        .metrics
        .request(route, answer.status().as_u16(), t0.elapsed());
    Ok(answer)
}

/// A slot among the admitted picks, given back when dropped (also when a client leaves and its
/// request's future is dropped).
struct Slot(Arc<State>);

impl Slot {
    fn take(state: &Arc<State>) -> Option<Slot> {
        let cap = state.config.workers + state.config.queue;
        let prev = state.admitted.fetch_add(1, Ordering::SeqCst);
        if prev >= cap {
            state.admitted.fetch_sub(1, Ordering::SeqCst);
            return None;
        }
        Some(Slot(state.clone()))
    }
}

impl Drop for Slot {
    fn drop(&mut self) {
        self.0.admitted.fetch_sub(1, Ordering::SeqCst);
    }
}

/// Counts a running pick until dropped, also when the pick panics.
struct Running<'a>(&'a AtomicUsize);

impl<'a> Running<'a> {
    fn start(n: &'a AtomicUsize) -> Running<'a> {
        n.fetch_add(1, Ordering::SeqCst);
        Running(n)
    }
}

impl Drop for Running<'_> {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

/// What a pick job ends in.
enum Done {
    Picked(Box<PickResult>),
    Bad(ServeError),
    Failed(PipelineError),
}

async fn pick(state: &Arc<State>, req: Request<Incoming>) -> Answer {
    // Answers given before the body is read close the connection (see `unread`).
    match admit(state, &req) {
        Ok(slot) => read_and_pick(state, req, slot).await,
        Err(a) if !req.body().is_end_stream() => unread(a, req.into_body()),
        Err(a) => a,
    }
}

/// The checks made on the head alone: draining, a free slot, a multipart content type and a
/// declared length within the limit.
fn admit(
    state: &Arc<State>,
    req: &Request<Incoming>,
) -> std::result::Result<(Slot, String), Answer> {
    if state.closing.load(Ordering::SeqCst) {
        return Err(error(
            StatusCode::SERVICE_UNAVAILABLE,
            "shutting down; not taking new picks",
        ));
    }
    let Some(slot) = Slot::take(state) else {
        return Err(error(
            StatusCode::TOO_MANY_REQUESTS,
            &format!(
                "the queue is full ({} running, {} waiting); retry later",
                state.config.workers, state.config.queue
            ),
        ));
    };
    let ctype = req
        .headers()
        .get(CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("");
    let boundary = match multipart::boundary(ctype) {
        Ok(b) => b,
        Err(e) => return Err(error(StatusCode::BAD_REQUEST, &e.to_string())),
    };
    let declared = req
        .headers()
        .get(CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<u64>().ok());
    let limit = state.config.body_limit;
    if declared.is_some_and(|n| n > limit as u64) {
        return Err(too_large(limit));
    }
    Ok((slot, boundary.to_string()))
}

/// Reads the body of an admitted pick and runs it.
async fn read_and_pick(
    state: &Arc<State>,
    req: Request<Incoming>,
    (slot, boundary): (Slot, String),
) -> Answer {
    let limit = state.config.body_limit;
    let mut body = req.into_body();
    let mut bytes = Vec::new();
    let deadline = tokio::time::Instant::now() + state.config.read_timeout;
    loop {
        match tokio::time::timeout_at(deadline, body.frame()).await {
            Ok(None) => break,
            Ok(Some(Ok(frame))) => {
                if let Ok(data) = frame.into_data() {
                    if bytes.len() + data.len() > limit {
                        return unread(too_large(limit), body);
                    }
                    bytes.extend_from_slice(&data);
                }
            }
            // A stalled client gets its answer and the connection closes: nothing to linger on.
            Err(_) => {
                return close(error(
                    StatusCode::REQUEST_TIMEOUT,
                    &format!(
                        "body: not received within {} s",
                        state.config.read_timeout.as_secs_f64()
                    ),
                ));
            }
            Ok(Some(Err(e))) => {
                return close(error(
                    StatusCode::BAD_REQUEST,
                    &format!("body: the upload broke off ({e})"),
                ));
            }
        }
    }
    let Ok(permit) = state.workers.clone().acquire_owned().await else {
        return error(StatusCode::SERVICE_UNAVAILABLE, "shutting down");
    };
    let st = state.clone();
    // The slot and the permit move into the job: a client that leaves does not free its worker
    // before the pick it started has finished.
    let job = tokio::task::spawn_blocking(move || {
        let _held = (slot, permit);
        let _running = Running::start(&st.running);
        run_pick(&st, &bytes, &boundary)
    });
    match job.await {
        Ok(Done::Picked(r)) => {
            state.metrics.stages(r.stages_ms.iter());
            match serde_json::to_vec(&r) {
                Ok(body) => json(StatusCode::OK, body),
                Err(e) => error(StatusCode::INTERNAL_SERVER_ERROR, &format!("result: {e}")),
            }
        }
        Ok(Done::Bad(e)) => error(StatusCode::BAD_REQUEST, &e.to_string()),
        Ok(Done::Failed(e @ (PipelineError::Frame { .. } | PipelineError::BadFrame { .. }))) => {
            error(StatusCode::BAD_REQUEST, &e.to_string())
        }
        Ok(Done::Failed(e)) => error(
            StatusCode::INTERNAL_SERVER_ERROR,
            &format!("the pick failed: {e}"),
        ),
        Err(e) => error(
            StatusCode::INTERNAL_SERVER_ERROR,
            &format!("the pick stopped: {}", panic_text(e)),
        ),
    }
}

/// Parses the upload and picks, on a worker thread.
fn run_pick(state: &State, body: &[u8], boundary: &str) -> Done {
    let parts = match multipart::parse(body, boundary) {
        Ok(p) => p,
        Err(e) => return Done::Bad(e),
    };
    let frame = match upload::frame_from_parts(&parts, state.camera.as_ref()) {
        Ok(f) => f,
        Err(e) => return Done::Bad(e),
    };
    match state.picker.pick(&frame) {
        Ok(r) => Done::Picked(Box::new(r)),
        Err(e) => Done::Failed(e),
    }
}

/// A worker's panic message, or why it did not finish.
fn panic_text(e: tokio::task::JoinError) -> String {
    if !e.is_panic() {
        return "cancelled".into();
    }
    let p = e.into_panic();
    let msg = p
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic".into());
    format!("panicked: {}", multipart::clip(&msg))
}

fn health(state: &State) -> Answer {
    let closing = state.closing.load(Ordering::SeqCst);
    let body = serde_json::json!({
        "status": if closing { "shutting down" } else { "ok" },
        "models": state.models,
        "workers": state.config.workers,
        "queue": state.config.queue,
        "in_flight": state.running.load(Ordering::SeqCst),
        "admitted": state.admitted.load(Ordering::SeqCst),
    });
    let code = if closing {
        StatusCode::SERVICE_UNAVAILABLE
    } else {
        StatusCode::OK
    };
    json(code, body.to_string().into_bytes())
}

fn metrics(state: &State) -> Answer {
    let text = state.metrics.render(
        state.running.load(Ordering::SeqCst),
        state.admitted.load(Ordering::SeqCst),
    );
    let mut a = Response::new(Full::new(Bytes::from(text)));
    a.headers_mut().insert(
        CONTENT_TYPE,
        HeaderValue::from_static("text/plain; version=0.0.4"),
    );
    a
}

/// How much of a body the service reads and discards after answering without it, and for how
/// long, before it closes the connection.
const LINGER_BYTES: usize = 16 << 20;
const LINGER_TIME: Duration = Duration::from_secs(2);

/// An answer given while the request's body is still (partly) unread: it says
/// `Connection: close`, and the rest of the body is read and discarded for a while (a
/// "lingering close", as nginx does). Otherwise hyper keeps the connection only when the unread
/// bytes happen to have arrived already, and closing a socket with unread bytes resets it, so a
/// client still sending its body (a 429 or 413 on an upload) would meet a broken pipe instead of
/// the answer.
fn unread(a: Answer, mut body: Incoming) -> Answer {
    tokio::spawn(async move {
        let mut left = LINGER_BYTES;
        let drain = async {
            while let Some(Ok(frame)) = body.frame().await {
                let n = frame.data_ref().map_or(0, |d| d.len());
                if n >= left {
                    break;
                }
                left -= n;
            }
        };
        let _ = tokio::time::timeout(LINGER_TIME, drain).await;
    });
    close(a)
}

/// `Connection: close`: the service reads nothing more on this connection.
fn close(mut a: Answer) -> Answer {
    a.headers_mut()
        .insert(hyper::header::CONNECTION, HeaderValue::from_static("close"));
    a
}

fn too_large(limit: usize) -> Answer {
    error(
        StatusCode::PAYLOAD_TOO_LARGE,
        &format!("body: over the limit of {} bytes (--body-limit)", limit),
    )
}

fn json(code: StatusCode, body: Vec<u8>) -> Answer {
    let mut a = Response::new(Full::new(Bytes::from(body)));
    *a.status_mut() = code;
    a.headers_mut()
        .insert(CONTENT_TYPE, HeaderValue::from_static("application/json"));
    a
}

/// `{"error": "one line"}`.
fn error(code: StatusCode, msg: &str) -> Answer {
    let line = msg.split_whitespace().collect::<Vec<_>>().join(" ");
    json(
        code,
        serde_json::json!({ "error": line })
            .to_string()
            .into_bytes(),
    )
}
