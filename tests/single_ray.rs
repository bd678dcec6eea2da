//! Single-ray hits against the brute-force double-precision reference.

mod common;
use common::*;
use kdray::Ray;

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
