//! Hostile geometry (issue 16): inputs on which an unbounded SAH kd-tree build grows with the
//! square of the triangle count (fans, slivers crossing near one point, coincident triangles,
//! huge triangles over tiny ones). The build's reference budget bounds them: references and bytes
//! per triangle stay under fixed ceilings (asserted from `SceneInfo`; no time limits), and every
//! path traces what the kernel over all triangles traces, and what the f64 reference sees.
//!
//! Before the budget, a 2,000-triangle polygon fan took 416 references per triangle (2,363 bytes)
//! and a 19,998-triangle one 3,468 (378 MB).

mod common;
use common::brute::{brute_force_in, key};
use common::*;
use kdray::kdtree::DEFAULT_REFERENCE_BUDGET;
use kdray::reference::{all_hits, plane_hit};
use kdray::{
    BuildOptions, BuildQuality, Hit, HitPacket16, Mesh, Ray, RayPacket16, Scene, StructureSet,
};

/// One convex `n`-gon in the plane z = 0, triangulated as an OBJ loader does: a fan from its
/// first vertex, `n - 2` slivers sharing that vertex and crossing the whole disc.
pub fn polygon_fan(n: u32) -> Mesh {
    let v: Vec<[f32; 3]> = (0..n)
        .map(|i| {
            let a = std::f32::consts::TAU * i as f32 / n as f32;
            [a.cos(), a.sin(), 0.0]
        })
        .collect();
    let idx: Vec<[u32; 3]> = (1..n - 1).map(|i| [0, i, i + 1]).collect();
    Mesh::new(&v, &idx).unwrap()
}

/// A disc of `n` wedges around a centre vertex (a cone cap flattened).
pub fn disc_fan(n: u32) -> Mesh {
    let mut v = vec![[0.0f32; 3]];
    v.extend((0..n).map(|i| {
        let a = std::f32::consts::TAU * i as f32 / n as f32;
        [a.cos(), a.sin(), 0.0]
    }));
    let idx: Vec<[u32; 3]> = (0..n).map(|i| [0, 1 + i, 1 + (i + 1) % n]).collect();
    Mesh::new(&v, &idx).unwrap()
}

/// `n` long thin triangles in random directions, all passing within 1e-3 of the origin.
pub fn needles(n: usize, rng: &mut Rng) -> Mesh {
    let tris: Vec<[[f32; 3]; 3]> = (0..n)
        .map(|_| {
            let c = [0; 3].map(|_| rng.range(-1e-3, 1e-3));
            let d = rng.unit_vector();
            let w = rng.unit_vector();
            let at = |s: f32, k: f32| [0, 1, 2].map(|a| c[a] + s * d[a] + k * w[a]);
            [at(-1.0, 0.0), at(1.0, 0.0), at(1.0, 0.01)]
        })
        .collect();
    triangle_list(&tris)
}

/// `n` copies of one triangle.
pub fn coincident(n: usize) -> Mesh {
    triangle_list(&vec![
        [[0.1, 0.2, 0.3], [1.0, 0.1, 0.2], [0.3, 0.9, 0.5]];
        n
    ])
}

/// `huge` large triangles crossing a cloud of `tiny` small ones.
pub fn huge_over_tiny(huge: usize, tiny: usize, rng: &mut Rng) -> Vec<Mesh> {
    let big: Vec<[[f32; 3]; 3]> = (0..huge)
        .map(|_| {
            let z = rng.range(-0.9, 0.9);
            [
                [-50.0, -50.0, z - 0.1],
                [60.0, -40.0, z + 0.1],
                [-40.0, 60.0, z],
            ]
        })
        .collect();
    vec![soup(tiny, 0.01, rng), triangle_list(&big)]
}

/// Bytes of the whole scene per triangle at most (`SceneInfo::bytes_total`; the meshes here are
/// separate triangles or fans: 48 bytes of record and 24 to 48 of mesh copy per triangle), with
/// the kd-tree alone and with the wide BVH (beside it, the default, its nodes cost 1-12 more;
/// measured at most 153, on the needles).
const MAX_BYTES_PER_TRIANGLE: f64 = 150.0;
const MAX_BYTES_PER_TRIANGLE_WIDE: f64 = 160.0;

/// The smallest barycentric of the ray's line through `tri` (negative outside), and its t.
fn margin(ray: &Ray, tri: [glam::Vec3; 3]) -> Option<(f64, f64)> {
    let (t, u, v) = plane_hit(ray.org, ray.dir, tri.map(|p| p.to_array()))?;
    Some((u.min(v).min(1.0 - u - v), t))
}

/// Against the f64 reference: a hit lies on its triangle (within 1e-3 in barycentrics) at the
/// reference's t, and no triangle the ray clearly crosses (margin over 1e-3) is nearer; a miss
/// crosses no triangle clearly. Returns whether the ray hit.
fn check_reference(scene: &Scene, ray: &Ray) -> bool {
    const CLEAR: f64 = 1e-3;
    let meshes = scene.meshes();
    let hit = scene.intersect1(ray, 0).unwrap();
    let refs = all_hits(meshes, ray.org, ray.dir, ray.tnear, ray.tfar);
    let tri = |g: u32, p: u32| meshes[g as usize].triangle(p as usize);
    let clear: Vec<_> = refs
        .iter()
        .filter(|r| margin(ray, tri(r.geom_id, r.prim_id)).unwrap().0 > CLEAR)
        .collect();
    if !hit.is_hit() {
        assert!(clear.is_empty(), "missed {:?} for {ray:?}", clear[0]);
        return false;
    }
    let (m, t) = margin(ray, tri(hit.geom_id, hit.prim_id)).expect("hit a parallel triangle");
    let tol = 1e-4 * t.abs().max(1e-2);
    assert!(
        m > -CLEAR,
        "hit {hit:?} outside its triangle ({m}) for {ray:?}"
    );
    assert!(
        (hit.t as f64 - t).abs() <= tol,
        "hit {hit:?}, reference t {t}"
    );
    if let Some(c) = clear.first() {
        assert!(c.t >= t - tol, "hit {hit:?} behind {c:?} for {ray:?}");
    }
    true
}

/// Random rays through the scene's box (some axis-parallel, a third aimed at a triangle's
/// centroid, some at `focus`, where the triangles meet).
fn rays(meshes: &[Mesh], focus: [f32; 3], n: usize, rng: &mut Rng) -> Vec<Ray> {
    let tris = valid_triangles(meshes);
    let (mut lo, mut hi) = (glam::Vec3::INFINITY, glam::Vec3::NEG_INFINITY);
    for t in &tris {
        for p in t {
            (lo, hi) = (lo.min(*p), hi.max(*p));
        }
    }
    let c = 0.5 * (lo + hi);
    let ext = (hi - lo).max_element();
    (0..n)
        .map(|i| {
            let o = c + glam::Vec3::from(rng.unit_vector()) * ext * rng.range(0.6, 1.5);
            let target = match i % 4 {
                0 => {
                    let t = tris[rng.next_u64() as usize % tris.len()];
                    (t[0] + t[1] + t[2]) / 3.0
                }
                1 => glam::Vec3::from(focus) + glam::Vec3::from(rng.unit_vector()) * 0.01 * ext,
                _ => c + glam::Vec3::from(rng.unit_vector()) * 0.5 * ext,
            };
            let mut d = (target - o).to_array();
            if i % 7 == 0 {
                // Axis-parallel, through the target.
                let a = i % 3;
                d = [0.0; 3];
                d[a] = if target[a] > o[a] { 1.0 } else { -1.0 };
                let mut org = target.to_array();
                org[a] = o[a];
                return Ray::new(org, d);
            }
            Ray::new(o.to_array(), d)
        })
        .collect()
}

/// Builds `meshes` with both builds, asserts the ceilings, and checks `n_rays` rays in every
/// path.
fn run(name: &str, meshes: Vec<Mesh>, focus: [f32; 3], n_rays: usize, seed: u64) {
    let mut rng = Rng::new(seed);
    let rays = rays(&meshes, focus, n_rays, &mut rng);
    let mut scene = Scene::new();
    for m in meshes {
        scene.add_mesh(m).unwrap();
    }
    for quality in [BuildQuality::High, BuildQuality::Fast] {
        for structures in [
            StructureSet::KD_TREE,
            StructureSet::BOTH,
            StructureSet::WIDE_BVH,
        ] {
            let opts = BuildOptions {
                quality,
                structures,
                ..Default::default()
            };
            scene.build(&opts).unwrap();
            let with = format!("{structures:?}");
            check_scene(
                &format!("{name}, {}, {with}", quality.name()),
                &scene,
                &rays,
            );
        }
    }
}

fn check_scene(name: &str, scene: &Scene, rays: &[Ray]) {
    let info = scene.info().unwrap();
    let n = (info.triangles - info.invalid_triangles) as f64;
    let refs = info.references as f64 / n;
    let bytes = info.bytes_total as f64 / info.triangles as f64;
    eprintln!(
        "{name}: {} triangles, {refs:.2} references and {:.2} nodes per triangle, {bytes:.0} bytes \
         per triangle, depth {}, SAH cost {:.1}",
        info.triangles,
        info.nodes as f64 / n,
        info.max_depth,
        info.sah_cost
    );
    assert!(
        refs <= DEFAULT_REFERENCE_BUDGET as f64,
        "{name}: {refs} references per triangle"
    );
    let most = if info.structures.wide_bvh {
        MAX_BYTES_PER_TRIANGLE_WIDE
    } else {
        MAX_BYTES_PER_TRIANGLE
    };
    assert!(bytes <= most, "{name}: {bytes} bytes per triangle");

    let order = scene.tie_order().unwrap();
    let mut hits = 0;
    for chunk in rays.chunks(16) {
        let (packet, valid) = RayPacket16::from_rays(chunk);
        let mut ph = HitPacket16::default();
        scene.intersect16(&valid, &packet, &mut ph, 0).unwrap();
        let mut occ = [false; 16];
        scene.occluded16(&valid, &packet, &mut occ, 0).unwrap();
        let mut sh = vec![Hit::MISS; chunk.len()];
        scene.intersect_stream(chunk, &mut sh, 0).unwrap();
        for (i, r) in chunk.iter().enumerate() {
            let want = brute_force_in(scene, &order, r);
            let single = scene.intersect1(r, 0).unwrap();
            assert_eq!(key(&single), key(&want), "{name}: single {r:?}");
            assert_eq!(key(&ph.get(i)), key(&want), "{name}: packet lane {i} {r:?}");
            assert_eq!(key(&sh[i]), key(&want), "{name}: stream {r:?}");
            assert_eq!(occ[i], want.is_hit(), "{name}: occluded16 {r:?}");
            assert_eq!(
                scene.occluded1(r, 0).unwrap(),
                want.is_hit(),
                "{name}: occluded1"
            );
            hits += check_reference(scene, r) as usize;
        }
    }
    // The rays are aimed: most must find something, or the test tests little.
    assert!(
        hits * 3 > rays.len(),
        "{name}: only {hits} of {} rays hit",
        rays.len()
    );
}

#[test]
fn polygon_fan_from_one_obj_face() {
    // The case: one 20,000-gon, 19,998 triangles sharing its first vertex.
    run(
        "polygon fan",
        vec![polygon_fan(20_000)],
        [1.0, 0.0, 0.0],
        400,
        1,
    );
}

#[test]
fn disc_fan_around_a_centre_vertex() {
    run("disc fan", vec![disc_fan(20_000)], [0.0; 3], 400, 2);
}

#[test]
fn needles_crossing_near_one_point() {
    let mut rng = Rng::new(3);
    run("needles", vec![needles(20_000, &mut rng)], [0.0; 3], 400, 3);
}

#[test]
fn coincident_triangles() {
    // Nothing separates them: one leaf, and ties resolved as the brute force resolves them.
    run(
        "coincident",
        vec![coincident(5_000)],
        [0.4, 0.4, 0.33],
        200,
        4,
    );
}

#[test]
fn huge_triangles_over_tiny_ones() {
    let mut rng = Rng::new(5);
    run(
        "huge over tiny",
        huge_over_tiny(500, 20_000, &mut rng),
        [0.0; 3],
        400,
        5,
    );
}

#[test]
fn several_fans_meeting_at_one_point() {
    // Fans in the three axis planes and a tilted one, sharing the hub: a vertex of a CAD
    // model where many faces meet.
    let tilt = |m: &Mesh, k: usize| {
        let v: Vec<[f32; 3]> = m
            .vertices()
            .unwrap()
            .iter()
            .map(|p| match k {
                0 => *p,
                1 => [p[0], 0.0, p[1]],
                2 => [0.0, p[0], p[1]],
                _ => [p[0], 0.5 * p[1], 0.8 * p[1] + 0.1 * p[0]],
            })
            .collect();
        Mesh::new(&v, m.triangles().unwrap()).unwrap()
    };
    let fan = disc_fan(5_000);
    let meshes = (0..4).map(|k| tilt(&fan, k)).collect();
    run("four fans", meshes, [0.0; 3], 400, 6);
}

#[test]
fn without_the_budget_the_fan_grows() {
    // What the budget prevents, on a size the unbounded build still does quickly.
    for quality in [BuildQuality::High, BuildQuality::Fast] {
        let mut per_tri = Vec::new();
        for budget in [0, DEFAULT_REFERENCE_BUDGET] {
            let mut s = Scene::new();
            s.add_mesh(polygon_fan(1_000)).unwrap();
            let mut o = BuildOptions {
                quality,
                ..Default::default()
            };
            o.kd.reference_budget = budget;
            s.build(&o).unwrap();
            let i = s.info().unwrap();
            assert_eq!(i.quality, quality);
            per_tri.push(i.references as f64 / i.triangles as f64);
        }
        assert!(per_tri[0] > 4.0 * per_tri[1], "{quality:?}: {per_tri:?}");
    }
}
