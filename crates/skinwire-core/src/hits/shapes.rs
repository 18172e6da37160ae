//! The queries' shapes: boxes, and rays, points and triangles checked at
//! construction, with the errors that refuse them.

use thiserror::Error;

/// An axis-aligned box; `min > max` on some axis when empty.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    /// The low corner.
    pub min: [f32; 3],
    /// The high corner.
    pub max: [f32; 3],
}

impl Aabb {
    /// The box of nothing: growing it by a point gives that point.
    pub const EMPTY: Aabb = Aabb {
        min: [f32::INFINITY; 3],
        max: [f32::NEG_INFINITY; 3],
    };

    /// Whether it holds no point.
    pub fn is_empty(&self) -> bool {
        (0..3).any(|k| self.min[k] > self.max[k])
    }

    /// Grows the box to hold `p`.
    #[inline]
    pub fn grow(&mut self, p: [f32; 3]) {
        for (k, c) in p.into_iter().enumerate() {
            self.min[k] = self.min[k].min(c);
            self.max[k] = self.max[k].max(c);
        }
    }

    /// The box holding both.
    #[inline]
    pub fn union(a: &Aabb, b: &Aabb) -> Aabb {
        Aabb {
            min: std::array::from_fn(|k| a.min[k].min(b.min[k])),
            max: std::array::from_fn(|k| a.max[k].max(b.max[k])),
        }
    }
}

/// Why a query's input was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum HitError {
    /// A ray's or a point's coordinates are not all finite.
    #[error("{what} has a coordinate that is not finite: {value:?}")]
    NotFinite {
        /// `origin`, `direction` or `point`.
        what: &'static str,
        /// The coordinates as sent.
        value: [f32; 3],
    },
    /// A ray's direction is zero.
    #[error("direction {0:?} has no length; give a non-zero vector")]
    ZeroDirection([f32; 3]),
    /// `max_distance` is negative or NaN.
    #[error("max_distance {0} is not a number ≥ 0")]
    BadMaxDistance(f32),
    /// A triangle names a vertex the mesh does not have.
    #[error("triangle {triangle} names vertex {vertex}, but the mesh has {vertices}")]
    VertexOutOfRange {
        /// The triangle.
        triangle: usize,
        /// The vertex it names.
        vertex: u32,
        /// Vertices of the mesh.
        vertices: usize,
    },
    /// More triangles than a `u32` names.
    #[error("{0} triangles, more than a tree holds (2³² − 1)")]
    TooManyTriangles(usize),
    /// The tree's boxes are not of this tree (refit it to the frame).
    #[error("{got} boxes for a tree of {expected} nodes")]
    BoxMismatch {
        /// Boxes given.
        got: usize,
        /// Nodes of the tree.
        expected: usize,
    },
    /// The caller stopped the queries (a deadline).
    #[error(transparent)]
    Cancelled(#[from] crate::cancel::Cancelled),
    /// A frame with another vertex count than the triangles were made for.
    #[error("the frame has {got} vertices, the triangles were made for {expected}")]
    FrameMismatch {
        /// Vertices of the frame.
        got: usize,
        /// Vertices of the mesh.
        expected: usize,
    },
}

/// A ray in the frame's space: a finite origin, a unit direction and the
/// farthest distance along it that counts (`f64::INFINITY` for none).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ray {
    pub(crate) origin: [f64; 3],
    pub(crate) direction: [f64; 3],
    pub(crate) max_distance: f64,
}

impl Ray {
    /// A ray from `origin` along `direction` (normalised here), up to
    /// `max_distance` (none: unbounded); refuses non-finite coordinates, a
    /// zero direction and a negative or NaN distance.
    pub fn new(
        origin: [f32; 3],
        direction: [f32; 3],
        max_distance: Option<f32>,
    ) -> Result<Ray, HitError> {
        let origin = finite("origin", origin)?;
        let d = finite("direction", direction)?;
        let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        if len == 0.0 || !len.is_normal() {
            return Err(HitError::ZeroDirection(direction));
        }
        let max_distance = match max_distance {
            None => f64::INFINITY,
            Some(m) if m >= 0.0 => m as f64,
            Some(m) => return Err(HitError::BadMaxDistance(m)),
        };
        Ok(Ray {
            origin,
            direction: d.map(|c| c / len),
            max_distance,
        })
    }

    /// Where it starts.
    pub fn origin(&self) -> [f64; 3] {
        self.origin
    }

    /// Its unit direction.
    pub fn direction(&self) -> [f64; 3] {
        self.direction
    }

    /// The point at distance `t` along the ray.
    pub fn at(&self, t: f64) -> [f64; 3] {
        std::array::from_fn(|k| self.origin[k] + t * self.direction[k])
    }
}

/// A query point, finite.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QueryPoint(pub(crate) [f64; 3]);

impl QueryPoint {
    /// The point, if every coordinate is finite.
    pub fn new(p: [f32; 3]) -> Result<QueryPoint, HitError> {
        finite("point", p).map(QueryPoint)
    }
}

/// The coordinates as f64, if all are finite.
fn finite(what: &'static str, value: [f32; 3]) -> Result<[f64; 3], HitError> {
    if value.iter().all(|c| c.is_finite()) {
        Ok(value.map(f64::from))
    } else {
        Err(HitError::NotFinite { what, value })
    }
}

/// A mesh's triangles as vertex triples, every index below the vertex
/// count they were checked against.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Triangles {
    pub(crate) corners: Vec<[u32; 3]>,
    pub(crate) vertex_count: usize,
}

impl Triangles {
    /// The triangles, if every index names one of `vertex_count` vertices
    /// and there are fewer than 2³² of them (they are named by `u32`).
    pub fn new(corners: Vec<[u32; 3]>, vertex_count: usize) -> Result<Triangles, HitError> {
        if corners.len() > u32::MAX as usize {
            return Err(HitError::TooManyTriangles(corners.len()));
        }
        for (triangle, c) in corners.iter().enumerate() {
            if let Some(&vertex) = c.iter().find(|&&v| v as usize >= vertex_count) {
                return Err(HitError::VertexOutOfRange {
                    triangle,
                    vertex,
                    vertices: vertex_count,
                });
            }
        }
        Ok(Triangles {
            corners,
            vertex_count,
        })
    }

    /// The number of triangles.
    pub fn len(&self) -> usize {
        self.corners.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.corners.is_empty()
    }

    /// Triangle `t`'s corners.
    pub fn corners(&self, t: usize) -> [u32; 3] {
        self.corners[t]
    }

    /// Checks that `positions` are a frame of the mesh these were made for.
    pub(crate) fn check(&self, positions: &[[f32; 3]]) -> Result<(), HitError> {
        if positions.len() == self.vertex_count {
            Ok(())
        } else {
            Err(HitError::FrameMismatch {
                got: positions.len(),
                expected: self.vertex_count,
            })
        }
    }

    /// Bytes held, for memory accounting.
    pub fn heap_bytes(&self) -> usize {
        self.corners.capacity() * 12
    }
}
