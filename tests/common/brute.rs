//! The brute-force reference of the traversal tests: every triangle of a scene tested with the
//! scene's own kernel, ties to the lower record index, so that a traversal must match it bit for
//! bit.
#![allow(dead_code)]

use kdray::geometry::{ProjAccel, TriAccel, TriEdges, TriVerts};
use kdray::kernels::{Context, HitLanes, NO_HIT, Primitive, RayLanes};
use kdray::{Hit, Intersector, Mesh, Ray, Scene};

/// What the kernels read beside a record: the meshes, and a box around all their vertices.
fn context(meshes: &[Mesh]) -> Context<'_> {
    let corners: Vec<glam::Vec3> = meshes
        .iter()
        .flat_map(|m| (0..m.vertex_count()).map(|i| glam::Vec3::from(m.vertex(i))))
        .collect();
    Context {
        meshes,
        bounds: kdray::geometry::Aabb::from_points(&corners),
        axis_aligned_path: true,
    }
}

/// Closest hit by testing every triangle with `P`'s kernel, in `order` (the scene's tie order,
/// [`Scene::tie_order`]).
pub fn brute_force_with<P: Primitive>(meshes: &[Mesh], order: &[(u32, u32)], ray: &Ray) -> Hit {
    if !ray.is_valid() {
        return Hit::MISS;
    }
    let lanes = RayLanes {
        org: ray.org,
        dir: ray.dir,
        tnear: ray.tnear,
    };
    let mut hit = HitLanes::<f32> {
        t: ray.tfar,
        u: 0.0,
        v: 0.0,
        id: NO_HIT,
        pending: false,
    };
    let cx = context(meshes);
    // SAFETY: the scalar lanes need no particular CPU.
    let pre = unsafe { P::prepare(&lanes, true, &cx) };
    let mut recs = Vec::new();
    for &(g, i) in order {
        let rec = P::new(meshes[g as usize].triangle(i as usize), i, g)
            .expect("the scene's order lists valid triangles only");
        let k = recs.len() as u32;
        // SAFETY: the scalar lanes need no particular CPU.
        unsafe { rec.intersect::<f32, false, true>(k, &lanes, &pre, &mut hit, true, &cx) };
        recs.push(rec);
    }
    if hit.id == NO_HIT {
        return Hit::MISS;
    }
    let r = &recs[hit.id as usize];
    let (u, v) = kdray::kernels::primitive::onto_triangle(hit.u, hit.v);
    Hit {
        t: hit.t,
        u,
        v,
        ng: r.normal(),
        prim_id: r.prim_id(),
        geom_id: r.geom_id(),
        inst_id: kdray::INVALID_ID,
    }
}

pub fn brute_force(scene: &Scene, ray: &Ray) -> Hit {
    brute_force_in(scene, &scene.tie_order().unwrap(), ray)
}

/// [`brute_force`] with the scene's tie order given (for callers that trace many rays).
pub fn brute_force_in(scene: &Scene, order: &[(u32, u32)], ray: &Ray) -> Hit {
    let m = scene.meshes();
    match scene.info().unwrap().intersector {
        Intersector::TriaccelPluecker => brute_force_with::<TriAccel>(m, order, ray),
        Intersector::Watertight => brute_force_with::<TriVerts>(m, order, ray),
        Intersector::MollerTrumbore => brute_force_with::<TriEdges>(m, order, ray),
        Intersector::TriaccelProjection => brute_force_with::<ProjAccel>(m, order, ray),
    }
}

pub fn key(h: &Hit) -> (u32, u32, u32, u32, u32) {
    if !h.is_hit() {
        return (u32::MAX, u32::MAX, 0, 0, 0);
    }
    (
        h.geom_id,
        h.prim_id,
        h.t.to_bits(),
        h.u.to_bits(),
        h.v.to_bits(),
    )
}

/// A hit the kernel reports on one triangle, tested alone against the ray's whole interval: what
/// a traversal offers an intersection filter (when it is closer than the ray's running hit).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KernelCandidate {
    /// Index in the scene's tie order: ties go to the lower.
    pub record: usize,
    pub geom_id: u32,
    pub prim_id: u32,
    pub t: f32,
    pub u: f32,
    pub v: f32,
}

fn candidates_with<P: Primitive>(
    meshes: &[Mesh],
    order: &[(u32, u32)],
    ray: &Ray,
) -> Vec<KernelCandidate> {
    if !ray.is_valid() {
        return Vec::new();
    }
    let lanes = RayLanes {
        org: ray.org,
        dir: ray.dir,
        tnear: ray.tnear,
    };
    let cx = context(meshes);
    // SAFETY: the scalar lanes need no particular CPU.
    let pre = unsafe { P::prepare(&lanes, true, &cx) };
    let mut out = Vec::new();
    for (k, &(g, i)) in order.iter().enumerate() {
        let rec = P::new(meshes[g as usize].triangle(i as usize), i, g)
            .expect("the scene's order lists valid triangles only");
        let mut hit = HitLanes::<f32> {
            t: ray.tfar,
            u: 0.0,
            v: 0.0,
            id: NO_HIT,
            pending: false,
        };
        // SAFETY: the scalar lanes need no particular CPU.
        if unsafe { rec.intersect::<f32, false, true>(k as u32, &lanes, &pre, &mut hit, true, &cx) }
        {
            let (u, v) = kdray::kernels::primitive::onto_triangle(hit.u, hit.v);
            out.push(KernelCandidate {
                record: k,
                geom_id: g,
                prim_id: i,
                t: hit.t,
                u,
                v,
            });
        }
    }
    out
}

/// Every hit the scene's kernel reports on `ray`, one per triangle, in tie order.
pub fn candidates_in(scene: &Scene, order: &[(u32, u32)], ray: &Ray) -> Vec<KernelCandidate> {
    let m = scene.meshes();
    match scene.info().unwrap().intersector {
        Intersector::TriaccelPluecker => candidates_with::<TriAccel>(m, order, ray),
        Intersector::Watertight => candidates_with::<TriVerts>(m, order, ray),
        Intersector::MollerTrumbore => candidates_with::<TriEdges>(m, order, ray),
        Intersector::TriaccelProjection => candidates_with::<ProjAccel>(m, order, ray),
    }
}

/// The closest of `cands` that `keep` keeps (ties to the lower record), as [`key`] makes of a
/// hit.
pub fn closest_key(
    cands: &[KernelCandidate],
    keep: impl Fn(&KernelCandidate) -> bool,
) -> (u32, u32, u32, u32, u32) {
    cands
        .iter()
        .filter(|c| keep(c))
        .min_by(|a, b| a.t.total_cmp(&b.t).then(a.record.cmp(&b.record)))
        .map_or((u32::MAX, u32::MAX, 0, 0, 0), |c| {
            (
                c.geom_id,
                c.prim_id,
                c.t.to_bits(),
                c.u.to_bits(),
                c.v.to_bits(),
            )
        })
}
