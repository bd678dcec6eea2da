//! Traversal: single rays (through the wide BVH, or the kd-tree when the scene has no wide BVH),
//! 16-ray packets (the kd-tree, or lane by lane as single rays without one), and streams that
//! gather rays into packets.

pub mod hooks;
pub mod packet;
pub mod single;
pub mod stats;
pub mod stream;
pub mod wide;

use crate::accel::Structures;
use crate::kernels::{Blocks, Context, HitLanes, Lanes, NO_HIT, Primitive, RayLanes};
use crate::ray::Ray;
use hooks::Hooks;
use stats as counters;
use std::mem::MaybeUninit;

/// A single ray's kernel hit: `(t, u, v, record index)`.
pub type KernelHit = (f32, f32, f32, u32);

/// One ray through the structure the scene has for single rays: its wide BVH when it was built
/// with one ([`crate::BuildOptions::structures`]), else the kd-tree. With `ANY`, the first hit found.
/// `hooks` are asked before each hit is taken, the ray numbered lane 0 of their block.
///
/// Inlined: the call goes from the entry point straight to the walk of the ISA in force.
#[inline(always)]
pub fn trace1<P: Primitive, H: Hooks, const ANY: bool>(
    s: &Structures,
    tris: &Blocks<P>,
    ray: &Ray,
    cx: &Context<'_>,
    hooks: H,
) -> Option<KernelHit> {
    match (&s.wide, &s.kd) {
        (Some(w), _) => wide::trace::<P, H, ANY>(w, tris, ray, cx, hooks),
        (None, Some(kd)) => single::trace::<P, H, ANY>(kd, tris, ray, cx, hooks),
        (None, None) => None,
    }
}

/// [`SingleRay::exact_run`] compiled for an instruction set, which [`SingleRay::test_run`] calls
/// for a ray left near an edge.
pub(crate) type ExactRun<P, H> =
    unsafe fn(&mut SingleRay<P, H>, std::ops::Range<usize>, &Blocks<P>, &Context<'_>) -> bool;

/// A single ray as the kernels see it: one lane, the test's per-ray precomputation, and the
/// running hit (from `tfar`, no triangle yet), and the hooks asked before a hit is taken.
pub(crate) struct SingleRay<P: Primitive, H: Hooks> {
    pub lanes: RayLanes<f32>,
    /// The test's per-ray precomputation, made at the first leaf (written once `prepared`): a
    /// ray that meets no leaf, such as one that misses the scene, never pays for it.
    pre: MaybeUninit<P::RayPre<f32>>,
    prepared: bool,
    pub hit: HitLanes<f32>,
    pub hooks: H,
}

impl<P: Primitive, H: Hooks> SingleRay<P, H> {
    #[inline(always)]
    pub fn new(ray: &Ray, hooks: H) -> SingleRay<P, H> {
        SingleRay {
            lanes: RayLanes {
                org: ray.org,
                dir: ray.dir,
                tnear: ray.tnear,
            },
            pre: MaybeUninit::uninit(),
            prepared: false,
            hit: HitLanes {
                t: ray.tfar,
                u: 0.0,
                v: 0.0,
                id: NO_HIT,
                pending: false,
            },
            hooks,
        }
    }

    /// Tests the records `prims` (the scalar kernel, which every path shares), recording closer
    /// hits. With `ANY`, returns true at the first hit. A ray the kernel leaves pending on one
    /// of them (near an edge) is tested against them all again, deciding every edge.
    #[inline(always)]
    pub fn test<const ANY: bool>(
        &mut self,
        prims: impl IntoIterator<Item = u32> + Clone,
        tris: &Blocks<P>,
        cx: &Context<'_>,
    ) -> bool {
        self.prepare(cx);
        if self.pass::<ANY, false>(prims.clone(), tris, cx) {
            return true;
        }
        if self.hit.pending {
            self.hit.pending = false;
            return self.retest::<ANY>(prims, tris, cx);
        }
        false
    }

    /// [`SingleRay::test`] for the run of consecutive records `records` (a wide-BVH leaf): in
    /// blocks of `B::WIDTH` records ([`Primitive::intersect_lanes`]: at once where the
    /// intersector has that form, one after another otherwise) where no hook needs asking. A
    /// ray left near an edge is tested against the run again by `exact`, which is
    /// [`SingleRay::exact_run`] compiled out of line for `B`'s instruction set. The same hits.
    ///
    /// # Safety
    /// `B`'s instruction set must be available (see [`crate::kernels::Lanes`]), and `exact`'s.
    #[inline(always)]
    pub unsafe fn test_run<B: Lanes, const ANY: bool>(
        &mut self,
        records: std::ops::Range<usize>,
        tris: &Blocks<P>,
        cx: &Context<'_>,
        exact: ExactRun<P, H>,
    ) -> bool {
        if H::ACTIVE || B::WIDTH == 1 {
            return self.test::<ANY>(records.map(|p| p as u32), tris, cx);
        }
        self.prepare(cx);
        // SAFETY: under the caller's ISA contract.
        if unsafe { self.blocks::<B, ANY, false>(records.clone(), tris, cx) } {
            return true;
        }
        if self.hit.pending {
            self.hit.pending = false;
            // SAFETY: under the caller's ISA contract.
            return unsafe { exact(self, records, tris, cx) };
        }
        false
    }

    /// The exact pass of [`SingleRay::test_run`]: the run's blocks again with `EXACT`, which
    /// decides the lanes near an edge from the triangles' corners.
    ///
    /// # Safety
    /// `B`'s instruction set must be available (see [`crate::kernels::Lanes`]), and the ray
    /// prepared ([`SingleRay::test_run`] has).
    #[inline(always)]
    pub unsafe fn exact_run<B: Lanes, const ANY: bool>(
        &mut self,
        records: std::ops::Range<usize>,
        tris: &Blocks<P>,
        cx: &Context<'_>,
    ) -> bool {
        // SAFETY: under the caller's ISA contract.
        unsafe { self.blocks::<B, ANY, true>(records, tris, cx) }
    }

    /// The blocks of [`SingleRay::test_run`]; with `ANY`, true at the first hit.
    ///
    /// # Safety
    /// As [`SingleRay::exact_run`].
    #[inline(always)]
    unsafe fn blocks<B: Lanes, const ANY: bool, const EXACT: bool>(
        &mut self,
        records: std::ops::Range<usize>,
        tris: &Blocks<P>,
        cx: &Context<'_>,
    ) -> bool {
        // SAFETY: written by `prepare`, which the callers made before.
        let pre = unsafe { self.pre.assume_init_ref() };
        let mut first = records.start;
        while first < records.end {
            let count = (records.end - first).min(B::WIDTH);
            counters::bump(|s| s.single_tests += count as u64);
            // SAFETY: under the caller's ISA contract; a run starts a block (the wide BVH's
            // leaves do), so each `B::WIDTH` from it lie in one.
            let hit = unsafe {
                P::intersect_lanes::<B, ANY, EXACT>(
                    tris,
                    first,
                    count,
                    &self.lanes,
                    pre,
                    &mut self.hit,
                    cx,
                )
            };
            if ANY && hit {
                return true;
            }
            // A whole block: past `count`, the run ends.
            first += B::WIDTH;
        }
        false
    }

    /// The test's per-ray precomputation, made once, at the first leaf.
    #[inline(always)]
    fn prepare(&mut self, cx: &Context<'_>) {
        if !self.prepared {
            // SAFETY: the scalar lanes need no particular CPU.
            self.pre.write(unsafe { P::prepare(&self.lanes, true, cx) });
            self.prepared = true;
        }
    }

    /// The exact pass of [`SingleRay::test`], out of line: it is rare, and its call of the
    /// exact decision kept out of the walks' loops.
    #[inline(never)]
    #[cold]
    fn retest<const ANY: bool>(
        &mut self,
        prims: impl IntoIterator<Item = u32>,
        tris: &Blocks<P>,
        cx: &Context<'_>,
    ) -> bool {
        self.pass::<ANY, true>(prims, tris, cx)
    }

    #[inline(always)]
    fn pass<const ANY: bool, const EXACT: bool>(
        &mut self,
        prims: impl IntoIterator<Item = u32>,
        tris: &Blocks<P>,
        cx: &Context<'_>,
    ) -> bool {
        // SAFETY: written by `test`, which alone calls `pass` (through `retest` too), before
        // it does.
        let pre = unsafe { self.pre.assume_init_ref() };
        for p in prims {
            counters::bump(|s| s.single_tests += 1);
            // SAFETY: the scalar lanes need no particular CPU.
            let m = unsafe {
                hooks::test::<P, f32, H, false, EXACT>(
                    &tris.get(p as usize),
                    p,
                    &self.lanes,
                    pre,
                    &mut self.hit,
                    true,
                    cx,
                    &self.hooks,
                    0,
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
