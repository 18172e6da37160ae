//! The NATS connection that `--store nats://…` and `--fanout nats://…`
//! use: one client per process, on a runtime of its own, so that the
//! store's blocking calls (the `RigStore` trait blocks) wait for NATS
//! without holding the service's reactor.
//!
//! Debian's nats-server is 2.9.10, and `async-nats` 0.53 declares
//! features for 2.10 and later: the crate is built without them
//! (`default-features = false`), and the key-value bucket's stream is
//! created here, because `create_key_value` first reads the account's
//! JetStream info in a form 2.9 does not send.

use std::future::Future;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use thiserror::Error;

/// How long one NATS operation may take before it is an error: a NATS
/// that does not answer is an outage, reported, never a hang.
pub const OP_TIMEOUT: Duration = Duration::from_secs(5);

/// How long [`NatsLink::connect`] waits for a first connection before it
/// returns without one.
pub const START_WAIT: Duration = Duration::from_secs(2);

/// Where NATS is and how to reach it.
#[derive(Debug, Clone)]
pub struct NatsOptions {
    /// `nats://HOST:PORT` or `tls://HOST:PORT` (the path, if any, is not part of it).
    pub url: String,
    /// A credentials file (JWT and NKey seed), for servers that want one.
    pub credentials: Option<PathBuf>,
    /// A CA certificate to trust for TLS, beside the system's.
    pub tls_ca: Option<PathBuf>,
    /// Require TLS even with a `nats://` URL.
    pub tls_required: bool,
    /// The first token of every subject and bucket name skinwire uses, so
    /// that several deployments can share one NATS.
    pub prefix: String,
}

impl NatsOptions {
    /// Splits `nats://HOST:PORT[/NAME]` into options with `prefix` and the
    /// name after the slash (or `default_name`).
    pub fn parse(
        spec: &str,
        prefix: &str,
        default_name: &str,
    ) -> Result<(Self, String), NatsError> {
        let (scheme, rest) = spec
            .split_once("://")
            .ok_or_else(|| NatsError::Url(format!("{spec:?}: expected nats://HOST:PORT[/NAME]")))?;
        if scheme != "nats" && scheme != "tls" {
            return Err(NatsError::Url(format!(
                "{spec:?}: the scheme must be nats:// or tls://"
            )));
        }
        let (host, name) = match rest.split_once('/') {
            Some((h, n)) if !n.is_empty() => (h, n.to_owned()),
            Some((h, _)) => (h, default_name.to_owned()),
            None => (rest, default_name.to_owned()),
        };
        if host.is_empty() {
            return Err(NatsError::Url(format!("{spec:?}: no host")));
        }
        if !valid_name(&name) || !valid_name(prefix) {
            return Err(NatsError::Url(format!(
                "bucket {name:?} and prefix {prefix:?} must be 1–32 of [A-Za-z0-9_-]"
            )));
        }
        Ok((
            Self {
                url: format!("{scheme}://{host}"),
                credentials: None,
                tls_ca: None,
                tls_required: scheme == "tls",
                prefix: prefix.to_owned(),
            },
            name,
        ))
    }
}

/// Bucket names and the subject prefix: what NATS accepts in both.
fn valid_name(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= 32
        && s.bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
}

/// Why NATS could not be used.
#[derive(Debug, Error)]
pub enum NatsError {
    /// A `--store`/`--fanout` value that is not a NATS address.
    #[error("{0}")]
    Url(String),
    /// No connection could be made.
    #[error("cannot connect to NATS at {url}: {detail}")]
    Connect {
        /// The server.
        url: String,
        /// Why.
        detail: String,
    },
    /// An operation failed.
    #[error("NATS {op}: {detail}")]
    Op {
        /// What was being done.
        op: &'static str,
        /// Why.
        detail: String,
    },
    /// An operation took longer than its limit ([`OP_TIMEOUT`], or the
    /// longer one a listing has).
    #[error("NATS {op}: no answer within {limit:?}")]
    Timeout {
        /// What was being done.
        op: &'static str,
        /// How long it was given.
        limit: Duration,
    },
}

/// Counters a `/metrics` scrape reads.
#[derive(Debug, Default)]
pub struct NatsCounters {
    /// Connections made (the first, then each reconnect).
    pub connects: AtomicU64,
    /// Blocking round trips (store operations).
    pub round_trips: AtomicU64,
    /// Their total time, µs.
    pub round_trip_micros: AtomicU64,
    /// Reconnects after a lost connection.
    pub reconnects: AtomicU64,
    /// Fan-out messages not sent or not delivered whole.
    pub dropped: AtomicU64,
    /// Fan-out messages published.
    pub published_messages: AtomicU64,
    /// Their bytes: payloads and header blocks (not the protocol line).
    pub published_bytes: AtomicU64,
}

impl Drop for NatsLink {
    /// Without waiting for the link's tasks: a link may be dropped on an
    /// async thread (a load test's), where a blocking shutdown panics.
    fn drop(&mut self) {
        if let Some(rt) = self.runtime.take() {
            rt.shutdown_background();
        }
    }
}

/// A connected client and the runtime its I/O runs on.
pub struct NatsLink {
    /// Counts lost connections: an operation in flight when it changes
    /// fails at once instead of waiting out [`OP_TIMEOUT`].
    lost: tokio::sync::watch::Receiver<u64>,
    /// Always `Some` until dropped (taken to shut it down without blocking).
    runtime: Option<tokio::runtime::Runtime>,
    client: async_nats::Client,
    options: NatsOptions,
    /// The link's counters.
    pub counters: Arc<NatsCounters>,
}

impl NatsLink {
    /// Makes the client (blocking for at most [`START_WAIT`]). A NATS that
    /// does not answer yet is not an error: the client keeps trying in the
    /// background, as after a lost connection, and the caller sees
    /// [`NatsLink::connected`] false until it succeeds. Errors are what no
    /// retry can fix: an unreadable credentials file, a bad option.
    pub fn connect(options: NatsOptions) -> Result<Arc<Self>, NatsError> {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("skinwire-nats")
            .enable_all()
            .build()
            .map_err(|e| NatsError::Connect {
                url: options.url.clone(),
                detail: e.to_string(),
            })?;
        let counters = Arc::new(NatsCounters::default());
        let events = Arc::clone(&counters);
        let (lost_tx, lost) = tokio::sync::watch::channel(0u64);
        let lost_tx = Arc::new(lost_tx);
        let url = options.url.clone();
        let opts = options.clone();
        let client = runtime.block_on(async move {
            let mut o = async_nats::ConnectOptions::new()
                .name("skinwire")
                .connection_timeout(OP_TIMEOUT)
                .retry_on_initial_connect()
                .event_callback(move |event| {
                    let events = Arc::clone(&events);
                    let lost_tx = Arc::clone(&lost_tx);
                    async move {
                        match event {
                            async_nats::Event::Connected => {
                                // The first is the connection itself.
                                if events.connects.fetch_add(1, Ordering::Relaxed) > 0 {
                                    events.reconnects.fetch_add(1, Ordering::Relaxed);
                                    tracing::info!("NATS connection re-established");
                                }
                            }
                            async_nats::Event::Disconnected => {
                                lost_tx.send_modify(|n| *n += 1);
                                tracing::warn!("NATS connection lost; reconnecting")
                            }
                            other => tracing::debug!(event = %other, "NATS event"),
                        }
                    }
                });
            if let Some(c) = &opts.credentials {
                o = o
                    .credentials_file(c)
                    .await
                    .map_err(|e| NatsError::Connect {
                        url: url.clone(),
                        detail: format!("credentials {}: {e}", c.display()),
                    })?;
            }
            if let Some(ca) = &opts.tls_ca {
                o = o.add_root_certificates(ca.clone());
            }
            if opts.tls_required {
                o = o.require_tls(true);
            }
            o.connect(url.as_str())
                .await
                .map_err(|e| NatsError::Connect {
                    url: url.clone(),
                    detail: e.to_string(),
                })
        })?;
        // Give a server that is up the time to answer, so that a replica
        // starting beside a healthy NATS is ready at once.
        let deadline = std::time::Instant::now() + START_WAIT;
        while client.connection_state() != async_nats::connection::State::Connected
            && std::time::Instant::now() < deadline
        {
            std::thread::sleep(Duration::from_millis(20));
        }
        if client.connection_state() != async_nats::connection::State::Connected {
            tracing::warn!(
                url = %options.url,
                "NATS does not answer; serving without it and retrying in the background (/readyz fails until it answers)"
            );
        }
        Ok(Arc::new(Self {
            lost,
            runtime: Some(runtime),
            client,
            options,
            counters,
        }))
    }

    fn rt(&self) -> &tokio::runtime::Runtime {
        self.runtime
            .as_ref()
            .expect("the runtime lives as long as the link")
    }

    /// The client.
    pub fn client(&self) -> &async_nats::Client {
        &self.client
    }

    /// JetStream on this client.
    pub fn jetstream(&self) -> async_nats::jetstream::Context {
        // The context spawns on the runtime it is made in: the link's.
        let _inside = self.rt().enter();
        async_nats::jetstream::new(self.client.clone())
    }

    /// The options it was made with.
    pub fn options(&self) -> &NatsOptions {
        &self.options
    }

    /// Whether the connection is up now.
    pub fn connected(&self) -> bool {
        self.client.connection_state() == async_nats::connection::State::Connected
    }

    /// Runs `f` on the link's runtime and waits for it (at most
    /// [`OP_TIMEOUT`]), from any thread, async or not.
    pub fn block<T: Send + 'static>(
        &self,
        op: &'static str,
        f: impl Future<Output = Result<T, NatsError>> + Send + 'static,
    ) -> Result<T, NatsError> {
        self.block_for(op, OP_TIMEOUT, f)
    }

    /// [`NatsLink::block`] with its own time limit, for operations whose
    /// length grows with the store (listing every rig at start).
    pub fn block_for<T: Send + 'static>(
        &self,
        op: &'static str,
        limit: Duration,
        f: impl Future<Output = Result<T, NatsError>> + Send + 'static,
    ) -> Result<T, NatsError> {
        // While the connection is down, say so at once rather than after
        // the timeout: the client is told to retry (503, Retry-After).
        if !self.connected() {
            return Err(NatsError::Op {
                op,
                detail: "not connected (reconnecting in the background)".into(),
            });
        }
        let (tx, rx) = std::sync::mpsc::sync_channel(1);
        let start = std::time::Instant::now();
        let mut lost = self.lost.clone();
        lost.mark_unchanged();
        self.rt().spawn(async move {
            // A connection lost while the operation waits ends it now: it
            // would otherwise wait out the timeout for an answer that will
            // not come (what it wrote may or may not be stored; the caller
            // reports 503 either way, and a retry is a new write).
            let out = tokio::select! {
                r = tokio::time::timeout(limit, f) => match r {
                    Ok(r) => r,
                    Err(_) => Err(NatsError::Timeout { op, limit }),
                },
                _ = lost.changed() => Err(NatsError::Op {
                    op,
                    detail: "the connection was lost (reconnecting in the background)".into(),
                }),
            };
            let _ = tx.send(out);
        });
        let out = rx.recv().unwrap_or(Err(NatsError::Timeout { op, limit }));
        self.counters.round_trips.fetch_add(1, Ordering::Relaxed);
        self.counters
            .round_trip_micros
            .fetch_add(start.elapsed().as_micros() as u64, Ordering::Relaxed);
        out
    }

    /// Spawns `f` on the link's runtime (from any thread, without waiting).
    pub fn spawn(&self, f: impl Future<Output = ()> + Send + 'static) -> tokio::task::AbortHandle {
        self.rt().spawn(f).abort_handle()
    }

    /// The key-value bucket `name` (created if missing, history 1), made
    /// by hand for nats-server 2.9 (module doc).
    pub async fn key_value(
        js: &async_nats::jetstream::Context,
        name: &str,
    ) -> Result<async_nats::jetstream::kv::Store, NatsError> {
        use async_nats::jetstream::stream;
        let op = |e: &dyn std::fmt::Display| NatsError::Op {
            op: "creating the key-value bucket",
            detail: e.to_string(),
        };
        js.get_or_create_stream(stream::Config {
            name: format!("KV_{name}"),
            subjects: vec![format!("$KV.{name}.>")],
            max_messages_per_subject: 1,
            discard: stream::DiscardPolicy::New,
            allow_rollup: true,
            deny_delete: true,
            allow_direct: true,
            storage: stream::StorageType::File,
            ..Default::default()
        })
        .await
        .map_err(|e| op(&e))?;
        js.get_key_value(name).await.map_err(|e| op(&e))
    }
}
