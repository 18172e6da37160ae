//! RFC 9457 problem details: every error the service answers is
//! `application/problem+json` with `type`, `title`, `status` and `detail`.
//!
//! `type` is a relative URI reference, `/problems/<slug>`, listed with its
//! meaning in `openapi.yaml`. Details of 5xx errors are logged, never sent.

use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;

/// The media type of problem documents.
pub const PROBLEM_JSON: &str = "application/problem+json";

/// One problem document.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Problem {
    /// `/problems/<slug>`.
    #[serde(rename = "type")]
    pub kind: String,
    /// Short, stable summary of the kind.
    pub title: &'static str,
    /// The HTTP status.
    pub status: u16,
    /// What happened in this case, and what to do about it.
    pub detail: String,
    /// Seconds to wait before retrying (503 only); also sent as `Retry-After`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub retry_after: Option<u32>,
    /// The quota or limit a refusal names (`quota-exceeded`,
    /// `cost-exceeded`), so that a client can tell them apart without
    /// reading `detail`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub quota: Option<&'static str>,
    /// For a 500: what failed, for the log and never for the client. The
    /// HTTP middleware (`service::observe`) and the stream loop log it,
    /// inside the request's span, so the line carries the request id.
    #[serde(skip)]
    pub cause: Option<String>,
}

/// The cause of an internal error, carried on the response to the
/// middleware that logs it.
#[derive(Debug, Clone)]
pub struct InternalCause(pub String);

impl Problem {
    /// A problem of kind `slug`.
    pub fn new(
        status: StatusCode,
        slug: &str,
        title: &'static str,
        detail: impl Into<String>,
    ) -> Self {
        Self {
            kind: format!("/problems/{slug}"),
            title,
            status: status.as_u16(),
            detail: detail.into(),
            retry_after: None,
            quota: None,
            cause: None,
        }
    }

    /// 400: the request is malformed.
    pub fn bad_request(detail: impl Into<String>) -> Self {
        Self::new(
            StatusCode::BAD_REQUEST,
            "bad-request",
            "Bad request",
            detail,
        )
    }

    /// 404: no such route or resource.
    pub fn not_found(detail: impl Into<String>) -> Self {
        Self::new(StatusCode::NOT_FOUND, "not-found", "Not found", detail)
    }

    /// 422: well-formed but refused by the rig or the core.
    pub fn unprocessable(slug: &str, title: &'static str, detail: impl Into<String>) -> Self {
        Self::new(StatusCode::UNPROCESSABLE_ENTITY, slug, title, detail)
    }

    /// 503 with `Retry-After`.
    pub fn unavailable(
        slug: &str,
        title: &'static str,
        detail: impl Into<String>,
        retry_after: u32,
    ) -> Self {
        Self {
            retry_after: Some(retry_after),
            ..Self::new(StatusCode::SERVICE_UNAVAILABLE, slug, title, detail)
        }
    }

    /// A stored rig whose source no longer decodes (found at its first use
    /// since start): 500, its cause logged, not sent.
    pub fn rig_unreadable(err: impl std::fmt::Display) -> Self {
        let mut p = Self::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "rig-unreadable",
            "Stored rig unreadable",
            "the rig's stored source no longer decodes; the error is logged, and the rig stays stored until it is deleted",
        );
        p.cause = Some(format!("decoding a stored rig: {err}"));
        p
    }

    /// 500: the detail goes to the log, the client gets a generic line.
    pub fn internal(context: &str, err: impl std::fmt::Display) -> Self {
        let mut p = Self::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "internal",
            "Internal server error",
            "the server failed to handle the request; the error is logged",
        );
        p.cause = Some(format!("{context}: {err}"));
        p
    }
}

/// A store failure as an answer: 507 when the disk or quota is full, 503
/// when the data folder is read-only (an operator must act; the client may
/// retry later), 500 otherwise. The detail names the operation, not paths.
pub fn store_problem(what: &'static str, e: crate::store::StoreError) -> Problem {
    use crate::store::StoreFault;
    match e.fault() {
        StoreFault::Full => Problem::new(
            StatusCode::INSUFFICIENT_STORAGE,
            "insufficient-storage",
            "Insufficient storage",
            format!("{what}: the data folder is full; nothing was stored"),
        ),
        StoreFault::ReadOnly => Problem::unavailable(
            "store-read-only",
            "Store read-only",
            format!(
                "{what}: the data folder cannot be written (read-only or no permission); nothing was stored"
            ),
            30,
        ),
        StoreFault::Unavailable => Problem::unavailable(
            "store-unavailable",
            "Store unavailable",
            format!("{what}: the shared store (NATS) cannot be reached; nothing was stored"),
            5,
        ),
        StoreFault::Other => Problem::internal(what, e),
    }
}

impl IntoResponse for Problem {
    fn into_response(self) -> Response {
        let status = StatusCode::from_u16(self.status).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
        let retry = self.retry_after;
        let body = serde_json::to_vec(&self).unwrap_or_default();
        let mut res = (status, body).into_response();
        if let Some(cause) = self.cause {
            res.extensions_mut().insert(InternalCause(cause));
        }
        res.headers_mut()
            .insert(header::CONTENT_TYPE, HeaderValue::from_static(PROBLEM_JSON));
        if let Some(s) = retry {
            res.headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from(s));
        }
        if status == StatusCode::UNAUTHORIZED {
            res.headers_mut()
                .insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
        }
        res
    }
}

/// 408: the request's deadline passed while its job ran (the job was
/// cancelled and stopped).
pub fn deadline_problem() -> Problem {
    Problem::new(
        StatusCode::REQUEST_TIMEOUT,
        "request-timeout",
        "Request timeout",
        "the request did not complete within the server's deadline (--request-timeout); \
         its work was stopped",
    )
}

// How each error of the layers below reads as a problem, so that handlers
// use `?`.

use crate::pipeline::{EncodeError, FrameError, RequestError};
use crate::rig::ImportError;
use crate::skin::SkinError;
use crate::wire::WireError;

/// An import error is 422 with the importer's message.
impl From<ImportError> for Problem {
    fn from(e: ImportError) -> Self {
        let slug = match e {
            ImportError::Cancelled(_) => return deadline_problem(),
            ImportError::Limit { .. } => "rig-limit",
            ImportError::ExternalUri { .. } => "external-uri",
            _ => "invalid-gltf",
        };
        Problem::unprocessable(slug, "Invalid glTF", e.to_string())
    }
}

/// A wire error is a request error.
impl From<WireError> for Problem {
    fn from(e: WireError) -> Self {
        RequestError::Wire(e).into()
    }
}

/// A request error is 400 (malformed) or 422 (well-formed, not valid).
impl From<RequestError> for Problem {
    fn from(e: RequestError) -> Self {
        match e {
            RequestError::Wire(WireError::Json(j)) => {
                Problem::bad_request(format!("invalid JSON: {j}"))
            }
            RequestError::Wire(WireError::Shape(m)) => Problem::bad_request(m),
            RequestError::UnknownClip(_) => {
                Problem::unprocessable("unknown-clip", "Unknown clip", e.to_string())
            }
            RequestError::BadTime(_) => {
                Problem::unprocessable("invalid-pose", "Invalid pose", e.to_string())
            }
            RequestError::Morph(_) => {
                Problem::unprocessable("invalid-morph", "Invalid morph weights", e.to_string())
            }
            RequestError::Layer(crate::pipeline::LayerError::UnknownClip { .. }) => {
                Problem::unprocessable("unknown-clip", "Unknown clip", e.to_string())
            }
            RequestError::Layer(_) => {
                Problem::unprocessable("invalid-layer", "Invalid clip layer", e.to_string())
            }
            RequestError::Wire(WireError::Skin(s)) | RequestError::Skin(s) => s.into(),
            RequestError::Wire(WireError::Invalid(m)) => {
                Problem::unprocessable("invalid-pose", "Invalid pose", m)
            }
            RequestError::Wire(WireError::Query(m)) => {
                Problem::unprocessable("invalid-query", "Invalid query", m)
            }
        }
    }
}

/// A frame that cannot be encoded: values beyond f32 range are the pose's
/// fault (422); an `mq16` refusal is ours (500).
impl From<EncodeError> for Problem {
    fn from(e: EncodeError) -> Self {
        match e {
            EncodeError::NotFinite(_) => {
                Problem::unprocessable("invalid-pose", "Invalid pose", e.to_string())
            }
            EncodeError::Mq16(e) => Problem::internal("mq16 encoding", e),
            EncodeError::Json(e) => Problem::internal("JSON frame encoding", e),
        }
    }
}

/// A frame error is its pose's, deformation's or encoding's.
impl From<FrameError> for Problem {
    fn from(e: FrameError) -> Self {
        match e {
            FrameError::Request(e) => e.into(),
            FrameError::Encode(e) => e.into(),
        }
    }
}

/// A core error is 422 with its message.
impl From<SkinError> for Problem {
    fn from(e: SkinError) -> Self {
        match e {
            SkinError::Cancelled(_) => deadline_problem(),
            SkinError::EdgeFan { .. } => {
                Problem::unprocessable("degenerate-mesh", "Degenerate mesh", e.to_string())
            }
            SkinError::NotARotation { .. } => Problem::unprocessable(
                "not-deformable",
                "Cannot deform with this method",
                e.to_string(),
            ),
            SkinError::BonesBlending { .. } => Problem::unprocessable(
                "invalid-bones-blending",
                "Invalid bones-blending configuration",
                e.to_string(),
            ),
            SkinError::BadLayer { .. } => {
                Problem::unprocessable("invalid-layer", "Invalid clip layer", e.to_string())
            }
            SkinError::NoCenters => Problem::unprocessable(
                "method-unavailable",
                "Method not available on this rig",
                "method \"cor\" needs the rig's centers of rotation, which were not computed: \
                 they would take more terms than the server's limit (--max-center-terms; the \
                 rig's warnings say how many); dqs or bones_blending work on every rig",
            ),
            SkinError::BadMorphWeight { .. } | SkinError::MorphWeightCount { .. } => {
                Problem::unprocessable("invalid-morph", "Invalid morph weights", e.to_string())
            }
            _ => Problem::unprocessable("invalid-pose", "Invalid pose", e.to_string()),
        }
    }
}

/// A fan-out at its channel limit is 503: retry, or close a channel.
impl From<crate::streams::FanOutError> for Problem {
    fn from(e: crate::streams::FanOutError) -> Self {
        Problem::unavailable("too-many-channels", "Too many channels", e.to_string(), 1)
    }
}
