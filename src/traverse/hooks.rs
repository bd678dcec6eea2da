//! What a scene may say about a hit before a ray takes it: per-mesh visibility masks (a mesh
//! whose mask shares no bit with the call's ray mask is not there for its rays) and per-mesh
//! intersection filters (a function that sees each candidate hit on its mesh and accepts or
//! rejects it: alpha-tested leaves, the triangle a ray starts on, every hit along a ray).
//!
//! The traversals take the hooks as a type: [`NoHooks`] compiles to exactly the kernel call it
//! replaces (nothing tested per triangle or per hit), so a scene and call that use neither pay
//! nothing; [`Active`] hides masked meshes' triangles before their test and runs each hit the
//! kernel would take through the mesh's filter, lane by lane, before taking it.

use crate::kernels::{Context, HitLanes, Lanes, NO_HIT, Primitive, RayLanes};
use crate::ray::{Candidate, INVALID_ID};
use std::sync::Arc;

/// An intersection filter: `true` takes the candidate hit (for occlusion: the ray is blocked),
/// `false` goes on as if the triangle were not there. Called on the tracing thread, possibly
/// from several threads at once, and possibly more than once for one triangle and ray (a
/// triangle in several cells of the kd-tree); it may trace the scene but not change it.
pub type Filter = Arc<dyn Fn(&Candidate) -> bool + Send + Sync>;

/// The masks and filters of a scene's meshes, by mesh id; a mesh past the end of either list has
/// the default (every mask bit, no filter).
#[derive(Clone)]
pub struct MeshHooks {
    masks: Vec<u32>,
    filters: Vec<Option<Filter>>,
    /// No mesh has a filter or a mask other than all bits: the one flag a trace call reads.
    plain: bool,
}

impl std::fmt::Debug for MeshHooks {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MeshHooks")
            .field("masks", &self.masks)
            .field(
                "filters",
                &self.filters.iter().map(Option::is_some).collect::<Vec<_>>(),
            )
            .finish()
    }
}

impl Default for MeshHooks {
    fn default() -> Self {
        MeshHooks {
            masks: Vec::new(),
            filters: Vec::new(),
            plain: true,
        }
    }
}

impl MeshHooks {
    /// The mask of mesh `geom_id`.
    pub fn mask(&self, geom_id: u32) -> u32 {
        self.masks.get(geom_id as usize).copied().unwrap_or(!0)
    }

    /// Whether mesh `geom_id`'s mask hides it from rays with mask `ray_mask` (no shared bit).
    #[inline(always)]
    pub fn hides(&self, geom_id: u32, ray_mask: u32) -> bool {
        self.mask(geom_id) & ray_mask == 0
    }

    /// The filter of mesh `geom_id`.
    pub fn filter(&self, geom_id: u32) -> Option<&Filter> {
        self.filters.get(geom_id as usize).and_then(Option::as_ref)
    }

    /// Sets mesh `geom_id`'s mask; the caller has checked the id. Only allocation can fail.
    pub fn set_mask(&mut self, geom_id: u32, mask: u32) -> crate::Result<()> {
        grow(&mut self.masks, geom_id, !0)?;
        self.masks[geom_id as usize] = mask;
        self.update();
        Ok(())
    }

    /// Sets (or with `None` removes) mesh `geom_id`'s filter; the caller has checked the id.
    pub fn set_filter(&mut self, geom_id: u32, filter: Option<Filter>) -> crate::Result<()> {
        grow(&mut self.filters, geom_id, None)?;
        self.filters[geom_id as usize] = filter;
        self.update();
        Ok(())
    }

    fn update(&mut self) {
        self.plain =
            self.masks.iter().all(|&m| m == !0) && self.filters.iter().all(Option::is_none);
    }

    /// The hooks a call with ray mask `ray_mask` (an occlusion call or not) needs: `None` when no mesh has a filter and
    /// no mesh is hidden from the rays (the traversal then runs without hooks).
    #[inline(always)]
    pub fn for_call(&self, ray_mask: u32, occlusion: bool) -> Option<Active<'_>> {
        self.for_instance(ray_mask, occlusion, INVALID_ID)
    }

    /// [`MeshHooks::for_call`] for rays traced in instance `inst_id` of this scene (what the
    /// filters are told; [`INVALID_ID`]: the scene traced itself).
    #[inline(always)]
    pub fn for_instance(&self, ray_mask: u32, occlusion: bool, inst_id: u32) -> Option<Active<'_>> {
        if self.plain && ray_mask != 0 {
            return None;
        }
        Some(Active {
            meshes: self,
            ray_mask,
            base: 0,
            occlusion,
            inst_id,
        })
    }
}

/// `v` long enough for index `i`, new entries `fill`; an allocation failure is an error.
fn grow<T: Clone>(v: &mut Vec<T>, i: u32, fill: T) -> crate::Result<()> {
    let n = i as usize + 1;
    if v.len() < n {
        v.try_reserve(n - v.len())
            .map_err(|_| crate::Error::out_of_memory("the mesh masks and filters"))?;
        v.resize(n, fill);
    }
    Ok(())
}

/// What a traversal asks of the hooks (see the module comment).
pub trait Hooks: Copy {
    /// Whether there is anything to ask: `false` removes every call below at compile time.
    const ACTIVE: bool;
    /// Whether mesh `geom_id` is hidden from the call's rays.
    fn hidden(&self, geom_id: u32) -> bool;
    /// The filter of mesh `geom_id`, if any.
    fn filter(&self, geom_id: u32) -> Option<&Filter>;
    /// The call's index of the ray in lane `lane` of the block being traced.
    fn ray_index(&self, lane: u32) -> u64;
    /// The same hooks for a block of rays that starts at the call's ray `base + lane 0`.
    fn based(self, base: usize) -> Self;
    /// Whether the call is an occlusion query (what the filter is told).
    fn occlusion(&self) -> bool;
    /// The instance the rays are traced in ([`INVALID_ID`]: the traced scene itself).
    fn inst_id(&self) -> u32;
}

/// No masks, no filters.
#[derive(Clone, Copy, Debug, Default)]
pub struct NoHooks;

impl Hooks for NoHooks {
    const ACTIVE: bool = false;
    #[inline(always)]
    fn hidden(&self, _: u32) -> bool {
        false
    }
    #[inline(always)]
    fn filter(&self, _: u32) -> Option<&Filter> {
        None
    }
    #[inline(always)]
    fn ray_index(&self, lane: u32) -> u64 {
        lane as u64
    }
    #[inline(always)]
    fn based(self, _: usize) -> Self {
        self
    }
    #[inline(always)]
    fn occlusion(&self) -> bool {
        false
    }
    #[inline(always)]
    fn inst_id(&self) -> u32 {
        INVALID_ID
    }
}

/// A scene's masks and filters, for a call with one ray mask.
#[derive(Clone, Copy, Debug)]
pub struct Active<'a> {
    meshes: &'a MeshHooks,
    ray_mask: u32,
    base: u64,
    occlusion: bool,
    inst_id: u32,
}

impl Hooks for Active<'_> {
    const ACTIVE: bool = true;
    #[inline(always)]
    fn hidden(&self, geom_id: u32) -> bool {
        self.meshes.hides(geom_id, self.ray_mask)
    }
    #[inline(always)]
    fn filter(&self, geom_id: u32) -> Option<&Filter> {
        self.meshes.filter(geom_id)
    }
    #[inline(always)]
    fn ray_index(&self, lane: u32) -> u64 {
        self.base + lane as u64
    }
    #[inline(always)]
    fn based(self, base: usize) -> Self {
        Active {
            base: self.base + base as u64,
            ..self
        }
    }
    #[inline(always)]
    fn occlusion(&self) -> bool {
        self.occlusion
    }
    #[inline(always)]
    fn inst_id(&self) -> u32 {
        self.inst_id
    }
}

/// The kernel test of record `tri` (index `id`) against the lanes `active` of `ray`, as
/// [`Primitive::intersect`], with the hooks asked before a hit is taken: nothing is tested when
/// the record's mesh is hidden, and each lane that would take the hit (closer than its running
/// hit; with `ANY`, the occlusion form, within its interval) is offered to the mesh's filter, its ray numbered
/// `lane0 + lane` in the block. Returns the lanes that took it. The hit a filter sees and the
/// one the ray takes are the kernel's, bit for bit, as without hooks. Lanes the kernel leaves
/// pending (near an edge) are added to `hit.pending`; with `EXACT` it decides them
/// ([`Primitive::intersect`]), for the caller's second pass over them.
///
/// # Safety
/// `L`'s instruction set must be available (see [`Lanes`]).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub unsafe fn test<P: Primitive, L: Lanes, H: Hooks, const ANY: bool, const EXACT: bool>(
    tri: &P,
    id: u32,
    ray: &RayLanes<L>,
    pre: &P::RayPre<L>,
    hit: &mut HitLanes<L>,
    active: L::Mask,
    cx: &Context<'_>,
    hooks: &H,
    lane0: u32,
) -> L::Mask {
    // SAFETY: kernel and lane calls under the caller's ISA contract.
    unsafe {
        if !H::ACTIVE {
            return tri.intersect::<L, ANY, EXACT>(id, ray, pre, hit, active, cx);
        }
        if hooks.hidden(tri.geom_id()) {
            return L::mask_from_bits(0);
        }
        // The closest-hit form of the test, on a copy: it reports the candidate's t, u and v,
        // which the occlusion form does not compute. Against no running triangle (NO_HIT), a
        // hit at t <= the running t passes, as in the occlusion form.
        let mut cand = *hit;
        if ANY {
            cand.id = L::ids_splat(NO_HIT);
        }
        let m = tri.intersect::<L, false, EXACT>(id, ray, pre, &mut cand, active, cx);
        hit.pending = cand.pending;
        let bits = L::mask_bits(m);
        if bits == 0 {
            return m;
        }
        let kept = match hooks.filter(tri.geom_id()) {
            None => bits,
            Some(f) => {
                let lanes = Spilled {
                    org: [spill(ray.org[0]), spill(ray.org[1]), spill(ray.org[2])],
                    dir: [spill(ray.dir[0]), spill(ray.dir[1]), spill(ray.dir[2])],
                    t: spill(cand.t),
                    u: spill(cand.u),
                    v: spill(cand.v),
                };
                let ids = RecordIds {
                    prim_id: tri.prim_id(),
                    geom_id: tri.geom_id(),
                };
                offer(f, bits, &lanes, ids, hooks, lane0)
            }
        };
        let k = L::mask_from_bits(kept);
        if !ANY {
            hit.t = L::select(k, cand.t, hit.t);
            hit.u = L::select(k, cand.u, hit.u);
            hit.v = L::select(k, cand.v, hit.v);
            hit.id = L::ids_select(k, cand.id, hit.id);
        }
        k
    }
}

/// The values of up to 16 lanes, spilled for the filter calls.
struct Spilled {
    org: [[f32; 16]; 3],
    dir: [[f32; 16]; 3],
    t: [f32; 16],
    u: [f32; 16],
    v: [f32; 16],
}

/// Which triangle a candidate is on.
#[derive(Clone, Copy)]
struct RecordIds {
    prim_id: u32,
    geom_id: u32,
}

/// The lanes of `x`, in the first `L::WIDTH` of 16 values. A function, not a closure: a closure
/// not inlined would be compiled without the kernel's instruction set.
///
/// # Safety
/// `L`'s instruction set must be available.
#[inline(always)]
unsafe fn spill<L: Lanes>(x: L) -> [f32; 16] {
    let mut a = [0.0f32; 16];
    // SAFETY: `L::WIDTH <= 16` floats into a 16-float array, under the caller's ISA contract.
    unsafe { x.store(a.as_mut_ptr()) };
    a
}

/// The lanes of `bits` whose candidate hit the filter `f` accepts. Out of line: it runs once per
/// candidate hit, not per test, and holds no lane type (it is compiled without the kernel's
/// instruction set).
#[inline(never)]
fn offer<H: Hooks>(
    f: &Filter,
    mut bits: u32,
    lanes: &Spilled,
    ids: RecordIds,
    hooks: &H,
    lane0: u32,
) -> u32 {
    let mut kept = 0;
    while bits != 0 {
        let k = bits.trailing_zeros() as usize;
        bits &= bits - 1;
        let (u, v) = crate::kernels::primitive::onto_triangle(lanes.u[k], lanes.v[k]);
        let c = Candidate {
            org: lanes.org.map(|a| a[k]),
            t: lanes.t[k],
            dir: lanes.dir.map(|a| a[k]),
            u,
            v,
            prim_id: ids.prim_id,
            geom_id: ids.geom_id,
            ray_index: hooks.ray_index(lane0 + k as u32),
            occlusion: hooks.occlusion() as u32,
            inst_id: hooks.inst_id(),
        };
        if f(&c) {
            kept |= 1 << k;
        }
    }
    kept
}
