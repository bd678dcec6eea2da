//! Single-ray hits against the brute-force double-precision reference.

mod common;
use common::*;
use kdray::reference::{all_hits, plane_hit};
use kdray::{Mesh, Ray, Scene};

/// [`check`], except where the closest reference hit is at a vertex or an edge (barycentric
/// margin under 1e-5) and the scene's hit, at the same t, is on another triangle sharing that
/// point, which the kernel's edge tolerance accepts and the f64 reference misses by rounding.
/// Which of the triangles meeting there wins the tie depends on the build's walk order (a FAST
/// tree has another one than a HIGH tree).
fn check_allowing_vertex_ties(scene: &Scene, meshes: &[Mesh], ray: &Ray) {
    let hit = scene.intersect1(ray, 0).unwrap();
    let refs = all_hits(meshes, ray.org, ray.dir, ray.tnear, ray.tfar);
    if let Some(r0) = refs.first()
        && hit.is_hit()
        && !refs
            .iter()
            .any(|r| (r.geom_id, r.prim_id) == (hit.geom_id, hit.prim_id))
    {
        let tri = meshes[hit.geom_id as usize].triangle(hit.prim_id as usize);
        let (t, u, v) = plane_hit(ray.org, ray.dir, tri.map(|p| p.to_array())).unwrap();
        let m = u.min(v).min(1.0 - u - v);
        let r0m = r0.u.min(r0.v).min(1.0 - r0.u - r0.v);
        let tol = 1e-5 * r0.t.abs().max(1e-3);
        if r0m < 1e-5 && m > -1e-5 && (t - r0.t).abs() <= tol && (hit.t as f64 - r0.t).abs() <= tol
        {
            return;
        }
    }
    check(scene, meshes, ray);
}

#[test]
fn random_soup_matches_reference() {
    let mut rng = Rng::new(1);
    let scene = build(vec![soup(2000, 0.3, &mut rng), soup(500, 0.1, &mut rng)]);
    for _ in 0..3000 {
        let org = [
            rng.range(-2.0, 2.0),
            rng.range(-2.0, 2.0),
            rng.range(-2.0, 2.0),
        ];
        let ray = Ray::new(org, rng.unit_vector());
        check(&scene, scene.meshes(), &ray);
    }
}

#[test]
fn spheres_and_axis_aligned_grids_match_reference() {
    let mut rng = Rng::new(2);
    let scene = build(vec![
        uv_sphere(24, [0.0, 0.0, 0.0], 1.0),
        grid(16, 0, -2.0, 5.0),
        grid(16, 1, 2.0, 5.0),
        grid(16, 2, -2.0, 5.0),
    ]);
    for i in 0..3000 {
        let org = if i % 2 == 0 {
            [
                rng.range(-0.5, 0.5),
                rng.range(-0.5, 0.5),
                rng.range(-0.5, 0.5),
            ]
        } else {
            [rng.range(-6.0, 6.0), rng.range(-6.0, 6.0), 6.0]
        };
        let mut dir = rng.unit_vector();
        if i % 7 == 0 {
            // Axis-parallel rays: zero direction components.
            dir = [0.0, 0.0, 0.0];
            dir[i % 3] = if i % 2 == 0 { 1.0 } else { -1.0 };
        }
        check(&scene, scene.meshes(), &Ray::new(org, dir));
    }
}

/// Rays lying in split planes: axis-parallel, their origin on a grid line (where the SAH puts
/// planes). Such a ray sees both children over the same interval; a traversal that stops at its
/// first hit as if the stack were front to back loses the closer hit in the other child.
#[test]
fn rays_in_split_planes_match_reference() {
    let mut rng = Rng::new(3);
    let scene = build(vec![
        uv_sphere(24, [0.0, 0.0, 0.0], 1.0),
        grid(16, 0, -2.0, 5.0),
        grid(16, 1, 2.0, 5.0),
        grid(16, 2, -2.0, 5.0),
    ]);
    // The regression case first: x = 0 is a grid line and a split plane, dir.x = -0.
    let ray = Ray {
        org: [0.0, -0.79551935, -2.402494],
        tnear: 0.0,
        dir: [-0.0, -0.0, 1.0],
        tfar: f32::INFINITY,
    };
    check(&scene, scene.meshes(), &ray);
    assert_eq!(scene.intersect1(&ray, 0).unwrap().geom_id, 3);
    for k in 0..600 {
        let axis = k % 3;
        let mut o = [0; 3].map(|_| rng.range(-2.5, 2.5));
        o[(axis + 1) % 3] = -2.5 + 0.3125 * (k % 17) as f32;
        if k % 2 == 0 {
            o[(axis + 2) % 3] = 0.0;
        }
        let zero = if k % 4 < 2 { 0.0 } else { -0.0 };
        let mut d = [zero; 3];
        d[axis] = if k % 5 < 2 { 1.0 } else { -1.0 };
        check_allowing_vertex_ties(&scene, scene.meshes(), &Ray::new(o, d));
    }
}
