//! Single-ray hits against the brute-force double-precision reference, for every intersector.
//! The misses excused near edges are counted and bounded per test and intersector.

mod common;
use common::*;
use kdray::{Intersector, Mesh, Ray};

/// Rays per 1000 whose miss may be excused near an edge (see `Tally`), in `Intersector::ALL`
/// order (TRIACCEL_PLUECKER, WATERTIGHT, MOLLER_TRUMBORE, TRIACCEL_PROJECTION). Measured at
/// 6f28c2b, the same on every ISA: none in the soup and the sphere-and-grids rays, for every
/// intersector; the ceilings leave 3 of their 3000 rays.
const SOUP_EXCUSED: [f64; 4] = [1.0; 4];
const SPHERE_GRID_EXCUSED: [f64; 4] = [1.0; 4];
/// Axis-parallel rays along grid lines run exactly through shared edges. Measured: no intersector
/// misses any of the 601 (the default missed 94 before its edge tolerance): ceiling 1 of 601.
/// Some report the neighbour across the edge at the same t, which both pass with the tolerant
/// test and the reference misses by a rounding; ties go to the lower record index, so which one
/// wins depends on the record order the build picks. Every walk finds both (each triangle is
/// referenced wherever its hit box reaches): on the exact build the default 41, MOLLER_TRUMBORE
/// 47, WATERTIGHT none; on the binned build 21 and 32. Ceiling for those: 60 of 601.
const SPLIT_PLANE_MISSES: f64 = 2.0;
const SPLIT_PLANE_TIES: f64 = 100.0;

#[test]
fn random_soup_matches_reference() {
    for (k, bound) in Intersector::ALL.into_iter().zip(SOUP_EXCUSED) {
        let mut rng = Rng::new(1);
        let scene = build_for(vec![soup(2000, 0.3, &mut rng), soup(500, 0.1, &mut rng)], k);
        let mut tally = Tally::default();
        for _ in 0..3000 {
            let org = [
                rng.range(-2.0, 2.0),
                rng.range(-2.0, 2.0),
                rng.range(-2.0, 2.0),
            ];
            let ray = Ray::new(org, rng.unit_vector());
            tally.check(&scene, scene.meshes(), &ray);
        }
        tally.assert_excused_at_most(&format!("soup {k:?}"), bound);
    }
}

#[test]
fn spheres_and_axis_aligned_grids_match_reference() {
    for (k, bound) in Intersector::ALL.into_iter().zip(SPHERE_GRID_EXCUSED) {
        spheres_and_grids(k, bound);
    }
}

fn sphere_and_grids() -> Vec<Mesh> {
    vec![
        uv_sphere(24, [0.0, 0.0, 0.0], 1.0),
        grid(16, 0, -2.0, 5.0),
        grid(16, 1, 2.0, 5.0),
        grid(16, 2, -2.0, 5.0),
    ]
}

fn spheres_and_grids(k: Intersector, bound: f64) {
    let mut rng = Rng::new(2);
    let scene = build_for(sphere_and_grids(), k);
    let mut tally = Tally::default();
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
        tally.check(&scene, scene.meshes(), &Ray::new(org, dir));
    }
    tally.assert_excused_at_most(&format!("sphere and grids {k:?}"), bound);
}

/// Rays lying in split planes: axis-parallel, their origin on a grid line (where the SAH puts
/// planes). Such a ray sees both children over the same interval; a traversal that stops at its
/// first hit as if the stack were front to back loses the closer hit in the other child.
#[test]
fn rays_in_split_planes_match_reference() {
    for k in Intersector::ALL {
        rays_in_split_planes(k);
    }
}

fn rays_in_split_planes(k: Intersector) {
    let mut rng = Rng::new(3);
    let scene = build_for(sphere_and_grids(), k);
    let mut tally = Tally::default();
    // The regression case first: x = 0 is a grid line and a split plane, dir.x = -0.
    let ray = Ray {
        org: [0.0, -0.79551935, -2.402494],
        tnear: 0.0,
        dir: [-0.0, -0.0, 1.0],
        tfar: f32::INFINITY,
    };
    tally.check(&scene, scene.meshes(), &ray);
    assert_eq!(scene.intersect1(&ray, 0).unwrap().geom_id, 3);
    for j in 0..600 {
        let axis = j % 3;
        let mut o = [0; 3].map(|_| rng.range(-2.5, 2.5));
        o[(axis + 1) % 3] = -2.5 + 0.3125 * (j % 17) as f32;
        if j % 2 == 0 {
            o[(axis + 2) % 3] = 0.0;
        }
        let zero = if j % 4 < 2 { 0.0 } else { -0.0 };
        let mut d = [zero; 3];
        d[axis] = if j % 5 < 2 { 1.0 } else { -1.0 };
        tally.check(&scene, scene.meshes(), &Ray::new(o, d));
    }
    tally.assert_edges_at_most(
        &format!("rays in split planes {k:?}"),
        SPLIT_PLANE_MISSES,
        SPLIT_PLANE_TIES,
    );
}

/// Thin but valid triangles, slivers with the apex near the long edge and needles with a short
/// base, valid in f64 and in f32, with widths down to 1e-4 of their length: every intersector
/// hits them where the reference hits them well inside (barycentrics at least 0.1, so at least
/// 1e-5 of the length, 80 f32 ulps, from an edge), on the same triangle. The reference decides
/// validity in f64 on its own (`reference::is_valid`), so a valid triangle the scene wrongly
/// drops shows here as a miss.
#[test]
fn thin_valid_triangles_are_hit_where_the_reference_hits_well_inside() {
    use glam::Vec3;
    use kdray::reference;
    let mut rng = Rng::new(4);
    let tris: Vec<[[f32; 3]; 3]> = (0..400)
        .map(|i| {
            let a = Vec3::from([0; 3].map(|_| rng.range(-1.0, 1.0)));
            let axis = Vec3::from(rng.unit_vector());
            let len = rng.range(0.2, 1.0);
            let b = a + len * axis;
            let perp = axis.cross(Vec3::from(rng.unit_vector())).normalize();
            // Width 1e-2 to 1e-4 of the length, log-uniform.
            let w = len * 10f32.powf(-rng.range(2.0, 4.0));
            let c = if i % 2 == 0 {
                a + rng.range(0.2, 0.8) * (b - a) + w * perp
            } else {
                a + w * perp
            };
            [a, b, c].map(|x| x.to_array())
        })
        .collect();
    for t in &tris {
        let v = t.map(Vec3::from);
        assert!(kdray::geometry::mesh::is_valid_triangle(&v), "{t:?}");
        assert!(reference::is_valid(*t), "{t:?}");
    }
    let meshes = vec![triangle_list(&tris)];
    let scenes = Intersector::ALL.map(|k| build_for(meshes.clone(), k));
    let mut compared = 0;
    let mut worst = [0f64; 4];
    for n in 0..4000 {
        let p = tris[n % tris.len()].map(Vec3::from);
        let (u, v) = (rng.range(0.15, 0.7), rng.range(0.15, 0.7));
        let (u, v) = if u + v > 0.85 {
            (0.85 - v, 0.85 - u)
        } else {
            (u, v)
        };
        let target = p[0] + u * (p[1] - p[0]) + v * (p[2] - p[0]);
        let org = target + 2.0 * Vec3::from(rng.unit_vector());
        let ray = Ray::new(org.to_array(), (target - org).to_array());
        let Some(want) = reference::closest_hit(&meshes, ray.org, ray.dir, ray.tnear, ray.tfar)
        else {
            continue;
        };
        let q = meshes[0].triangle(want.prim_id as usize);
        let normal = (q[1] - q[0]).cross(q[2] - q[0]).normalize();
        let cos = normal.dot(Vec3::from(ray.dir).normalize()).abs();
        // Well inside, and not grazing.
        if want.u.min(want.v).min(1.0 - want.u - want.v) < 0.1 || cos < 0.2 {
            continue;
        }
        compared += 1;
        for (k, s) in Intersector::ALL.iter().zip(&scenes) {
            let h = s.intersect1(&ray, 0).unwrap();
            assert!(
                h.is_hit() && h.prim_id == want.prim_id,
                "{k:?}: {h:?} but reference {want:?} on {:?} for {ray:?}",
                tris[want.prim_id as usize]
            );
            // The right triangle, at about its t: t's accuracy on slivers is stability.rs's
            // (measured worst here: 4.5e-7 for the default, 4.4e-5 WATERTIGHT, 1.0e-3
            // MOLLER_TRUMBORE, 3.5e-7 TRIACCEL_PROJECTION).
            let rel = (h.t as f64 - want.t).abs() / want.t;
            assert!(rel < 1e-2, "{k:?}: t {} but reference {want:?}", h.t);
            worst[*k as usize] = worst[*k as usize].max(rel);
        }
    }
    println!("{compared} rays well inside thin triangles; worst relative t error {worst:?}");
    assert!(compared > 1000, "only {compared} rays compared");
}
