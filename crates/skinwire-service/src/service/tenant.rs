//! Tenants: who a request speaks for, what it may see, and how much it
//! may hold.
//!
//! Each bearer token belongs to one tenant (`--token-file` lines
//! `TOKEN TENANT`; a bare `TOKEN`, and a server without tokens, speak for
//! the shared tenant [`Tenant::DEFAULT`]). A rig belongs to the tenant
//! that stored it (`RigMeta::tenant`), and every lookup of a rig names
//! the caller's tenant ([`super::AppState::entry`]): another tenant's rig
//! is "not found", exactly as a rig that does not exist, so ids leak
//! nothing. Channels hang off rigs, so they are a tenant's too.
//!
//! Quotas ([`Quotas`]) bound what one tenant holds at once: rigs, stored
//! bytes, channels it posts on, and WebSocket sessions. Past one the
//! answer is 429 `quota-exceeded`, naming the quota.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use axum::extract::FromRequestParts;
use axum::http::StatusCode;
use axum::http::request::Parts;

use super::problem::Problem;

/// A tenant's name: 1 to 64 ASCII letters, digits, `-`, `_` or `.`.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Tenant(Arc<str>);

impl Tenant {
    /// The shared tenant of bare tokens and of a server without tokens.
    pub const DEFAULT: &'static str = "default";

    /// The shared tenant.
    pub fn shared() -> Self {
        Self(Arc::from(Self::DEFAULT))
    }

    /// A tenant name, checked.
    pub fn parse(name: &str) -> Result<Self, String> {
        let ok = !name.is_empty()
            && name.len() <= 64
            && name
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'-' | b'_' | b'.'));
        if ok {
            Ok(Self(Arc::from(name)))
        } else {
            Err(format!(
                "tenant {name:?} must be 1 to 64 letters, digits, '-', '_' or '.'"
            ))
        }
    }

    /// The name.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl Default for Tenant {
    fn default() -> Self {
        Self::shared()
    }
}

impl std::fmt::Display for Tenant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// A bearer token and the tenant it speaks for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AccessToken {
    /// The secret.
    pub token: String,
    /// Whose rigs it reaches.
    pub tenant: Tenant,
}

impl From<&str> for AccessToken {
    /// A bare token: the shared tenant.
    fn from(token: &str) -> Self {
        Self {
            token: token.to_owned(),
            tenant: Tenant::shared(),
        }
    }
}

impl From<String> for AccessToken {
    /// A bare token: the shared tenant.
    fn from(token: String) -> Self {
        Self {
            token,
            tenant: Tenant::shared(),
        }
    }
}

/// Characters a browser can send in `Sec-WebSocket-Protocol` (RFC 7230 tchar).
fn is_tchar(c: char) -> bool {
    c.is_ascii_alphanumeric() || "!#$%&'*+-.^_`|~".contains(c)
}

/// Tokens from `--token` values (bare: the shared tenant) and the lines of
/// a `--token-file` (`TOKEN` or `TOKEN TENANT`; a word starting with `#`
/// starts a comment).
/// A token a browser could not send as a subprotocol, a malformed tenant
/// name, or one token given for two tenants is an error naming its line.
pub fn parse_tokens(given: &[String], file: Option<&str>) -> Result<Vec<AccessToken>, String> {
    let mut out: Vec<AccessToken> = Vec::new();
    let mut push = |token: &str, tenant: Tenant, place: String| -> Result<(), String> {
        if !token.chars().all(is_tchar) {
            return Err(format!(
                "{place}: the token has characters a browser cannot send in Sec-WebSocket-Protocol; \
                 use letters, digits and !#$%&'*+-.^_`|~ (base64url without padding works)"
            ));
        }
        if let Some(dup) = out.iter().find(|t| t.token == token) {
            if dup.tenant != tenant {
                return Err(format!(
                    "{place}: the token is given for tenants {} and {tenant}",
                    dup.tenant
                ));
            }
            return Ok(());
        }
        out.push(AccessToken {
            token: token.to_owned(),
            tenant,
        });
        Ok(())
    };
    for (i, t) in given.iter().enumerate() {
        let t = t.trim();
        if !t.is_empty() {
            push(t, Tenant::shared(), format!("--token value {}", i + 1))?;
        }
    }
    if let Some(text) = file {
        for (n, line) in text.lines().enumerate() {
            // A `#` starts a comment at the start of a word only: it is a
            // token character, and cutting a token there would accept a
            // shorter, weaker one.
            let mut words = line.split_whitespace().take_while(|w| !w.starts_with('#'));
            let Some(token) = words.next() else { continue };
            let place = format!("--token-file line {}", n + 1);
            let tenant = match words.next() {
                None => Tenant::shared(),
                Some(name) => Tenant::parse(name).map_err(|e| format!("{place}: {e}"))?,
            };
            if words.next().is_some() {
                return Err(format!(
                    "{place}: expected `TOKEN` or `TOKEN TENANT`, found more words"
                ));
            }
            push(token, tenant, place)?;
        }
    }
    Ok(out)
}

/// The caller's tenant, as the authorisation middleware found it (the
/// shared tenant on routes without it, or on a server without tokens).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Caller(pub Tenant);

impl<S: Send + Sync> FromRequestParts<S> for Caller {
    type Rejection = std::convert::Infallible;

    async fn from_request_parts(parts: &mut Parts, _: &S) -> Result<Self, Self::Rejection> {
        Ok(parts
            .extensions
            .get::<Caller>()
            .cloned()
            .unwrap_or_default())
    }
}

/// A rig as a request names it: the caller's tenant and a well-formed id.
/// Every lookup of a rig takes one ([`super::AppState::entry`]), so a
/// route cannot reach a rig without saying whose it asks for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RigRef {
    /// Whose rig the caller may see.
    pub tenant: Tenant,
    /// 32 lowercase hex digits.
    pub id: String,
}

impl RigRef {
    /// `id` as `tenant` names it; 404 when it cannot be a rig id.
    pub fn new(tenant: Tenant, id: &str) -> Result<Self, Problem> {
        if id.len() == 32
            && id
                .bytes()
                .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
        {
            Ok(Self {
                tenant,
                id: id.to_owned(),
            })
        } else {
            Err(Problem::not_found(format!("no rig with id {id:?}")))
        }
    }

    /// The "not found" every miss answers, a rig of another tenant's
    /// included.
    pub fn not_found(&self) -> Problem {
        Problem::not_found(format!("no rig with id {:?}", self.id))
    }
}

impl<S: Send + Sync> FromRequestParts<S> for RigRef {
    type Rejection = Problem;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, Self::Rejection> {
        let axum::extract::Path(id) =
            axum::extract::Path::<String>::from_request_parts(parts, state)
                .await
                .map_err(|e| Problem::not_found(e.body_text()))?;
        let Caller(tenant) = parts
            .extensions
            .get::<Caller>()
            .cloned()
            .unwrap_or_default();
        Self::new(tenant, &id)
    }
}

/// What one tenant may hold at once.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Quotas {
    /// Rigs stored.
    pub rigs: usize,
    /// Bytes stored (uploads, their canonical GLBs and metadata).
    pub stored_bytes: u64,
    /// Channels with a poster of the tenant's.
    pub channels: usize,
    /// WebSocket sessions (streams and viewers).
    pub websockets: usize,
    /// Long CPU jobs (import, subdivision, analysis, a binding) running at
    /// once; more wait their turn. 0: half of `--max-long-jobs`, rounded
    /// up, where tokens name tenants (so one tenant's jobs never take
    /// every place where there are two or more), all of them otherwise.
    pub long_jobs: usize,
}

impl Default for Quotas {
    /// 10,000 rigs, 16 GiB, 1,024 channels and 512 WebSockets: a tenant
    /// can use half the server's sessions (`--max-websockets`, 1,024), so
    /// another tenant always finds room.
    fn default() -> Self {
        Self {
            rigs: 10_000,
            stored_bytes: 16 << 30,
            channels: 1024,
            websockets: 512,
            long_jobs: 0,
        }
    }
}

/// The quota a request would pass.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quota {
    /// [`Quotas::rigs`].
    Rigs,
    /// [`Quotas::stored_bytes`].
    StoredBytes,
    /// [`Quotas::channels`].
    Channels,
    /// [`Quotas::websockets`].
    Websockets,
}

impl Quota {
    /// The quota's name, as problems and the flags name it.
    pub fn name(self) -> &'static str {
        match self {
            Quota::Rigs => "rigs",
            Quota::StoredBytes => "stored-bytes",
            Quota::Channels => "channels",
            Quota::Websockets => "websockets",
        }
    }
}

/// 429 `quota-exceeded`, naming the quota, its limit and the tenant
/// (and counted in `skinwire_quota_refused_total`).
pub fn quota_problem(
    metrics: &super::metrics::Metrics,
    tenant: &Tenant,
    quota: Quota,
    limit: u64,
    detail: &str,
) -> Problem {
    metrics
        .quota_refused
        .with_label_values(&[tenant.as_str(), quota.name()])
        .inc();
    let mut p = Problem::new(
        StatusCode::TOO_MANY_REQUESTS,
        "quota-exceeded",
        "Quota exceeded",
        format!(
            "tenant {tenant} is at its quota \"{}\" of {limit} ({detail}; --tenant-max-{})",
            quota.name(),
            quota.name()
        ),
    );
    p.quota = Some(quota.name());
    p
}

/// Sessions and channels each tenant holds now (stored rigs and bytes are
/// counted from the registry, which mirrors the store).
#[derive(Debug, Default)]
pub struct Usage {
    live: Mutex<HashMap<Tenant, Live>>,
}

#[derive(Debug, Default, Clone, Copy)]
struct Live {
    websockets: usize,
    channels: usize,
}

/// The quotas of what a tenant holds while connected, not stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LiveQuota {
    /// [`Quotas::websockets`].
    Websockets,
    /// [`Quotas::channels`].
    Channels,
}

impl From<LiveQuota> for Quota {
    fn from(q: LiveQuota) -> Self {
        match q {
            LiveQuota::Websockets => Quota::Websockets,
            LiveQuota::Channels => Quota::Channels,
        }
    }
}

/// A unit of a live quota (one WebSocket, one posted channel), given back
/// when dropped.
#[derive(Debug)]
pub struct Held {
    usage: Arc<Usage>,
    tenant: Tenant,
    quota: LiveQuota,
}

impl Usage {
    /// Takes one unit of `quota` (websockets or channels) for `tenant`
    /// within `limit`, or says it is full.
    pub fn take(
        self: &Arc<Self>,
        tenant: &Tenant,
        quota: LiveQuota,
        limit: usize,
    ) -> Result<Held, usize> {
        let mut live = self.live.lock().unwrap_or_else(|e| e.into_inner());
        let l = live.entry(tenant.clone()).or_default();
        let n = match quota {
            LiveQuota::Websockets => &mut l.websockets,
            LiveQuota::Channels => &mut l.channels,
        };
        if *n >= limit {
            return Err(*n);
        }
        *n += 1;
        Ok(Held {
            usage: Arc::clone(self),
            tenant: tenant.clone(),
            quota,
        })
    }

    /// (WebSockets, channels) `tenant` holds now.
    pub fn of(&self, tenant: &Tenant) -> (usize, usize) {
        let live = self.live.lock().unwrap_or_else(|e| e.into_inner());
        live.get(tenant)
            .map_or((0, 0), |l| (l.websockets, l.channels))
    }
}

impl Drop for Held {
    fn drop(&mut self) {
        let mut live = self.usage.live.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(l) = live.get_mut(&self.tenant) {
            match self.quota {
                LiveQuota::Websockets => l.websockets = l.websockets.saturating_sub(1),
                LiveQuota::Channels => l.channels = l.channels.saturating_sub(1),
            }
            if l.websockets == 0 && l.channels == 0 {
                live.remove(&self.tenant);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn token_lines_name_their_tenant_and_bare_tokens_share_one() {
        let file = "# ops\nalice-token alice\nbob-token bob # comment\n\nshared-token\n";
        let t = parse_tokens(&["cli-token".into()], Some(file)).unwrap();
        let pairs: Vec<(&str, &str)> = t
            .iter()
            .map(|t| (t.token.as_str(), t.tenant.as_str()))
            .collect();
        assert_eq!(
            pairs,
            [
                ("cli-token", "default"),
                ("alice-token", "alice"),
                ("bob-token", "bob"),
                ("shared-token", "default"),
            ]
        );
    }

    #[test]
    fn a_hash_inside_a_token_is_part_of_it() {
        let t = parse_tokens(&[], Some("ab#cd alice #note\n#whole line\n")).unwrap();
        assert_eq!(t.len(), 1);
        assert_eq!(
            (t[0].token.as_str(), t[0].tenant.as_str()),
            ("ab#cd", "alice")
        );
    }

    #[test]
    fn bad_token_lines_name_the_line() {
        let e = parse_tokens(&[], Some("ok-token a\nbad-token no/slash\n")).unwrap_err();
        assert!(e.contains("line 2"), "{e}");
        let e = parse_tokens(&[], Some("t1 a b\n")).unwrap_err();
        assert!(e.contains("line 1") && e.contains("more words"), "{e}");
        let e = parse_tokens(&[], Some("same a\nsame b\n")).unwrap_err();
        assert!(e.contains("tenants a and b"), "{e}");
        let e = parse_tokens(&["has space".into()], None).unwrap_err();
        assert!(e.contains("--token value 1"), "{e}");
    }

    #[test]
    fn live_units_are_given_back_when_dropped() {
        let usage = Arc::new(Usage::default());
        let a = Tenant::parse("a").unwrap();
        let one = usage.take(&a, LiveQuota::Websockets, 2).unwrap();
        let two = usage.take(&a, LiveQuota::Websockets, 2).unwrap();
        assert_eq!(usage.take(&a, LiveQuota::Websockets, 2).unwrap_err(), 2);
        // Another tenant has its own count.
        let b = Tenant::parse("b").unwrap();
        let _b = usage.take(&b, LiveQuota::Websockets, 2).unwrap();
        drop(one);
        assert_eq!(usage.of(&a), (1, 0));
        drop(two);
        assert_eq!(usage.of(&a), (0, 0));
    }
}
