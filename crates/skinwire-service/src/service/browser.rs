//! What a browser can be made to send, refused before any route runs.
//!
//! - **`Host`** must be one the server answers to ([`HostPolicy`]): a
//!   page on `evil.example` whose name an attacker points at 127.0.0.1
//!   (DNS rebinding) sends `Host: evil.example`, and is refused, so it
//!   can neither read nor change a loopback server's rigs.
//! - **`Origin`**, when present, must be the server's own (its scheme and
//!   host are the request's `Host`, which passed the check above) or one
//!   of `--cors-origins`. Browsers send it on every cross-site request
//!   that could change something, the "simple" `text/plain` POST and the
//!   WebSocket handshake included, so a page on another site cannot make
//!   a visitor's browser store, delete or stream anything.
//!
//! A request with neither header is not from a browser page (curl, a
//! server, a test in process) and passes; it needs a token like any other
//! where tokens are set.

use axum::http::{HeaderMap, StatusCode, header};

use super::problem::Problem;

/// Which `Host` values the server answers to.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum HostPolicy {
    /// Loopback names and addresses only (`localhost`, `*.localhost`,
    /// `127.0.0.0/8`, `::1`), on any port: the default for a loopback
    /// listener.
    #[default]
    Loopback,
    /// Any host: a listener beyond loopback without `--allowed-hosts`
    /// (the token protects it; DNS rebinding needs a loopback or LAN
    /// server reached without one).
    Any,
    /// These names (any port); `.example.com` also allows its
    /// subdomains, `*` any host.
    List(Vec<String>),
}

impl HostPolicy {
    /// The policy for `--allowed-hosts` (empty: by listener) on `addr`.
    pub fn for_listener(allowed: &[String], addr: std::net::SocketAddr) -> Self {
        let list: Vec<String> = allowed
            .iter()
            .map(|h| h.trim().to_ascii_lowercase())
            .filter(|h| !h.is_empty())
            .collect();
        if list.iter().any(|h| h == "*") {
            HostPolicy::Any
        } else if !list.is_empty() {
            HostPolicy::List(list)
        } else if addr.ip().is_loopback() {
            HostPolicy::Loopback
        } else {
            HostPolicy::Any
        }
    }

    /// Whether the host part of a `Host` value (without its port) is allowed.
    pub fn allows(&self, host: &str) -> bool {
        let host = host.to_ascii_lowercase();
        match self {
            HostPolicy::Any => true,
            HostPolicy::Loopback => is_loopback_name(&host),
            HostPolicy::List(names) => names.iter().any(|n| {
                n == &host
                    || n.strip_prefix('.').is_some_and(|suffix| {
                        host == suffix || host.ends_with(&format!(".{suffix}"))
                    })
            }),
        }
    }
}

fn is_loopback_name(host: &str) -> bool {
    if host == "localhost" || host.ends_with(".localhost") {
        return true;
    }
    let bare = host.trim_start_matches('[').trim_end_matches(']');
    bare.parse::<std::net::IpAddr>()
        .is_ok_and(|ip| ip.is_loopback())
}

/// The host of a `Host` value without its port (`[::1]:8080` → `[::1]`).
fn host_part(value: &str) -> &str {
    if value.starts_with('[') {
        // `[v6]` or `[v6]:port`; anything else after the bracket is kept,
        // so `[::1]evil.example` is no loopback name.
        return match value.split_once(']') {
            Some((h, rest))
                if rest.is_empty()
                    || rest.strip_prefix(':').is_some_and(|p| {
                        !p.is_empty() && p.bytes().all(|b| b.is_ascii_digit())
                    }) =>
            {
                &value[..h.len() + 1]
            }
            _ => value,
        };
    }
    value.rsplit_once(':').map_or(value, |(h, port)| {
        if port.bytes().all(|b| b.is_ascii_digit()) {
            h
        } else {
            value
        }
    })
}

/// Routes a health checker probes by address (a load balancer's `Host` is
/// the replica's IP): they hold no data, so no page gains by reaching them.
pub const PROBES: &[&str] = &["/healthz", "/readyz"];

/// `Host` on the policy, `Origin` (if any) the server's own or allowed.
pub fn check(headers: &HeaderMap, hosts: &HostPolicy, origins: &[String]) -> Result<(), Problem> {
    let host = headers.get(header::HOST).map(|v| v.to_str().unwrap_or(""));
    // Two `Host` headers: a proxy may route by one and this server read
    // the other, so neither is trusted.
    let several = headers.get_all(header::HOST).iter().nth(1).is_some();
    if let Some(host) = host
        && (several || !hosts.allows(host_part(host.trim())))
    {
        return Err(Problem::new(
            StatusCode::MISDIRECTED_REQUEST,
            "host-not-allowed",
            "Host not allowed",
            format!(
                "this server does not answer to Host {host:?}; a loopback server answers to \
                 loopback names only, others to those of --allowed-hosts"
            ),
        ));
    }
    let Some(origin) = headers.get(header::ORIGIN) else {
        return Ok(());
    };
    let origin = origin.to_str().unwrap_or("");
    if origins
        .iter()
        .any(|o| o == "*" || o.eq_ignore_ascii_case(origin))
    {
        return Ok(());
    }
    // The server's own origin: `http` or `https`, the request's Host, no
    // path (browsers send exactly `scheme://host[:port]`).
    if let Some(host) = host
        && !host.is_empty()
        && ["http://", "https://"].iter().any(|scheme| {
            origin.len() == scheme.len() + host.trim().len()
                && origin
                    .get(..scheme.len())
                    .is_some_and(|s| s.eq_ignore_ascii_case(scheme))
                && origin
                    .get(scheme.len()..)
                    .is_some_and(|h| h.eq_ignore_ascii_case(host.trim()))
        })
    {
        return Ok(());
    }
    Err(Problem::new(
        StatusCode::FORBIDDEN,
        "origin-not-allowed",
        "Origin not allowed",
        format!(
            "a page from {origin:?} may not use this server; it answers pages of its own \
             origin and of those given to --cors-origins"
        ),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hosts_lose_their_port_but_not_their_brackets() {
        assert_eq!(host_part("127.0.0.1:8080"), "127.0.0.1");
        assert_eq!(host_part("[::1]:8080"), "[::1]");
        assert_eq!(host_part("[::1]"), "[::1]");
        assert_eq!(host_part("example.com"), "example.com");
        assert_eq!(host_part("[::1]evil.example"), "[::1]evil.example");
        assert_eq!(host_part("[::1].evil.example"), "[::1].evil.example");
        assert_eq!(host_part("[::1]:"), "[::1]:");
        assert!(!HostPolicy::Loopback.allows(host_part("[::1]evil.example")));
    }

    #[test]
    fn only_the_exact_own_origin_passes_and_two_hosts_never() {
        let h = |pairs: &[(&str, &str)]| {
            let mut m = HeaderMap::new();
            for (k, v) in pairs {
                m.append(
                    axum::http::HeaderName::from_bytes(k.as_bytes()).unwrap(),
                    v.parse().unwrap(),
                );
            }
            m
        };
        let ok = |pairs: &[(&str, &str)]| check(&h(pairs), &HostPolicy::Loopback, &[]).is_ok();
        let host = ("host", "127.0.0.1:8080");
        assert!(ok(&[host, ("origin", "http://127.0.0.1:8080")]));
        assert!(ok(&[host, ("origin", "HTTPS://127.0.0.1:8080")]));
        for bad in [
            "evil://127.0.0.1:8080",
            "http://127.0.0.1:8080/",
            "null",
            "http://127.0.0.1",
        ] {
            assert!(!ok(&[host, ("origin", bad)]), "{bad}");
        }
        assert!(!ok(&[host, ("host", "evil.example")]), "two Host headers");
    }

    #[test]
    fn loopback_allows_loopback_names_only() {
        let p = HostPolicy::Loopback;
        for ok in [
            "localhost",
            "LOCALHOST",
            "app.localhost",
            "127.0.0.1",
            "127.1.2.3",
            "[::1]",
        ] {
            assert!(p.allows(ok), "{ok}");
        }
        for no in [
            "evil.example",
            "localhost.evil.example",
            "10.0.0.1",
            "[::2]",
            "",
        ] {
            assert!(!p.allows(no), "{no}");
        }
    }

    #[test]
    fn a_list_allows_its_names_and_dotted_suffixes() {
        let p = HostPolicy::for_listener(
            &["Skin.example".into(), ".rigs.example".into()],
            "0.0.0.0:80".parse().unwrap(),
        );
        assert!(p.allows("skin.example"));
        assert!(p.allows("rigs.example") && p.allows("a.rigs.example"));
        assert!(!p.allows("evilrigs.example") && !p.allows("localhost"));
        assert_eq!(
            HostPolicy::for_listener(&[], "0.0.0.0:80".parse().unwrap()),
            HostPolicy::Any
        );
        assert_eq!(
            HostPolicy::for_listener(&[], "127.0.0.1:80".parse().unwrap()),
            HostPolicy::Loopback
        );
    }
}
