//! Traversal: single rays (through the kd-tree, or the wide BVH when the scene has one), 16-ray
//! packets (the kd-tree), and streams that gather rays into packets.

pub mod packet;
pub mod single;
pub mod stats;
pub mod stream;
pub mod wide;

use crate::accel::Structures;
use crate::kernels::{HitLanes, NO_HIT, Primitive, RayLanes};
use crate::ray::Ray;
use stats as counters;

/// A single ray's kernel hit: `(t, u, v, record index)`.
pub type KernelHit = (f32, f32, f32, u32);

/// One ray through the structure the scene has for single rays: its wide BVH when it was built
/// with one ([`crate::BuildOptions::wide_bvh`]), else the kd-tree. With `ANY`, the first hit found.
#[inline]
pub fn trace1<P: Primitive, const ANY: bool>(
    s: &Structures,
    tris: &[P],
    ray: &Ray,
    axis_aligned_path: bool,
) -> Option<KernelHit> {
    match &s.wide {
        Some(w) => wide::trace::<P, ANY>(w, tris, ray, axis_aligned_path),
        None => single::trace::<P, ANY>(&s.kd, tris, ray, axis_aligned_path),
    }
}

/// A single ray as the kernels see it: one lane, the test's per-ray precomputation, and the
/// running hit (from `tfar`, no triangle yet).
pub(crate) struct SingleRay<P: Primitive> {
    pub lanes: RayLanes<f32>,
    pub pre: P::RayPre<f32>,
    pub hit: HitLanes<f32>,
}

impl<P: Primitive> SingleRay<P> {
    #[inline(always)]
    pub fn new(ray: &Ray) -> SingleRay<P> {
        let lanes = RayLanes {
            org: ray.org,
            dir: ray.dir,
            tnear: ray.tnear,
        };
        SingleRay {
            // SAFETY: the scalar lanes need no particular CPU.
            pre: unsafe { P::prepare(&lanes, true) },
            lanes,
            hit: HitLanes {
                t: ray.tfar,
                u: 0.0,
                v: 0.0,
                id: NO_HIT,
            },
        }
    }

    /// Tests the records `prims` (the scalar kernel, which every path shares), recording closer
    /// hits. With `ANY`, returns true at the first hit.
    #[inline(always)]
    pub fn test<const ANY: bool>(
        &mut self,
        prims: impl IntoIterator<Item = u32>,
        tris: &[P],
        aa: bool,
    ) -> bool {
        for p in prims {
            counters::bump(|s| s.single_tests += 1);
            // SAFETY: the scalar lanes need no particular CPU.
            let m = unsafe {
                tris[p as usize].intersect::<f32, false>(
                    p,
                    &self.lanes,
                    &self.pre,
                    &mut self.hit,
                    true,
                    aa,
                )
            };
            if ANY && m {
                return true;
            }
        }
        false
    }

    /// The closest hit so far.
    #[inline(always)]
    pub fn result(&self) -> Option<KernelHit> {
        let h = &self.hit;
        (h.id != NO_HIT).then_some((h.t, h.u, h.v, h.id))
    }
}
