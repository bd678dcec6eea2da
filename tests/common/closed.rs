//! Generators for the accuracy lab (tests/stability.rs, and benches/accuracy.rs, which includes
//! this file by path, so it depends on nothing else in tests/common):
//! - closed, welded meshes (every edge shared by exactly two triangles through the same vertex
//!   indices) and the seam probes through their vertices and edges: a probe from inside that
//!   gets out has slipped through a crack of the hit test or the traversal;
//! - single-triangle cases (a triangle and 16 rays, one packet): well-conditioned, far from the
//!   origin, grazing, slivers and needles, tiny and huge, starting on the surface.
#![allow(dead_code)]

use kdray::{Mesh, Ray};
use std::collections::HashMap;

/// xorshift64*, self-contained so that the bench can include this file alone.
pub struct CaseRng(u64);

impl CaseRng {
    pub fn new(seed: u64) -> CaseRng {
        CaseRng(seed.wrapping_mul(0x9E3779B97F4A7C15) | 1)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545F4914F6CDD1D)
    }
    /// Uniform in [0, 1).
    pub fn f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.f64()
    }
    /// log-uniform in [lo, hi].
    pub fn log_range(&mut self, lo: f64, hi: f64) -> f64 {
        (lo.ln() + (hi.ln() - lo.ln()) * self.f64()).exp()
    }
    pub fn unit(&mut self) -> [f64; 3] {
        loop {
            let v = [
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
            ];
            let l = dot(v, v).sqrt();
            if l > 0.1 && l <= 1.0 {
                return v.map(|c| c / l);
            }
        }
    }
}

pub fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
pub fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
pub fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
pub fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
pub fn mul(a: [f64; 3], s: f64) -> [f64; 3] {
    a.map(|c| c * s)
}
pub fn normalize(a: [f64; 3]) -> [f64; 3] {
    mul(a, 1.0 / dot(a, a).sqrt())
}
fn to64(a: [f32; 3]) -> [f64; 3] {
    a.map(f64::from)
}
fn to32(a: [f64; 3]) -> [f32; 3] {
    a.map(|c| c as f32)
}

// ---------------------------------------------------------------------------------------------
// Closed meshes

/// A closed welded mesh: unit-sized shape moved to `center` and scaled by `radius`.
pub struct Closed {
    pub name: String,
    pub vertices: Vec<[f32; 3]>,
    pub triangles: Vec<[u32; 3]>,
    pub center: [f64; 3],
    pub radius: f64,
}

impl Closed {
    pub fn mesh(&self) -> Mesh {
        Mesh::new(&self.vertices, &self.triangles).unwrap()
    }

    /// Each undirected edge once, sorted.
    pub fn edges(&self) -> Vec<[u32; 2]> {
        let mut e: Vec<[u32; 2]> = self
            .triangles
            .iter()
            .flat_map(|t| [[t[0], t[1]], [t[1], t[2]], [t[2], t[0]]])
            .map(|[a, b]| [a.min(b), a.max(b)])
            .collect();
        e.sort_unstable();
        e.dedup();
        e
    }

    /// Whether every directed edge appears once and its reverse once: closed, consistently
    /// oriented, no edge shared by more than two triangles.
    pub fn is_closed(&self) -> bool {
        let mut count: HashMap<[u32; 2], i32> = HashMap::new();
        for t in &self.triangles {
            for [a, b] in [[t[0], t[1]], [t[1], t[2]], [t[2], t[0]]] {
                *count.entry([a, b]).or_default() += 1;
            }
        }
        count
            .iter()
            .all(|(&[a, b], &n)| n == 1 && count.get(&[b, a]) == Some(&1))
    }

    /// Seam probes: from points well inside, rays through every vertex, every edge midpoint
    /// and `per_edge` random points on every edge. Sorted by direction octant (packets of 16
    /// neighbours then share signs and take the packet path, not the mixed-sign fallback).
    pub fn probes(&self, per_edge: usize, rng: &mut CaseRng) -> Vec<Ray> {
        let mut targets: Vec<[f64; 3]> = self.vertices.iter().map(|&v| to64(v)).collect();
        for [a, b] in self.edges() {
            let (pa, pb) = (
                to64(self.vertices[a as usize]),
                to64(self.vertices[b as usize]),
            );
            targets.push(mul(add(pa, pb), 0.5));
            for _ in 0..per_edge {
                let s = rng.f64();
                targets.push(add(pa, mul(sub(pb, pa), s)));
            }
        }
        let mut rays: Vec<(u32, Ray)> = targets
            .iter()
            .map(|&t| {
                // Inside: within 0.3 of the radius of the center (the inradius is above 0.55).
                let j = mul(rng.unit(), 0.3 * self.radius * rng.f64());
                let org = to32(add(self.center, j));
                let dir = to32(sub(t, to64(org)));
                let oct = (dir[0] < 0.0) as u32
                    | ((dir[1] < 0.0) as u32) << 1
                    | ((dir[2] < 0.0) as u32) << 2;
                (oct, Ray::new(org, dir))
            })
            .filter(|(_, r)| r.dir != [0.0; 3])
            .collect();
        rays.sort_by_key(|(o, _)| *o);
        rays.into_iter().map(|(_, r)| r).collect()
    }
}

/// A ray from outside a closed convex mesh, aimed at a point of its surface.
#[derive(Clone, Copy, Debug)]
pub struct OutsideProbe {
    pub ray: Ray,
    /// The point aimed at (a vertex or a point of an edge), which the first hit must be near.
    pub target: [f64; 3],
}

impl Closed {
    /// Probes from outside (the mesh must be convex, around its center): rays aimed at every
    /// vertex, every edge midpoint and `per_edge` random points on every edge, each from its own
    /// origin `ratio` times the mesh's mean edge length away, on the target's side (within 60
    /// degrees of its outward direction: not grazing). A ray that gets past the near side has
    /// slipped through a crack. Sorted by direction octant, as [`Closed::probes`].
    pub fn outside_probes(
        &self,
        per_edge: usize,
        ratio: f64,
        rng: &mut CaseRng,
    ) -> Vec<OutsideProbe> {
        let edges = self.edges();
        let vertex = |i: u32| to64(self.vertices[i as usize]);
        let mean_edge = edges
            .iter()
            .map(|&[a, b]| dot(sub(vertex(a), vertex(b)), sub(vertex(a), vertex(b))).sqrt())
            .sum::<f64>()
            / edges.len() as f64;
        let mut targets: Vec<[f64; 3]> = self.vertices.iter().map(|&v| to64(v)).collect();
        for &[a, b] in &edges {
            let (pa, pb) = (vertex(a), vertex(b));
            targets.push(mul(add(pa, pb), 0.5));
            for _ in 0..per_edge {
                targets.push(add(pa, mul(sub(pb, pa), rng.f64())));
            }
        }
        let mut rays: Vec<(u32, OutsideProbe)> = targets
            .iter()
            .filter_map(|&t| {
                let out = normalize(sub(t, self.center));
                // Within 60 degrees of the outward direction: out + 0.8 * a random unit vector
                // (and the target seen from there is on the near side of the convex mesh).
                let side = normalize(add(out, mul(rng.unit(), 0.8)));
                if dot(side, out) < 0.5 {
                    return None;
                }
                let org = to32(add(t, mul(side, ratio * mean_edge)));
                let dir = to32(sub(t, to64(org)));
                let oct = (dir[0] < 0.0) as u32
                    | ((dir[1] < 0.0) as u32) << 1
                    | ((dir[2] < 0.0) as u32) << 2;
                (dir != [0.0; 3]).then_some((
                    oct,
                    OutsideProbe {
                        ray: Ray::new(org, dir),
                        target: t,
                    },
                ))
            })
            .collect();
        rays.sort_by_key(|(o, _)| *o);
        rays.into_iter().map(|(_, r)| r).collect()
    }
}

/// Builds a closed mesh from unit-shape vertices (f64) and triangles.
fn place(
    name: String,
    unit: &[[f64; 3]],
    tris: Vec<[u32; 3]>,
    center: [f64; 3],
    radius: f64,
) -> Closed {
    Closed {
        name,
        vertices: unit
            .iter()
            .map(|&u| to32(add(center, mul(u, radius))))
            .collect(),
        triangles: tris,
        center,
        radius,
    }
}

/// An icosahedron subdivided `levels` times (each triangle into 4), on the unit sphere:
/// `20 * 4^levels` triangles.
pub fn icosphere(levels: u32, center: [f64; 3], radius: f64) -> Closed {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let mut v: Vec<[f64; 3]> = [
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ]
    .iter()
    .map(|&p| normalize(p))
    .collect();
    let mut f: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..levels {
        let mut mid: HashMap<[u32; 2], u32> = HashMap::new();
        let mut m = |a: u32, b: u32, v: &mut Vec<[f64; 3]>| {
            *mid.entry([a.min(b), a.max(b)]).or_insert_with(|| {
                v.push(normalize(mul(add(v[a as usize], v[b as usize]), 0.5)));
                v.len() as u32 - 1
            })
        };
        let mut g = Vec::with_capacity(f.len() * 4);
        for [a, b, c] in f {
            let (ab, bc, ca) = (m(a, b, &mut v), m(b, c, &mut v), m(c, a, &mut v));
            g.extend_from_slice(&[[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        f = g;
    }
    place(format!("icosphere{}", f.len()), &v, f, center, radius)
}

/// The cube [-0.75, 0.75]^3 with every face an `n x n` grid of quads, welded along its edges
/// and corners (a lattice point has one index): `12 n^2` triangles, many axis-aligned.
pub fn subdivided_cube(n: u32, center: [f64; 3], radius: f64) -> Closed {
    let mut index: HashMap<[u32; 3], u32> = HashMap::new();
    let mut v = Vec::new();
    let mut id = |p: [u32; 3], v: &mut Vec<[f64; 3]>| {
        *index.entry(p).or_insert_with(|| {
            v.push(p.map(|c| 1.5 * (c as f64 / n as f64) - 0.75));
            v.len() as u32 - 1
        })
    };
    let mut f = Vec::new();
    for axis in 0..3 {
        for side in [0, n] {
            let (a1, a2) = ((axis + 1) % 3, (axis + 2) % 3);
            for i in 0..n {
                for j in 0..n {
                    let at = |di: u32, dj: u32| {
                        let mut p = [0u32; 3];
                        p[axis] = side;
                        p[a1] = i + di;
                        p[a2] = j + dj;
                        p
                    };
                    let q = [at(0, 0), at(1, 0), at(1, 1), at(0, 1)].map(|p| id(p, &mut v));
                    // Outward orientation: (a1, a2, axis) is right-handed, so the +side face
                    // keeps the lattice order and the -side face reverses it.
                    if side == n {
                        f.push([q[0], q[1], q[2]]);
                        f.push([q[0], q[2], q[3]]);
                    } else {
                        f.push([q[0], q[2], q[1]]);
                        f.push([q[0], q[3], q[2]]);
                    }
                }
            }
        }
    }
    place(format!("cube{}", f.len()), &v, f, center, radius)
}

/// A UV sphere of `rings` latitude bands and `2 * rings` segments, welded at the seam and the
/// poles (one vertex each): `4 rings (rings - 1)` triangles.
pub fn uv_sphere(rings: u32, center: [f64; 3], radius: f64) -> Closed {
    let segs = 2 * rings;
    let mut v = vec![[0.0, 0.0, 1.0]];
    for r in 1..rings {
        let th = std::f64::consts::PI * r as f64 / rings as f64;
        for s in 0..segs {
            let ph = 2.0 * std::f64::consts::PI * s as f64 / segs as f64;
            v.push([th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()]);
        }
    }
    v.push([0.0, 0.0, -1.0]);
    let ring = |r: u32, s: u32| 1 + (r - 1) * segs + (s % segs);
    let south = v.len() as u32 - 1;
    let mut f = Vec::new();
    for s in 0..segs {
        f.push([0, ring(1, s), ring(1, s + 1)]);
        f.push([south, ring(rings - 1, s + 1), ring(rings - 1, s)]);
    }
    for r in 1..rings - 1 {
        for s in 0..segs {
            let (a, b, c, d) = (
                ring(r, s),
                ring(r, s + 1),
                ring(r + 1, s),
                ring(r + 1, s + 1),
            );
            f.push([a, c, b]);
            f.push([b, c, d]);
        }
    }
    place(format!("uvsphere{}", f.len()), &v, f, center, radius)
}

/// The placements of the seam probes: (distance of the center from the origin, radius).
/// Radii too small for f32 at that distance (fewer than ~2^13 ulps across) are left out.
pub fn placements() -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    for offset in [0.0, 1e2, 1e3, 1e5] {
        for scale in [1e-3, 1.0, 1e2, 1e4] {
            if scale >= offset * 1e-2 {
                out.push((offset, scale));
            }
        }
    }
    out
}

/// A center at distance `offset` from the origin, off every axis.
pub fn center_at(offset: f64) -> [f64; 3] {
    mul([0.8, 0.5, -0.33], offset)
}

// ---------------------------------------------------------------------------------------------
// Single-triangle cases

/// What a case is for, which decides what is asserted and measured.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Kind {
    /// Unit-sized, not thin, within 0.25 of the origin, rays at angles above 0.5 rad from 0.5-1.5
    /// units away: the reference comparison (16 ulps) applies to rays aimed inside by a margin.
    WellConditioned,
    /// Unit-sized, 1e3..1e5 from the origin, rays from 1-3 units away.
    Far,
    /// Rays at 1e-6..1e-1 rad to the plane.
    Grazing,
    /// Slivers and needles: aspect ratios 1e2..1e6.
    Sliver,
    /// Well-conditioned scaled by 1e-6.
    Tiny,
    /// Well-conditioned scaled by 1e6.
    Huge,
    /// Rays starting on the triangle (tnear = 0), in any direction.
    OnSurface,
}

impl Kind {
    pub const ALL: [Kind; 7] = [
        Kind::WellConditioned,
        Kind::Far,
        Kind::Grazing,
        Kind::Sliver,
        Kind::Tiny,
        Kind::Huge,
        Kind::OnSurface,
    ];
}

/// A triangle and one packet of rays at it; `aim[i]` is the barycentric target of ray `i`
/// (`min(u, v, 1-u-v)` below 0 for a ray aimed outside).
pub struct Case {
    pub kind: Kind,
    pub tri: [[f32; 3]; 3],
    pub rays: [Ray; 16],
}

/// Rays aimed inside with min barycentric >= this (the rest aim outside by at least as much).
pub const AIM_MARGIN: f64 = 0.02;

fn barycentric_target(rng: &mut CaseRng, inside: bool) -> (f64, f64) {
    loop {
        let (u, v) = if inside {
            (rng.f64(), rng.f64())
        } else {
            (rng.range(-0.3, 1.3), rng.range(-0.3, 1.3))
        };
        let m = u.min(v).min(1.0 - u - v);
        if (inside && m >= AIM_MARGIN) || (!inside && m <= -AIM_MARGIN) {
            return (u, v);
        }
    }
}

/// A random frame: rotation of the unit axes.
fn frame(rng: &mut CaseRng) -> [[f64; 3]; 3] {
    let a = rng.unit();
    let mut b = cross(a, rng.unit());
    while dot(b, b) < 1e-3 {
        b = cross(a, rng.unit());
    }
    let b = normalize(b);
    [a, b, cross(a, b)]
}

fn in_frame(f: &[[f64; 3]; 3], x: f64, y: f64, z: f64) -> [f64; 3] {
    add(add(mul(f[0], x), mul(f[1], y)), mul(f[2], z))
}

/// A triangle (in f32) for `kind`, and the f64 position it is centred near.
fn triangle(kind: Kind, rng: &mut CaseRng) -> [[f32; 3]; 3] {
    let f = frame(rng);
    let (center, size, aspect) = match kind {
        // Near the origin, as Embree's verify places its triangle: coordinates of the
        // triangle's own size, so that the inputs carry no more rounding than the shape.
        Kind::WellConditioned => (mul(rng.unit(), rng.range(0.0, 0.25)), 1.0, 1.0),
        Kind::Grazing | Kind::OnSurface => (mul(rng.unit(), rng.range(0.0, 1.0)), 1.0, 1.0),
        Kind::Far => (mul(rng.unit(), rng.log_range(1e3, 1e5)), 1.0, 1.0),
        Kind::Sliver => (
            mul(rng.unit(), rng.range(0.0, 1.0)),
            1.0,
            rng.log_range(1e2, 1e6),
        ),
        Kind::Tiny => (mul(rng.unit(), rng.range(0.0, 0.25e-6)), 1e-6, 1.0),
        Kind::Huge => (mul(rng.unit(), rng.range(0.0, 0.25e6)), 1e6, 1.0),
    };
    loop {
        // In the frame's plane z = 0: a random triangle not too thin, or a sliver (apex near the
        // base's middle) / needle (apex near one end) of height 1/aspect of the base.
        let p: [[f64; 2]; 3] = if aspect > 1.0 {
            let h = 1.0 / aspect;
            let x = if rng.f64() < 0.5 {
                rng.range(0.3, 0.7)
            } else {
                rng.range(1.0, 1.2)
            };
            [[0.0, 0.0], [1.0, 0.0], [x, h]]
        } else {
            [0, 1, 2].map(|_| [rng.range(-0.6, 0.6), rng.range(-0.6, 0.6)])
        };
        let (e0, e1) = (
            [p[1][0] - p[0][0], p[1][1] - p[0][1]],
            [p[2][0] - p[0][0], p[2][1] - p[0][1]],
        );
        let area = 0.5 * (e0[0] * e1[1] - e0[1] * e1[0]).abs();
        let longest = [e0, e1, [p[2][0] - p[1][0], p[2][1] - p[1][1]]]
            .iter()
            .map(|e| (e[0] * e[0] + e[1] * e[1]).sqrt())
            .fold(0.0, f64::max);
        // Well-shaped: area at least 0.2 of the equilateral's on the longest edge.
        if aspect > 1.0 || (longest > 0.3 && area >= 0.2 * 0.433 * longest * longest) {
            return p.map(|q| to32(add(center, in_frame(&f, q[0] * size, q[1] * size, 0.0))));
        }
    }
}

/// The f64 point at barycentrics (u, v) of the f32 triangle.
pub fn point_at(tri: &[[f32; 3]; 3], u: f64, v: f64) -> [f64; 3] {
    let [a, b, c] = tri.map(to64);
    add(a, add(mul(sub(b, a), u), mul(sub(c, a), v)))
}

/// The triangle's unit normal (f64, of the f32 corners) and its longest edge.
pub fn normal_and_size(tri: &[[f32; 3]; 3]) -> ([f64; 3], f64) {
    let [a, b, c] = tri.map(to64);
    let n = cross(sub(b, a), sub(c, a));
    let size = [sub(b, a), sub(c, a), sub(c, b)]
        .iter()
        .map(|e| dot(*e, *e).sqrt())
        .fold(0.0, f64::max);
    (normalize(n), size)
}

/// A case of `kind`: 12 rays aimed inside (by [`AIM_MARGIN`]), 4 outside, except on-surface
/// rays which all start inside.
pub fn case(kind: Kind, rng: &mut CaseRng) -> Case {
    let tri = triangle(kind, rng);
    let (n, size) = normal_and_size(&tri);
    let rays = std::array::from_fn(|i| {
        let inside = i < 12 || kind == Kind::OnSurface;
        let (u, v) = barycentric_target(rng, inside);
        let target = point_at(&tri, u, v);
        match kind {
            Kind::OnSurface => {
                let org = to32(target);
                Ray::new(org, to32(rng.unit()))
            }
            _ => {
                // Direction at angle `a` to the plane, from either side.
                let a = match kind {
                    Kind::Grazing => rng.log_range(1e-6, 1e-1),
                    _ => rng.range(0.5, std::f64::consts::FRAC_PI_2),
                };
                let mut t = cross(n, rng.unit());
                while dot(t, t) < 1e-6 {
                    t = cross(n, rng.unit());
                }
                let side = if rng.f64() < 0.5 { 1.0 } else { -1.0 };
                let d = add(mul(normalize(t), a.cos()), mul(n, side * a.sin()));
                let dist = match kind {
                    Kind::WellConditioned | Kind::Tiny | Kind::Huge => size * rng.range(0.5, 1.5),
                    _ => size * rng.range(1.0, 3.0),
                };
                let org = to32(sub(target, mul(d, dist)));
                // Unnormalised: t is near 1 at the target; every fourth ray has an interval
                // around it, [0.5, 1.5], rather than [0, inf].
                let dir = to32(sub(target, to64(org)));
                let mut r = Ray::new(org, dir);
                if i % 4 == 3 {
                    (r.tnear, r.tfar) = (0.5, 1.5);
                }
                r
            }
        }
    });
    Case { kind, tri, rays }
}

/// `ulp` of an f32 value near `x` (f64 arithmetic): the spacing of f32 at |x|.
pub fn ulp32(x: f64) -> f64 {
    let x = (x.abs() as f32).max(f32::MIN_POSITIVE);
    f64::from(f32::from_bits(x.to_bits() & 0x7f80_0000)) * f64::from(f32::EPSILON)
}
