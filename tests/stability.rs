//! The stability suite: where each intersector fails, through every trace path.
//!
//! - Seams: closed welded meshes (icosphere, subdivided cube, UV sphere) at distances 0..1e5
//!   from the origin and scales 1e-3..1e4, rays from inside through every vertex, every edge
//!   midpoint and random points on edges; a miss is a leak. WATERTIGHT must not leak; the others'
//!   leaks are counted and printed (`-- --nocapture`).
//! - Single triangles: well-conditioned, far from the origin, grazing (to 1e-6 rad), slivers and
//!   needles (aspect to 1e6), tiny (1e-6) and huge (1e6), rays starting on the surface. Every
//!   reported hit, of every method and path, has finite t/u/v, t in [tnear, tfar], and u, v,
//!   1-u-v at most a few ulps outside [0, 1]; on the well-conditioned ones (also tiny and huge,
//!   which are the same up to scale) t and u/v are within 16 ulps of the f64 reference.
//! - Secondary-ray origins (`offset_ray_origin`) at every scale: on the normal's side, no re-hit
//!   of their own triangle, no skipping of a parallel triangle a few hundred ulps away.

mod common;

use common::closed::{self, Case, CaseRng, Closed, Kind};
use kdray::reference::plane_hit;
use kdray::{
    BuildOptions, Hit, HitPacket16, Intersector, Mesh, Ray, RayPacket16, Scene, offset_ray_origin,
};

/// How far outside [0, 1] u, v and 1-u-v may be: a few ulps of 1.
const BARY_SLACK: f32 = 4.0 * f32::EPSILON;
/// Embree's verify bound on t and u/v against the reference.
const MAX_ULPS: f64 = 16.0;

fn isa() -> &'static str {
    kdray::kernels::isa_name()
}

/// The scene of `meshes` built for `method`.
fn build(meshes: Vec<Mesh>, method: Intersector) -> Scene {
    let mut s = Scene::new();
    for m in meshes {
        s.add_mesh(m).unwrap();
    }
    let opts = BuildOptions {
        intersector: method,
        threads: 1,
        ..BuildOptions::default()
    };
    s.build(&opts)
        .unwrap_or_else(|e| panic!("build with {}: {e:?}", method.name()));
    s
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Path {
    Single,
    Packet,
    Stream,
}

const PATHS: [Path; 3] = [Path::Single, Path::Packet, Path::Stream];

fn intersect(scene: &Scene, rays: &[Ray], path: Path) -> Vec<Hit> {
    match path {
        Path::Single => rays
            .iter()
            .map(|r| scene.intersect1(r, 0).unwrap())
            .collect(),
        Path::Packet => {
            let mut out = Vec::with_capacity(rays.len());
            for chunk in rays.chunks(16) {
                let (rp, valid) = RayPacket16::from_rays(chunk);
                let mut hp = HitPacket16::default();
                scene.intersect16(&valid, &rp, &mut hp, 0).unwrap();
                out.extend((0..chunk.len()).map(|i| hp.get(i)));
            }
            out
        }
        Path::Stream => {
            let mut hits = vec![Hit::MISS; rays.len()];
            scene.intersect_stream(rays, &mut hits, 0).unwrap();
            hits
        }
    }
}

fn occluded(scene: &Scene, rays: &[Ray], path: Path) -> Vec<bool> {
    match path {
        Path::Single => rays
            .iter()
            .map(|r| scene.occluded1(r, 0).unwrap())
            .collect(),
        Path::Packet => {
            let mut out = Vec::with_capacity(rays.len());
            for chunk in rays.chunks(16) {
                let (rp, valid) = RayPacket16::from_rays(chunk);
                let mut o = [false; 16];
                scene.occluded16(&valid, &rp, &mut o, 0).unwrap();
                out.extend_from_slice(&o[..chunk.len()]);
            }
            out
        }
        Path::Stream => {
            let mut o = vec![false; rays.len()];
            scene.occluded_stream(rays, &mut o, 0).unwrap();
            o
        }
    }
}

/// What a user may rely on for any reported hit: finite t/u/v, t in the ray's interval,
/// barycentrics no more than a few ulps outside [0, 1].
fn assert_sane(h: &Hit, r: &Ray, what: &dyn Fn() -> String) {
    if !h.is_hit() {
        return;
    }
    assert!(
        h.t.is_finite() && h.u.is_finite() && h.v.is_finite(),
        "non-finite hit {h:?} for {r:?}: {}",
        what()
    );
    assert!(
        h.t >= r.tnear && h.t <= r.tfar,
        "t outside [tnear, tfar]: {h:?} for {r:?}: {}",
        what()
    );
    let w = 1.0 - h.u - h.v;
    let ok = |x: f32| (-BARY_SLACK..=1.0 + BARY_SLACK).contains(&x);
    assert!(
        ok(h.u) && ok(h.v) && ok(w),
        "barycentrics out of [0, 1]: u {} v {} 1-u-v {w} for {r:?}: {}",
        h.u,
        h.v,
        what()
    );
}

// ----------------------------------------------------------------------------------------------
// Seams

#[test]
fn closed_meshes_are_closed_and_welded() {
    for m in [
        closed::icosphere(2, [0.0; 3], 1.0),
        closed::subdivided_cube(5, [0.0; 3], 1.0),
        closed::uv_sphere(7, [0.0; 3], 1.0),
    ] {
        assert!(m.is_closed(), "{} is not closed", m.name);
        // Euler characteristic of a sphere: V - E + F = 2.
        let (v, e, f) = (m.vertices.len(), m.edges().len(), m.triangles.len());
        assert_eq!(v + f, e + 2, "{}", m.name);
    }
}

/// Leaks of one mesh placement per path and query: [intersect, occluded] per path.
fn seam_leaks(scene: &Scene, probes: &[Ray], what: &dyn Fn() -> String) -> [[usize; 2]; 3] {
    let mut leaks = [[0; 2]; 3];
    for (k, path) in PATHS.into_iter().enumerate() {
        let hits = intersect(scene, probes, path);
        for (h, r) in hits.iter().zip(probes) {
            assert_sane(h, r, &|| format!("{path:?} {}", what()));
        }
        leaks[k][0] = hits.iter().filter(|h| !h.is_hit()).count();
        leaks[k][1] = occluded(scene, probes, path)
            .iter()
            .filter(|&&o| !o)
            .count();
    }
    leaks
}

#[test]
fn seams_of_closed_meshes_leak_only_where_allowed() {
    let methods = Intersector::ALL;
    let mut rng = CaseRng::new(5);
    let mut totals = vec![([[0usize; 2]; 3], 0usize); methods.len()];
    for (offset, scale) in closed::placements() {
        let c = closed::center_at(offset);
        let meshes: [Closed; 3] = [
            closed::icosphere(4, c, scale),
            closed::subdivided_cube(20, c, scale),
            closed::uv_sphere(36, c, scale),
        ];
        for m in &meshes {
            let probes = m.probes(1, &mut rng);
            for (mi, &method) in methods.iter().enumerate() {
                let scene = build(vec![m.mesh()], method);
                let what = || {
                    format!(
                        "{} {} offset {offset:e} scale {scale:e}",
                        method.name(),
                        m.name
                    )
                };
                let leaks = seam_leaks(&scene, &probes, &what);
                let n: usize = leaks.iter().flatten().sum();
                if n > 0 {
                    println!(
                        "seams {} {:18} {:14} offset {offset:7.0e} scale {scale:7.0e}: {:6} probes, leaks \
                         intersect/occluded: single {:?} packet {:?} stream {:?}",
                        isa(),
                        method.name(),
                        m.name,
                        probes.len(),
                        leaks[0],
                        leaks[1],
                        leaks[2]
                    );
                }
                for (t, l) in totals[mi].0.iter_mut().zip(leaks) {
                    t[0] += l[0];
                    t[1] += l[1];
                }
                totals[mi].1 += probes.len();
                if method == Intersector::Watertight {
                    assert_eq!(n, 0, "WATERTIGHT leaked: {leaks:?} ({})", what());
                }
            }
        }
    }
    for (method, (t, n)) in methods.iter().zip(totals) {
        println!(
            "seams {} {:18} total {n} probes per query; leaks intersect/occluded: single {:?} packet {:?} stream {:?} \
             ({:.4}% of intersect1)",
            isa(),
            method.name(),
            t[0],
            t[1],
            t[2],
            100.0 * t[0][0] as f64 / n as f64
        );
    }
}

// ----------------------------------------------------------------------------------------------
// Single triangles

/// Per kind and method: rays aimed inside that missed, aimed outside that hit, and the largest t
/// and u/v errors (ulps) of hits aimed inside.
#[derive(Default, Clone, Copy)]
struct Tally {
    rays: usize,
    missed_inside: usize,
    hit_outside: usize,
    max_t_ulps: f64,
    max_uv_ulps: f64,
}

/// Traces `case` through every path; checks sanity; compares with the reference.
fn run_case(scene: &Scene, case: &Case, tally: &mut Tally, method: Intersector) {
    for path in PATHS {
        let hits = intersect(scene, &case.rays, path);
        let occ = occluded(scene, &case.rays, path);
        for (i, (h, r)) in hits.iter().zip(&case.rays).enumerate() {
            let what = || {
                format!(
                    "{} {:?} {path:?} {:?} triangle {:?}",
                    method.name(),
                    case.kind,
                    isa(),
                    case.tri
                )
            };
            assert_sane(h, r, &what);
            assert_eq!(
                h.is_hit(),
                occ[i],
                "intersect and occluded disagree: {h:?} {r:?}: {}",
                what()
            );
            if case.kind == Kind::OnSurface {
                continue;
            }
            tally.rays += 1;
            let inside = i < 12;
            match (inside, h.is_hit()) {
                (true, false) => tally.missed_inside += 1,
                (false, true) => tally.hit_outside += 1,
                (true, true) => {
                    let (t, u, v) = plane_hit(r.org, r.dir, case.tri).unwrap();
                    let et = (f64::from(h.t) - t).abs() / closed::ulp32(t);
                    let eu = (f64::from(h.u) - u).abs().max((f64::from(h.v) - v).abs())
                        / f64::from(f32::EPSILON);
                    tally.max_t_ulps = tally.max_t_ulps.max(et);
                    tally.max_uv_ulps = tally.max_uv_ulps.max(eu);
                }
                (false, false) => {}
            }
        }
    }
}

#[test]
fn single_triangle_cases_give_sane_hits_and_match_the_reference_where_well_conditioned() {
    let methods = Intersector::ALL;
    let mut rng = CaseRng::new(7);
    let per_kind = 60;
    let cases: Vec<Case> = Kind::ALL
        .iter()
        .flat_map(|&k| {
            (0..per_kind)
                .map(|_| closed::case(k, &mut rng))
                .collect::<Vec<_>>()
        })
        .collect();
    for &method in &methods {
        let mut tallies = std::collections::HashMap::<Kind, Tally>::new();
        for case in &cases {
            let mesh = Mesh::new(&case.tri, &[[0, 1, 2]]).unwrap();
            let scene = build(vec![mesh], method);
            run_case(&scene, case, tallies.entry(case.kind).or_default(), method);
        }
        for kind in Kind::ALL {
            let t = tallies[&kind];
            println!(
                "triangles {} {:18} {:15}: {:5} rays, aimed inside but missed {:3}, aimed outside but hit {:3}, \
                 max error t {:10.1} ulps, u/v {:8.1} ulps",
                isa(),
                method.name(),
                format!("{kind:?}"),
                t.rays,
                t.missed_inside,
                t.hit_outside,
                t.max_t_ulps,
                t.max_uv_ulps
            );
            if matches!(kind, Kind::WellConditioned | Kind::Tiny | Kind::Huge) {
                assert_eq!(
                    t.missed_inside,
                    0,
                    "{} {kind:?}: missed rays aimed inside",
                    method.name()
                );
                assert_eq!(
                    t.hit_outside,
                    0,
                    "{} {kind:?}: hit rays aimed outside",
                    method.name()
                );
                assert!(
                    t.max_t_ulps <= MAX_ULPS && t.max_uv_ulps <= MAX_ULPS,
                    "{} {kind:?}: error t {} ulps, u/v {} ulps (at most {MAX_ULPS})",
                    method.name(),
                    t.max_t_ulps,
                    t.max_uv_ulps
                );
            }
        }
    }
}

// ----------------------------------------------------------------------------------------------
// Secondary-ray origins

fn ulps_of(p: [f32; 3]) -> f64 {
    closed::ulp32(p.iter().fold(0.0f32, |m, c| m.max(c.abs())) as f64)
}

#[test]
fn offset_origins_neither_hit_their_own_triangle_nor_skip_a_parallel_one() {
    let methods = Intersector::ALL;
    let mut rng = CaseRng::new(11);
    // (distance from the origin, triangle size): unit, far, very far, tiny triangles in a unit
    // and a far scene, huge triangles, and a small scene within 1/32 of the origin.
    let placements = [
        (1.0, 1.0),
        (1e3, 1.0),
        (1e5, 10.0),
        (1.0, 1e-6),
        (1e3, 1e-3),
        (1e6, 1e6),
        (1e7, 1e5),
        (0.01, 0.01),
    ];
    for &method in &methods {
        for (dist, size) in placements {
            for _ in 0..40 {
                // A tilted triangle around a point at `dist`.
                let f = [rng.unit(), rng.unit()];
                let c: [f64; 3] = rng.unit().map(|x| x * dist);
                let corner = |a: f64, b: f64| -> [f32; 3] {
                    std::array::from_fn(|k| (c[k] + size * (a * f[0][k] + b * f[1][k])) as f32)
                };
                let tri = [corner(-0.5, -0.4), corner(0.6, -0.3), corner(0.0, 0.7)];
                let (n, _) = closed::normal_and_size(&tri);
                if closed::dot(closed::cross(f[0], f[1]), closed::cross(f[0], f[1])) < 0.1 {
                    continue;
                }
                let mesh = Mesh::new(&tri, &[[0, 1, 2]]).unwrap();
                let scene = build(vec![mesh.clone()], method);
                // The viewer, on a random side; the hit point as a renderer computes it.
                let target = closed::point_at(&tri, rng.range(0.2, 0.5), rng.range(0.2, 0.4));
                let side = if rng.f64() < 0.5 { 1.0 } else { -1.0 };
                let view = closed::cross(n, rng.unit()).map(|x| x * 0.5);
                let eye: [f32; 3] = std::array::from_fn(|k| {
                    (target[k] + 2.0 * size * (side * n[k] + view[k])) as f32
                });
                let dir: [f32; 3] = std::array::from_fn(|k| (target[k] - eye[k] as f64) as f32);
                let primary = Ray::new(eye, dir);
                let hit = scene.intersect1(&primary, 0).unwrap();
                assert!(hit.is_hit(), "{} primary missed {primary:?}", method.name());
                let p: [f32; 3] = std::array::from_fn(|k| eye[k] + hit.t * dir[k]);
                let towards = hit.ng.iter().zip(&dir).map(|(a, b)| a * b).sum::<f32>() > 0.0;
                let ng = hit.ng.map(|x| if towards { -x } else { x });
                let o = offset_ray_origin(p, ng);
                let what = || {
                    format!(
                        "{} dist {dist:e} size {size:e} p {p:?} o {o:?} tri {tri:?}",
                        method.name()
                    )
                };
                // On the viewer's side of the triangle's plane (exactly, in f64).
                let nv = n.map(|x| x * side);
                let height: f64 = (0..3)
                    .map(|k| (o[k] as f64 - tri[0][k] as f64) * nv[k])
                    .sum();
                assert!(
                    height > 0.0,
                    "offset origin on the wrong side ({height}): {}",
                    what()
                );
                // Shadow rays leaving the surface, down to grazing: no hit on the own triangle.
                for a in [1.2, 0.5, 1e-2, 1e-4] {
                    let t = closed::cross(nv, rng.unit());
                    let tl = closed::dot(t, t).sqrt();
                    let d: [f32; 3] = std::array::from_fn(|k| {
                        (nv[k] * f64::sin(a) + t[k] / tl * f64::cos(a)) as f32
                    });
                    let r = Ray::new(o, d);
                    let h = scene.intersect1(&r, 0).unwrap();
                    assert!(
                        !h.is_hit(),
                        "self-hit at angle {a}: {h:?} {r:?}: {}",
                        what()
                    );
                    assert!(
                        !scene.occluded1(&r, 0).unwrap(),
                        "self-occlusion at angle {a}: {}",
                        what()
                    );
                }
                // A parallel triangle 512 ulps (of the point's magnitude) above, or twice the fixed
                // offset near the origin: a ray up from the offset origin hits it, not skips it.
                let gap = if p.iter().all(|c| c.abs() < 1.0 / 32.0) {
                    2.0 / 65536.0
                } else {
                    512.0 * ulps_of(p)
                };
                let above: Vec<[f32; 3]> = tri
                    .iter()
                    .map(|v| std::array::from_fn(|k| (v[k] as f64 + nv[k] * gap) as f32))
                    .collect();
                let mut two = Scene::new();
                two.add_mesh(mesh).unwrap();
                two.add_mesh(Mesh::new(&above, &[[0, 1, 2]]).unwrap())
                    .unwrap();
                two.build(&BuildOptions {
                    intersector: method,
                    threads: 1,
                    ..BuildOptions::default()
                })
                .unwrap();
                // Tilted at most so far that the ray stays well inside the triangle above.
                let tilt = (0.05 * size / gap).min(0.8);
                let t = closed::cross(nv, rng.unit());
                let tl = closed::dot(t, t).sqrt().max(1e-30);
                let d: [f32; 3] =
                    std::array::from_fn(|k| (nv[k] + t[k] / tl * tilt * rng.f64()) as f32);
                let up = Ray::new(o, d);
                let h = two.intersect1(&up, 0).unwrap();
                assert!(
                    h.is_hit() && h.geom_id == 1,
                    "the triangle {gap:e} above was skipped or the own one hit: {h:?} {up:?}: {}",
                    what()
                );
                assert!(two.occluded1(&up, 0).unwrap(), "{}", what());
            }
        }
    }
}
