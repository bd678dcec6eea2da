//! The kd-tree walk never loses a hit the kernel reports: for every ray, the single-ray, packet and
//! stream traversals return exactly (bit for bit) what testing every triangle of the scene with the
//! same kernel returns. Rays aimed at shared edges and vertices of axis-aligned grids (where the SAH
//! puts its split planes), grazing and axis-parallel rays: the cases where a traversal that trusts
//! rounded split distances skips the cell holding the closest hit.
//!
//! A miss here that the brute force also misses is the kernel's own non-watertightness (measured in
//! the accuracy lab), not the traversal's. The rays start off the surfaces: a ray starting on one
//! may get a rounding hit at t = 0 from a triangle in a cell its interval never reaches, which no
//! path tests (tests/packet.rs has that case).

mod common;
use common::brute::{brute_force, key};
use common::*;
use kdray::{
    BuildOptions, BuildQuality, Hit, HitPacket16, Intersector, Mesh, Ray, RayPacket16, Scene,
};

/// Both builds: every test runs on HIGH's and on FAST's trees.
const QUALITIES: [BuildQuality; 2] = [BuildQuality::High, BuildQuality::Fast];

fn build_k(meshes: Vec<Mesh>, intersector: Intersector, quality: BuildQuality) -> Scene {
    let mut s = Scene::new();
    for m in meshes {
        s.add_mesh(m).unwrap();
    }
    let o = BuildOptions {
        intersector,
        quality,
        ..BuildOptions::default()
    };
    s.build(&o).unwrap();
    s
}

fn check_all(scene: &Scene, rays: &[Ray]) -> usize {
    let mut hits = 0;
    for chunk in rays.chunks(16) {
        let (packet, valid) = RayPacket16::from_rays(chunk);
        let mut ph = HitPacket16::default();
        scene.intersect16(&valid, &packet, &mut ph, 0).unwrap();
        let mut sh = vec![Hit::MISS; chunk.len()];
        scene.intersect_stream(chunk, &mut sh, 0).unwrap();
        for (i, r) in chunk.iter().enumerate() {
            let want = brute_force(scene, r);
            let single = scene.intersect1(r, 0).unwrap();
            assert_eq!(
                key(&single),
                key(&want),
                "single ray {r:?}: {single:?}, kernel over all triangles: {want:?}"
            );
            assert_eq!(key(&ph.get(i)), key(&want), "packet lane {i} {r:?}");
            assert_eq!(key(&sh[i]), key(&want), "stream {r:?}");
            assert_eq!(
                scene.occluded1(r, 0).unwrap(),
                want.is_hit(),
                "occluded1 {r:?}"
            );
            hits += want.is_hit() as usize;
        }
    }
    hits
}

/// A room of tessellated axis-aligned walls and floor with a sphere in it: the default scene's kind.
fn room() -> Vec<Mesh> {
    vec![
        grid(12, 1, -1.0, 4.0),
        grid(12, 0, -2.0, 4.0),
        grid(12, 2, -2.0, 4.0),
        uv_sphere(16, [0.0, 0.0, 0.0], 0.8),
    ]
}

#[test]
fn rays_at_shared_edges_and_vertices_lose_nothing_in_the_tree() {
    let mut rng = Rng::new(21);
    let step = 4.0 / 12.0;
    let mut rays = Vec::new();
    for k in 0..1600 {
        // A point on the floor grid (y = -1): a vertex, an edge point or a diagonal point.
        let i = (k % 13) as f32;
        let j = ((k / 13) % 13) as f32;
        let (a, b) = match k % 3 {
            0 => (i, j),
            1 => (i + rng.f32(), j),
            _ => (i + 0.5, j + 0.5),
        };
        let target = [-2.0 + a * step, -1.0, -2.0 + b * step];
        let org = [
            rng.range(-1.5, 1.5),
            rng.range(0.5, 1.8),
            rng.range(-1.5, 1.5),
        ];
        let mut d = [target[0] - org[0], target[1] - org[1], target[2] - org[2]];
        if k % 7 == 0 {
            // Straight down: zero x and z components, origin on a grid line.
            let o = [target[0], 1.5, target[2]];
            d = [0.0, -1.0, 0.0];
            rays.push(Ray::new(o, d));
            continue;
        }
        if k % 11 == 0 {
            // Grazing: nearly parallel to the floor.
            d[1] = -1e-3 * (d[0].abs() + d[2].abs());
        }
        rays.push(Ray::new(org, d));
    }
    for q in QUALITIES {
        for k in Intersector::ALL {
            let hits = check_all(&build_k(room(), k, q), &rays);
            assert!(
                hits > rays.len() / 2,
                "{k:?}: only {hits} of {} rays hit",
                rays.len()
            );
        }
    }
    // A ray through a floor vertex where three split planes of the FAST tree meet: a cell pushed
    // later started a few ulps after one pushed before it, and the single-ray walk, taking the
    // first cell beyond its hit as the end, lost the tie of lower index in the other.
    let ray = Ray::new(
        [-0.016000986, 1.4209292, 0.7522645],
        [-1.6506656, -2.4209292, -0.418931],
    );
    for q in QUALITIES {
        check_all(&build_k(room(), Intersector::TriaccelPluecker, q), &[ray]);
    }
}

#[test]
fn random_and_axis_parallel_rays_lose_nothing_in_the_tree() {
    let mut rng = Rng::new(22);
    let meshes = vec![soup(1500, 0.25, &mut rng), grid(8, 2, 0.0, 2.0)];
    let mut rays = Vec::new();
    for k in 0..1600 {
        let mut o = [0; 3].map(|_| rng.range(-1.5, 1.5));
        let mut d = rng.unit_vector();
        if k % 3 == 0 {
            d = [0.0; 3];
            d[k % 3] = if k % 2 == 0 { 1.0 } else { -1.0 };
            o[(k + 1) % 3] = (o[(k + 1) % 3] * 4.0).round() / 4.0;
        }
        rays.push(Ray::new(o, d));
    }
    for q in QUALITIES {
        for k in Intersector::ALL {
            check_all(&build_k(meshes.clone(), k, q), &rays);
        }
    }
}

/// The real model, rays aimed exactly at its vertices and edge midpoints from outside.
#[test]
fn bunny_vertices_and_edges_lose_nothing_in_the_tree() {
    let Some(path) = scene_file("bunny.obj") else {
        return;
    };
    let mut scene = Scene::new();
    scene.add_obj(&path).unwrap();
    scene.build(&BuildOptions::default()).unwrap();
    let m = &scene.meshes()[0];
    let (lo, hi) = bounds(m);
    let eye = [0.5 * (lo[0] + hi[0]), hi[1] + 0.1, hi[2] + 0.3];
    let mut rays = Vec::new();
    for (k, t) in m
        .triangles()
        .unwrap()
        .iter()
        .step_by(97)
        .take(240)
        .enumerate()
    {
        let (a, b) = (
            m.vertices().unwrap()[t[0] as usize],
            m.vertices().unwrap()[t[1] as usize],
        );
        let target = if k % 2 == 0 {
            a
        } else {
            [0, 1, 2].map(|i| 0.5 * (a[i] + b[i]))
        };
        let d = [0, 1, 2].map(|i| target[i] - eye[i]);
        rays.push(Ray::new(eye, d));
    }
    for q in QUALITIES {
        for k in Intersector::ALL {
            let o = BuildOptions {
                intersector: k,
                quality: q,
                ..BuildOptions::default()
            };
            scene.build(&o).unwrap();
            check_all(&scene, &rays);
        }
    }
}
