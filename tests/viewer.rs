//! The viewer's routes in process (`oneshot`): the redirect, content types,
//! the CSP, revalidation, 404s, no token for the page; and that every file
//! the page or a script names is one the server embeds, so a missing asset
//! fails here rather than as a blank page. The page itself runs in
//! `viewer_browser`.

use crate::common;

use std::collections::BTreeSet;

use axum::body::Body;
use axum::http::{Request, StatusCode, header};
use common::service::*;
use skinwire::service::viewer::{CSP, files};
use skinwire::service::{ServiceConfig, app};

fn get(uri: &str) -> Request<Body> {
    Request::builder().uri(uri).body(Body::empty()).unwrap()
}

#[tokio::test]
async fn root_leads_to_the_page_and_every_file_has_its_type() {
    let dir = TempDir::new("viewer");
    let app = app(state_in(&dir, ServiceConfig::default()).await);
    let r = call(&app, get("/")).await;
    assert_eq!(r.status, StatusCode::PERMANENT_REDIRECT);
    assert_eq!(r.headers[header::LOCATION], "/viewer");

    let page = call(&app, get("/viewer")).await;
    assert_eq!(page.status, StatusCode::OK);
    assert_eq!(page.content_type(), "text/html; charset=utf-8");
    assert_eq!(page.headers[header::CONTENT_SECURITY_POLICY], CSP);
    assert_eq!(page.headers[header::CACHE_CONTROL], "no-cache");
    assert!(
        String::from_utf8_lossy(&page.body)
            .contains("<script type=\"module\" src=\"/viewer/app.js\">")
    );
    // The policy allows this origin only: no inline script, no other host.
    for directive in [
        "default-src 'none'",
        "script-src 'self' 'wasm-unsafe-eval'",
        "connect-src 'self' blob:",
        "frame-ancestors 'none'",
    ] {
        assert!(CSP.contains(directive), "{directive}");
    }
    assert!(!CSP.contains("unsafe-inline") && !CSP.contains('*'));

    let mut seen = 0;
    for f in files() {
        let r = call(&app, get(&format!("/viewer/{f}"))).await;
        assert_eq!(r.status, StatusCode::OK, "{f}");
        let want = match f.rsplit('.').next() {
            Some("js") => "text/javascript; charset=utf-8",
            Some("css") => "text/css; charset=utf-8",
            _ => "text/plain; charset=utf-8",
        };
        assert_eq!(r.content_type(), want, "{f}");
        assert_eq!(r.headers[header::X_CONTENT_TYPE_OPTIONS], "nosniff", "{f}");
        let cache = if f.starts_with("vendor/") {
            "public, max-age=86400"
        } else {
            "no-cache"
        };
        assert_eq!(r.headers[header::CACHE_CONTROL], cache, "{f}");
        seen += 1;
    }
    assert!(seen >= 15, "{seen} files");
}

#[tokio::test]
async fn etag_revalidates_and_unknown_files_are_problems() {
    let dir = TempDir::new("viewer-etag");
    let app = app(state_in(&dir, ServiceConfig::default()).await);
    let first = call(&app, get("/viewer/app.js")).await;
    let etag = first.headers[header::ETAG].to_str().unwrap().to_owned();
    assert!(etag.starts_with('"') && etag.len() == 26, "{etag}");
    let again = call(
        &app,
        Request::builder()
            .uri("/viewer/app.js")
            .header(header::IF_NONE_MATCH, &etag)
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    assert_eq!(again.status, StatusCode::NOT_MODIFIED);
    assert!(again.body.is_empty());
    let other = call(
        &app,
        Request::builder()
            .uri("/viewer/app.js")
            .header(header::IF_NONE_MATCH, "\"0000\"")
            .body(Body::empty())
            .unwrap(),
    )
    .await;
    assert_eq!(other.status, StatusCode::OK);
    for bad in [
        "/viewer/nope.js",
        "/viewer/../Cargo.toml",
        "/viewer/vendor/three/",
        "/viewer/%2e%2e/src/lib.rs",
    ] {
        let r = call(&app, get(bad)).await;
        assert!(r.status == StatusCode::NOT_FOUND, "{bad}: {}", r.status);
        r.assert_problem(404, "not-found");
    }
}

#[tokio::test]
async fn gzip_for_clients_that_accept_it() {
    let dir = TempDir::new("viewer-gzip");
    let app = app(state_in(&dir, ServiceConfig::default()).await);
    let with = |enc: &str| {
        Request::builder()
            .uri("/viewer/vendor/three/build/three.core.js")
            .header(header::ACCEPT_ENCODING, enc)
            .body(Body::empty())
            .unwrap()
    };
    let t = std::time::Instant::now();
    let plain = call(&app, get("/viewer/vendor/three/build/three.core.js")).await;
    println!("first request (encodes every file once): {:?}", t.elapsed());
    let gz = call(&app, with("br, gzip;q=0.8")).await;
    assert_eq!(gz.headers[header::CONTENT_ENCODING], "gzip");
    assert_eq!(gz.headers[header::VARY], "accept-encoding");
    assert!(plain.headers.get(header::CONTENT_ENCODING).is_none());
    let mut unzipped = Vec::new();
    std::io::Read::read_to_end(
        &mut flate2::read::GzDecoder::new(&gz.body[..]),
        &mut unzipped,
    )
    .unwrap();
    assert_eq!(unzipped, plain.body, "the gzip is the file");
    let ratio = gz.body.len() as f64 / plain.body.len() as f64;
    println!(
        "three.core.js: {} bytes, gzip {} ({ratio:.2})",
        plain.body.len(),
        gz.body.len()
    );
    assert!(ratio < 0.35, "{ratio}");
    assert_ne!(
        gz.headers[header::ETAG],
        plain.headers[header::ETAG],
        "one tag per representation"
    );
    for refused in ["gzip;q=0", "identity", "deflate, br"] {
        let r = call(&app, with(refused)).await;
        assert!(
            r.headers.get(header::CONTENT_ENCODING).is_none(),
            "{refused}"
        );
        assert_eq!(r.body, plain.body, "{refused}");
    }
}

#[tokio::test]
async fn the_page_needs_no_token_and_the_api_still_does() {
    let dir = TempDir::new("viewer-token");
    let config = ServiceConfig {
        tokens: vec!["t0ken".into()],
        ..ServiceConfig::default()
    };
    let app = app(state_in(&dir, config).await);
    assert_eq!(call(&app, get("/viewer")).await.status, StatusCode::OK);
    assert_eq!(
        call(&app, get("/viewer/app.js")).await.status,
        StatusCode::OK
    );
    call(&app, get("/v1/rigs"))
        .await
        .assert_problem(401, "unauthorized");
}

/// Every `src`/`href` of the page and every relative `import … from` of
/// every embedded script names an embedded file.
#[test]
fn every_file_the_viewer_names_is_embedded() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let embedded: BTreeSet<&str> = files().collect();
    let read = |f: &str| {
        let p = if f == "mq16.js" {
            root.join("clients/js/mq16.js")
        } else {
            root.join("viewer").join(f)
        };
        std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
    };
    let html = read("index.html");
    let mut named = 0;
    for attr in ["src=\"/viewer/", "href=\"/viewer/"] {
        for part in html.split(attr).skip(1) {
            let f = &part[..part.find('"').unwrap()];
            assert!(
                embedded.contains(f),
                "index.html names {f}, which is not embedded"
            );
            named += 1;
        }
    }
    assert_eq!(named, 2, "app.js and style.css");
    let mut imports = 0;
    for f in embedded.iter().filter(|f| f.ends_with(".js")) {
        let text = read(f);
        let base = std::path::Path::new(f).parent().unwrap().to_path_buf();
        for part in text.split("from '").skip(1) {
            let spec = &part[..part.find('\'').unwrap()];
            if !spec.starts_with('.') {
                // Bare specifiers only appear in three's doc comments.
                continue;
            }
            let mut path = base.clone();
            for seg in spec.split('/') {
                match seg {
                    "." => {}
                    ".." => assert!(path.pop(), "{f}: {spec} leaves /viewer"),
                    s => path.push(s),
                }
            }
            let p = path.to_string_lossy().into_owned();
            assert!(
                embedded.contains(p.as_str()),
                "{f} imports {spec} ({p}), which is not embedded"
            );
            imports += 1;
        }
    }
    // app.js alone imports seven modules; three's addons import three.
    assert!(imports >= 20, "{imports} imports resolved");
}
