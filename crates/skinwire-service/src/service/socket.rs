//! The WebSocket transport under streams and viewers (fastwebsockets).
//!
//! Why not axum's own `WebSocket` (tungstenite): tungstenite copies every
//! outgoing message into its write buffer before the socket sees it, and
//! shifts the unsent rest after each partial write. For 1.2 MB frames that
//! copy was a fifth of the cost of sending one; fastwebsockets writes the
//! header and our `Bytes` with one vectored write, no copy (measured on
//! loopback: 1,335 against 1,700 frames/s of 1.2 MB with 0.25 ms of work
//! per frame; docs/benchmarks.md).
//!
//! The reading half runs in its own task ([`Reader::spawn`]) and hands whole
//! messages over a channel, because fastwebsockets' reads are not
//! cancel-safe and streams `select!` over the client, a clock and shutdown.
//! It assembles fragmented messages itself, under the message size limit
//! (fastwebsockets' own collector has no limit across fragments), and
//! closes with 1002 on an unmasked client frame, which fastwebsockets
//! accepts (RFC 6455 §5.1 says a server must not).

use axum::body::Body;
use axum::extract::FromRequestParts;
use axum::http::StatusCode;
use axum::http::request::Parts;
use axum::response::{IntoResponse, Response};
use bytes::Bytes;
use fastwebsockets::upgrade::IncomingUpgrade;
use fastwebsockets::{Frame, OpCode, Payload, WebSocketError, WebSocketRead, WebSocketWrite};
use hyper::upgrade::Upgraded;
use hyper_util::rt::TokioIo;
use tokio::io::{ReadHalf, WriteHalf};
use tokio::sync::mpsc;

use super::problem::Problem;

/// The subprotocol a WebSocket client offers to say it speaks this API;
/// the server echoes it, as RFC 6455 §4.2.2 requires of a chosen one.
pub const WS_PROTOCOL: &str = "skinwire.v1";
/// A WebSocket client that cannot set `Authorization` (every browser)
/// offers its token as the subprotocol `bearer.<token>`, next to
/// [`WS_PROTOCOL`]; the server never echoes it.
pub const WS_TOKEN_PREFIX: &str = "bearer.";

type Io = TokioIo<Upgraded>;

/// Close codes we send (RFC 6455 §7.4.1).
pub mod close_code {
    /// Server shutting down, or a channel gone.
    pub const AWAY: u16 = 1001;
    /// A protocol violation (bad framing).
    pub const PROTOCOL: u16 = 1002;
    /// A message of a kind the endpoint does not take (binary from a client).
    pub const UNSUPPORTED: u16 = 1003;
    /// A text message that is not UTF-8.
    pub const INVALID: u16 = 1007;
    /// A message over the size limit.
    pub const SIZE: u16 = 1009;
    /// The server met an unexpected condition (a bug) serving the stream.
    pub const INTERNAL: u16 = 1011;
    /// Idle past `--ws-idle-timeout`: a stream that heard nothing from its
    /// client, a viewer whose channel had no poster (private range, after
    /// HTTP's 408).
    pub const IDLE: u16 = 4008;
}

/// A frame to send.
#[derive(Debug)]
pub enum Out {
    /// A JSON text message.
    Text(String),
    /// A binary `SKW1` frame, sent without a copy.
    Binary(Bytes),
    /// A close frame; nothing is sent after it.
    Close(u16, &'static str),
    /// A control frame the protocol obliges us to answer with (pong, the
    /// echo of a client's close).
    Control(OpCode, Vec<u8>),
}

/// What the client sent.
#[derive(Debug)]
pub enum Incoming {
    /// A whole text message.
    Text(String),
    /// A whole binary message (clients send none; the stream closes).
    Binary,
    /// A frame that must be sent back (see [`Out::Control`]).
    Control(Out),
    /// The client closed; its echo was queued as [`Incoming::Control`].
    Closed,
    /// The connection failed or broke the protocol: close with this code
    /// (if any) and end.
    Failed(Option<u16>),
}

/// Limits of one WebSocket.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// Largest client message (all of its fragments).
    pub max_message: usize,
    /// Largest single client frame.
    pub max_frame: usize,
}

/// A checked WebSocket upgrade request. Anything else on a WebSocket route
/// is 426 with problem+json.
pub struct WsUpgrade {
    upgrade: IncomingUpgrade,
    /// Whether the client offered [`WS_PROTOCOL`], to be echoed.
    offers_protocol: bool,
}

fn has_token(parts: &Parts, name: axum::http::HeaderName, token: &str) -> bool {
    parts.headers.get_all(name).iter().any(|v| {
        v.to_str()
            .is_ok_and(|s| s.split(',').any(|t| t.trim().eq_ignore_ascii_case(token)))
    })
}

impl<S: Send + Sync> FromRequestParts<S> for WsUpgrade {
    type Rejection = Problem;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, Problem> {
        let required = |why: &str| {
            Problem::new(
                StatusCode::UPGRADE_REQUIRED,
                "upgrade-required",
                "WebSocket upgrade required",
                format!("this route is a WebSocket: {why}"),
            )
        };
        if !has_token(parts, axum::http::header::CONNECTION, "upgrade")
            || !has_token(parts, axum::http::header::UPGRADE, "websocket")
        {
            return Err(required("send Connection: upgrade and Upgrade: websocket"));
        }
        let offers_protocol = has_token(
            parts,
            axum::http::header::SEC_WEBSOCKET_PROTOCOL,
            WS_PROTOCOL,
        );
        IncomingUpgrade::from_request_parts(parts, state)
            .await
            .map(|upgrade| Self {
                upgrade,
                offers_protocol,
            })
            .map_err(|_| required("Sec-WebSocket-Key and Sec-WebSocket-Version: 13 are required"))
    }
}

impl WsUpgrade {
    /// Answers 101 and runs `session` on the socket once the upgrade is done.
    pub fn on_upgrade<F, Fut>(self, limits: Limits, session: F) -> Response
    where
        F: FnOnce(Reader, Writer) -> Fut + Send + 'static,
        Fut: std::future::Future<Output = ()> + Send + 'static,
    {
        let (mut response, upgrade) = match self.upgrade.upgrade() {
            Ok(r) => r,
            Err(e) => {
                return Problem::bad_request(format!("WebSocket upgrade: {e}")).into_response();
            }
        };
        tokio::spawn(async move {
            let mut ws = match upgrade.await {
                Ok(ws) => ws,
                Err(e) => {
                    tracing::debug!(error = %e, "WebSocket upgrade failed");
                    return;
                }
            };
            // A frame over the limit is refused from its header, before its
            // payload is read: fastwebsockets refuses lengths ≥ the value.
            ws.set_max_message_size(limits.max_frame.min(limits.max_message).saturating_add(1));
            ws.set_auto_close(true);
            ws.set_auto_pong(true);
            ws.set_writev(true);
            let (read, write) = ws.split(tokio::io::split);
            session(
                Reader {
                    ws: read,
                    max_message: limits.max_message,
                },
                Writer { ws: write },
            )
            .await;
        });
        if self.offers_protocol {
            response.headers_mut().insert(
                axum::http::header::SEC_WEBSOCKET_PROTOCOL,
                axum::http::HeaderValue::from_static(WS_PROTOCOL),
            );
        }
        response.map(Body::new)
    }
}

/// The reading half.
pub struct Reader {
    ws: WebSocketRead<ReadHalf<Io>>,
    max_message: usize,
}

impl Reader {
    /// Reads in a task of its own until the connection ends, handing
    /// messages over a small channel (its back-pressure stops reading).
    /// Control frames the protocol obliges us to answer come through the
    /// same channel, in order, as [`Incoming::Control`].
    pub fn spawn(mut self) -> Inbox {
        let (tx, rx) = mpsc::channel(8);
        let task = tokio::spawn(async move {
            loop {
                let item = self.next(&tx).await;
                let last = matches!(item, Incoming::Closed | Incoming::Failed(_));
                if tx.send(item).await.is_err() || last {
                    return;
                }
            }
        });
        Inbox {
            rx,
            task: Some(task),
        }
    }

    async fn next(&mut self, tx: &mpsc::Sender<Incoming>) -> Incoming {
        let mut partial: Option<(OpCode, Vec<u8>)> = None;
        loop {
            let frame = self
                .ws
                .read_frame(&mut |f: Frame<'_>| {
                    let out = Incoming::Control(Out::Control(f.opcode, f.payload.to_vec()));
                    let tx = tx.clone();
                    async move {
                        tx.send(out)
                            .await
                            .map_err(|_| std::io::Error::other("stream ended"))
                    }
                })
                .await;
            let mut frame = match frame {
                Ok(f) => f,
                Err(e) => return Incoming::Failed(failure_code(&e)),
            };
            if !masked(&mut frame) {
                // RFC 6455 §5.1: a server closes on an unmasked client frame.
                return Incoming::Failed(Some(close_code::PROTOCOL));
            }
            let (fin, opcode) = (frame.fin, frame.opcode);
            let payload: &[u8] = &frame.payload;
            match opcode {
                OpCode::Close => return Incoming::Closed,
                OpCode::Ping | OpCode::Pong => continue,
                OpCode::Text | OpCode::Binary if partial.is_some() => {
                    return Incoming::Failed(Some(close_code::PROTOCOL));
                }
                OpCode::Text | OpCode::Binary => {
                    if payload.len() > self.max_message {
                        return Incoming::Failed(Some(close_code::SIZE));
                    }
                    if fin {
                        return complete(opcode, payload.to_vec());
                    }
                    partial = Some((opcode, payload.to_vec()));
                }
                OpCode::Continuation => {
                    let Some((_, bytes)) = partial.as_mut() else {
                        return Incoming::Failed(Some(close_code::PROTOCOL));
                    };
                    if bytes.len() + payload.len() > self.max_message {
                        return Incoming::Failed(Some(close_code::SIZE));
                    }
                    bytes.extend_from_slice(payload);
                    if fin {
                        let (op, bytes) = partial.take().expect("checked above");
                        return complete(op, bytes);
                    }
                }
            }
        }
    }
}

/// The client's messages, read by a task of their own. Dropping the inbox
/// stops the reading task, which lets the connection close.
pub struct Inbox {
    rx: mpsc::Receiver<Incoming>,
    /// The reading task; none for an inbox fed by a test.
    task: Option<tokio::task::JoinHandle<()>>,
}

impl Inbox {
    /// The next message; `None` once the reader has ended.
    pub async fn recv(&mut self) -> Option<Incoming> {
        self.rx.recv().await
    }

    /// An inbox fed by a channel instead of a socket, so that stream logic
    /// is tested without a connection (axum's testing-websockets example).
    #[cfg(test)]
    pub(crate) fn from_channel(rx: mpsc::Receiver<Incoming>) -> Self {
        Self { rx, task: None }
    }
}

impl Drop for Inbox {
    fn drop(&mut self) {
        if let Some(task) = &self.task {
            task.abort();
        }
    }
}

/// Whether a frame came masked. fastwebsockets unmasks what it reads but
/// neither refuses an unmasked client frame nor exposes the bit; its header
/// writer does show it (a mask key is kept after unmasking).
fn masked(frame: &mut Frame<'_>) -> bool {
    let mut head = [0u8; 16];
    frame.fmt_head(&mut head);
    head[1] & 0x80 != 0
}

fn complete(opcode: OpCode, bytes: Vec<u8>) -> Incoming {
    match opcode {
        OpCode::Text => match String::from_utf8(bytes) {
            Ok(s) => Incoming::Text(s),
            Err(_) => Incoming::Failed(Some(close_code::INVALID)),
        },
        _ => Incoming::Binary,
    }
}

fn failure_code(e: &WebSocketError) -> Option<u16> {
    match e {
        WebSocketError::FrameTooLarge => Some(close_code::SIZE),
        WebSocketError::InvalidUTF8 => Some(close_code::INVALID),
        WebSocketError::IoError(_) | WebSocketError::UnexpectedEOF => None,
        WebSocketError::ConnectionClosed => None,
        _ => Some(close_code::PROTOCOL),
    }
}

/// The writing half.
pub struct Writer {
    ws: WebSocketWrite<WriteHalf<Io>>,
}

impl Writer {
    /// Sends one frame.
    pub async fn send(&mut self, out: &Out) -> Result<(), WebSocketError> {
        let frame = match out {
            Out::Text(s) => Frame::text(Payload::Borrowed(s.as_bytes())),
            Out::Binary(b) => Frame::binary(Payload::Borrowed(b)),
            Out::Close(code, reason) => Frame::close(*code, reason.as_bytes()),
            Out::Control(op, payload) => Frame::new(true, *op, None, Payload::Borrowed(payload)),
        };
        self.ws.write_frame(frame).await?;
        self.ws.flush().await
    }
}
