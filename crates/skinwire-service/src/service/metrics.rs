//! Prometheus metrics, served as text at `GET /metrics`.

use prometheus::{
    Encoder, HistogramOpts, HistogramVec, IntCounter, IntCounterVec, IntGauge, IntGaugeVec, Opts,
    Registry, TextEncoder,
};

/// Every metric the service exports.
#[derive(Debug)]
pub struct Metrics {
    registry: Registry,
    /// Requests by route template, method and status.
    pub requests: IntCounterVec,
    /// Request latency by route template.
    pub latency: HistogramVec,
    /// Frames produced, by source (`rest`, `batch`, `stream`, `keyframe`, `playback`).
    pub frames: IntCounterVec,
    /// Frame bytes sent, by source.
    pub frame_bytes: IntCounterVec,
    /// `q16` stream frames by how they were quantised.
    pub q16_frames: IntCounterVec,
    /// Open HTTP connections.
    pub connections_open: IntGauge,
    /// Connections refused past `max_connections`.
    pub connections_refused: IntCounter,
    /// WebSocket upgrades refused past `max_websockets`.
    pub websockets_refused: IntCounter,
    /// Open pose streams.
    pub streams_open: IntGauge,
    /// Connected viewers.
    pub viewers: IntGauge,
    /// Frames a slow viewer never saw because a newer one replaced them.
    pub viewer_skipped: IntCounter,
    /// `mq16` frames sent to viewers, by form (key, previous, linear).
    pub mq16_frames: IntCounterVec,
    /// Frames per second each viewer received, one sample per viewer per
    /// second the channel was live, by encoding.
    pub viewer_fps: HistogramVec,
    /// Bytes per second each viewer received, sampled as `viewer_fps`.
    pub viewer_bytes_per_s: HistogramVec,
    /// Workspace checkouts.
    pub pool_checkouts: IntCounter,
    /// Checkouts that reused a returned workspace.
    pub pool_hits: IntCounter,
    /// Checkouts that created a workspace.
    pub pool_misses: IntCounter,
    /// Checkouts that had to wait for a return.
    pub pool_waits: IntCounter,
    /// Requests refused with 503 because the compute queue was full.
    pub overload: IntCounter,
    /// Recipes from other replicas that made no frame here, by reason:
    /// `no-rig`, `overloaded`, `bad-recipe`.
    pub relay_skipped: IntCounterVec,
    /// Rigs in the store.
    pub rigs_stored: IntGauge,
    /// Rigs decoded in memory.
    pub rigs_loaded: IntGauge,
    /// Bytes held by decoded rigs.
    pub rig_memory: IntGauge,
    /// Bytes a decoded rig holds, by rig id.
    pub rig_resident: IntGaugeVec,
    /// Bytes of a rig's vertex and binding arrays, by rig id.
    pub rig_arrays: IntGaugeVec,
    /// Bytes of a rig's per-frame workspaces, by rig id.
    pub pool_bytes: IntGaugeVec,
    /// Rigs per tenant (set when `/metrics` is read).
    pub tenant_rigs: IntGaugeVec,
    /// Stored bytes per tenant (set when `/metrics` is read).
    pub tenant_stored_bytes: IntGaugeVec,
    /// WebSocket sessions per tenant (set when `/metrics` is read).
    pub tenant_websockets: IntGaugeVec,
    /// Posted channels per tenant (set when `/metrics` is read).
    pub tenant_channels: IntGaugeVec,
    /// Refusals at a tenant quota.
    pub quota_refused: IntCounterVec,
    /// WebSocket sessions closed for idleness, by kind (stream, viewer).
    pub ws_idle_closed: IntCounterVec,
    /// CPU jobs running on the blocking pool now.
    pub jobs_running: IntGauge,
    /// Requests refused before they started because their cost was past
    /// its budget, by route.
    pub cost_refused: IntCounterVec,
}

impl Metrics {
    /// Registers every metric.
    pub fn new() -> Self {
        let registry = Registry::new_custom(Some("skinwire".into()), None).expect("valid prefix");
        let r = Reg(&registry);
        let (counter_vec, counter, gauge, gauge_vec, histogram_vec) = (
            |n: &str, h: &str, l: &[&str]| r.add(IntCounterVec::new(Opts::new(n, h), l)),
            |n: &str, h: &str| r.add(IntCounter::new(n, h)),
            |n: &str, h: &str| r.add(IntGauge::new(n, h)),
            |n: &str, h: &str, l: &[&str]| r.add(IntGaugeVec::new(Opts::new(n, h), l)),
            |n: &str, h: &str, b: Vec<f64>, l: &[&str]| {
                r.add(HistogramVec::new(HistogramOpts::new(n, h).buckets(b), l))
            },
        );
        let viewer_fps = histogram_vec(
            "viewer_frames_per_second",
            "Frames per second a viewer received (a sample per viewer per live second), by encoding",
            vec![
                1.0, 2.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 45.0, 60.0, 90.0, 120.0, 240.0,
            ],
            &["encoding"],
        );
        let viewer_bytes_per_s = histogram_vec(
            "viewer_bytes_per_second",
            "Bytes per second a viewer received (sampled as viewer_frames_per_second), by encoding",
            vec![1e4, 1e5, 1e6, 3e6, 1e7, 3e7, 1e8, 3e8, 1e9],
            &["encoding"],
        );
        let latency = HistogramVec::new(
            HistogramOpts::new(
                "http_request_duration_seconds",
                "HTTP request latency by route",
            )
            .buckets(vec![
                0.000_25, 0.000_5, 0.001, 0.002, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0,
                2.5, 5.0, 10.0,
            ]),
            &["route"],
        )
        .expect("valid metric");
        registry
            .register(Box::new(latency.clone()))
            .expect("unique metric");
        Self {
            requests: counter_vec(
                "http_requests_total",
                "HTTP requests by route, method and status",
                &["route", "method", "status"],
            ),
            latency,
            frames: counter_vec("frames_total", "Frames produced, by source", &["source"]),
            frame_bytes: counter_vec(
                "frame_bytes_total",
                "Frame bytes sent, by source",
                &["source"],
            ),
            q16_frames: counter_vec(
                "q16_frames_total",
                "q16 stream frames by path: kernel (straight from the LBS kernel) or floats (deformed, then quantised)",
                &["path"],
            ),
            connections_open: gauge("connections_open", "Open HTTP connections"),
            connections_refused: counter(
                "connections_refused_total",
                "Connections refused with 503: connection limit reached",
            ),
            websockets_refused: counter(
                "websockets_refused_total",
                "WebSocket upgrades refused with 503: WebSocket limit reached",
            ),
            streams_open: gauge("streams_open", "Open pose streams"),
            viewers: gauge("viewers", "Connected viewers"),
            viewer_skipped: counter(
                "viewer_frames_skipped_total",
                "Frames a slow viewer skipped (latest-value-wins)",
            ),
            mq16_frames: counter_vec(
                "mq16_frames_total",
                "mq16 frames sent to viewers, by form: key, previous or linear",
                &["form"],
            ),
            viewer_fps,
            viewer_bytes_per_s,
            pool_checkouts: counter("pool_checkouts_total", "Workspace checkouts"),
            pool_hits: counter("pool_hits_total", "Checkouts that reused a workspace"),
            pool_misses: counter("pool_misses_total", "Checkouts that created a workspace"),
            pool_waits: counter(
                "pool_waits_total",
                "Checkouts that waited for a free workspace",
            ),
            overload: counter(
                "overload_rejections_total",
                "Requests refused with 503: compute queue full",
            ),
            relay_skipped: counter_vec(
                "relay_skipped_total",
                "Recipes from other replicas that made no frame here, by reason",
                &["reason"],
            ),
            rigs_stored: gauge("rigs_stored", "Rigs in the store"),
            rigs_loaded: gauge("rigs_loaded", "Rigs decoded in memory"),
            rig_memory: gauge("rig_memory_bytes", "Bytes held by decoded rigs"),
            rig_resident: gauge_vec("rig_resident_bytes", "Bytes a decoded rig holds", &["rig"]),
            rig_arrays: gauge_vec(
                "rig_array_bytes",
                "Bytes of a rig's vertex and binding arrays",
                &["rig"],
            ),
            pool_bytes: gauge_vec(
                "pool_workspace_bytes",
                "Bytes of a rig's per-frame workspaces (joint caches and frames)",
                &["rig"],
            ),
            tenant_rigs: gauge_vec("tenant_rigs", "Rigs a tenant has stored", &["tenant"]),
            tenant_stored_bytes: gauge_vec(
                "tenant_stored_bytes",
                "Bytes a tenant's rigs hold in the store",
                &["tenant"],
            ),
            tenant_websockets: gauge_vec(
                "tenant_websockets",
                "WebSocket sessions a tenant has open",
                &["tenant"],
            ),
            tenant_channels: gauge_vec(
                "tenant_channels",
                "Channels a tenant posts on",
                &["tenant"],
            ),
            ws_idle_closed: counter_vec(
                "websocket_idle_closed_total",
                "WebSocket sessions closed with 4008 after --ws-idle-timeout without activity",
                &["kind"],
            ),
            jobs_running: gauge(
                "jobs_running",
                "CPU jobs running off the reactor now (a cancelled one stops within 100 ms)",
            ),
            cost_refused: counter_vec(
                "cost_refused_total",
                "Requests refused before they started: their cost was past its budget",
                &["route"],
            ),
            quota_refused: counter_vec(
                "quota_refused_total",
                "Requests refused at a tenant's quota, by quota",
                &["tenant", "quota"],
            ),
            registry,
        }
    }

    /// Adds a metric a part outside the service keeps (the NATS link's,
    /// which `main` wires up), under the `skinwire_` prefix.
    pub fn register(&self, metric: Box<dyn prometheus::core::Collector>) -> Result<(), String> {
        self.registry.register(metric).map_err(|e| e.to_string())
    }

    /// The Prometheus text exposition.
    pub fn render(&self) -> String {
        self.render_series(|_| true)
    }

    /// The exposition of the series `keep` accepts, given each series'
    /// labels as (name, value): a tenant's view leaves out other
    /// tenants' rigs and counts.
    pub fn render_series(&self, keep: impl Fn(&[(&str, &str)]) -> bool) -> String {
        let mut families = self.registry.gather();
        for f in &mut families {
            let metrics: Vec<prometheus::proto::Metric> = f
                .take_metric()
                .into_iter()
                .filter(|m| {
                    let labels: Vec<(&str, &str)> = m
                        .get_label()
                        .iter()
                        .map(|l| (l.name(), l.value()))
                        .collect();
                    keep(&labels)
                })
                .collect();
            f.set_metric(metrics);
        }
        families.retain(|f| !f.get_metric().is_empty());
        let mut buf = Vec::new();
        TextEncoder::new()
            .encode(&families, &mut buf)
            .expect("text encoding cannot fail");
        String::from_utf8(buf).unwrap_or_default()
    }
}

/// Registers metrics in one registry: each is made, registered and handed
/// back (a clone shares the series).
struct Reg<'a>(&'a Registry);

impl Reg<'_> {
    fn add<M: prometheus::core::Collector + Clone + 'static>(
        &self,
        made: prometheus::Result<M>,
    ) -> M {
        let m = made.expect("valid metric");
        self.0.register(Box::new(m.clone())).expect("unique metric");
        m
    }
}

impl Default for Metrics {
    fn default() -> Self {
        Self::new()
    }
}
