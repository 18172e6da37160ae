//! Morph targets carried onto a refined mesh (subdivision): an old vertex
//! keeps its deltas at its new index, and a new vertex gets its own
//! side's parents' deltas interpolated like every other attribute (its
//! UVs, its normal). Its position comes from the welded parents, but two
//! parts welded at a seam need not share targets (an eyelid over an eye),
//! so each side morphs by its own part's deltas; where the copies' deltas
//! agree, as a mesh's seam duplicates do, the sides move together.
//!
//! The work is one pass over each target's stored deltas and each moved
//! vertex's children: a vertex of high valence has many, so the result is
//! bounded first ([`Refining::bound`], checked against the plan's
//! `max_morph_deltas`) and built only if it fits. The zero deltas that
//! fill the gaps of a target's runs carry nothing and are skipped.

use super::cancel::Cancel;
use super::error::SkinError;
use super::morph::{MorphTargets, SparseTarget, TargetDelta};

/// Whether a delta moves anything (a run's gap filler does not).
fn moves(d: &TargetDelta) -> bool {
    d.position != [0.0; 3] || d.normal.is_some_and(|n| n != [0.0; 3])
}

/// A parent's share of a new vertex.
type Share = (u32, f32);

/// How the new vertices of one refinement were made, recorded as they are
/// (only when the mesh has morph targets).
#[derive(Debug, Clone, Default)]
pub struct Refining {
    active: bool,
    /// `(new vertex, parent, share of its position, share of its normal)`.
    links: Vec<(u32, u32, f32, f32)>,
}

impl Refining {
    /// Records nothing unless `active` (the mesh has targets).
    pub fn new(active: bool) -> Self {
        Self {
            active,
            links: Vec::new(),
        }
    }

    /// Records new vertex `index`, made from its own side's parents
    /// `own` (their shares).
    pub fn push(&mut self, index: u32, own: &[Share]) {
        if !self.active {
            return;
        }
        for &(v, w) in own {
            self.links.push((index, v, w, w));
        }
    }

    /// At most how many deltas [`Refining::targets`] would make: each
    /// stored delta, and one for each child of its vertex. Linear in the
    /// links and the stored deltas, and allocates one count per parent.
    pub fn bound(&self, old: &MorphTargets) -> usize {
        let parents = self
            .links
            .iter()
            .map(|l| l.1 as usize + 1)
            .max()
            .unwrap_or(0);
        let mut children = vec![0u32; parents];
        for l in &self.links {
            children[l.1 as usize] += 1;
        }
        (0..old.target_count())
            .flat_map(|t| old.deltas(t))
            .filter(moves)
            .map(|d| 1 + children.get(d.vertex as usize).map_or(0, |&c| c as usize))
            .fold(0usize, usize::saturating_add)
    }

    /// The targets of the refined mesh of `vertex_count` vertices, where
    /// old vertex `v` became `old_to_new[v]`.
    pub fn targets(
        mut self,
        old: &MorphTargets,
        old_to_new: &[u32],
        vertex_count: usize,
        cancel: &Cancel,
    ) -> Result<Vec<SparseTarget>, SkinError> {
        // Children of each old vertex, as a compressed list by parent.
        self.links.sort_unstable_by_key(|l| l.1);
        let mut start = vec![0u32; old_to_new.len() + 1];
        for l in &self.links {
            start[l.1 as usize + 1] += 1;
        }
        for v in 0..old_to_new.len() {
            start[v + 1] += start[v];
        }
        let with_normals = old.has_normals();
        let mut pos = vec![[0.0f32; 3]; vertex_count];
        let mut nrm = vec![[0.0f32; 3]; if with_normals { vertex_count } else { 0 }];
        let mut touched = vec![false; vertex_count];
        let mut list: Vec<u32> = Vec::new();
        let mut out = Vec::with_capacity(old.target_count());
        let mut seen = 0usize;
        for t in 0..old.target_count() {
            for d in old.deltas(t).filter(moves) {
                cancel.every(seen).map_err(SkinError::from)?;
                seen += 1;
                let v = d.vertex as usize;
                let mut add = |k: usize, wp: f32, wn: f32| {
                    if !touched[k] {
                        touched[k] = true;
                        list.push(k as u32);
                    }
                    for (p, d) in pos[k].iter_mut().zip(d.position) {
                        *p += wp * d;
                    }
                    if let Some(n) = d.normal {
                        for (o, d) in nrm[k].iter_mut().zip(n) {
                            *o += wn * d;
                        }
                    }
                };
                add(old_to_new[v] as usize, 1.0, 1.0);
                for l in &self.links[start[v] as usize..start[v + 1] as usize] {
                    add(l.0 as usize, l.2, l.3);
                }
            }
            list.sort_unstable();
            out.push(SparseTarget {
                positions: list.iter().map(|&k| pos[k as usize]).collect(),
                normals: with_normals.then(|| list.iter().map(|&k| nrm[k as usize]).collect()),
                vertices: list.clone(),
            });
            for &k in &list {
                let k = k as usize;
                (pos[k], touched[k]) = ([0.0; 3], false);
                if with_normals {
                    nrm[k] = [0.0; 3];
                }
            }
            list.clear();
        }
        Ok(out)
    }
}
