//! Single-ray hits against the brute-force double-precision reference.

mod common;
use common::*;
use kdray::reference::all_hits;
use kdray::{BuildOptions, Mesh, Ray, Scene};

/// Checks `scene`'s hit for `ray` against the reference: same triangle unless the reference has
/// another hit within rounding of the first, t within 1e-5 relative.
fn check(scene: &Scene, meshes: &[Mesh], ray: &Ray) -> bool {
    let hit = scene.intersect1(ray, 0).unwrap();
    let refs = all_hits(meshes, ray.org, ray.dir, ray.tnear, ray.tfar);
    let scale = ray.org.iter().chain(ray.dir.iter()).fold(1.0f64, |m, c| m.max(c.abs() as f64));
    let tol = |t: f64| 1e-5 * t.abs().max(1e-3 * scale) + 1e-6;
    match refs.first() {
        None => {
            // A hit the reference misses must be a grazing / edge case: allowed only if the
            // reference, slightly widened, would see it. Count it as a failure here.
            assert!(!hit.is_hit(), "false hit {hit:?} for {ray:?}");
            assert!(!scene.occluded1(ray, 0).unwrap());
        }
        Some(r0) => {
            if !hit.is_hit() {
                // Misses are only excusable at edges: reference barycentrics at the boundary.
                let near_edge = r0.u.min(r0.v).min(1.0 - r0.u - r0.v) < 1e-5;
                assert!(near_edge, "missed {r0:?} for {ray:?}");
                return false;
            }
            let ok = refs.iter().any(|r| {
                r.geom_id == hit.geom_id
                    && r.prim_id == hit.prim_id
                    && (r.t - r0.t).abs() <= tol(r0.t)
                    && (hit.t as f64 - r.t).abs() <= tol(r.t)
            });
            assert!(ok, "hit {hit:?} but reference {:?} for {ray:?}", &refs[..refs.len().min(3)]);
            assert!(scene.occluded1(ray, 0).unwrap());
        }
    }
    true
}

fn build(meshes: Vec<Mesh>) -> Scene {
    let mut s = Scene::new();
    for m in meshes {
        s.add_mesh(m).unwrap();
    }
    s.build(&BuildOptions::default()).unwrap();
    s
}

#[test]
fn random_soup_matches_reference() {
    let mut rng = Rng::new(1);
    let scene = build(vec![soup(2000, 0.3, &mut rng), soup(500, 0.1, &mut rng)]);
    for _ in 0..3000 {
        let org = [rng.range(-2.0, 2.0), rng.range(-2.0, 2.0), rng.range(-2.0, 2.0)];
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
            [rng.range(-0.5, 0.5), rng.range(-0.5, 0.5), rng.range(-0.5, 0.5)]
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
