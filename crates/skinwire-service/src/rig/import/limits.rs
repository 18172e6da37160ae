//! What a file may make: [`ImportLimits`] (vertices, joints, influences,
//! nodes, depth, morph deltas) and the budget of bytes its accessors may decode to.

/// Import limits. Every limit error names the limit it hit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ImportLimits {
    /// Vertices in the deformable mesh, over all primitives.
    pub vertices: usize,
    /// Joints in the skeleton (skin joints and their ancestors).
    pub joints: usize,
    /// Non-zero influences on one vertex.
    pub influences: usize,
    /// Nodes in the file.
    pub nodes: usize,
    /// Depth of the node hierarchy (a root alone is 1).
    pub depth: usize,
    /// Morph-target deltas over all primitives: targets × vertices, what
    /// reading every target of every morphing primitive costs.
    pub morph_deltas: usize,
    /// Similarity terms the centers of rotation may take (vertex weight
    /// vectors × triangles sharing a joint pair with them); past it the
    /// rig is kept without them and `cor` is refused on it.
    pub center_terms: u64,
}

impl Default for ImportLimits {
    /// 4M vertices (48 MiB of positions), 1,024 joints (four times the
    /// largest production character rigs), 16 influences (four
    /// `JOINTS_n` sets), 65,536 nodes, depth 256, 16M morph deltas (52
    /// ARKit face shapes on a 300k-vertex body): generous for any
    /// real-time asset, small enough that a hostile file cannot exhaust
    /// memory or recursion.
    fn default() -> Self {
        Self {
            vertices: 4 * 1024 * 1024,
            joints: 1024,
            influences: 16,
            nodes: 65_536,
            depth: 256,
            morph_deltas: 16 * 1024 * 1024,
            center_terms: CENTER_TERMS,
        }
    }
}

/// The default [`ImportLimits::center_terms`]: 2³⁰ terms of the binned
/// sums (`Centers::compute_binned`), a few seconds on two cores; a
/// 100k-vertex humanoid takes well under a second.
pub const CENTER_TERMS: u64 = 1 << 30;

/// What a file may decode to beyond four times its bytes: accessors
/// without a buffer view (zeros, or a few sparse values) cost nothing to
/// send, so what they decode to is bounded by this alone. 1 MiB: 87k
/// vertices of positions. It was 64 MiB, and a 1,267-byte file decoded to
/// a 4,194,297-vertex rig (issue 24, finding 3).
pub const DECODE_ALLOWANCE: u64 = 1 << 20;

/// Bytes the accessors of a file may decode to, in all and counting every
/// use (an accessor read by several primitives, a mesh instanced by
/// several nodes, counts each time): what its data can hold, four times
/// over (normalised integers widen to f32), plus [`DECODE_ALLOWANCE`].
/// Everything a rig holds is proportional to what it decodes, so a rig's
/// memory is bounded by the bytes sent plus a fixed amount.
pub fn decoded_budget(input_len: usize) -> u64 {
    DECODE_ALLOWANCE + 4 * input_len as u64
}
