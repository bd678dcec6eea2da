//! The cost of one kernel call, for the paper's Table 1 (`benches/paper.rs table1`): one 16-ray
//! packet against many hot triangles, through the same kernel the traversal inlines
//! ([`Primitive::intersect`], each intersector's), with the traversal's split of a packet into
//! register groups (SSE four 4-wide calls per triangle, AVX2 two, AVX-512 one; scalar sixteen),
//! and its per-ray precomputation ([`Primitive::prepare`]) once per packet, outside the timed
//! triangle loop's inner part as in a traversal. Not an API: it exists because only kernel code
//! may hold the `unsafe` of the lane types.
#![doc(hidden)]

use super::dispatch::{CpuFeatures, Isa, simd_isas};
use super::intersector::{Intersector, Records, records_for, with_records};
use super::{Blocks, Context, HitLanes, Lanes, NO_HIT, Primitive, RayLanes};
use crate::geometry::{Aabb, Mesh};
use crate::ray::RayPacket16;
use glam::Vec3;
use std::time::Instant;

/// Triangles precomputed into one intersector's records, and the mesh of their corners (what
/// the kernels read beside a record).
#[doc(hidden)]
pub struct CostTriangles(Records, [Mesh; 1]);

fn records<P: Primitive>(tris: &[[Vec3; 3]]) -> Option<Blocks<P>> {
    let recs: Vec<P> = tris
        .iter()
        .enumerate()
        .map(|(i, &p)| P::new(p, i as u32, 0))
        .collect::<Option<_>>()?;
    Blocks::from_records(&recs).ok()
}

impl CostTriangles {
    /// `None` if a triangle is degenerate for the intersector (the measurement must test every
    /// triangle it is given).
    pub fn new(intersector: Intersector, tris: &[[Vec3; 3]]) -> Option<CostTriangles> {
        let vertices: Vec<[f32; 3]> = tris.iter().flatten().map(|v| v.to_array()).collect();
        let indices: Vec<[u32; 3]> = (0..tris.len() as u32)
            .map(|i| [3 * i, 3 * i + 1, 3 * i + 2])
            .collect();
        let mesh = Mesh::new(&vertices, &indices).ok()?;
        Some(CostTriangles(
            records_for!(intersector, P => records::<P>(tris)?.into()),
            [mesh],
        ))
    }

    pub fn len(&self) -> usize {
        with_records!(&self.0, p => p.len())
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// How many of the triangles are axis-aligned (those TRIACCEL_PLUECKER's axis-aligned path
    /// takes; the other tests have no such path).
    pub fn axis_aligned(&self) -> usize {
        with_records!(&self.0, p => p.iter().filter(|t| t.is_axis_aligned()).count())
    }
}

/// One timed run: `passes` times every triangle against the packet.
#[doc(hidden)]
#[derive(Clone, Copy, Debug)]
pub struct CostRun {
    /// Packet-triangle tests (each = all register groups of the 16 rays).
    pub tests: u64,
    /// Lane hits reported by the kernel, summed (16 per test for an all-hit packet).
    pub lane_hits: u64,
    pub seconds: f64,
    /// Time-stamp-counter ticks (`rdtsc`); `None` off x86-64. On current CPUs the TSC runs at a
    /// constant nominal rate, not at the core's actual clock.
    pub tsc: Option<u64>,
}

fn tsc() -> Option<u64> {
    #[cfg(target_arch = "x86_64")]
    {
        // SAFETY: rdtsc exists on every x86-64 CPU and has no preconditions.
        Some(unsafe { std::arch::x86_64::_rdtsc() })
    }
    #[cfg(not(target_arch = "x86_64"))]
    None
}

/// Runs `passes` passes of the whole triangle slice against the packet `rays` (all 16 lanes
/// active; each pass starts from every lane's `tfar`), with closest-hit semantics. `None` if
/// this CPU lacks `isa`.
#[doc(hidden)]
pub fn run(
    isa: Isa,
    tris: &CostTriangles,
    rays: &RayPacket16,
    passes: u32,
    axis_aligned_path: bool,
) -> Option<CostRun> {
    let corners: Vec<Vec3> = tris.1[0]
        .vertices()
        .expect("the cost scene's mesh is a copy")
        .iter()
        .map(|&v| Vec3::from(v))
        .collect();
    let cx = Context {
        meshes: &tris.1,
        bounds: Aabb::from_points(&corners),
        axis_aligned_path,
    };
    with_records!(&tris.0, t => run_with(isa, t, rays, passes, &cx))
}

fn run_with<P: Primitive>(
    isa: Isa,
    t: &Blocks<P>,
    rays: &RayPacket16,
    passes: u32,
    cx: &Context<'_>,
) -> Option<CostRun> {
    if !CpuFeatures::detect().has(isa) {
        return None;
    }
    let start = Instant::now();
    let c0 = tsc();
    // SAFETY: the CPU has `isa`, checked above.
    let lane_hits = unsafe { passes_for(isa, t, rays, passes, cx) };
    let c1 = tsc();
    Some(CostRun {
        tests: passes as u64 * t.len() as u64,
        lane_hits,
        seconds: start.elapsed().as_secs_f64(),
        tsc: c0.zip(c1).map(|(a, b)| b.wrapping_sub(a)),
    })
}

/// # Safety
/// `L`'s instruction set must be available, and this inlined into code compiled with it.
#[inline(always)]
unsafe fn passes_of<P: Primitive, L: Lanes, const G: usize>(
    tris: &Blocks<P>,
    rays: &RayPacket16,
    passes: u32,
    cx: &Context<'_>,
) -> u64 {
    // SAFETY: lane operations under the caller's contract; every load reads `L::WIDTH` floats
    // at `g * WIDTH` of a 16-float array, `G * WIDTH == 16`.
    unsafe {
        let w = L::WIDTH;
        debug_assert_eq!(G * w, 16);
        let lanes: [RayLanes<L>; G] = std::array::from_fn(|g| {
            let at = |a: &[f32; 16]| L::load(a.as_ptr().add(g * w));
            RayLanes {
                org: [at(&rays.org_x), at(&rays.org_y), at(&rays.org_z)],
                dir: [at(&rays.dir_x), at(&rays.dir_y), at(&rays.dir_z)],
                tnear: at(&rays.tnear),
            }
        });
        let tfar: [L; G] = std::array::from_fn(|g| L::load(rays.tfar.as_ptr().add(g * w)));
        let all = L::mask_from_bits((1u32 << w) - 1);
        let mut lane_hits = 0u64;
        for _ in 0..passes {
            // Once per packet, as a traversal does.
            let pre: [P::RayPre<L>; G] = std::array::from_fn(|g| P::prepare(&lanes[g], all, cx));
            let mut hit: [HitLanes<L>; G] = std::array::from_fn(|g| HitLanes {
                t: tfar[g],
                u: L::splat(0.0),
                v: L::splat(0.0),
                id: L::ids_splat(NO_HIT),
                pending: L::mask_from_bits(0),
            });
            for (i, tri) in tris.iter().enumerate() {
                for g in 0..G {
                    let m = tri.intersect::<L, false, false>(
                        i as u32,
                        &lanes[g],
                        &pre[g],
                        &mut hit[g],
                        all,
                        cx,
                    );
                    lane_hits += L::mask_bits(m).count_ones() as u64;
                }
            }
            // The hits must look used, or the blends could be dropped.
            std::hint::black_box(&hit);
        }
        lane_hits
    }
}

/// The passes compiled for each SIMD instruction set (one module per row of [`simd_isas`]),
/// and [`passes_for`], which runs those of one.
macro_rules! cost_entries {
    ($([$isa:ident, $feature:literal, $lanes:ty, $groups:literal, $lanes8:ty])*) => {
        #[cfg(target_arch = "x86_64")]
        #[allow(non_snake_case)]
        mod x86 {
            $(pub mod $isa {
                use super::super::*;
                use std::arch::x86_64::*;

                /// # Safety
                #[doc = concat!("`", $feature, "` must be available.")]
                #[target_feature(enable = $feature)]
                pub unsafe fn passes<P: Primitive>(
                    tris: &Blocks<P>,
                    rays: &RayPacket16,
                    passes: u32,
                    cx: &Context<'_>,
                ) -> u64 {
                    // SAFETY: compiled with the feature, which the caller guarantees.
                    unsafe {
                        passes_of::<P, $lanes, $groups>(tris, rays, passes, cx)
                    }
                }
            })*
        }

        /// [`passes_of`] with `isa`'s lanes.
        ///
        /// # Safety
        /// The CPU has `isa`.
        unsafe fn passes_for<P: Primitive>(
            isa: Isa,
            tris: &Blocks<P>,
            rays: &RayPacket16,
            passes: u32,
            cx: &Context<'_>,
        ) -> u64 {
            // SAFETY: the caller's contract on `isa`; the scalar lanes need no instruction set.
            unsafe {
                match isa {
                    $(#[cfg(target_arch = "x86_64")]
                    Isa::$isa => x86::$isa::passes(tris, rays, passes, cx),)*
                    _ => passes_of::<P, f32, 16>(tris, rays, passes, cx),
                }
            }
        }
    };
}
simd_isas!(cost_entries);
