//! A WebSocket client for the stream tests: tokio-tungstenite, an
//! implementation apart from the server's, with a 10 s wait per message.

use std::time::Duration;

use futures_util::{SinkExt, StreamExt};
use skinwire::wire::frame;
use tokio::net::TcpStream;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::protocol::frame::coding::CloseCode;
use tokio_tungstenite::{MaybeTlsStream, WebSocketStream, connect_async};

use super::service::Server;

/// A client WebSocket (tokio-tungstenite, not the server's library).
pub type Ws = WebSocketStream<MaybeTlsStream<TcpStream>>;

pub async fn connect(server: &Server, path: &str) -> Ws {
    let (ws, _) = connect_async(format!("ws://{}{path}", server.addr))
        .await
        .unwrap();
    ws
}

/// An upgrade to `path` is refused before it happens: 400, with a problem
/// document.
pub async fn refused_with_400(server: &Server, path: &str) {
    match connect_async(format!("ws://{}{path}", server.addr)).await {
        Err(tokio_tungstenite::tungstenite::Error::Http(resp)) => {
            assert_eq!(resp.status(), 400, "{path}");
            let body: serde_json::Value =
                serde_json::from_slice(resp.body().as_deref().unwrap()).unwrap();
            assert_eq!(body["status"], 400, "{path}: {body}");
        }
        other => panic!("{path}: expected 400, got {other:?}"),
    }
}

pub async fn next(ws: &mut Ws) -> Message {
    loop {
        match tokio::time::timeout(Duration::from_secs(10), ws.next()).await {
            Ok(Some(Ok(Message::Ping(_) | Message::Pong(_)))) => continue,
            Ok(Some(Ok(m))) => return m,
            other => panic!("no message: {other:?}"),
        }
    }
}

pub async fn next_json(ws: &mut Ws) -> serde_json::Value {
    match next(ws).await {
        Message::Text(t) => serde_json::from_str(t.as_str()).unwrap(),
        other => panic!("expected text, got {other:?}"),
    }
}

pub async fn next_frame(ws: &mut Ws) -> frame::Decoded {
    match next(ws).await {
        Message::Binary(b) => frame::decode(&b).unwrap(),
        Message::Text(t) => panic!("expected a frame, got {t}"),
        other => panic!("expected a frame, got {other:?}"),
    }
}

pub async fn send(ws: &mut Ws, v: serde_json::Value) {
    ws.send(Message::Text(v.to_string().into())).await.unwrap();
}

pub async fn close_code(ws: &mut Ws) -> CloseCode {
    match next(ws).await {
        Message::Close(Some(f)) => f.code,
        other => panic!("expected a close frame, got {other:?}"),
    }
}

pub async fn next_bytes(ws: &mut Ws) -> Vec<u8> {
    match next(ws).await {
        Message::Binary(b) => b.to_vec(),
        other => panic!("expected a frame, got {other:?}"),
    }
}
