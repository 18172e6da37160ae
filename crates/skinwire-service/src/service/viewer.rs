//! The web viewer's static files, embedded in the binary: `/viewer`
//! serves the page, `/viewer/{file}` its scripts, styles and the vendored
//! three.js, and `/` leads to `/viewer`.
//!
//! The viewer renders the server's frames and does no skinning of its own
//! (`viewer/README.md`). The files carry no data, so they need no token:
//! the page asks for it and sends it with every API call.

use std::io::Write;
use std::sync::OnceLock;

use axum::extract::Path;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Redirect, Response};
use sha2::{Digest, Sha256};

use super::problem::Problem;

/// The page's Content-Security-Policy: everything from this origin only.
/// `'wasm-unsafe-eval'` lets meshoptimizer's decoder (the `mq16` codec)
/// compile its WebAssembly, which it carries inline; `blob:` in `img-src`
/// and `connect-src` lets three.js's GLB loader read the textures it
/// unpacks from the GLB into blob URLs. No inline script or style.
pub const CSP: &str = "default-src 'none'; script-src 'self' 'wasm-unsafe-eval'; \
     style-src 'self'; img-src 'self' blob: data:; connect-src 'self' blob:; \
     base-uri 'none'; form-action 'none'; frame-ancestors 'none'";

/// One embedded file.
struct Asset {
    /// The path under `/viewer/` (`""` is the page itself).
    path: &'static str,
    bytes: &'static [u8],
    content_type: &'static str,
    /// Vendored files change only with a three.js refresh, so a browser may
    /// reuse them for a day; our own files are revalidated every time.
    vendored: bool,
}

const JS: &str = "text/javascript; charset=utf-8";

macro_rules! own {
    ($path:literal, $file:literal, $ty:expr) => {
        Asset {
            path: $path,
            bytes: include_bytes!(concat!("../../../../viewer/", $file)),
            content_type: $ty,
            vendored: false,
        }
    };
}

macro_rules! three {
    ($path:literal) => {
        Asset {
            path: concat!("vendor/three/", $path),
            bytes: include_bytes!(concat!("../../../../viewer/vendor/three/", $path)),
            content_type: JS,
            vendored: true,
        }
    };
}

/// Every file the viewer serves.
const ASSETS: &[Asset] = &[
    own!("", "index.html", "text/html; charset=utf-8"),
    own!("style.css", "style.css", "text/css; charset=utf-8"),
    own!("app.js", "app.js", JS),
    own!("api.js", "api.js", JS),
    own!("frames.js", "frames.js", JS),
    own!("stream.js", "stream.js", JS),
    own!("view.js", "view.js", JS),
    own!("posing.js", "posing.js", JS),
    own!("picking.js", "picking.js", JS),
    Asset {
        path: "mq16.js",
        bytes: include_bytes!("../../../../clients/js/mq16.js"),
        content_type: JS,
        vendored: false,
    },
    three!("build/three.module.js"),
    three!("build/three.core.js"),
    three!("examples/jsm/loaders/GLTFLoader.js"),
    three!("examples/jsm/controls/OrbitControls.js"),
    three!("examples/jsm/utils/BufferGeometryUtils.js"),
    three!("examples/jsm/utils/SkeletonUtils.js"),
    three!("examples/jsm/libs/meshopt_decoder.module.js"),
    Asset {
        path: "vendor/three/LICENSE",
        bytes: include_bytes!("../../../../viewer/vendor/three/LICENSE"),
        content_type: "text/plain; charset=utf-8",
        vendored: true,
    },
];

/// One asset's two representations: its bytes and their gzip, each with
/// its strong ETag (a SHA-256 prefix of the bytes, `-gz` for the gzip).
struct Encoded {
    etag: HeaderValue,
    gzip: Vec<u8>,
    gzip_etag: HeaderValue,
}

/// Every asset encoded once, at first use: three.js is 2.1 MB as shipped
/// and about a fifth of it gzipped, which is what a viewer on a real
/// network waits for.
fn encoded() -> &'static [Encoded] {
    static ENCODED: OnceLock<Vec<Encoded>> = OnceLock::new();
    ENCODED.get_or_init(|| {
        ASSETS
            .iter()
            .map(|a| {
                let d = Sha256::digest(a.bytes);
                let hex: String = d[..12].iter().map(|b| format!("{b:02x}")).collect();
                let tag = |s: &str| HeaderValue::from_str(s).expect("hex is a valid header");
                let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::best());
                gz.write_all(a.bytes).expect("writing to a Vec");
                Encoded {
                    etag: tag(&format!("\"{hex}\"")),
                    gzip: gz.finish().expect("writing to a Vec"),
                    gzip_etag: tag(&format!("\"{hex}-gz\"")),
                }
            })
            .collect()
    })
}

/// Encodes every asset now (`serve` calls it on a blocking thread at
/// start, so no request waits for the gzip).
pub fn encode_all() {
    encoded();
}

/// Whether `Accept-Encoding` accepts gzip (a `q=0` refuses it).
fn accepts_gzip(headers: &HeaderMap) -> bool {
    headers
        .get_all(header::ACCEPT_ENCODING)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(','))
        .any(|item| {
            let mut parts = item.split(';').map(str::trim);
            let coding = parts.next().unwrap_or("");
            let refused = parts.any(|p| {
                p.strip_prefix("q=")
                    .and_then(|q| q.parse::<f32>().ok())
                    .is_some_and(|q| q <= 0.0)
            });
            (coding.eq_ignore_ascii_case("gzip") || coding == "*") && !refused
        })
}

/// The paths the viewer serves under `/viewer/` (for tests and docs).
pub fn files() -> impl Iterator<Item = &'static str> {
    ASSETS.iter().map(|a| a.path).filter(|p| !p.is_empty())
}

/// `GET /`: a permanent redirect to the viewer.
pub async fn root() -> Redirect {
    Redirect::permanent("/viewer")
}

/// `GET /viewer`: the page.
pub async fn page(headers: HeaderMap) -> Response {
    serve("", &headers)
}

/// `GET /viewer/{file}`: one of the page's files, or 404.
pub async fn file(Path(path): Path<String>, headers: HeaderMap) -> Response {
    serve(&path, &headers)
}

fn serve(path: &str, headers: &HeaderMap) -> Response {
    let Some(i) = ASSETS.iter().position(|a| a.path == path) else {
        return Problem::not_found(format!(
            "the viewer has no file {path:?}; the page is /viewer"
        ))
        .into_response();
    };
    let asset = &ASSETS[i];
    let enc = &encoded()[i];
    let gzip = accepts_gzip(headers);
    let (etag, body): (HeaderValue, &'static [u8]) = if gzip {
        (enc.gzip_etag.clone(), &enc.gzip)
    } else {
        (enc.etag.clone(), asset.bytes)
    };
    let cache = if asset.vendored {
        "public, max-age=86400"
    } else {
        "no-cache"
    };
    let matches = headers
        .get(header::IF_NONE_MATCH)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.split(',').any(|t| t.trim() == etag || t.trim() == "*"));
    let common = [
        (header::ETAG, etag),
        (header::CACHE_CONTROL, HeaderValue::from_static(cache)),
        (
            header::CONTENT_SECURITY_POLICY,
            HeaderValue::from_static(CSP),
        ),
        (
            header::REFERRER_POLICY,
            HeaderValue::from_static("no-referrer"),
        ),
        (header::VARY, HeaderValue::from_static("accept-encoding")),
    ];
    if matches {
        return (StatusCode::NOT_MODIFIED, common).into_response();
    }
    let mut res = (
        common,
        [(
            header::CONTENT_TYPE,
            HeaderValue::from_static(asset.content_type),
        )],
        body,
    )
        .into_response();
    if gzip {
        res.headers_mut()
            .insert(header::CONTENT_ENCODING, HeaderValue::from_static("gzip"));
    }
    res
}
