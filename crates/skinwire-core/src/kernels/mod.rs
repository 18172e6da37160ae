//! Fast kernels, chosen at run time for the CPU at hand.
//!
//! One portable binary: the AVX2+FMA kernels are compiled with
//! `#[target_feature]` and selected by `is_x86_feature_detected!` on first
//! use, so the Docker image runs on any x86-64 (and the portable kernels run
//! everywhere else). `SKINWIRE_KERNELS=portable|avx2|avx512` picks a set the
//! CPU supports, for comparison; tests run every supported set.

/// Calls `$f::<K>(args)` with `K` the row width (1 to 4): the kernels are
/// specialised per width so their inner loop over influences unrolls.
macro_rules! by_stride {
    ($stride:expr, $f:ident($($arg:expr),* $(,)?)) => {
        match $stride {
            1 => $f::<1>($($arg),*),
            2 => $f::<2>($($arg),*),
            3 => $f::<3>($($arg),*),
            _ => $f::<4>($($arg),*),
        }
    };
}

#[cfg(target_arch = "x86_64")]
pub(crate) mod avx2;
#[cfg(target_arch = "x86_64")]
pub(crate) mod avx512;
pub(crate) mod portable;
pub(crate) mod table;

use std::sync::OnceLock;

use glam::Vec3A;

/// Which kernel set runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    /// glam (SSE2 on x86-64) and scalar code.
    Portable,
    /// Hand-written AVX2 + FMA.
    Avx2,
    /// AVX2 + FMA, with AVX-512 where it pays (LBS).
    Avx512,
}

impl Backend {
    /// The name printed by the bench.
    pub fn as_str(self) -> &'static str {
        match self {
            Backend::Portable => "portable",
            Backend::Avx2 => "avx2+fma",
            Backend::Avx512 => "avx512f",
        }
    }

    /// Every kernel set, weakest first.
    pub const ALL: [Backend; 3] = [Backend::Portable, Backend::Avx2, Backend::Avx512];

    /// The best set this CPU runs, unless `SKINWIRE_KERNELS` names another
    /// (`portable`, `avx2`, `avx512`) that it also runs.
    pub fn detect() -> Backend {
        static CHOSEN: OnceLock<Backend> = OnceLock::new();
        *CHOSEN.get_or_init(|| {
            let asked = std::env::var("SKINWIRE_KERNELS")
                .ok()
                .and_then(|v| Self::parse(&v));
            match asked {
                Some(b) if b.is_supported() => b,
                _ => Self::best_supported(),
            }
        })
    }

    /// Parses `portable`, `avx2` or `avx512`.
    pub fn parse(s: &str) -> Option<Backend> {
        match s {
            "portable" => Some(Backend::Portable),
            "avx2" => Some(Backend::Avx2),
            "avx512" => Some(Backend::Avx512),
            _ => None,
        }
    }

    /// The best set the CPU supports, ignoring the environment.
    pub fn best_supported() -> Backend {
        Self::ALL
            .into_iter()
            .rev()
            .find(|b| b.is_supported())
            .unwrap_or(Backend::Portable)
    }

    /// Whether the set includes AVX2 (and this CPU runs it): for code
    /// outside the skinning kernels, such as the wire encoder, that has an
    /// AVX2 build of its own and follows the same choice.
    pub fn has_avx2(self) -> bool {
        self != Backend::Portable && self.is_supported()
    }

    /// Whether this CPU can run the set.
    pub fn is_supported(self) -> bool {
        #[cfg(target_arch = "x86_64")]
        {
            let avx2 = std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma");
            match self {
                Backend::Portable => true,
                Backend::Avx2 => avx2,
                Backend::Avx512 => {
                    avx2 && std::arch::is_x86_feature_detected!("avx512f")
                        && std::arch::is_x86_feature_detected!("avx512vl")
                }
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            self == Backend::Portable
        }
    }
}

/// The per-vertex inputs the kernels read: bind positions and normals, the
/// fixed-width influence rows, and (for `cor`, else empty) the centers of
/// rotation as `[x, y, z, has]`.
#[derive(Clone, Copy)]
pub(crate) struct Rows<'a> {
    pub positions: &'a [[f32; 3]],
    pub normals: Option<&'a [[f32; 3]]>,
    pub stride: usize,
    pub joints: &'a [u16],
    pub weights: &'a [f32],
    pub dominant: &'a [u16],
    pub centers: &'a [[f32; 4]],
}

/// Where kernels write: raw pointers into the frame's position and normal
/// arrays, shared by the parallel tasks.
///
/// Raw pointers because tasks write disjoint but non-contiguous sets of
/// vertices (bones-blending blocks scatter to their vertex indices), which
/// `split_at_mut` cannot express. The invariant every caller upholds: each
/// vertex index is written by exactly one task while tasks run, and every
/// index is below `len`. (The morph pass writes some vertices a second
/// time, after the frame's tasks have ended, in phases of its own: within a
/// phase each of its chunks writes only its own moved vertices, which are
/// distinct because the moved vertices ascend.) The lifetime ties `Out` to
/// the borrow of the arrays it was made
/// from, so it cannot outlive them or alias a second borrow of them.
pub(crate) struct Out<'a> {
    pos: *mut [f32; 3],
    nrm: *mut [f32; 3],
    len: usize,
    frame: std::marker::PhantomData<&'a mut [[f32; 3]]>,
}

// SAFETY: `Out` is only shared between tasks that write disjoint indices (see
// the type's invariant), so no two threads touch the same element; the
// arrays are borrowed mutably for `'a`, so nothing else reads them meanwhile.
unsafe impl Send for Out<'_> {}
// SAFETY: as above.
unsafe impl Sync for Out<'_> {}

impl<'a> Out<'a> {
    /// Wraps the frame's arrays, borrowed for as long as `Out` lives.
    /// `normals` is empty when not wanted.
    pub(crate) fn new(positions: &'a mut [[f32; 3]], normals: &'a mut [[f32; 3]]) -> Self {
        assert!(
            normals.is_empty() || normals.len() == positions.len(),
            "normals are as many as positions, or none"
        );
        Self {
            pos: positions.as_mut_ptr(),
            nrm: if normals.is_empty() {
                std::ptr::null_mut()
            } else {
                normals.as_mut_ptr()
            },
            len: positions.len(),
            frame: std::marker::PhantomData,
        }
    }

    /// Whether normals are written.
    #[inline]
    pub(crate) fn has_normals(&self) -> bool {
        !self.nrm.is_null()
    }

    pub(crate) fn pos_ptr(&self) -> *mut [f32; 3] {
        self.pos
    }

    pub(crate) fn nrm_ptr(&self) -> *mut [f32; 3] {
        self.nrm
    }

    /// Writes vertex `v`.
    ///
    /// # Safety
    /// No other task may write `v` concurrently.
    #[inline]
    pub(crate) unsafe fn write(&self, v: usize, pos: Vec3A, nrm: Option<Vec3A>) {
        assert!(v < self.len, "vertex {v} out of range");
        // SAFETY: `v < len` was checked; exclusivity is the caller's contract.
        unsafe {
            *self.pos.add(v) = pos.to_array();
            if let (Some(n), false) = (nrm, self.nrm.is_null()) {
                *self.nrm.add(v) = n.to_array();
            }
        }
    }

    /// Writes `pos.len()` consecutive vertices from `v` (and their normals
    /// where given and the frame has them).
    ///
    /// # Safety
    /// No other task may write those vertices concurrently.
    pub(crate) unsafe fn write_run(&self, v: usize, pos: &[[f32; 3]], nrm: Option<&[[f32; 3]]>) {
        let n = pos.len();
        assert!(v + n <= self.len, "vertices {v}..{} out of range", v + n);
        assert!(nrm.is_none_or(|x| x.len() == n), "one normal per position");
        // SAFETY: `v + n <= len` was checked; the frame's arrays are not the
        // sources (those are borrowed here); exclusivity is the caller's
        // contract.
        unsafe {
            std::ptr::copy_nonoverlapping(pos.as_ptr(), self.pos.add(v), n);
            if let (Some(x), false) = (nrm, self.nrm.is_null()) {
                std::ptr::copy_nonoverlapping(x.as_ptr(), self.nrm.add(v), n);
            }
        }
    }
}
