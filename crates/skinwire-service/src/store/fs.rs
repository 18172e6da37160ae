//! The default store: one folder per rig under `<data>/rigs/`.
//!
//! Writes are atomic and durable: write a temporary file, fsync it, rename
//! it over the target, fsync the folder. Deletion renames the rig's folder
//! out of `rigs/` first (one atomic step), then removes it.

use std::fs::{self, File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

use super::contract::{Blob, RigStore, StoreError, valid_key};

/// Rigs in a data folder.
#[derive(Debug, Clone)]
pub struct FsStore {
    root: PathBuf,
    /// The data folder's lock file, locked exclusively for as long as the
    /// store lives: a second server on the same folder would delete this
    /// one's temporaries at start and race its writes.
    _lock: std::sync::Arc<File>,
}

fn io(op: &'static str, path: &Path) -> impl FnOnce(std::io::Error) -> StoreError {
    let path = path.display().to_string();
    move |source| StoreError::Io { op, path, source }
}

fn sync_dir(dir: &Path) -> Result<(), StoreError> {
    File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(io("fsync", dir))
}

impl FsStore {
    /// Opens (creating) `<root>/rigs`, locks the folder, and removes
    /// temporaries of writes that never completed.
    pub fn open(root: impl Into<PathBuf>) -> Result<Self, StoreError> {
        let root = root.into();
        let rigs = root.join("rigs");
        fs::create_dir_all(&rigs).map_err(io("create", &rigs))?;
        let lock_path = root.join("lock");
        let mut lock = OpenOptions::new()
            .create(true)
            .truncate(false)
            .read(true)
            .write(true)
            .open(&lock_path)
            .map_err(io("open", &lock_path))?;
        match lock.try_lock() {
            Ok(()) => {}
            Err(fs::TryLockError::WouldBlock) => {
                let holder = fs::read_to_string(&lock_path).unwrap_or_default();
                return Err(StoreError::InUse {
                    path: root.display().to_string(),
                    holder: holder.trim().to_owned(),
                });
            }
            Err(fs::TryLockError::Error(e)) => return Err(io("lock", &lock_path)(e)),
        }
        // Who holds it, for the error a second server prints.
        let _ = lock.set_len(0).and_then(|()| {
            write!(lock, "pid {}", std::process::id())?;
            lock.sync_all()
        });
        let trash = root.join("trash");
        if trash.exists() {
            fs::remove_dir_all(&trash).map_err(io("remove", &trash))?;
        }
        for rig in fs::read_dir(&rigs).map_err(io("list", &rigs))?.flatten() {
            if let Ok(files) = fs::read_dir(rig.path()) {
                for f in files.flatten() {
                    if f.file_name().to_string_lossy().starts_with(".tmp-") {
                        let _ = fs::remove_file(f.path());
                    }
                }
            }
        }
        Ok(Self {
            root,
            _lock: std::sync::Arc::new(lock),
        })
    }

    fn rig_dir(&self, rig: &str) -> Result<PathBuf, StoreError> {
        if !valid_key(rig) {
            return Err(StoreError::BadKey(rig.to_owned()));
        }
        Ok(self.root.join("rigs").join(rig))
    }

    fn blob(&self, rig: &str, key: &str) -> Result<PathBuf, StoreError> {
        if !valid_key(key) {
            return Err(StoreError::BadKey(key.to_owned()));
        }
        Ok(self.rig_dir(rig)?.join(key))
    }
}

impl RigStore for FsStore {
    fn put(&self, rig: &str, key: &str, bytes: &[u8]) -> Result<(), StoreError> {
        let dir = self.rig_dir(rig)?;
        let target = self.blob(rig, key)?;
        let created = !dir.exists();
        if created {
            fs::create_dir_all(&dir).map_err(io("create", &dir))?;
        }
        let tmp = dir.join(format!(".tmp-{key}-{}", uuid::Uuid::new_v4().simple()));
        let written = (|| {
            if created {
                sync_dir(&self.root.join("rigs"))?;
            }
            let mut f = OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&tmp)
                .map_err(io("create", &tmp))?;
            f.write_all(bytes).map_err(io("write", &tmp))?;
            f.sync_all().map_err(io("fsync", &tmp))?;
            drop(f);
            fs::rename(&tmp, &target).map_err(io("rename", &target))?;
            sync_dir(&dir)
        })();
        if written.is_err() {
            // A failed write (a full disk, say) leaves nothing behind: not
            // its temporary, nor a folder it made (remove_dir refuses a
            // folder that holds anything).
            let _ = fs::remove_file(&tmp);
            if created {
                let _ = fs::remove_dir(&dir);
            }
        }
        written
    }

    fn get(&self, rig: &str, key: &str) -> Result<Option<Vec<u8>>, StoreError> {
        let path = self.blob(rig, key)?;
        match fs::read(&path) {
            Ok(b) => Ok(Some(b)),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(io("read", &path)(e)),
        }
    }

    fn open(&self, rig: &str, key: &str) -> Result<Option<Blob>, StoreError> {
        let path = self.blob(rig, key)?;
        match File::open(&path) {
            Ok(f) => {
                let len = f.metadata().map_err(io("stat", &path))?.len();
                Ok(Some(Blob {
                    len,
                    reader: Box::new(f),
                }))
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(io("open", &path)(e)),
        }
    }

    fn list(&self) -> Result<Vec<String>, StoreError> {
        let rigs = self.root.join("rigs");
        let mut out: Vec<String> = fs::read_dir(&rigs)
            .map_err(io("list", &rigs))?
            .flatten()
            .filter(|e| e.path().is_dir())
            .filter_map(|e| e.file_name().into_string().ok())
            .filter(|n| valid_key(n))
            .collect();
        out.sort();
        Ok(out)
    }

    fn delete(&self, rig: &str) -> Result<(), StoreError> {
        let dir = self.rig_dir(rig)?;
        if !dir.exists() {
            return Ok(());
        }
        let trash = self.root.join("trash");
        fs::create_dir_all(&trash).map_err(io("create", &trash))?;
        let gone = trash.join(format!("{rig}-{}", uuid::Uuid::new_v4().simple()));
        fs::rename(&dir, &gone).map_err(io("rename", &dir))?;
        sync_dir(&self.root.join("rigs"))?;
        fs::remove_dir_all(&gone).map_err(io("remove", &gone))
    }

    fn describe(&self) -> String {
        format!("filesystem store at {}", self.root.join("rigs").display())
    }
}
