//! Raycasts and nearest points against a refitted [`Bvh`], and the plain
//! versions that test every triangle, which the tree's answers equal
//! exactly: both use the same triangle tests, in f64, and break ties by
//! triangle index; the tree only skips boxes that are padded well past the
//! tests' rounding.

use super::bvh::Bvh;
use super::shapes::{Aabb, HitError, QueryPoint, Ray, Triangles};
use crate::bindings::Influences;

/// Which hits a raycast reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HitMode {
    /// The nearest hit only.
    Closest,
    /// Every hit, nearest first, at most this many.
    All(usize),
}

/// Where a ray meets a triangle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayHit {
    /// The triangle, as indexed in [`Triangles`].
    pub triangle: u32,
    /// Distance along the ray's unit direction.
    pub distance: f64,
    /// Barycentric coordinates of the point, for the triangle's corners.
    pub barycentric: [f64; 3],
}

/// The nearest point of the surface to a query point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NearestHit {
    /// The triangle it lies on.
    pub triangle: u32,
    /// Its distance from the query point.
    pub distance: f64,
    /// The point.
    pub point: [f64; 3],
    /// Its barycentric coordinates on the triangle.
    pub barycentric: [f64; 3],
}

/// Entries a traversal's stack holds: one per level of the tree and one
/// more, and `Bvh::build` refuses a deeper tree ([`super::bvh::MAX_DEPTH`]).
const STACK: usize = super::bvh::MAX_DEPTH + 2;

/// The hits of `ray` on the frame `positions`, through the tree and its
/// boxes from [`Bvh::refit`] at that frame, into `out` (cleared): the
/// nearest, or all nearest first. Returns how many hits there were before
/// an `All` limit cut them.
pub fn raycast(
    bvh: &Bvh,
    boxes: &[Aabb],
    positions: &[[f32; 3]],
    ray: &Ray,
    mode: HitMode,
    out: &mut Vec<RayHit>,
) -> Result<usize, HitError> {
    check(bvh, boxes, positions)?;
    out.clear();
    let Some(root) = boxes.first() else {
        return Ok(0);
    };
    let slab = Slab::of(ray, root);
    let mut best: Option<RayHit> = None;
    let mut found = 0;
    // Each entry is a node the ray enters, with where it enters: a box is
    // tested once, when its parent is opened.
    let mut stack = [(0u32, 0.0f64); STACK];
    let mut top = 0;
    if let Some(t) = slab.enter(root, ray.max_distance) {
        stack[0] = (0, t);
        top = 1;
    }
    while top > 0 {
        top -= 1;
        let (i, entry) = stack[top];
        let reach = match (mode, best) {
            (HitMode::Closest, Some(b)) => b.distance,
            _ => ray.max_distance,
        };
        if entry > reach {
            continue;
        }
        let node = bvh.nodes[i as usize];
        if node.is_leaf() {
            let (a, e) = (node.first as usize, (node.first + node.count) as usize);
            for (&t, &c) in bvh.order[a..e].iter().zip(&bvh.leaf_corners[a..e]) {
                let Some(hit) = intersect(ray, c, positions, t) else {
                    continue;
                };
                match mode {
                    HitMode::Closest => {
                        if best.is_none_or(|b| earlier(&hit, &b)) {
                            best = Some(hit);
                        }
                    }
                    HitMode::All(most) => keep(out, hit, most, &mut found),
                }
            }
            continue;
        }
        // The farther child first, so the nearer is searched first.
        let (l, r) = (i as usize + 1, node.first as usize);
        let tl = slab.enter(&boxes[l], reach);
        let tr = slab.enter(&boxes[r], reach);
        for (c, t) in order_far_first((l, tl), (r, tr)) {
            // The tree's depth is checked at build (`Bvh::depth`).
            stack[top] = (c as u32, t);
            top += 1;
        }
    }
    Ok(finish(best, mode, out, found))
}

/// [`raycast`] by testing every triangle: the reference.
pub fn raycast_brute(
    triangles: &Triangles,
    positions: &[[f32; 3]],
    ray: &Ray,
    mode: HitMode,
    out: &mut Vec<RayHit>,
) -> Result<usize, HitError> {
    triangles.check(positions)?;
    out.clear();
    let mut best: Option<RayHit> = None;
    let mut found = 0;
    for t in 0..triangles.len() as u32 {
        if let Some(hit) = intersect(ray, triangles.corners[t as usize], positions, t) {
            match mode {
                HitMode::Closest => {
                    if best.is_none_or(|b| earlier(&hit, &b)) {
                        best = Some(hit);
                    }
                }
                HitMode::All(most) => keep(out, hit, most, &mut found),
            }
        }
    }
    Ok(finish(best, mode, out, found))
}

/// Checks the frame and the boxes against the tree.
fn check(bvh: &Bvh, boxes: &[Aabb], positions: &[[f32; 3]]) -> Result<(), HitError> {
    bvh.triangles.check(positions)?;
    if boxes.len() != bvh.nodes.len() {
        return Err(HitError::BoxMismatch {
            got: boxes.len(),
            expected: bvh.nodes.len(),
        });
    }
    Ok(())
}

/// Adds an `All` hit, keeping at most about twice `most` in `out`: past
/// that the earliest `most` are kept, so a ray through a stack of many
/// triangles holds `O(most)` hits, not one per triangle.
fn keep(out: &mut Vec<RayHit>, hit: RayHit, most: usize, found: &mut usize) {
    *found += 1;
    out.push(hit);
    if out.len() >= 2 * most.max(1) {
        sort_hits(out);
        out.truncate(most);
    }
}

/// Nearest first, ties by triangle.
fn sort_hits(out: &mut [RayHit]) {
    out.sort_by(|a, b| {
        a.distance
            .total_cmp(&b.distance)
            .then(a.triangle.cmp(&b.triangle))
    });
}

/// The answer from the best hit (closest) or the hits kept (all), and how
/// many there were.
fn finish(best: Option<RayHit>, mode: HitMode, out: &mut Vec<RayHit>, found: usize) -> usize {
    match mode {
        HitMode::Closest => {
            out.extend(best);
            out.len()
        }
        HitMode::All(most) => {
            sort_hits(out);
            out.truncate(most);
            found
        }
    }
}

/// Whether `a` comes before `b`: nearer, or as near on a lower triangle.
fn earlier(a: &RayHit, b: &RayHit) -> bool {
    a.distance < b.distance || (a.distance == b.distance && a.triangle < b.triangle)
}

/// The children that the ray enters, the farther (or missed) one first.
fn order_far_first(
    a: (usize, Option<f64>),
    b: (usize, Option<f64>),
) -> impl Iterator<Item = (usize, f64)> {
    let (first, second) = match (a.1, b.1) {
        (Some(ta), Some(tb)) if ta < tb => (b, a),
        _ => (a, b),
    };
    [first, second]
        .into_iter()
        .filter_map(|(c, t)| t.map(|t| (c, t)))
}

/// What every box of a frame is widened by in a query: three millionths
/// of the frame's largest coordinate (the root's box), which is at least a
/// millionth of any box's size and place, far beyond the rounding of the
/// f64 triangle tests, so that no hit the tests find lies outside its
/// leaf's widened box.
fn frame_pad(root: &Aabb) -> f64 {
    let far = (0..3).fold(0.0f64, |m, k| {
        m.max((root.min[k] as f64).abs())
            .max((root.max[k] as f64).abs())
    });
    3e-6 * far + 1e-30
}

/// A ray made ready for box tests: its inverse direction, and what it
/// widens every box by.
struct Slab {
    origin: [f64; 3],
    /// `1 / direction`, per axis (unused where the direction is 0).
    inv: [f64; 3],
    /// Axes the ray runs parallel to.
    flat: [bool; 3],
    /// The frame's padding ([`frame_pad`]) and the ray's own slack: its
    /// origin's rounding in the triangle test grows with the origin's
    /// distance from zero (a ray from far away), about 10⁻¹⁶ of it, and
    /// grazing hits (the determinant down to [`GRAZING`] of its scale)
    /// amplify it up to 10⁸ times.
    slack: f64,
}

impl Slab {
    fn of(ray: &Ray, root: &Aabb) -> Slab {
        let far = ray.origin.iter().fold(0.0f64, |m, c| m.max(c.abs()));
        Slab {
            origin: ray.origin,
            inv: ray.direction.map(|d| 1.0 / d),
            flat: ray.direction.map(|d| d == 0.0),
            slack: frame_pad(root) + 1e-7 * far,
        }
    }

    /// Where the ray enters the box (widened by the slack), if it does
    /// before `reach`.
    #[inline]
    fn enter(&self, b: &Aabb, reach: f64) -> Option<f64> {
        let (mut near, mut far) = (0.0f64, reach);
        for k in 0..3 {
            let (lo, hi) = (b.min[k] as f64 - self.slack, b.max[k] as f64 + self.slack);
            let o = self.origin[k];
            if self.flat[k] {
                if o < lo || o > hi {
                    return None;
                }
                continue;
            }
            let (t1, t2) = ((lo - o) * self.inv[k], (hi - o) * self.inv[k]);
            near = near.max(t1.min(t2));
            far = far.min(t1.max(t2));
        }
        (near <= far).then_some(near)
    }
}

/// A triangle's corners at the frame.
#[inline]
fn corner(corners: [u32; 3], positions: &[[f32; 3]]) -> [[f64; 3]; 3] {
    corners.map(|v| positions[v as usize].map(f64::from))
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// Below this fraction of its scale (`|e1|·|e2|`), a triangle test's
/// determinant counts as zero: the ray runs within about 10⁻⁸ radians of
/// the triangle's plane, where the barycentrics are mostly rounding.
const GRAZING: f64 = 1e-8;

/// Möller–Trumbore, both faces, in f64: the hit of `ray` on triangle `t`
/// (whose corners are `corners`) within `0..=max_distance`. A triangle of
/// no area, or one the ray only grazes ([`GRAZING`]), is never hit.
#[inline]
fn intersect(ray: &Ray, corners: [u32; 3], positions: &[[f32; 3]], t: u32) -> Option<RayHit> {
    let [a, b, c] = corner(corners, positions);
    let (e1, e2) = (sub(b, a), sub(c, a));
    let p = cross(ray.direction, e2);
    let det = dot(e1, p);
    // |det| ≤ GRAZING·|e1|·|e2|, squared: no square root per triangle.
    if !det.is_finite() || det * det <= GRAZING * GRAZING * dot(e1, e1) * dot(e2, e2) {
        return None;
    }
    let inv = 1.0 / det;
    let s = sub(ray.origin, a);
    let u = dot(s, p) * inv;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let q = cross(s, e1);
    let v = dot(ray.direction, q) * inv;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    let distance = dot(e2, q) * inv;
    if !(0.0..=ray.max_distance).contains(&distance) {
        return None;
    }
    Some(RayHit {
        triangle: t,
        distance,
        barycentric: [1.0 - u - v, u, v],
    })
}

/// The nearest point of the surface to `point`, through the tree and its
/// boxes at the frame, within `max_distance` (`f64::INFINITY` for any).
pub fn nearest(
    bvh: &Bvh,
    boxes: &[Aabb],
    positions: &[[f32; 3]],
    point: &QueryPoint,
    max_distance: f64,
) -> Result<Option<NearestHit>, HitError> {
    check(bvh, boxes, positions)?;
    let p = point.0;
    let mut best: Option<(f64, NearestHit)> = None;
    let limit = max_distance * max_distance;
    // Each entry is a node with its box's squared distance: a box is
    // measured once, when its parent is opened.
    let Some(root) = boxes.first() else {
        return Ok(None);
    };
    let pad = frame_pad(root);
    let mut stack = [(0u32, box_distance2(p, root, pad)); STACK];
    let mut top = 1;
    while top > 0 {
        top -= 1;
        let (i, d2) = stack[top];
        // A millionth more than the best: the squared distances' rounding
        // grows with them (a far query point).
        let reach = best.map_or(limit, |(b2, _)| b2) * (1.0 + 1e-6);
        if d2 > reach {
            continue;
        }
        let node = bvh.nodes[i as usize];
        if node.is_leaf() {
            let (a, e) = (node.first as usize, (node.first + node.count) as usize);
            for (&t, &c) in bvh.order[a..e].iter().zip(&bvh.leaf_corners[a..e]) {
                offer(&mut best, closest_on(p, c, positions, t), limit);
            }
            continue;
        }
        let (l, r) = (i + 1, node.first);
        let dl = box_distance2(p, &boxes[l as usize], pad);
        let dr = box_distance2(p, &boxes[r as usize], pad);
        // The farther child first, so the nearer is searched first.
        let pair = if dl < dr {
            [(r, dr), (l, dl)]
        } else {
            [(l, dl), (r, dr)]
        };
        for (c, d) in pair {
            if d <= reach {
                stack[top] = (c, d);
                top += 1;
            }
        }
    }
    Ok(best.map(|(_, h)| h))
}

/// [`nearest`] by testing every triangle: the reference.
pub fn nearest_brute(
    triangles: &Triangles,
    positions: &[[f32; 3]],
    point: &QueryPoint,
    max_distance: f64,
) -> Result<Option<NearestHit>, HitError> {
    triangles.check(positions)?;
    let mut best = None;
    for t in 0..triangles.len() as u32 {
        offer(
            &mut best,
            closest_on(point.0, triangles.corners[t as usize], positions, t),
            max_distance * max_distance,
        );
    }
    Ok(best.map(|(_, h)| h))
}

/// Keeps `hit` (at squared distance `d2`) if it is within `limit` and
/// before the best so far: nearer, or as near on a lower triangle.
fn offer(best: &mut Option<(f64, NearestHit)>, (d2, hit): (f64, NearestHit), limit: f64) {
    if d2.is_nan() || d2 > limit {
        // Beyond the limit, or NaN (a frame with a non-finite corner).
        return;
    }
    let better = match best {
        None => true,
        Some((b2, b)) => d2 < *b2 || (d2 == *b2 && hit.triangle < b.triangle),
    };
    if better {
        *best = Some((d2, hit));
    }
}

/// Squared distance from `p` to the box widened by `pad` (0 inside).
#[inline]
fn box_distance2(p: [f64; 3], b: &Aabb, pad: f64) -> f64 {
    (0..3)
        .map(|k| {
            let (lo, hi) = (b.min[k] as f64 - pad, b.max[k] as f64 + pad);
            let d = (lo - p[k]).max(0.0).max(p[k] - hi);
            d * d
        })
        .sum()
}

/// The point of triangle `t` nearest `p` (Ericson, *Real-Time Collision
/// Detection*, 5.1.5), with its squared distance.
#[inline]
fn closest_on(p: [f64; 3], corners: [u32; 3], positions: &[[f32; 3]], t: u32) -> (f64, NearestHit) {
    let [a, b, c] = corner(corners, positions);
    let bary = closest_barycentric(p, a, b, c);
    let q: [f64; 3] = std::array::from_fn(|k| bary[0] * a[k] + bary[1] * b[k] + bary[2] * c[k]);
    let d = sub(p, q);
    let d2 = dot(d, d);
    (
        d2,
        NearestHit {
            triangle: t,
            distance: d2.sqrt(),
            point: q,
            barycentric: bary,
        },
    )
}

/// Barycentric coordinates of the point of triangle `abc` nearest `p`, by
/// the Voronoi region `p` falls in.
fn closest_barycentric(p: [f64; 3], a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> [f64; 3] {
    let (ab, ac, ap) = (sub(b, a), sub(c, a), sub(p, a));
    let (d1, d2) = (dot(ab, ap), dot(ac, ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return [1.0, 0.0, 0.0];
    }
    let bp = sub(p, b);
    let (d3, d4) = (dot(ab, bp), dot(ac, bp));
    if d3 >= 0.0 && d4 <= d3 {
        return [0.0, 1.0, 0.0];
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return [1.0 - v, v, 0.0];
    }
    let cp = sub(p, c);
    let (d5, d6) = (dot(ab, cp), dot(ac, cp));
    if d6 >= 0.0 && d5 <= d6 {
        return [0.0, 0.0, 1.0];
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return [1.0 - w, 0.0, w];
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return [0.0, 1.0 - w, w];
    }
    let denom = va + vb + vc;
    if denom == 0.0 || !denom.is_finite() {
        // No area: the corners are on a line or a point; the nearest corner.
        let ds = [a, b, c].map(|q| dot(sub(p, q), sub(p, q)));
        let k = (0..3).min_by(|&x, &y| ds[x].total_cmp(&ds[y])).unwrap_or(0);
        let mut out = [0.0; 3];
        out[k] = 1.0;
        return out;
    }
    let (v, w) = (vb / denom, vc / denom);
    [1.0 - v - w, v, w]
}

/// The surface normal at barycentric `bary` of triangle `t`: the frame's
/// normals interpolated and renormalised where the frame has them, else
/// the triangle's own; zero for a triangle of no area without normals.
pub fn surface_normal(
    triangles: &Triangles,
    positions: &[[f32; 3]],
    normals: Option<&[[f32; 3]]>,
    t: u32,
    bary: [f64; 3],
) -> [f32; 3] {
    let corners = triangles.corners[t as usize];
    if let Some(ns) = normals.filter(|ns| ns.len() == positions.len()) {
        let n: [f64; 3] = std::array::from_fn(|k| {
            (0..3)
                .map(|i| bary[i] * ns[corners[i] as usize][k] as f64)
                .sum()
        });
        if let Some(u) = unit(n) {
            return u;
        }
    }
    let [a, b, c] = corner(corners, positions);
    unit(cross(sub(b, a), sub(c, a))).unwrap_or([0.0; 3])
}

/// `v` over its length, if it has one.
fn unit(v: [f64; 3]) -> Option<[f32; 3]> {
    let len = dot(v, v).sqrt();
    (len > 0.0 && len.is_finite()).then(|| v.map(|c| (c / len) as f32))
}

/// The joint with the largest weight at barycentric `bary` of triangle
/// `t`, its corners' weights interpolated (ties to the lower joint).
pub fn dominant_joint(
    influences: &Influences,
    triangles: &Triangles,
    t: u32,
    bary: [f64; 3],
) -> usize {
    let mut sums: Vec<(usize, f64)> = Vec::with_capacity(12);
    for (i, &v) in triangles.corners[t as usize].iter().enumerate() {
        for (j, w) in influences.vertex(v as usize) {
            let add = bary[i] * w as f64;
            match sums.iter_mut().find(|(k, _)| *k == j) {
                Some((_, s)) => *s += add,
                None => sums.push((j, add)),
            }
        }
    }
    sums.iter()
        .copied()
        .max_by(|a, b| a.1.total_cmp(&b.1).then(b.0.cmp(&a.0)))
        .map_or(0, |(j, _)| j)
}
