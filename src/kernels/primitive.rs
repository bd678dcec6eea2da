//! What every intersector shares: the lanes of rays and hits a kernel works on, the
//! [`Primitive`] trait (a per-triangle record and its hit test), and the distance test and hit
//! record every test ends with. The traversals are generic over [`Primitive`] as well as over
//! [`Lanes`], so each intersector exists in every width and every path from one kernel.

use super::{Blocks, Lanes};
use crate::geometry::{Aabb, Mesh};
use glam::Vec3;
use std::mem::MaybeUninit;

/// "No triangle yet" in a [`HitLanes::id`]; triangle indices stay below it, so the signed integer
/// compares of every ISA order them correctly.
pub const NO_HIT: u32 = i32::MAX as u32;

/// The rays of one kernel call, `WIDTH` lanes in SoA form.
#[derive(Clone, Copy, Debug)]
pub struct RayLanes<L> {
    pub org: [L; 3],
    pub dir: [L; 3],
    pub tnear: L,
}

/// The running closest hit of each lane; `t` starts at the ray's `tfar`, `id` at [`NO_HIT`].
#[derive(Clone, Copy)]
pub struct HitLanes<L: Lanes> {
    pub t: L,
    /// Barycentric weight of the triangle's second vertex (`v1`).
    pub u: L,
    /// Barycentric weight of the third vertex (`v2`).
    pub v: L,
    /// Index of the triangle in the scene's record array.
    pub id: L::Ids,
    /// Lanes that a test left undecided, within the rounding bound of an edge (module
    /// [`super::edge`]): the caller tests them again, with [`Primitive::intersect`]'s `EXACT`,
    /// against every triangle it has just tested, and clears this. Deciding them out of the
    /// test keeps the call of the exact decision out of the walks' innermost loops, where its
    /// mere presence made the packet walk a quarter slower.
    pub pending: L::Mask,
}

/// What a hit test reads beside its record and the rays: the scene's meshes (the corners of a
/// triangle, for the decision near an edge, [`super::edge`]) and the test's switches.
#[derive(Clone, Copy, Debug)]
pub struct Context<'a> {
    /// The scene's meshes by id, as its records were built from them.
    pub meshes: &'a [Mesh],
    /// A box holding every corner of the triangles (the bounds of the per-ray error bounds).
    pub bounds: Aabb,
    /// The cheaper path for axis-aligned triangles, in the tests that have one
    /// (`BuildOptions::axis_aligned_path`).
    pub axis_aligned_path: bool,
}

impl Context<'_> {
    /// The corners of triangle `prim_id` of mesh `geom_id`.
    #[inline]
    pub fn corners(&self, geom_id: u32, prim_id: u32) -> [Vec3; 3] {
        self.meshes[geom_id as usize].triangle(prim_id as usize)
    }
}

/// A triangle precomputed for one intersector, and that intersector's hit test.
///
/// Each record stores only what its test reads, plus the user's ids. Records are built once per
/// scene ([`Primitive::new`]); the test runs over any [`Lanes`] width.
///
/// # Safety
/// The record is `f32`s and `u32`s (4-byte words of which any bits are a value) without padding:
/// the scene stores it a word at a time, in blocks ([`super::Blocks`]).
pub unsafe trait Primitive: Copy + Send + Sync + std::fmt::Debug + 'static {
    /// What the test precomputes per ray, once for all the triangles the ray meets (the
    /// watertight test's shear); `()` for the others.
    type RayPre<L: Lanes>: Copy;

    /// The record of triangle `p`, or `None` for a triangle this test cannot hit (zero area or
    /// non-finite in single precision, or degenerate for the test's own precomputation).
    fn new(p: [Vec3; 3], prim_id: u32, geom_id: u32) -> Option<Self>;
    fn prim_id(&self) -> u32;
    fn geom_id(&self) -> u32;
    /// Geometric normal, in the direction of `cross(v1 - v0, v2 - v0)`; length unspecified.
    fn normal(&self) -> [f32; 3];
    /// The triangle lies in a plane `x`, `y` or `z` = const.
    fn is_axis_aligned(&self) -> bool;

    /// The precomputation for the rays of `ray`; only the `active` lanes will be tested.
    ///
    /// # Safety
    /// `L`'s instruction set must be available (see [`Lanes`]).
    unsafe fn prepare<L: Lanes>(
        ray: &RayLanes<L>,
        active: L::Mask,
        cx: &Context<'_>,
    ) -> Self::RayPre<L>;

    /// Tests this triangle (index `id`) against the `active` lanes and records closer hits in
    /// `hit`; returns the lanes that hit it within `[tnear, hit.t]`. Ties go to the lower index,
    /// so the reported triangle does not depend on the order a traversal visits triangles in.
    /// With `ANY` (occlusion) nothing is recorded: only the returned lanes matter.
    ///
    /// # Safety
    /// `L`'s instruction set must be available (see [`Lanes`]).
    /// Lanes within the rounding bound of an edge: with `EXACT`, decided from the triangle's
    /// corners ([`super::edge::settle`]); without, added to `hit.pending` (and not returned), for
    /// the caller to test again with `EXACT`. Both give the same hits, bit for bit.
    unsafe fn intersect<L: Lanes, const ANY: bool, const EXACT: bool>(
        &self,
        id: u32,
        ray: &RayLanes<L>,
        pre: &Self::RayPre<L>,
        hit: &mut HitLanes<L>,
        active: L::Mask,
        cx: &Context<'_>,
    ) -> L::Mask;

    /// This record as the filling of a leaf's last block ([`Primitive::LEAF_BLOCK`] above one):
    /// a record that [`Primitive::intersect_lanes`] never reports, whatever the ray, so that the
    /// test takes the block whole. A test whose blocks hold one record has no filling.
    fn filler(self) -> Self {
        self
    }

    /// Records the single-ray walk's test takes at once ([`Primitive::intersect_lanes`]): the
    /// wide build sizes its leaves by it and starts each at a block of that many, and the
    /// records are stored in blocks of it ([`Blocks`]). One for a test without that form.
    const LEAF_BLOCK: usize = 1;

    /// One ray against records `first..first + count` of `tris` (one to `B::WIDTH` of them; `first`
    /// a multiple of `B::WIDTH` within one block, [`Blocks::lanes`], whose records after the
    /// `count` are [`Primitive::filler`]s where the test takes a block whole), with the arithmetic of
    /// [`Primitive::intersect`] for each: the closest hit among them (with `ANY`, the first in
    /// record order) folded into the ray's running `hit`, and `hit.pending` set where one was left
    /// near an edge (the caller then tests the records again with `EXACT`, which decides such
    /// lanes from the corners; with `ANY`, only if none hit). Returns whether one of them hit. A
    /// test with [`Primitive::LEAF_BLOCK`] above one tests them at once, a record per lane of `B`;
    /// this default tests them one after another.
    ///
    /// # Safety
    /// `B`'s instruction set must be available (see [`Lanes`]), and records `first..first +
    /// count` must be held, `1 <= count <= B::WIDTH`, `first` as above.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn intersect_lanes<B: Lanes, const ANY: bool, const EXACT: bool>(
        tris: &Blocks<Self>,
        first: usize,
        count: usize,
        ray: &RayLanes<f32>,
        pre: &Self::RayPre<f32>,
        hit: &mut HitLanes<f32>,
        cx: &Context<'_>,
    ) -> bool {
        let mut any = false;
        for r in first..first + count {
            // SAFETY: the scalar lanes need no particular CPU.
            any |= unsafe {
                tris.get(r)
                    .intersect::<f32, false, EXACT>(r as u32, ray, pre, hit, true, cx)
            };
            if ANY && any {
                break;
            }
        }
        any
    }
}

/// The hit boxes' margin around a triangle, in units of its size. The tests decide edges by
/// the signs of their exact edge terms (module [`super::edge`]), so a reported hit lies in its
/// triangle up to the rounding of its `t`, which the walks' interval slack covers; the margin is
/// a conservative allowance beyond that, which the structures' placement was tuned with.
pub const HIT_BOX_MARGIN: f32 = 1e-5;

/// How far outside the box `b` of a triangle a hit test may report a hit on it, with room to
/// spare: [`HIT_BOX_MARGIN`] of its size twice over, and four ulps of its coordinates for the
/// rounding of the test and of the box tests of the traversals.
pub fn hit_margin(b: &Aabb) -> f32 {
    let size = b.extent().max_element();
    let magnitude = b.min.abs().max(b.max.abs()).max_element();
    2.0 * HIT_BOX_MARGIN * size + 4.0 * f32::EPSILON * magnitude
}

/// The box within which every hit a test may report on triangle `p` lies: its bounding box
/// grown by [`hit_margin`]. The acceleration structures place each triangle by it (the kd-tree
/// references a triangle in every cell its hit box, clipped, overlaps; the wide BVH's leaves
/// are bounded by it), so that their walks find every hit the kernel reports.
pub fn hit_box(p: &[Vec3; 3]) -> Aabb {
    let tri = Aabb::from_points(p);
    tri.grown(hit_margin(&tri))
}

/// The end of every test: of the lanes `m` that passed the aperture test, those whose `t` lies in
/// `[tnear, hit.t]` (ties to the lower record index) hit; without `ANY` their `t`, `u`, `v`
/// and `id` are recorded. Returns the lanes that hit.
///
/// `HIT_IN_MEMORY` is for a test that keeps too many values live for the running hit to stay in
/// registers (the watertight one): the old `t`, `u`, `v` are then read from memory, and a blend
/// of a value with a load from the same place, stored back there, is what LLVM 22 turns into a
/// masked store (`vmaskmovps`), which AMD's Zen 1-3 run as microcode (the watertight AVX2 kernel
/// took 2.5 times as long). A volatile read of the old values keeps the blend a blend. Tests
/// whose hit stays in registers pass `false`: a volatile read would force it into memory.
///
/// # Safety
/// `L`'s instruction set must be available (see [`Lanes`]).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub unsafe fn accept<L: Lanes, const ANY: bool, const HIT_IN_MEMORY: bool>(
    m: L::Mask,
    t: L,
    u: L,
    v: L,
    id: u32,
    ray: &RayLanes<L>,
    hit: &mut HitLanes<L>,
) -> L::Mask {
    // SAFETY: under the caller's ISA contract.
    unsafe { accept_ids::<L, ANY, HIT_IN_MEMORY>(m, t, u, v, L::ids_splat(id), ray, hit) }
}

/// [`accept`] with a record index per lane (`ids`).
///
/// # Safety
/// `L`'s instruction set must be available (see [`Lanes`]).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub unsafe fn accept_ids<L: Lanes, const ANY: bool, const HIT_IN_MEMORY: bool>(
    m: L::Mask,
    t: L,
    u: L,
    v: L,
    ids: L::Ids,
    ray: &RayLanes<L>,
    hit: &mut HitLanes<L>,
) -> L::Mask {
    // SAFETY: lane operations under the caller's ISA contract; the volatile reads are of the
    // fields of a live `&mut`, aligned for their type.
    unsafe {
        if ANY {
            // A lane leaves the packet at its first hit, so any hit at t <= hit.t blocks (the
            // full test accepts it against the initial NO_HIT): the tie-break is moot.
            return L::mask_and(m, L::mask_and(ray.tnear.le(t), t.le(hit.t)));
        }
        let closer = L::mask_or(
            t.lt(hit.t),
            L::mask_and(t.eq(hit.t), L::ids_lt(ids, hit.id)),
        );
        let m = L::mask_and(m, L::mask_and(ray.tnear.le(t), closer));
        hit.t = L::select(m, t, old::<L, HIT_IN_MEMORY>(&hit.t));
        hit.u = L::select(m, u, old::<L, HIT_IN_MEMORY>(&hit.u));
        hit.v = L::select(m, v, old::<L, HIT_IN_MEMORY>(&hit.v));
        hit.id = L::ids_select(m, ids, hit.id);
        m
    }
}

/// The hits `m` of one ray against a record per lane (`lanes`, each started from the ray's
/// running hit), folded into that running `hit`: the closest, ties to the lower record index
/// (the lower lane: lanes hold records in order), as testing the records one after another
/// keeps it; with `ANY`, the lowest lane, which such a loop would have stopped at. Marks `hit`
/// pending where a lane is. Returns whether any lane hit.
///
/// # Safety
/// `B`'s instruction set must be available (see [`Lanes`]).
#[inline(always)]
pub unsafe fn fold_lanes<B: Lanes, const ANY: bool>(
    m: B::Mask,
    lanes: &HitLanes<B>,
    hit: &mut HitLanes<f32>,
) -> bool {
    // SAFETY: lane operations under the caller's ISA contract; stores of `B::WIDTH <= 16`
    // values into arrays of 16, of which only lanes below `B::WIDTH` (set bits of a mask) are
    // read.
    unsafe {
        if B::any(lanes.pending) {
            hit.pending = true;
        }
        let mut bits = B::mask_bits(m);
        if bits == 0 {
            return false;
        }
        // Not zeroed: only the first `B::WIDTH` values are written, and read.
        let mut t = MaybeUninit::<[f32; 16]>::uninit();
        let mut u = MaybeUninit::<[f32; 16]>::uninit();
        let mut v = MaybeUninit::<[f32; 16]>::uninit();
        let mut id = MaybeUninit::<[u32; 16]>::uninit();
        lanes.t.store(t.as_mut_ptr().cast());
        lanes.u.store(u.as_mut_ptr().cast());
        lanes.v.store(v.as_mut_ptr().cast());
        B::ids_store(lanes.id, id.as_mut_ptr().cast());
        let lane = |x: &MaybeUninit<[f32; 16]>, k: usize| *x.as_ptr().cast::<f32>().add(k);
        let mut best = bits.trailing_zeros() as usize;
        if !ANY {
            bits &= bits - 1;
            while bits != 0 {
                let k = bits.trailing_zeros() as usize;
                bits &= bits - 1;
                if lane(&t, k) < lane(&t, best) {
                    best = k;
                }
            }
        }
        hit.t = lane(&t, best);
        hit.u = lane(&u, best);
        hit.v = lane(&v, best);
        hit.id = *id.as_ptr().cast::<u32>().add(best);
        true
    }
}

/// The running hit's old value, read volatile for [`accept`]'s `HIT_IN_MEMORY`. A function, not a
/// closure: a closure not inlined would be compiled without the kernel's instruction set.
///
/// # Safety
/// `x` is a live reference (always, here); for `L`'s contract see [`Lanes`].
#[inline(always)]
unsafe fn old<L: Copy, const VOLATILE: bool>(x: &L) -> L {
    // SAFETY: a read through a reference, aligned and valid.
    if VOLATILE {
        unsafe { std::ptr::read_volatile(x) }
    } else {
        *x
    }
}

/// The barycentrics a hit reports: the kernel's `(u, v)` moved onto the triangle where rounding
/// left them a little outside, so that `u >= 0`, `v >= 0` and `u + v <= 1`
/// (up to an ulp). Applied once per reported hit, in every path alike.
#[inline]
pub fn onto_triangle(u: f32, v: f32) -> (f32, f32) {
    let (u, v) = (u.max(0.0), v.max(0.0));
    let s = u + v;
    if s > 1.0 { (u / s, v / s) } else { (u, v) }
}

/// Whether the triangle `p` lies in a plane `x`, `y` or `z` = const (two components of its
/// normal exactly zero, computed exactly enough in double precision).
pub fn corners_axis_aligned(p: &[Vec3; 3]) -> bool {
    let d = |v: Vec3| v.as_dvec3();
    let n = (d(p[1]) - d(p[0])).cross(d(p[2]) - d(p[0]));
    (n.x == 0.0) as u8 + (n.y == 0.0) as u8 + (n.z == 0.0) as u8 >= 2
}
