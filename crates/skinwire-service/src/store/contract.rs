//! The contract every rig store keeps: [`RigStore`] (blobs by rig and key,
//! with `meta.json` written last), its [`Blob`] reads and [`StoreError`].

use thiserror::Error;

/// Why a store operation failed.
#[derive(Debug, Error)]
pub enum StoreError {
    /// The backend's I/O failed.
    #[error("{op} {path}: {source}")]
    Io {
        /// What was being done.
        op: &'static str,
        /// Where.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Another process holds the data folder's lock.
    #[error(
        "the data folder {path} is in use by another skinwire ({holder}); give each server its own --data"
    )]
    InUse {
        /// The data folder.
        path: String,
        /// What the lock file says of its holder.
        holder: String,
    },
    /// A rig id or blob key that is not of the documented form.
    #[error("invalid store key {0:?}")]
    BadKey(String),
    /// A networked store (NATS) cannot be reached or did not answer.
    #[error("the store is unavailable: {0}")]
    Unavailable(String),
}

/// A blob opened for reading.
pub struct Blob {
    /// Its length in bytes.
    pub len: u64,
    /// Its bytes.
    pub reader: Box<dyn std::io::Read + Send>,
}

/// What kind of fault a store error is, for the answer a client gets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StoreFault {
    /// No space or quota left.
    Full,
    /// The store cannot be written: a read-only file system, or no permission.
    ReadOnly,
    /// A networked store cannot be reached now; retrying later may work.
    Unavailable,
    /// Anything else.
    Other,
}

impl StoreError {
    /// The kind of fault.
    pub fn fault(&self) -> StoreFault {
        use std::io::ErrorKind;
        match self {
            StoreError::Io { source, .. } => match source.kind() {
                ErrorKind::StorageFull | ErrorKind::QuotaExceeded => StoreFault::Full,
                ErrorKind::ReadOnlyFilesystem | ErrorKind::PermissionDenied => StoreFault::ReadOnly,
                _ => StoreFault::Other,
            },
            StoreError::Unavailable(_) => StoreFault::Unavailable,
            StoreError::BadKey(_) | StoreError::InUse { .. } => StoreFault::Other,
        }
    }
}

/// A rig id and its `meta.json` bytes, if it has one ([`RigStore::list_meta`]).
pub type ListedRig = (String, Option<Vec<u8>>);

/// Durable storage of rigs as named blobs.
///
/// Every method may block; the service calls them off the async reactor.
pub trait RigStore: Send + Sync + 'static {
    /// Writes a blob atomically and durably: once this returns, the blob
    /// survives a crash, and a crash before it returns leaves the old blob
    /// (or none), never a torn one.
    fn put(&self, rig: &str, key: &str, bytes: &[u8]) -> Result<(), StoreError>;
    /// Reads a blob, `None` if absent.
    fn get(&self, rig: &str, key: &str) -> Result<Option<Vec<u8>>, StoreError>;
    /// A blob to read in pieces, and its length: large answers stream from
    /// it instead of being read whole per request. The default reads the
    /// blob whole; a backend that can do better (a file) overrides it.
    fn open(&self, rig: &str, key: &str) -> Result<Option<Blob>, StoreError> {
        Ok(self.get(rig, key)?.map(|bytes| Blob {
            len: bytes.len() as u64,
            reader: Box::new(std::io::Cursor::new(bytes)),
        }))
    }
    /// Every rig id with any blob.
    fn list(&self) -> Result<Vec<String>, StoreError>;
    /// Every rig id with any blob and its `meta.json`, if it has one: what
    /// a starting service registers, without reading any other blob. The
    /// default lists, then reads each `meta.json`; a backend that keeps the
    /// metadata apart (NATS's key-value bucket) lists it in one pass, and
    /// may leave out rigs that have blobs but no metadata (uploads in
    /// flight or abandoned, which [`RigStore::list`] still names).
    /// A rig whose metadata cannot be read is left out, logged: it is
    /// neither served nor removed.
    fn list_meta(&self) -> Result<Vec<ListedRig>, StoreError> {
        Ok(self
            .list()?
            .into_iter()
            .filter_map(|id| match self.get(&id, "meta.json") {
                Ok(meta) => Some((id, meta)),
                Err(e) => {
                    tracing::error!(rig = %id, error = %e, "skipping a stored rig whose metadata cannot be read");
                    None
                }
            })
            .collect())
    }
    /// Removes a rig and all its blobs.
    fn delete(&self, rig: &str) -> Result<(), StoreError>;
    /// Whether `rig`, which has blobs but no `meta.json`, is an upload
    /// abandoned for good, which a starting service may remove. The default
    /// says yes: on a store no one else writes, nothing is in flight but
    /// this process's own uploads, which the service skips. A shared store
    /// says yes only once the blobs are older than any upload takes: until
    /// then another replica may be writing them.
    fn abandoned(&self, _rig: &str) -> Result<bool, StoreError> {
        Ok(true)
    }
    /// A line for logs: where the data lives.
    fn describe(&self) -> String;
    /// The rig ids other writers change (replicas sharing the store), once:
    /// the service brings each in line (registers, updates or drops it). `None` (the default) for a store no one
    /// else writes, like a locked data folder.
    fn watch(&self) -> Option<tokio::sync::mpsc::UnboundedReceiver<String>> {
        None
    }
    /// Whether other writers share the store, so that a rig missing from
    /// memory may exist in it (written by another replica and not yet
    /// seen through [`RigStore::watch`]).
    fn shared(&self) -> bool {
        false
    }
    /// Whether the store can be reached now (for `/readyz`).
    fn available(&self) -> bool {
        true
    }
}

/// Rig ids and blob keys: lowercase letters, digits, `.`, `-`, `_`, 1–64
/// characters, not starting with `.` (so they can never escape a folder).
pub fn valid_key(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= 64
        && !s.starts_with('.')
        && s.bytes().all(|b| {
            b.is_ascii_lowercase() || b.is_ascii_digit() || matches!(b, b'.' | b'-' | b'_')
        })
}
