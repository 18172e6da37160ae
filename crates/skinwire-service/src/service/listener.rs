//! Connections: the accept loop, its cap and its timeouts.
//!
//! `axum::serve` has neither a header read timeout nor a connection cap,
//! so a client that sends half a request head holds a connection for
//! ever, and enough of them exhaust file descriptors. This loop serves
//! each connection with hyper's HTTP/1 builder, whose header timer runs
//! from the moment the connection waits for a request head until the
//! head is complete: it bounds a slow-loris head and an idle keep-alive
//! connection alike. Connections past `max_connections` get a short 503
//! and are closed, before hyper sees them.

use std::future::Future;
use std::sync::Arc;
use std::time::Duration;

use axum::Router;
use hyper_util::rt::{TokioExecutor, TokioIo, TokioTimer};
use hyper_util::server::conn::auto;
use hyper_util::server::graceful::GracefulShutdown;
use hyper_util::service::TowerToHyperService;
use tokio::io::AsyncWriteExt;
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::Semaphore;
use tokio_util::sync::CancellationToken;

use super::metrics::Metrics;

/// Limits on connections, before any request is parsed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConnLimits {
    /// HTTP connections open at once. A connection that upgrades to a
    /// WebSocket leaves this count and holds one of `max_websockets`.
    pub max_connections: usize,
    /// Time a connection may take to send a complete request head, and
    /// may sit idle between keep-alive requests.
    pub header_timeout: Duration,
    /// Most bytes a connection may have queued in the kernel and not yet
    /// sent (`TCP_NOTSENT_LOWAT`); 0 leaves the kernel's default (no
    /// limit). See [`DEFAULT_UNSENT_LIMIT`].
    pub unsent_limit: u32,
    /// A connection whose writes make no progress for this long (its
    /// client reads nothing) is dropped, HTTP or upgraded alike.
    pub write_timeout: Duration,
}

/// 256 KiB of unsent bytes per connection: 20 ms at 100 Mbit/s. A viewer's
/// frames wait in the channel (latest-value-wins) instead of in a socket
/// buffer that the kernel grows to megabytes, where a slow link would see
/// every frame seconds late; on the 100 Mbit/s shaped link, f32 frames of a
/// 100k-vertex rig (docs/benchmarks.md) arrive about a frame sooner.
pub const DEFAULT_UNSENT_LIMIT: u32 = 256 << 10;

impl Default for ConnLimits {
    /// 4,096 connections (below the usual 65,536 descriptor limit, with
    /// room for data files); 10 s for a request head: a real client sends
    /// one in a round trip.
    fn default() -> Self {
        Self {
            max_connections: 4096,
            header_timeout: Duration::from_secs(10),
            unsent_limit: DEFAULT_UNSENT_LIMIT,
            write_timeout: Duration::from_secs(30),
        }
    }
}

/// The body of the answer to a connection past the cap.
const REFUSED_BODY: &str = r#"{"type":"/problems/too-many-connections","title":"Too many connections","status":503,"detail":"the server's connection limit is reached; retry later","retry_after":1}"#;

/// Accepts until `shutdown`, then lets open HTTP connections finish (idle
/// keep-alive ones close at once) and returns. Upgraded WebSockets are
/// not waited for here: their sessions are tracked by the caller.
pub async fn run(
    listener: TcpListener,
    router: Router,
    limits: ConnLimits,
    metrics: Arc<Metrics>,
    shutdown: CancellationToken,
) {
    let slots = Arc::new(Semaphore::new(limits.max_connections.max(1)));
    let graceful = GracefulShutdown::new();
    let mut builder = auto::Builder::new(TokioExecutor::new()).http1_only();
    builder
        .http1()
        .timer(TokioTimer::new())
        .header_read_timeout(limits.header_timeout)
        .keep_alive(true);
    let builder = Arc::new(builder);
    loop {
        let accepted = tokio::select! {
            r = listener.accept() => r,
            () = shutdown.cancelled() => break,
        };
        let stream = match accepted {
            Ok((stream, _peer)) => stream,
            Err(e) => {
                // EMFILE and the like: back off instead of spinning.
                tracing::warn!(error = %e, "accept failed");
                tokio::time::sleep(Duration::from_millis(50)).await;
                continue;
            }
        };
        let Ok(slot) = Arc::clone(&slots).try_acquire_owned() else {
            metrics.connections_refused.inc();
            tokio::spawn(refuse(stream));
            continue;
        };
        let _ = stream.set_nodelay(true);
        if limits.unsent_limit > 0 {
            let _ = socket2::SockRef::from(&stream).set_tcp_notsent_lowat(limits.unsent_limit);
        }
        let service = TowerToHyperService::new(router.clone());
        let watcher = graceful.watcher();
        let builder = Arc::clone(&builder);
        let open = metrics.connections_open.clone();
        open.inc();
        let write_timeout = limits.write_timeout;
        tokio::spawn(async move {
            let io = TokioIo::new(WriteTimeout::new(stream, write_timeout));
            let conn = builder.serve_connection_with_upgrades(io, service);
            if let Err(e) = watcher.watch(conn).await {
                tracing::debug!(error = %e, "connection ended with an error");
            }
            open.dec();
            drop(slot);
        });
    }
    graceful.shutdown().await;
}

/// A stream whose writes fail once they have been pending for `limit`
/// without a byte going out: hyper, and a WebSocket after an upgrade,
/// then drop the connection instead of holding its buffers for a client
/// that reads nothing (an answer of 16 MB to a client that never reads
/// was held for ever).
pub struct WriteTimeout<S> {
    inner: S,
    limit: Duration,
    stalled: Option<std::pin::Pin<Box<tokio::time::Sleep>>>,
}

impl<S> WriteTimeout<S> {
    /// `inner`, with writes that give up after `limit` without progress.
    pub fn new(inner: S, limit: Duration) -> Self {
        Self {
            inner,
            limit,
            stalled: None,
        }
    }

    /// After a write poll: progress clears the timer; a pending write
    /// starts it, or fails once it has run out.
    fn watch<T>(
        &mut self,
        cx: &mut std::task::Context<'_>,
        polled: std::task::Poll<std::io::Result<T>>,
    ) -> std::task::Poll<std::io::Result<T>> {
        use std::task::Poll;
        match polled {
            Poll::Pending => {
                let limit = self.limit;
                let timer = self
                    .stalled
                    .get_or_insert_with(|| Box::pin(tokio::time::sleep(limit)));
                match timer.as_mut().poll(cx) {
                    Poll::Ready(()) => Poll::Ready(Err(std::io::Error::new(
                        std::io::ErrorKind::TimedOut,
                        "the client read nothing within the write timeout",
                    ))),
                    Poll::Pending => Poll::Pending,
                }
            }
            ready => {
                self.stalled = None;
                ready
            }
        }
    }
}

impl<S: tokio::io::AsyncRead + Unpin> tokio::io::AsyncRead for WriteTimeout<S> {
    fn poll_read(
        mut self: std::pin::Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
        buf: &mut tokio::io::ReadBuf<'_>,
    ) -> std::task::Poll<std::io::Result<()>> {
        std::pin::Pin::new(&mut self.inner).poll_read(cx, buf)
    }
}

impl<S: tokio::io::AsyncWrite + Unpin> tokio::io::AsyncWrite for WriteTimeout<S> {
    fn poll_write(
        mut self: std::pin::Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
        buf: &[u8],
    ) -> std::task::Poll<std::io::Result<usize>> {
        let polled = std::pin::Pin::new(&mut self.inner).poll_write(cx, buf);
        self.watch(cx, polled)
    }

    fn poll_write_vectored(
        mut self: std::pin::Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
        bufs: &[std::io::IoSlice<'_>],
    ) -> std::task::Poll<std::io::Result<usize>> {
        let polled = std::pin::Pin::new(&mut self.inner).poll_write_vectored(cx, bufs);
        self.watch(cx, polled)
    }

    fn is_write_vectored(&self) -> bool {
        self.inner.is_write_vectored()
    }

    fn poll_flush(
        mut self: std::pin::Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
    ) -> std::task::Poll<std::io::Result<()>> {
        let polled = std::pin::Pin::new(&mut self.inner).poll_flush(cx);
        self.watch(cx, polled)
    }

    fn poll_shutdown(
        mut self: std::pin::Pin<&mut Self>,
        cx: &mut std::task::Context<'_>,
    ) -> std::task::Poll<std::io::Result<()>> {
        std::pin::Pin::new(&mut self.inner).poll_shutdown(cx)
    }
}

/// Answers 503 raw, since hyper never sees the connection, and closes.
async fn refuse(mut stream: TcpStream) {
    let answer = format!(
        "HTTP/1.1 503 Service Unavailable\r\ncontent-type: application/problem+json\r\n\
         retry-after: 1\r\nconnection: close\r\ncontent-length: {}\r\n\r\n{REFUSED_BODY}",
        REFUSED_BODY.len()
    );
    let _ = tokio::time::timeout(Duration::from_secs(1), async {
        stream.write_all(answer.as_bytes()).await?;
        stream.shutdown().await
    })
    .await;
}
