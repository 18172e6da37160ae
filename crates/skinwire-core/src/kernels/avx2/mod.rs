//! AVX2 + FMA kernels, one file per kind: `vertex` (LBS, rigid and DQS
//! one vertex at a time), `cor` (centers of rotation, per vertex and by
//! joint set), `blend` (bones blending), `grouped` (LBS and DQS
//! by joint set), `quantised` (grouped LBS written as `q16`) and `morph`
//! (the morph pass's accumulation). `simd`
//! holds the lane helpers they share; this file, the contracts they all keep.
//!
//! - **LBS and rigid** work one vertex at a time on whole matrices: a
//!   skinning matrix is 16 floats, two 256-bit registers holding columns
//!   `[c0|c1]` and `[c2|c3]`, so blending an influence is two FMAs and
//!   applying the blend to `(x, y, z, 1)` is one multiply and one FMA on
//!   `[x…|y…]` and `[z…|1…]`, then one 128-bit add of the halves. With
//!   normals, LBS-2..4 transpose eight vertices' blended columns into
//!   lanes and compute positions and normals there; rigid and LBS-1 keep
//!   positions per vertex and normalise eight normals at once.
//! - **DQS** blends a vertex's dual quaternions (8 floats: one register)
//!   with the sign of the real-part dot product against the first influence,
//!   then normalises and transforms.
//! - **Bones blending** runs eight vertices of one joint per step,
//!   structure-of-arrays, with the joint's axis, angle and matrices
//!   broadcast once per group; `sin`/`cos` of the half angle `t·φ/2 ∈ [0, π/2]`
//!   are Taylor polynomials to degree 11 and 12, accurate to 6e-8 on that
//!   interval with no range reduction.
//!
//! - **Grouped** kernels run eight vertices that share one joint set per
//!   step, its matrices (or dual quaternions) broadcast once per block;
//!   the **quantised** one writes the frame's `q16` bytes directly.
//!
//! Every kernel computes each vertex with the same instructions wherever it
//! falls in a range, so any split across threads gives the same bits.
//!
//! ## Safety
//! Every function here is `unsafe` for these contracts, which its
//! `# Safety` section names (and adds to):
//! - **CPU:** the CPU runs AVX2 and FMA. Callers get the kernels from
//!   `KernelSet::of`, which hands out this set only then.
//! - **Range:** `start..end` are vertices of `rows` (its arrays hold at
//!   least `end` of them, their joints below the cache's joint count, as
//!   `Influences` guarantees) and of `out`, and no other thread writes
//!   `out`'s records `start..end` while the kernel runs (`deform_into`
//!   gives each task its own range).
//! - **Block:** every lane index of the blocks is `u32::MAX` (padding, never
//!   written) or a vertex of `out`, and no other thread writes those
//!   vertices while the kernel runs (a vertex is in one block of one task).

mod blend;
mod cor;
mod grouped;
mod morph;
mod quantised;
mod simd;
mod vertex;

pub(crate) use blend::blend;
pub(crate) use cor::{CENTER_ROWS, cor_group, cor_k};
pub(crate) use grouped::{dqs_group, lbs_group};
pub(crate) use morph::{axpy, axpy_i16};
pub(crate) use quantised::{QuantOut, lbs_group_quantised};
pub(crate) use simd::{PREFETCH_AHEAD, prefetch_rows};
pub(crate) use vertex::{dqs_k_for, lbs_k, rigid, rigid_normals};
