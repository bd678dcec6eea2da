//! The stability suite: where each intersector fails, through every trace path.
//!
//! - Seams: closed welded meshes (icosphere, subdivided cube, UV sphere) at distances 0..1e5
//!   from the origin and scales 1e-3..1e4, rays from inside through every vertex, every edge
//!   midpoint and random points on edges; a miss is a leak. No intersector may leak.
//! - Exact shared edges and vertices from both sides: the diagonal of flat and tilted quads,
//!   the hub of triangle fans, the edges and corners of axis-aligned boxes; every ray must hit.
//! - Open edges: rays 1e-4 of a triangle's size outside an edge miss, inside hit, at any
//!   distance from the origin; t within a few ulps of the reference at distances up to 1e5.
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
                // Every intersector is crack-free on these probes: WATERTIGHT by construction,
                // the others through their edge tolerance (and vertex-relative planes far away).
                assert_eq!(n, 0, "leaked: {leaks:?} ({})", what());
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

/// Rays from outside, long against the triangles they meet (a camera's): aimed at every vertex
/// and points of every edge of convex closed meshes, from 10 to 10^4 mean edge lengths away,
/// each ending a fifth of the radius past its target. A ray that is not blocked there has
/// passed between the triangles of the near side. No intersector may leak, on any path: the
/// watertight test by construction, the others through the bound on their edge terms and the
/// exact decision within it (module `kernels::edge`).
#[test]
fn rays_from_outside_through_shared_edges_and_vertices_never_leak() {
    let mut rng = CaseRng::new(27);
    let methods = Intersector::ALL;
    let mut totals = vec![([[0usize; 2]; 3], 0usize); methods.len()];
    for (offset, scale) in [(0.0, 1.0), (1e3, 1e2), (1e2, 1e-3)] {
        let c = closed::center_at(offset);
        for m in [
            closed::icosphere(4, c, scale),
            closed::uv_sphere(36, c, scale),
        ] {
            for ratio in [10.0, 100.0, 1e3, 1e4] {
                let probes = m.outside_probes(2, ratio, &mut rng);
                let rays: Vec<Ray> = probes
                    .iter()
                    .map(|p| {
                        let d = p.ray.dir.map(f64::from);
                        let len = closed::dot(d, d).sqrt();
                        Ray {
                            tfar: (1.0 + 0.2 * m.radius / len) as f32,
                            ..p.ray
                        }
                    })
                    .collect();
                for (mi, &method) in methods.iter().enumerate() {
                    let scene = build(vec![m.mesh()], method);
                    let what = || {
                        format!(
                            "{} {} offset {offset:e} scale {scale:e} ratio {ratio:e}",
                            method.name(),
                            m.name
                        )
                    };
                    let leaks = seam_leaks(&scene, &rays, &what);
                    for (t, l) in totals[mi].0.iter_mut().zip(leaks) {
                        t[0] += l[0];
                        t[1] += l[1];
                    }
                    totals[mi].1 += rays.len();
                    let n: usize = leaks.iter().flatten().sum();
                    assert_eq!(n, 0, "leaked: {leaks:?} of {} ({})", rays.len(), what());
                }
            }
        }
    }
    for (method, (t, n)) in methods.iter().zip(totals) {
        println!(
            "outside {} {:18} {n} probes per query; leaks intersect/occluded: single {:?} packet \
             {:?} stream {:?} ({:.3}% of intersect1)",
            isa(),
            method.name(),
            t[0],
            t[1],
            t[2],
            100.0 * t[0][0] as f64 / n as f64
        );
    }
}

/// The tests with a bound on their edge terms (the paper's, Möller-Trumbore, projection) against
/// the exact side of each edge: on rays near the edges of well-shaped
/// triangles and slivers (to 1e-9 barycentric inside or outside), from 1 to 10^5 times the
/// triangle's size away and at distances to 1e4 from the origin, it hits exactly where the
/// line passes through the triangle by the double-precision triple products
/// (`kernels::edge::exact_inside`): the bound on its edge terms' rounding holds, and the lanes
/// within it are decided by those products.
#[test]
fn the_bounded_tests_decide_rays_near_edges_as_the_exact_edge_signs_do() {
    let mut rng = CaseRng::new(2707);
    let mut checked = 0usize;
    for trial in 0..400 {
        let c = closed::mul(rng.unit(), rng.log_range(1e-3, 1e4) * (trial % 2) as f64);
        let size = rng.log_range(1e-3, 1e3);
        // A sliver every fourth triangle: one corner pulled toward the opposite edge.
        let squash = if trial % 4 == 0 {
            rng.log_range(1e-5, 1e-1)
        } else {
            1.0
        };
        let mut p = [0; 3].map(|_| closed::add(c, closed::mul(rng.unit(), size)));
        p[2] = closed::add(
            closed::mul(closed::add(p[0], p[1]), 0.5 * (1.0 - squash)),
            closed::mul(p[2], squash),
        );
        let tri = p.map(|v| v.map(|x| x as f32));
        let Ok(mesh) = Mesh::new(&tri, &[[0, 1, 2]]) else {
            continue;
        };
        let method = [
            Intersector::TriaccelPluecker,
            Intersector::MollerTrumbore,
            Intersector::TriaccelProjection,
        ][trial % 3];
        let scene = build(vec![mesh], method);
        if scene.info().unwrap().invalid_triangles > 0 {
            continue;
        }
        let corners = tri.map(glam::Vec3::from);
        let (normal, _) = closed::normal_and_size(&tri);
        let mut rays = Vec::new();
        for _ in 0..256 {
            // A point near edge k: barycentric s along it, delta across it.
            let k = (rng.next_u64() % 3) as usize;
            let s = rng.f64();
            let delta = rng.log_range(1e-9, 1e-3) * if rng.f64() < 0.5 { -1.0 } else { 1.0 };
            let mut w = [0.0; 3];
            w[(k + 1) % 3] = s * (1.0 - delta);
            w[(k + 2) % 3] = (1.0 - s) * (1.0 - delta);
            w[k] = delta;
            let f32c = |i: usize| tri[i].map(f64::from);
            let target: [f64; 3] =
                std::array::from_fn(|j| w[0] * f32c(0)[j] + w[1] * f32c(1)[j] + w[2] * f32c(2)[j]);
            let side = if rng.f64() < 0.5 { 1.0 } else { -1.0 };
            let dir = closed::normalize(closed::add(
                closed::mul(normal, side),
                closed::mul(rng.unit(), 0.9),
            ));
            let dist = size * rng.log_range(1.0, 1e5);
            rays.push(ray_through(
                closed::add(target, closed::mul(dir, dist)),
                target,
            ));
        }
        for r in &rays {
            let hit = scene.intersect1(r, 0).unwrap().is_hit();
            let exact = kdray::kernels::edge::exact_inside(
                &corners,
                glam::Vec3::from(r.org),
                glam::Vec3::from(r.dir),
            );
            assert_eq!(hit, exact, "{} triangle {tri:?} ray {r:?}", method.name());
            checked += 1;
        }
    }
    println!("{checked} rays near edges decided as the exact edge signs");
}

/// The ray of the first crack found in the sample renderer's image (issue 27): 9.8e-5
/// barycentric inside the shared edge 0-2 of two knot triangles, 9 units away against an
/// altitude of 0.008. The exact answer (rational arithmetic on these floats) is triangle 1.
#[test]
fn a_long_ray_through_a_shared_edge_of_the_knot_hits_the_right_triangle() {
    let v = [
        [
            f32::from_bits(0x3f73de8c),
            f32::from_bits(0x3fb85eed),
            f32::from_bits(0xbeee6bba),
        ],
        [
            f32::from_bits(0x3f7044be),
            f32::from_bits(0x3fbb7cfc),
            f32::from_bits(0xbef4fc82),
        ],
        [
            f32::from_bits(0x3f706ec8),
            f32::from_bits(0x3fbc0320),
            f32::from_bits(0xbef16217),
        ],
        [
            f32::from_bits(0x3f740a0d),
            f32::from_bits(0x3fb8e398),
            f32::from_bits(0xbeeace2d),
        ],
    ];
    let ray = Ray::new(
        [
            f32::from_bits(0x406236a9),
            f32::from_bits(0x407ff1a1),
            f32::from_bits(0x40fb592f),
        ],
        [
            f32::from_bits(0xbe920064),
            f32::from_bits(0xbe8f651a),
            f32::from_bits(0xbf6aa988),
        ],
    );
    for method in Intersector::ALL {
        let scene = build(
            vec![Mesh::new(&v, &[[0, 1, 2], [0, 2, 3]]).unwrap()],
            method,
        );
        for path in PATHS {
            let h = intersect(&scene, &[ray], path)[0];
            assert_eq!(h.prim_id, 1, "{} {path:?}: {h:?}", method.name());
            assert!(
                (h.t - 9.080328).abs() < 1e-4,
                "{} {path:?}: {h:?}",
                method.name()
            );
        }
    }
}

// ----------------------------------------------------------------------------------------------
// Single triangles

/// Per kind and method: rays aimed inside that missed, aimed outside that hit, and the largest t
/// and u/v errors (ulps) of hits aimed inside.
#[derive(Default, Clone)]
struct Tally {
    rays: usize,
    missed_inside: usize,
    hit_outside: usize,
    max_t_ulps: f64,
    max_uv_ulps: f64,
    /// The t error (ulps) of every hit aimed inside.
    t_ulps: Vec<f64>,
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
                    tally.t_ulps.push(et);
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
            let t = tallies.get_mut(&kind).unwrap();
            let (p50, p99) = if t.t_ulps.is_empty() {
                (0.0, 0.0)
            } else {
                (quantile(&mut t.t_ulps, 0.5), quantile(&mut t.t_ulps, 0.99))
            };
            println!(
                "triangles {} {:18} {:15}: {:5} rays, aimed inside but missed {:3}, aimed outside but hit {:3}, \
                 error t p50 {p50:8.1} p99 {p99:10.1} max {:10.1} ulps, u/v max {:8.1} ulps",
                isa(),
                method.name(),
                format!("{kind:?}"),
                t.rays,
                t.missed_inside,
                t.hit_outside,
                t.max_t_ulps,
                t.max_uv_ulps
            );
            let what = format!("{} {kind:?}", method.name());
            if kind == Kind::OnSurface {
                continue;
            }
            // No ray aimed outside by the case's margin may hit, whatever the conditioning.
            assert_eq!(t.hit_outside, 0, "{what}: hit rays aimed outside");
            let bound = TriangleBound::of(method, kind);
            assert!(
                t.missed_inside <= bound.missed,
                "{what}: {} rays aimed inside missed (at most {})",
                t.missed_inside,
                bound.missed
            );
            assert!(
                p50 <= bound.t_p50 && p99 <= bound.t_p99 && t.max_t_ulps <= bound.t_max,
                "{what}: t error p50 {p50} p99 {p99} max {} ulps (at most {bound:?})",
                t.max_t_ulps
            );
            assert!(
                t.max_uv_ulps <= bound.uv_max,
                "{what}: u/v error {} ulps (at most {})",
                t.max_uv_ulps,
                bound.uv_max
            );
        }
    }
}

/// What a kind of single-triangle case may show per intersector, over its 60 cases x 12 rays
/// aimed inside x 3 paths: rays that miss, and t error quantiles and u/v error (ulps). The
/// well-conditioned kinds (also far from the origin, tiny and huge) are held to Embree's verify
/// bound of 16 ulps; grazing rays and slivers to about four times what was measured, their
/// error being the problem's conditioning more than the test's.
#[derive(Debug)]
struct TriangleBound {
    missed: usize,
    t_p50: f64,
    t_p99: f64,
    t_max: f64,
    uv_max: f64,
}

impl TriangleBound {
    /// An ill-conditioned kind: misses and t quantiles bounded, the largest errors not.
    fn conditioned((missed, t_p50, t_p99): (usize, f64, f64)) -> TriangleBound {
        TriangleBound {
            missed,
            t_p50,
            t_p99,
            t_max: f64::INFINITY,
            uv_max: f64::INFINITY,
        }
    }

    fn of(method: Intersector, kind: Kind) -> TriangleBound {
        use Intersector::*;
        let exact = TriangleBound {
            missed: 0,
            t_p50: MAX_ULPS,
            t_p99: MAX_ULPS,
            t_max: MAX_ULPS,
            uv_max: MAX_ULPS,
        };
        match kind {
            Kind::WellConditioned | Kind::Tiny | Kind::Huge => exact,
            // u/v far away: the hit point's offset from the vertex carries the rounding of
            // coordinates 1e5 times the triangle's size.
            Kind::Far => TriangleBound {
                uv_max: 4.0 * MAX_ULPS,
                ..exact
            },
            // Measured (avx2 = every ISA): grazing misses 9 / 12 / 21 / 6 of 2160 rays, t p50
            // 241 / 203 / 386 / 242, p99 2.1e5 / 1.3e5 / 4.2e5 / 2.3e5 ulps.
            Kind::Grazing => TriangleBound::conditioned(match method {
                TriaccelPluecker => (20, 1000.0, 1e6),
                Watertight => (24, 1000.0, 5e5),
                MollerTrumbore => (42, 1500.0, 2e6),
                TriaccelProjection => (15, 1000.0, 1e6),
            }),
            // Slivers: misses 15 / 0 / 3 / 6, t p50 0.3 / 3.1 / 202 / 0.3, p99 1.5 / 3683 /
            // 2.1e5 / 1.7 ulps.
            Kind::Sliver => TriangleBound::conditioned(match method {
                TriaccelPluecker => (30, 2.0, 8.0),
                Watertight => (3, 16.0, 15000.0),
                MollerTrumbore => (8, 800.0, 1e6),
                TriaccelProjection => (15, 2.0, 8.0),
            }),
            Kind::OnSurface => unreachable!("on-surface rays have no reference"),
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

// ----------------------------------------------------------------------------------------------
// Exact shared edges and vertices, from both sides

/// Every ray of `rays` must hit (and be occluded) in every path; each hit sane.
fn assert_all_hit(scene: &Scene, rays: &[Ray], what: &dyn Fn() -> String) {
    for path in PATHS {
        let hits = intersect(scene, rays, path);
        let occ = occluded(scene, rays, path);
        for (h, r) in hits.iter().zip(rays) {
            assert_sane(h, r, &|| format!("{path:?} {}", what()));
        }
        let missed: Vec<&Ray> = rays
            .iter()
            .zip(&hits)
            .filter(|(_, h)| !h.is_hit())
            .map(|(r, _)| r)
            .collect();
        let unblocked = occ.iter().filter(|&&o| !o).count();
        assert!(
            missed.is_empty() && unblocked == 0,
            "{path:?} {}: {} of {} rays missed (first {:?}), {unblocked} not occluded",
            what(),
            missed.len(),
            rays.len(),
            missed.first()
        );
    }
}

/// A ray from `org` through the point `at` (exactly where `at - org` rounds exactly).
fn ray_through(org: [f64; 3], at: [f64; 3]) -> Ray {
    let o = org.map(|x| x as f32);
    Ray::new(o, std::array::from_fn(|k| (at[k] - o[k] as f64) as f32))
}

/// Directions sorted by octant, so that the packet path gets whole same-signed packets.
fn by_octant(mut rays: Vec<Ray>) -> Vec<Ray> {
    rays.sort_by_key(|r| {
        (r.dir[0] < 0.0) as u32 | ((r.dir[1] < 0.0) as u32) << 1 | ((r.dir[2] < 0.0) as u32) << 2
    });
    rays
}

/// A quad of side `s` at `(c, c, z)` as two triangles sharing the diagonal `x = y`, flat
/// (`z` constant: the axis-aligned path) or tilted by dyadic slopes (exact corners).
fn diagonal_quad(c: f32, s: f32, tilted: bool) -> Mesh {
    let z = |x: f32, y: f32| {
        if tilted {
            c + 0.5 * (x - c) + 0.25 * (y - c)
        } else {
            c
        }
    };
    let p = |x: f32, y: f32| [x, y, z(x, y)];
    Mesh::new(
        &[p(c, c), p(c + s, c), p(c + s, c + s), p(c, c + s)],
        &[[0, 1, 2], [0, 2, 3]],
    )
    .unwrap()
}

#[test]
fn rays_along_the_shared_diagonal_of_a_quad_never_crack() {
    for &method in &Intersector::ALL {
        for (c, s) in [
            (0.0f32, 1.0f32),
            (100.0, 1.0),
            (1e4, 1.0),
            (1e5, 64.0),
            (0.0, 1e-3),
        ] {
            for tilted in [false, true] {
                let scene = build(vec![diagonal_quad(c, s, tilted)], method);
                let mut rays = Vec::new();
                let (c64, s64) = (c as f64, s as f64);
                for i in 0..=1000 {
                    // Rays in the plane x = y (origin and direction rounded alike): they cross
                    // the quad exactly on its diagonal, vertical ones through the corners too.
                    let x = c64 + s64 * i as f64 / 1000.0;
                    let z = if tilted { c64 + 0.75 * (x - c64) } else { c64 };
                    for (k, side) in [
                        (0.0, 1.0),
                        (0.0, -1.0),
                        (0.3, -1.0),
                        (-0.45, 1.0),
                        (0.2, 1.0),
                    ] {
                        if k != 0.0 && (i == 0 || i == 1000) {
                            continue;
                        }
                        let d = [k * s64, k * s64, -side * s64];
                        let at = [x, x, z];
                        rays.push(ray_through(closed::sub(at, closed::mul(d, 2.0)), at));
                    }
                }
                let what = || format!("{} quad at {c:e} side {s:e} tilted {tilted}", method.name());
                assert_all_hit(&scene, &by_octant(rays), &what);
            }
        }
    }
}

/// A flat fan of `n` triangles around `hub` in the plane spanned by `a` and `b` (unit, normal to
/// each other), radius `r`.
fn fan(n: usize, hub: [f64; 3], a: [f64; 3], b: [f64; 3], r: f64) -> Mesh {
    let mut v = vec![hub.map(|x| x as f32)];
    for i in 0..n {
        let th = std::f64::consts::TAU * (i as f64 + 0.37) / n as f64;
        v.push(std::array::from_fn(|k| {
            (hub[k] + r * (th.cos() * a[k] + th.sin() * b[k])) as f32
        }));
    }
    let tris: Vec<[u32; 3]> = (0..n as u32)
        .map(|i| [0, 1 + i, 1 + (i + 1) % n as u32])
        .collect();
    Mesh::new(&v, &tris).unwrap()
}

#[test]
fn rays_through_the_hub_of_a_fan_hit_from_both_sides() {
    let mut rng = CaseRng::new(21);
    let flat = ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0]);
    let tilted = {
        let a = closed::normalize([0.8, 0.1, -0.3]);
        let b = closed::normalize(closed::cross(a, [0.2, 0.9, 0.4]));
        (a, b)
    };
    for &method in &Intersector::ALL {
        for (hub, (a, b)) in [
            ([0.0; 3], flat),
            ([0.0; 3], tilted),
            ([3.0, -2.0, 5.0], tilted),
            ([1e4, 2e3, -3e3], tilted),
        ] {
            for n in [3, 4, 7, 16, 48] {
                let scene = build(vec![fan(n, hub, a, b, 1.0)], method);
                let hub32 = hub.map(|x| x as f32 as f64);
                let normal = closed::cross(a, b);
                // 128 rays from each side, at least 0.2 rad off the plane.
                let rays: Vec<Ray> = (0..256)
                    .map(|i| {
                        let side = if i % 2 == 0 { 1.0 } else { -1.0 };
                        let mut d = rng.unit();
                        let h = closed::dot(d, normal);
                        if h.abs() < 0.2 {
                            d = closed::add(d, closed::mul(normal, 0.5));
                        }
                        let s = side * closed::dot(d, normal).signum();
                        let org = std::array::from_fn(|k| hub32[k] + 2.0 * s * d[k]);
                        ray_through(org, hub32)
                    })
                    .collect();
                let what = || format!("{} fan of {n} at {hub:?}", method.name());
                assert_all_hit(&scene, &by_octant(rays), &what);
            }
        }
    }
}

/// An axis-aligned box `[c, c + s]^3`, each face two triangles.
fn aabox(c: f32, s: f32) -> Mesh {
    let v: Vec<[f32; 3]> = (0..8)
        .map(|i| [0, 1, 2].map(|k| if i >> k & 1 == 1 { c + s } else { c }))
        .collect();
    let quads = [
        [0, 2, 3, 1],
        [4, 5, 7, 6],
        [0, 1, 5, 4],
        [2, 6, 7, 3],
        [0, 4, 6, 2],
        [1, 3, 7, 5],
    ];
    let tris: Vec<[u32; 3]> = quads
        .iter()
        .flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
        .collect();
    Mesh::new(&v, &tris).unwrap()
}

#[test]
fn rays_at_the_edges_and_corners_of_a_box_hit_from_inside_and_outside() {
    let mut rng = CaseRng::new(22);
    for &method in &Intersector::ALL {
        for (c, s) in [
            (0.0f32, 1.0f32),
            (-0.5, 1.0),
            (1e2, 2.0),
            (1e4, 16.0),
            (1e5, 128.0),
        ] {
            let mesh = aabox(c, s);
            let scene = build(vec![mesh.clone()], method);
            let (c64, s64) = (c as f64, s as f64);
            let center = [c64 + 0.5 * s64; 3];
            let mut rays = Vec::new();
            for t in 0..mesh.triangle_count() {
                let p = mesh.triangle(t).map(|q| q.to_array().map(f64::from));
                for e in 0..3 {
                    let (pa, pb) = (p[e], p[(e + 1) % 3]);
                    for f in [0.0, 0.5, rng.f64(), rng.f64()] {
                        let at: [f64; 3] = std::array::from_fn(|k| pa[k] + f * (pb[k] - pa[k]));
                        // From inside, near the center; from outside, in front of the point.
                        let inside = closed::mul(rng.unit(), 0.2 * s64);
                        rays.push(ray_through(closed::add(center, inside), at));
                        let out = closed::add(
                            closed::sub(at, center),
                            closed::mul(rng.unit(), 0.3 * s64),
                        );
                        rays.push(ray_through(closed::add(at, closed::mul(out, 2.0)), at));
                    }
                }
            }
            let what = || format!("{} box at {c:e} side {s:e}", method.name());
            assert_all_hit(&scene, &by_octant(rays), &what);
        }
    }
}

// ----------------------------------------------------------------------------------------------
// Open edges and t far from the origin

/// A random well-shaped triangle of size about 1 around `c`.
fn unit_triangle(c: [f64; 3], rng: &mut CaseRng) -> [[f32; 3]; 3] {
    loop {
        let tri: [[f32; 3]; 3] =
            std::array::from_fn(|_| closed::add(c, closed::mul(rng.unit(), 0.6)).map(|x| x as f32));
        let (n, size) = closed::normal_and_size(&tri);
        let [a, b, cc] = tri.map(|p| p.map(f64::from));
        let area2 = closed::dot(closed::cross(closed::sub(b, a), closed::sub(cc, a)), n);
        if size > 0.3 && area2.abs() >= 0.3 * size * size {
            return tri;
        }
    }
}

#[test]
fn rays_just_outside_an_open_edge_miss_and_just_inside_hit_at_any_distance() {
    let mut rng = CaseRng::new(23);
    // (ray aimed inside, hit) counts per method: false misses and false hits.
    for &method in &Intersector::ALL {
        for offset in [0.0, 1e2, 1e4] {
            let (mut false_hits, mut false_misses, mut rays_n) = (0, 0, 0);
            for _ in 0..250 {
                let c = closed::mul(rng.unit(), offset);
                let tri = unit_triangle(c, &mut rng);
                let (n, size) = closed::normal_and_size(&tri);
                let scene = build(vec![Mesh::new(&tri, &[[0, 1, 2]]).unwrap()], method);
                let p = tri.map(|q| q.map(f64::from));
                let mut rays = Vec::new();
                let mut inside = Vec::new();
                for e in 0..3 {
                    let (a, b) = (p[e], p[(e + 1) % 3]);
                    // In the plane, perpendicular to the edge, pointing out of the triangle.
                    let along = closed::normalize(closed::sub(b, a));
                    let mut out = closed::normalize(closed::cross(along, n));
                    let third = p[(e + 2) % 3];
                    if closed::dot(out, closed::sub(third, a)) > 0.0 {
                        out = closed::mul(out, -1.0);
                    }
                    for sign in [1.0, -1.0] {
                        let f = rng.range(0.1, 0.9);
                        let on = closed::add(a, closed::mul(closed::sub(b, a), f));
                        let at = closed::add(on, closed::mul(out, sign * 1e-4 * size));
                        // At least 0.9 rad off the plane: no grazing rays here.
                        let d = closed::add(n, closed::mul(closed::cross(n, rng.unit()), 0.8));
                        let side = if rng.f64() < 0.5 { 1.0 } else { -1.0 };
                        let org = closed::sub(at, closed::mul(closed::normalize(d), side * 2.0));
                        let r = ray_through(org, at);
                        // The f64 reference on the f32 ray decides which side it passes.
                        let Some((_, u, v)) = plane_hit(r.org, r.dir, tri) else {
                            continue;
                        };
                        let m = u.min(v).min(1.0 - u - v);
                        if m.abs() < 0.5e-4 * 0.3 {
                            continue;
                        }
                        inside.push(m > 0.0);
                        rays.push(r);
                    }
                }
                for path in PATHS {
                    let hits = intersect(&scene, &rays, path);
                    for (h, &ins) in hits.iter().zip(&inside) {
                        false_hits += (!ins && h.is_hit()) as usize;
                        false_misses += (ins && !h.is_hit()) as usize;
                        rays_n += 1;
                    }
                }
            }
            println!(
                "open edges {} {:18} offset {offset:5.0e}: {rays_n} rays, false hits {false_hits}, \
                 false misses {false_misses}",
                isa(),
                method.name()
            );
            assert_eq!(
                (false_hits, false_misses),
                (0, 0),
                "{} at offset {offset:e}: false hits, false misses of {rays_n} rays aimed 1e-4 of \
                 the size outside / inside an edge",
                method.name()
            );
        }
    }
}

/// p-th quantile of `v` (sorted in place).
fn quantile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

#[test]
fn t_stays_within_a_few_ulps_of_the_reference_at_any_distance_from_the_origin() {
    let mut rng = CaseRng::new(24);
    for &method in &Intersector::ALL {
        for offset in [0.0, 1e2, 1e3, 1e4, 1e5] {
            let sphere = closed::icosphere(3, closed::center_at(offset), 1.0);
            let scene = build(vec![sphere.mesh()], method);
            let c = sphere.center;
            let rays: Vec<Ray> = (0..2000)
                .map(|_| {
                    let org = closed::add(c, closed::mul(rng.unit(), 3.0));
                    let at = closed::add(c, closed::mul(rng.unit(), 0.7));
                    ray_through(org, at)
                })
                .collect();
            let mut ulps = Vec::new();
            for path in PATHS {
                for (h, r) in intersect(&scene, &rays, path).iter().zip(&rays) {
                    assert!(h.is_hit(), "{} missed the sphere: {r:?}", method.name());
                    let tri =
                        sphere.triangles[h.prim_id as usize].map(|i| sphere.vertices[i as usize]);
                    let (t, _, _) = plane_hit(r.org, r.dir, tri).unwrap();
                    ulps.push((f64::from(h.t) - t).abs() / closed::ulp32(t));
                }
            }
            let (p50, p99) = (quantile(&mut ulps, 0.5), quantile(&mut ulps, 0.99));
            let max = ulps.last().copied().unwrap_or(0.0);
            println!(
                "t error {} {:18} offset {offset:5.0e}: ulps p50 {p50:.2} p99 {p99:.2} max {max:.2}",
                isa(),
                method.name()
            );
            // Embree 3's default test: p99 1.2-1.6 ulps, max 2.0-2.5, at every one of these
            // offsets on the same rays (the accuracy bench); within twice that.
            assert!(
                p99 <= 3.2 && max <= 8.0,
                "{} offset {offset:e}: t error p99 {p99} max {max} ulps",
                method.name()
            );
        }
    }
}
