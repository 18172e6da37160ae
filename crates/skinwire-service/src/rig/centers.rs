//! A rig's centers of rotation (the `cor` method): computed from its own
//! triangles and weights when it is imported, within a budget of terms,
//! and kept beside it in the store as `centers.bin`, so that a restart or
//! another replica reads them back instead of summing again.
//!
//! `centers.bin` is `SKWC`, a format version (u32), the kernel width σ
//! (f64), the vertex count (u32), the SHA-256 of what the centers were
//! computed from (`fingerprint`), then one `[x, y, z, has]` (4 × f32) per
//! vertex, little-endian. A blob that does not match the rig it is read
//! with, bit for bit, is not used: the centers are computed again.

use sha2::{Digest, Sha256};

use super::model::{Primitive, Rig};
use crate::skin::SkinnedMesh;
use crate::skin::centers::{BIN_STEP, Centers, CentersError, SIGMA};
use crate::skin::hits::{HitError, Triangles};
use crate::skin::{Cancel, Cancelled};

/// The store's name for the blob.
pub const BLOB: &str = "centers.bin";

const MAGIC: &[u8; 4] = b"SKWC";
const VERSION: u32 = 1;
const HEADER: usize = 4 + 4 + 8 + 4 + 32;

/// The triangles of every primitive, in the rig's vertex order.
pub fn triangles(primitives: &[Primitive], vertex_count: usize) -> Result<Triangles, HitError> {
    let corners = primitives
        .iter()
        .flat_map(|p| {
            let base = p.first_vertex as u32;
            p.indices
                .chunks_exact(3)
                .map(move |t| [base + t[0], base + t[1], base + t[2]])
        })
        .collect();
    Triangles::new(corners, vertex_count)
}

/// The SHA-256 of what centers are computed from: the bind positions, each
/// vertex's weights, the triangles, σ and the format's version.
pub fn fingerprint(mesh: &SkinnedMesh, triangles: &Triangles) -> [u8; 32] {
    let mut h = Sha256::new();
    h.update(MAGIC);
    h.update(VERSION.to_le_bytes());
    h.update(SIGMA.to_le_bytes());
    h.update(BIN_STEP.to_le_bytes());
    h.update(bytemuck::cast_slice::<[f32; 3], u8>(mesh.positions()));
    let infl = mesh.influences();
    for v in 0..infl.vertex_count() {
        for (j, w) in infl.vertex(v) {
            h.update((j as u32).to_le_bytes());
            h.update(w.to_le_bytes());
        }
        h.update(u32::MAX.to_le_bytes());
    }
    for t in 0..triangles.len() {
        h.update(bytemuck::cast_slice::<u32, u8>(&triangles.corners(t)));
    }
    h.finalize().into()
}

/// `centers.bin` for `centers` computed from what `fingerprint` names.
pub fn encode(centers: &Centers, fingerprint: &[u8; 32]) -> Vec<u8> {
    let mut out = Vec::with_capacity(HEADER + centers.len() * 16);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.extend_from_slice(&SIGMA.to_le_bytes());
    out.extend_from_slice(&(centers.len() as u32).to_le_bytes());
    out.extend_from_slice(fingerprint);
    for v in 0..centers.len() {
        let row = match centers.of(v) {
            Some([x, y, z]) => [x, y, z, 1.0],
            None => [0.0; 4],
        };
        row.iter()
            .for_each(|x| out.extend_from_slice(&x.to_le_bytes()));
    }
    out
}

/// `centers.bin` for `rig`, if it has centers.
pub fn blob(rig: &Rig) -> Option<Vec<u8>> {
    let centers = rig.mesh.centers()?;
    let triangles = triangles(&rig.primitives, rig.mesh.vertex_count()).ok()?;
    Some(encode(centers, &fingerprint(&rig.mesh, &triangles)))
}

/// Why a stored `centers.bin` was not used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum BlobError {
    /// Not the format, or another version or σ.
    #[error("centers.bin: not a version {VERSION} blob with σ = {SIGMA}")]
    Format,
    /// Computed from another mesh.
    #[error("centers.bin: computed from other vertices, weights or triangles")]
    Stale,
    /// Of another length, or a row that is not a center or none.
    #[error("centers.bin: {0}")]
    Damaged(String),
}

/// The centers in `bytes`, if they were computed from what `fingerprint`
/// names for `vertex_count` vertices.
pub fn decode(
    bytes: &[u8],
    fingerprint: &[u8; 32],
    vertex_count: usize,
) -> Result<Centers, BlobError> {
    if bytes.len() < HEADER
        || &bytes[..4] != MAGIC
        || bytes[4..8] != VERSION.to_le_bytes()
        || bytes[8..16] != SIGMA.to_le_bytes()
    {
        return Err(BlobError::Format);
    }
    if bytes[20..HEADER] != fingerprint[..] {
        return Err(BlobError::Stale);
    }
    let n = u32::from_le_bytes(bytes[16..20].try_into().expect("4 bytes")) as usize;
    if n != vertex_count || bytes.len() != HEADER + 16 * n {
        return Err(BlobError::Damaged(format!(
            "{} bytes for {n} centers of a {vertex_count}-vertex rig",
            bytes.len()
        )));
    }
    let rows = bytes[HEADER..].chunks_exact(16).map(|r| {
        let f = |i: usize| f32::from_le_bytes(r[4 * i..4 * i + 4].try_into().expect("4 bytes"));
        (f(0), f(1), f(2), f(3))
    });
    let mut points = Vec::with_capacity(n);
    for (v, (x, y, z, has)) in rows.enumerate() {
        points.push(if has == 1.0 {
            Some([x, y, z])
        } else if has == 0.0 && x == 0.0 && y == 0.0 && z == 0.0 {
            None
        } else {
            return Err(BlobError::Damaged(format!(
                "row {v} is not a center or none"
            )));
        });
    }
    Centers::from_points(points).ok_or_else(|| BlobError::Damaged("a center is not finite".into()))
}

/// `rig` with its centers of rotation: read from `stored` where that
/// matches it, else summed within `max_terms` terms; past them (or where
/// the rig's triangles or centers do not fit its vertices, which import
/// has already refused), the rig without centers and a warning that says
/// so (`cor` is then refused on it, 422 `method-unavailable`).
pub fn attach(
    mut rig: Rig,
    stored: Option<&[u8]>,
    max_terms: u64,
    cancel: &Cancel,
) -> Result<Rig, Cancelled> {
    let without = |mut rig: Rig, why: String| {
        rig.warnings.push(format!(
            "{why}: the rig is kept without centers of rotation, and method \"cor\" is refused on it"
        ));
        rig
    };
    let triangles = match triangles(&rig.primitives, rig.mesh.vertex_count()) {
        Ok(t) => t,
        Err(e) => return Ok(without(rig, format!("triangles: {e}"))),
    };
    let mesh = &rig.mesh;
    let from_store = stored.and_then(|bytes| {
        decode(bytes, &fingerprint(mesh, &triangles), mesh.vertex_count())
            .inspect_err(|e| tracing::warn!(error = %e, "computing the centers of rotation again"))
            .ok()
    });
    let centers = match from_store {
        Some(c) => c,
        None => {
            let computed = Centers::compute_binned(
                mesh.positions(),
                mesh.influences(),
                &triangles,
                SIGMA,
                BIN_STEP,
                max_terms,
                cancel,
            );
            match computed {
                Ok(c) => c,
                Err(CentersError::Cancelled(c)) => return Err(c),
                Err(e @ CentersError::TooCostly { .. }) => return Ok(without(rig, e.to_string())),
            }
        }
    };
    match rig.mesh.set_centers(centers) {
        Ok(()) => Ok(rig),
        Err(e) => Ok(without(rig, e.to_string())),
    }
}
