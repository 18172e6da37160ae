//! glTF 2.0 → [`Rig`]. Parse, don't validate: every size, index and type is
//! checked before any data is read, so a `Rig` that exists is sound.
//!
//! ## What is accepted
//! - GLB, or glTF JSON whose buffers and images are all `data:` URIs.
//!   Import never touches the filesystem or the network; any other URI is an
//!   error that says how to fix the upload.
//! - The default scene (or scene 0; or, with no scene at all, every root
//!   node, with a warning). World transforms follow the spec: a node's
//!   `matrix` or TRS, through every ancestor, joint or not.
//!
//! ## The rig's vertex order
//! Mesh nodes in ascending node index; within a node, primitives in order;
//! within a primitive, vertices in accessor order. Every output (REST,
//! WebSocket, CLI) uses this order.
//!
//! ## Which meshes deform
//! - A node with a mesh and a skin joins the deformable mesh. Per the spec
//!   its own transform does not apply: vertices are skinned from mesh space
//!   by `Σ wᵢ · (world(jointᵢ) · IBMᵢ)`.
//! - A node with a mesh but no skin, below a joint, moves rigidly with its
//!   node (a sword in a hand): its vertices are bound to that node.
//! - Any other mesh node is static scenery and is left out, with a warning.
//!
//! ## Skins
//! The skeleton is the union of all skins' joints and their ancestors, in
//! depth-first order from the scene roots. Missing inverse bind matrices
//! are the identity. Every `JOINTS_n`/`WEIGHTS_n` set is read (u8 or u16
//! joints; f32, normalised u8 or normalised u16 weights). Weights are divided
//! by their sum, as three.js does; the count of vertices whose sum was not 1
//! is a warning. A vertex whose weights are all zero is bound rigidly to the
//! skin's root joint, with a warning (three.js binds it to the joint in its
//! first slot instead).
//!
//! ## Animations
//! Each animation becomes a clip named from the file, or `animation_<i>`.
//! Channels on non-joint ancestors count, because they move the joints
//! below. Morph-weight channels of morphable mesh nodes become the clip's
//! weight channels (one that breaks glTF's rules is left out, with a
//! warning). Morph targets are kept as targets (`morphs`), their default
//! weights as the rig's. Non-triangle primitives are skipped with a warning.
//!
//! ## The stages
//! [`import`] runs them in order, each in the file named for it:
//! `document` (GLB or JSON, parsed and checked), `buffers` (buffers and
//! views), `accessors` (layouts and the decode budget), `materials` (the
//! images; at the end, the material set), `hierarchy` (the node forest and
//! world matrices), then the `Builder`'s steps: `skins` (joints,
//! mesh nodes, skeleton), `geometry` (the vertices of every primitive, with
//! `weights` for skinned ones) and `clips`. `error` and `limits` hold what
//! they all return and obey.

mod accessors;
mod buffers;
mod builder;
mod clips;
mod document;
mod error;
mod geometry;
mod hierarchy;
mod limits;
mod materials;
mod morphs;
mod skins;
mod weights;

use std::panic::{AssertUnwindSafe, catch_unwind};

use self::accessors::check_accessors;
use self::buffers::{check_views, load_buffers};
use self::builder::Builder;
use self::document::read_document;
use self::hierarchy::Graph;
use self::materials::{load_images, material_set};
use self::skins::Bones;
use crate::rig::centers;
use crate::rig::model::{Image, Rig};
use crate::skin::Cancel;

pub use self::error::ImportError;
pub use self::limits::{CENTER_TERMS, DECODE_ALLOWANCE, ImportLimits, decoded_budget};

/// Imports a rig from GLB or self-contained glTF JSON bytes.
///
/// Untrusted input cannot crash the caller: a panic inside the glTF parser
/// is caught and reported as [`ImportError::Internal`].
pub fn import(bytes: &[u8], limits: &ImportLimits) -> Result<Rig, ImportError> {
    import_with(bytes, limits, &Cancel::never())
}

/// [`import`], stopped by `cancel` between primitives, vertices and
/// animation channels ([`ImportError::Cancelled`]).
pub fn import_with(
    bytes: &[u8],
    limits: &ImportLimits,
    cancel: &Cancel,
) -> Result<Rig, ImportError> {
    import_stored(bytes, limits, cancel, None)
}

/// [`import_with`] for a stored rig: its centers of rotation are read from
/// its `centers.bin` where that matches the rig (`rig::centers`), and
/// computed again otherwise.
pub fn import_stored(
    bytes: &[u8],
    limits: &ImportLimits,
    cancel: &Cancel,
    stored_centers: Option<&[u8]>,
) -> Result<Rig, ImportError> {
    let run = || import_checked(bytes, limits, cancel, stored_centers);
    match catch_unwind(AssertUnwindSafe(run)) {
        Ok(result) => result,
        Err(panic) => {
            let msg = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            Err(ImportError::Internal(msg))
        }
    }
}

/// Every stage in order; [`import_with`] runs it under `catch_unwind`.
fn import_checked(
    bytes: &[u8],
    limits: &ImportLimits,
    cancel: &Cancel,
    stored_centers: Option<&[u8]>,
) -> Result<Rig, ImportError> {
    let (doc, bin) = read_document(bytes, limits)?;
    let buffers = load_buffers(&doc, bin)?;
    check_views(&doc, &buffers)?;
    check_accessors(&doc, &buffers, limits, bytes.len())?;
    let images = load_images(&doc, &buffers, bytes.len())?;
    let graph = Graph::build(&doc, limits)?;
    Builder {
        doc: &doc,
        buffers: &buffers,
        graph: &graph,
        limits,
        warnings: Vec::new(),
        decoded_budget: decoded_budget(bytes.len()),
        cancel,
        stored_centers,
    }
    .build(images)
}

impl Builder<'_> {
    /// The rig, in its steps (each a method in the file named for it): skin
    /// joints, mesh nodes and skeleton (`skins`), vertices (`geometry`),
    /// then clips (`clips`) and materials (`materials`), and last its
    /// centers of rotation (`rig::centers`).
    fn build(mut self, images: Vec<Image>) -> Result<Rig, ImportError> {
        let doc = self.doc;
        let nodes: Vec<gltf::Node> = doc.nodes().collect();
        let joints = self.skin_joints(&nodes)?;
        let mesh_nodes = self.mesh_nodes(&nodes, &joints.is_joint)?;
        let Bones {
            skeleton,
            order,
            joint_of,
        } = self.skeleton(&nodes, &joints, &mesh_nodes)?;
        let (mesh, primitives, morph) = self.vertices(&nodes, &mesh_nodes, skeleton, &joint_of)?;
        let clips = self.read_clips(&joint_of, mesh.skeleton(), &morph)?;
        let materials = material_set(doc, images);
        let rig = Rig {
            mesh,
            clips,
            joint_nodes: order,
            primitives,
            materials,
            warnings: self.warnings,
            morph,
        };
        let (stored, limit) = (self.stored_centers, self.limits.center_terms);
        Ok(centers::attach(rig, stored, limit, self.cancel)?)
    }
}
