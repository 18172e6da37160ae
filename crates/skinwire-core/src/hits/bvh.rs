//! The bounding volume hierarchy: a binary tree over a mesh's triangles,
//! split at the median of their centres along the widest axis (so its
//! depth is about log₂ of the triangles over [`LEAF`], whatever the mesh),
//! built once from the rest pose and refitted to each frame.

use glam::Vec3A;

use super::shapes::{Aabb, HitError, Triangles};

/// Most triangles a leaf holds.
pub const LEAF: usize = 4;

/// The deepest a tree gets: each level halves the triangles (median
/// splits) and [`Triangles`] holds fewer than 2³² of them, so 31 levels
/// reach leaves of four; the traversals' stacks hold this many and two.
pub(crate) const MAX_DEPTH: usize = 32;

/// One node, in depth-first order: a parent comes before its children, the
/// left child right after it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Node {
    /// A leaf's first triangle in [`Bvh::order`]; an inner node's right child.
    pub first: u32,
    /// A leaf's triangles (≥ 1); 0 for an inner node.
    pub count: u32,
}

impl Node {
    /// Whether it is a leaf.
    #[inline]
    pub fn is_leaf(&self) -> bool {
        self.count > 0
    }
}

/// The tree's shape, shared by every frame of a rig; boxes are per frame
/// ([`Bvh::refit`]).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Bvh {
    pub(crate) triangles: Triangles,
    pub(crate) nodes: Vec<Node>,
    /// Triangle indices in leaf order.
    pub(crate) order: Vec<u32>,
    /// Their corners in the same order, so a leaf's refit reads in order.
    pub(crate) leaf_corners: Vec<[u32; 3]>,
}

impl Bvh {
    /// The tree over `triangles`, split by their centres at `rest` (the
    /// positions the triangles index).
    pub fn build(triangles: Triangles, rest: &[[f32; 3]]) -> Result<Bvh, HitError> {
        triangles.check(rest)?;
        let centres: Vec<[f32; 3]> = triangles
            .corners
            .iter()
            .map(|c| {
                let p = c.map(|v| rest[v as usize]);
                std::array::from_fn(|k| (p[0][k] + p[1][k] + p[2][k]) / 3.0)
            })
            .collect();
        let mut order: Vec<u32> = (0..triangles.len() as u32).collect();
        let mut nodes = Vec::with_capacity(2 * triangles.len().div_ceil(LEAF));
        if !order.is_empty() {
            split(&mut nodes, &mut order, 0, &centres);
        }
        let leaf_corners = order
            .iter()
            .map(|&t| triangles.corners[t as usize])
            .collect();
        Ok(Bvh {
            triangles,
            nodes,
            order,
            leaf_corners,
        })
    }

    /// The triangles it was built over.
    pub fn triangles(&self) -> &Triangles {
        &self.triangles
    }

    /// Its nodes, depth first.
    pub fn nodes(&self) -> &[Node] {
        &self.nodes
    }

    /// Every node's box at the frame `positions`, into `boxes` (resized;
    /// no allocation once it has held a frame): the leaves' from their
    /// triangles' corners, the inner nodes' from their children, in one
    /// pass from the last node back.
    pub fn refit(&self, positions: &[[f32; 3]], boxes: &mut Vec<Aabb>) -> Result<(), HitError> {
        self.triangles.check(positions)?;
        boxes.clear();
        boxes.resize(self.nodes.len(), Aabb::EMPTY);
        // SSE `minps`/`maxps` (glam's), not `f32::min`'s NaN rule: a
        // vertex is finite or its triangles are never hit (their tests
        // refuse non-finite values), so no box needs to hold it.
        let v3 = |p: [f32; 3]| Vec3A::from_array(p);
        for i in (0..self.nodes.len()).rev() {
            let n = self.nodes[i];
            let (lo, hi) = if n.is_leaf() {
                let (a, e) = (n.first as usize, (n.first + n.count) as usize);
                let (mut lo, mut hi) = (Vec3A::INFINITY, Vec3A::NEG_INFINITY);
                for c in &self.leaf_corners[a..e] {
                    for &v in c {
                        let p = v3(positions[v as usize]);
                        (lo, hi) = (lo.min(p), hi.max(p));
                    }
                }
                (lo, hi)
            } else {
                let (l, r) = (&boxes[i + 1], &boxes[n.first as usize]);
                (v3(l.min).min(v3(r.min)), v3(l.max).max(v3(r.max)))
            };
            boxes[i] = Aabb {
                min: lo.to_array(),
                max: hi.to_array(),
            };
        }
        Ok(())
    }

    /// Bytes held, for memory accounting.
    pub fn heap_bytes(&self) -> usize {
        self.triangles.heap_bytes()
            + self.nodes.capacity() * std::mem::size_of::<Node>()
            + self.order.capacity() * 4
            + self.leaf_corners.capacity() * 12
    }
}

/// Appends the subtree over `order` (whose first element is triangle
/// `base` of the leaf order) and returns its root's index.
fn split(nodes: &mut Vec<Node>, order: &mut [u32], base: usize, centres: &[[f32; 3]]) -> usize {
    let at = nodes.len();
    if order.len() <= LEAF {
        nodes.push(Node {
            first: base as u32,
            count: order.len() as u32,
        });
        return at;
    }
    let mut b = Aabb::EMPTY;
    for &t in order.iter() {
        b.grow(centres[t as usize]);
    }
    let axis = (0..3)
        .max_by(|&x, &y| (b.max[x] - b.min[x]).total_cmp(&(b.max[y] - b.min[y])))
        .unwrap_or(0);
    let mid = order.len() / 2;
    // Ties broken by index, so the tree is the same on every run.
    order.select_nth_unstable_by(mid, |&x, &y| {
        centres[x as usize][axis]
            .total_cmp(&centres[y as usize][axis])
            .then(x.cmp(&y))
    });
    nodes.push(Node { first: 0, count: 0 });
    let (left, right) = order.split_at_mut(mid);
    split(nodes, left, base, centres);
    let r = split(nodes, right, base + mid, centres);
    nodes[at].first = r as u32;
    at
}
