//! The ray domain (`Ray::is_valid`, the `KdrRay` doc, docs/c-api.md section 5): rays just
//! inside it are traced, and single, packet and stream calls agree on them, with the kd-tree
//! alone and with the wide BVH; rays just outside it miss on every path.

mod common;
use common::*;
use kdray::{BuildOptions, Hit, HitPacket16, Intersector, Ray, RayPacket16, Scene, StructureSet};

const MAX: f32 = Ray::MAX_COMPONENT;
const MIN: f32 = Ray::MIN_DIRECTION;

fn up(x: f32) -> f32 {
    if x >= 0.0 {
        f32::from_bits(x.to_bits() + 1)
    } else {
        -up(-x)
    }
}

fn down(x: f32) -> f32 {
    if x > 0.0 {
        f32::from_bits(x.to_bits() - 1)
    } else {
        -down(-x)
    }
}

/// A sphere and a plane of axis-aligned triangles through it, built with `intersector`, with
/// with the structures `structures`.
fn scene(intersector: Intersector, structures: StructureSet) -> Scene {
    let mut s = Scene::new();
    s.add_mesh(uv_sphere(12, [0.0; 3], 1.0)).unwrap();
    s.add_mesh(grid(6, 2, 0.125, 3.0)).unwrap();
    s.build(&BuildOptions {
        intersector,
        structures,
        ..BuildOptions::default()
    })
    .unwrap();
    assert_eq!(s.info().unwrap().structures, structures);
    s
}

/// Every path's answer for `rays` (in chunks of 16), checked to agree with the single-ray
/// calls: the same triangle, and occlusion where there is a hit. Returns the single-ray hits.
fn every_path(s: &Scene, rays: &[Ray]) -> Vec<Hit> {
    let same = |a: &Hit, b: &Hit| a.geom_id == b.geom_id && a.prim_id == b.prim_id;
    let mut single = Vec::new();
    for r in rays {
        let h = s.intersect1(r, 0).unwrap();
        assert_eq!(s.occluded1(r, 0).unwrap(), h.is_hit(), "occluded1 on {r:?}");
        single.push(h);
    }
    for (c, chunk) in rays.chunks(16).enumerate() {
        let (p, valid) = RayPacket16::from_rays(chunk);
        let mut hits = HitPacket16::default();
        let mut occ = [false; 16];
        s.intersect16(&valid, &p, &mut hits, 0).unwrap();
        s.occluded16(&valid, &p, &mut occ, 0).unwrap();
        for (i, r) in chunk.iter().enumerate() {
            let h = &single[16 * c + i];
            assert!(
                same(&hits.get(i), h),
                "packet {:?}, single {h:?} on {r:?}",
                hits.get(i)
            );
            assert_eq!(occ[i], h.is_hit(), "occluded16 on {r:?}");
        }
    }
    let mut stream = vec![Hit::MISS; rays.len()];
    let mut socc = vec![false; rays.len()];
    s.intersect_stream(rays, &mut stream, 0).unwrap();
    s.occluded_stream(rays, &mut socc, 0).unwrap();
    for (i, r) in rays.iter().enumerate() {
        assert!(same(&stream[i], &single[i]), "stream on {r:?}");
        assert_eq!(socc[i], single[i].is_hit(), "occluded_stream on {r:?}");
    }
    single
}

/// Rays in the domain at its edges, aimed at the sphere (each hits it): origins at the bound
/// along each axis with directions at the bound or at the least length, and origins near the
/// scene with directions at either end of the range.
fn inside_rays(rng: &mut Rng) -> Vec<Ray> {
    let mut rays = Vec::new();
    for a in 0..3 {
        for sign in [1.0f32, -1.0] {
            for i in 0..8 {
                // A point on the sphere's cross-section through the centre.
                let mut target = [
                    rng.range(-0.5, 0.5),
                    rng.range(-0.5, 0.5),
                    rng.range(-0.5, 0.5),
                ];
                target[a] = 0.0;
                let mut org = target;
                org[a] = sign * if i % 2 == 0 { MAX } else { 3.0 };
                // Zero components of either sign: -0 picks the other row of planes in a walk.
                let mut dir = [if i % 4 < 2 { 0.0 } else { -0.0 }; 3];
                dir[a] = -sign * [MAX, MIN, 1.0, MAX][i / 2];
                // A subnormal component beside the largest one.
                if i >= 6 {
                    dir[(a + 1) % 3] = 1e-40;
                }
                rays.push(Ray::new(org, dir));
            }
        }
    }
    // Random directions from near the scene, at the largest and smallest lengths.
    for i in 0..64 {
        let d = rng.unit_vector();
        let target = [
            rng.range(-0.3, 0.3),
            rng.range(-0.3, 0.3),
            rng.range(-0.3, 0.3),
        ];
        let org = [0, 1, 2].map(|a| target[a] - 4.0 * d[a]);
        let m = d.iter().fold(0.0f32, |m, c| m.max(c.abs()));
        let scale = if i % 2 == 0 { MAX / m } else { MIN / m };
        // The largest component exactly at the bound: the scaled direction may round past it.
        let dir = d.map(|c| (c * scale).clamp(-MAX, MAX));
        let dir = if i % 2 == 0 {
            dir
        } else {
            dir.map(|c| c.abs().max(0.0).copysign(c))
        };
        let mut r = Ray::new(org, dir);
        if i % 2 == 1 && dir.iter().all(|c| c.abs() < MIN) {
            continue;
        }
        if i % 4 == 3 {
            // Cut the interval at the hit and back: tnear == tfar at the single ray's hit.
            r.tnear = -0.0;
        }
        rays.push(r);
    }
    rays
}

/// The same hit from scenes whose records are in different orders (the kd-tree alone numbers
/// them in its walk order, a scene with the wide BVH in the wide BVH's leaf order): the same
/// triangle, or a tie at the same `t`, which each scene gives to its lower record index. At the
/// domain's edges such ties are common: a ray from 2^63 away with a direction of length 2^63
/// reaches every triangle of a scene of size 1 at `t` = 1 exactly.
fn same_or_tie(a: &Hit, b: &Hit) -> bool {
    a.is_hit() == b.is_hit()
        && ((a.geom_id, a.prim_id) == (b.geom_id, b.prim_id) || a.t.to_bits() == b.t.to_bits())
}

#[test]
fn rays_at_the_edges_of_the_domain_are_traced_alike_on_every_path() {
    let mut rng = Rng::new(28);
    let rays = inside_rays(&mut rng);
    for r in &rays {
        assert!(r.is_valid(), "{r:?} should be in the domain");
    }
    for intersector in Intersector::ALL {
        let kd = scene(intersector, StructureSet::KD_TREE);
        let wide = scene(intersector, StructureSet::BOTH);
        let alone = scene(intersector, StructureSet::WIDE_BVH);
        let a = every_path(&kd, &rays);
        let b = every_path(&wide, &rays);
        let c = every_path(&alone, &rays);
        for (i, r) in rays.iter().enumerate() {
            assert!(a[i].is_hit(), "{intersector:?}: {r:?} misses the sphere");
            assert!(
                same_or_tie(&a[i], &b[i]),
                "{r:?}: kd-tree {:?}, both {:?}",
                a[i],
                b[i]
            );
            assert_eq!(
                (b[i].geom_id, b[i].prim_id),
                (c[i].geom_id, c[i].prim_id),
                "{r:?}"
            );
        }
        // Intervals of one point: at each hit's own distance, and where nothing is.
        let mut points = Vec::new();
        for (r, h) in rays.iter().zip(&a) {
            let mut p = *r;
            (p.tnear, p.tfar) = (h.t, h.t);
            points.push(p);
            (p.tnear, p.tfar) = (0.5 * h.t, 0.5 * h.t);
            points.push(p);
        }
        let pa = every_path(&kd, &points);
        let pb = every_path(&wide, &points);
        let pc = every_path(&alone, &points);
        for (i, r) in points.iter().enumerate() {
            assert_eq!(
                (pb[i].geom_id, pb[i].prim_id),
                (pc[i].geom_id, pc[i].prim_id),
                "{r:?}"
            );
        }
        for (i, r) in points.iter().enumerate() {
            assert!(
                same_or_tie(&pa[i], &pb[i]),
                "{r:?}: kd-tree {:?}, both {:?}",
                pa[i],
                pb[i]
            );
            if i % 2 == 1 {
                assert!(
                    !pa[i].is_hit(),
                    "{intersector:?}: {r:?} hits before the sphere"
                );
            }
        }
    }
}

/// Each ray of `rays` moved just out of the domain, once per way out: a component one ulp past
/// the bound, the direction one ulp under the least length, `tnear` one ulp past `tfar`.
fn outside_rays(rays: &[Ray]) -> Vec<Ray> {
    let mut out = Vec::new();
    for r in rays {
        for a in 0..3 {
            let mut o = *r;
            o.org[a] = up(if r.org[a] < 0.0 { -MAX } else { MAX });
            out.push(o);
            let mut o = *r;
            o.dir[a] = up(if r.dir[a] < 0.0 { -MAX } else { MAX });
            out.push(o);
        }
        let m = r.dir.iter().fold(0.0f32, |m, c| m.max(c.abs()));
        let mut o = *r;
        o.dir = r.dir.map(|c| (c / m) * down(MIN));
        out.push(o);
        let mut o = *r;
        (o.tnear, o.tfar) = (up(1.0), 1.0);
        out.push(o);
        let mut o = *r;
        o.dir = r.dir.map(|c| c * f32::INFINITY);
        out.push(o);
    }
    out
}

#[test]
fn rays_just_outside_the_domain_miss_on_every_path() {
    let mut rng = Rng::new(29);
    let rays = outside_rays(&inside_rays(&mut rng));
    for structures in [
        StructureSet::KD_TREE,
        StructureSet::BOTH,
        StructureSet::WIDE_BVH,
    ] {
        let s = scene(Intersector::default(), structures);
        for r in &rays {
            assert!(!r.is_valid(), "{r:?} should be outside the domain");
            let h = s.intersect1(r, 0).unwrap();
            assert!(
                !h.is_hit() && h.t == f32::INFINITY && h.prim_id == kdray::INVALID_ID,
                "{r:?}"
            );
        }
        let hits = every_path(&s, &rays);
        assert!(hits.iter().all(|h| !h.is_hit()));
    }
}

/// The same through an instance: a ray in the domain whose transformed copy leaves it misses
/// in the instance on every path, as the child scene would answer it.
#[test]
fn an_instance_scaling_a_ray_out_of_the_domain_agrees_on_every_path() {
    for structures in [
        StructureSet::KD_TREE,
        StructureSet::BOTH,
        StructureSet::WIDE_BVH,
    ] {
        let child = scene(Intersector::default(), structures);
        let mut parent = Scene::new();
        // Scaled down by 2^-40: the child sees directions 2^40 times longer.
        let k = 2f32.powi(-40);
        let xfm = [k, 0.0, 0.0, 0.0, 0.0, k, 0.0, 0.0, 0.0, 0.0, k, 0.0];
        parent.add_instance(&child, &xfm).unwrap();
        parent
            .build(&BuildOptions {
                structures,
                ..BuildOptions::default()
            })
            .unwrap();
        let mut rng = Rng::new(30);
        let rays: Vec<Ray> = inside_rays(&mut rng)
            .iter()
            .map(|r| Ray::new(r.org.map(|c| c * k), r.dir))
            .collect();
        every_path(&parent, &rays);
    }
}
