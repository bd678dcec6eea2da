//! Shared test fixtures: procedural meshes, a tiny deterministic RNG, the real scenes.
#![allow(dead_code)]

pub mod brute;
pub mod closed;

use kdray::reference::{RefHit, all_hits};
use kdray::{BuildOptions, Intersector, Mesh, Ray, Scene};
use std::path::PathBuf;

/// xorshift64*: deterministic per seed, fresh inputs per seed.
pub struct Rng(pub u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed.wrapping_mul(0x9E3779B97F4A7C15) | 1)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545F4914F6CDD1D)
    }
    /// Uniform in [0, 1).
    pub fn f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.f32()
    }
    pub fn unit_vector(&mut self) -> [f32; 3] {
        loop {
            let v = [
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
            ];
            let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            if l > 0.1 && l <= 1.0 {
                return v.map(|c| c / l);
            }
        }
    }
}

/// A UV sphere of `4 * n * (n - 1)` triangles (welded, closed).
pub fn uv_sphere(n: u32, center: [f32; 3], radius: f32) -> Mesh {
    let mut v = Vec::new();
    let mut idx = Vec::new();
    let rings = n;
    let segs = 2 * n;
    v.push([center[0], center[1], center[2] + radius]);
    for r in 1..rings {
        let th = std::f32::consts::PI * r as f32 / rings as f32;
        for s in 0..segs {
            let ph = 2.0 * std::f32::consts::PI * s as f32 / segs as f32;
            v.push([
                center[0] + radius * th.sin() * ph.cos(),
                center[1] + radius * th.sin() * ph.sin(),
                center[2] + radius * th.cos(),
            ]);
        }
    }
    v.push([center[0], center[1], center[2] - radius]);
    let ring = |r: u32, s: u32| 1 + (r - 1) * segs + (s % segs);
    for s in 0..segs {
        idx.push([0, ring(1, s), ring(1, s + 1)]);
    }
    for r in 1..rings - 1 {
        for s in 0..segs {
            let (a, b, c, d) = (
                ring(r, s),
                ring(r, s + 1),
                ring(r + 1, s),
                ring(r + 1, s + 1),
            );
            idx.push([a, c, b]);
            idx.push([b, c, d]);
        }
    }
    let south = v.len() as u32 - 1;
    for s in 0..segs {
        idx.push([south, ring(rings - 1, s + 1), ring(rings - 1, s)]);
    }
    Mesh::new(&v, &idx).unwrap()
}

/// An `n x n` grid of quads in the plane `axis = offset` (axis-aligned triangles), side `size`.
pub fn grid(n: u32, axis: usize, offset: f32, size: f32) -> Mesh {
    let mut v = Vec::new();
    let mut idx = Vec::new();
    for j in 0..=n {
        for i in 0..=n {
            let a = size * (i as f32 / n as f32 - 0.5);
            let b = size * (j as f32 / n as f32 - 0.5);
            let mut p = [0.0; 3];
            p[axis] = offset;
            p[(axis + 1) % 3] = a;
            p[(axis + 2) % 3] = b;
            v.push(p);
        }
    }
    for j in 0..n {
        for i in 0..n {
            let k = j * (n + 1) + i;
            idx.push([k, k + 1, k + n + 1]);
            idx.push([k + 1, k + n + 2, k + n + 1]);
        }
    }
    Mesh::new(&v, &idx).unwrap()
}

/// `n` random triangles in the cube [-1, 1]^3, of edge up to `size`.
pub fn soup(n: usize, size: f32, rng: &mut Rng) -> Mesh {
    let mut v = Vec::new();
    let mut idx = Vec::new();
    for t in 0..n {
        let c = [
            rng.range(-1.0, 1.0),
            rng.range(-1.0, 1.0),
            rng.range(-1.0, 1.0),
        ];
        for _ in 0..3 {
            v.push([
                c[0] + size * rng.range(-0.5, 0.5),
                c[1] + size * rng.range(-0.5, 0.5),
                c[2] + size * rng.range(-0.5, 0.5),
            ]);
        }
        let b = 3 * t as u32;
        idx.push([b, b + 1, b + 2]);
    }
    Mesh::new(&v, &idx).unwrap()
}

/// `$KDRAY_SCENES`, or `../shared/scenes` beside the project.
pub fn scenes_dir() -> PathBuf {
    std::env::var_os("KDRAY_SCENES")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/scenes"))
}

/// The file that collects skipped scene-dependent tests, one line each, for `tests/all.sh`'s
/// summary (libtest has no "skipped" outcome: a test that returns early is reported "ok").
pub fn skipped_scenes_log() -> PathBuf {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("kdray-skipped-scenes.txt")
}

/// A real scene file. When it is missing: with `KDRAY_REQUIRE_SCENES=1` (as `.ci/run` sets) the
/// test fails; otherwise this returns `None` after writing a `skipped:` line to stderr (past
/// libtest's capture, so it shows in a normal run) and to [`skipped_scenes_log`].
pub fn scene_file(name: &str) -> Option<PathBuf> {
    let p = scenes_dir().join(name);
    if p.is_file() {
        return Some(p);
    }
    assert!(
        std::env::var_os("KDRAY_REQUIRE_SCENES").is_none_or(|v| v != "1"),
        "scene {} not found and KDRAY_REQUIRE_SCENES=1 (set KDRAY_SCENES to the folder holding it)",
        p.display()
    );
    let thread = std::thread::current();
    let test = thread.name().unwrap_or("?");
    let line = format!(
        "skipped: scene {} not found (set KDRAY_SCENES): {test}\n",
        p.display()
    );
    use std::io::Write;
    // `eprintln!` would be captured and shown only if the test failed.
    let _ = std::io::stderr().write_all(line.as_bytes());
    if let Ok(mut f) = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(skipped_scenes_log())
    {
        let _ = f.write_all(line.as_bytes());
    }
    None
}

/// What [`Tally::check`] saw and what it excused, over a run of rays.
#[derive(Clone, Copy, Debug, Default)]
pub struct Tally {
    pub rays: usize,
    /// Reference hits found (same triangle or a tie within rounding).
    pub hits: usize,
    /// Reference hits missed, excused because the reference's barycentrics put the hit within
    /// `EDGE` of an edge: an edge leak of the f32 test, or its rounding the other way.
    pub edge_misses: usize,
    /// Hits the reference does not have, excused because the reported barycentrics are within
    /// `EDGE` of an edge (only `kdtree_build.rs`'s looser check excuses these).
    pub edge_false_hits: usize,
}

/// Barycentric distance from an edge within which a disagreement with the reference is excused
/// (and counted).
pub const EDGE: f64 = 1e-5;

impl Tally {
    /// Rays excused per 1000.
    pub fn excused_per_1000(&self) -> f64 {
        1000.0 * (self.edge_misses + self.edge_false_hits) as f64 / self.rays.max(1) as f64
    }

    /// Asserts that at most `misses_per_1000` rays in 1000 missed near an edge (edge leaks past
    /// that fail) and at most `ties_per_1000` reported the neighbour across an edge, at the same
    /// t, that the reference misses by a rounding (which of the two wins depends on the walk
    /// order and on the test's rounding).
    pub fn assert_edges_at_most(&self, what: &str, misses_per_1000: f64, ties_per_1000: f64) {
        let per_1000 = |n: usize| 1000.0 * n as f64 / self.rays.max(1) as f64;
        println!("{what}: {self:?}");
        assert!(
            per_1000(self.edge_misses) <= misses_per_1000
                && per_1000(self.edge_false_hits) <= ties_per_1000,
            "{what}: {} edge misses (at most {misses_per_1000} per 1000) and {} ties across an \
             edge (at most {ties_per_1000} per 1000) in {} rays",
            self.edge_misses,
            self.edge_false_hits,
            self.rays
        );
    }

    /// Asserts that at most `per_1000` rays in 1000 needed an excuse: edge leaks past that fail.
    pub fn assert_excused_at_most(&self, what: &str, per_1000: f64) {
        println!(
            "{what}: {self:?}, {:.2} excused per 1000",
            self.excused_per_1000()
        );
        assert!(
            self.excused_per_1000() <= per_1000,
            "{what}: {} edge misses and {} edge false hits in {} rays ({:.2} per 1000, at most \
             {per_1000} allowed)",
            self.edge_misses,
            self.edge_false_hits,
            self.rays,
            self.excused_per_1000()
        );
    }

    /// Checks `scene`'s hit for `ray` against the reference: same triangle unless the reference
    /// has another hit within rounding of the first, t within 1e-5 relative. A miss is excused
    /// (and counted) only near an edge; a hit the reference lacks fails. Returns whether the
    /// scene's answer was checked (not excused).
    pub fn check(&mut self, scene: &Scene, meshes: &[Mesh], ray: &Ray) -> bool {
        let refs = all_hits(meshes, ray.org, ray.dir, ray.tnear, ray.tfar);
        self.check_against(scene, &refs, ray)
    }

    /// [`Tally::check`] given the reference's hits (`all_hits`), for several scenes of the
    /// same meshes.
    pub fn check_against(&mut self, scene: &Scene, refs: &[RefHit], ray: &Ray) -> bool {
        self.rays += 1;
        let hit = scene.intersect1(ray, 0).unwrap();
        let scale = ray
            .org
            .iter()
            .chain(ray.dir.iter())
            .fold(1.0f64, |m, c| m.max(c.abs() as f64));
        let tol = |t: f64| 1e-5 * t.abs().max(1e-3 * scale) + 1e-6;
        match refs.first() {
            None => {
                assert!(!hit.is_hit(), "false hit {hit:?} for {ray:?}");
                assert!(!scene.occluded1(ray, 0).unwrap());
            }
            Some(r0) => {
                if !hit.is_hit() {
                    // Misses are only excusable at edges: reference barycentrics at the boundary.
                    let near_edge = r0.u.min(r0.v).min(1.0 - r0.u - r0.v) < EDGE;
                    assert!(near_edge, "missed {r0:?} for {ray:?}");
                    self.edge_misses += 1;
                    return false;
                }
                let ok = refs.iter().any(|r| {
                    r.geom_id == hit.geom_id
                        && r.prim_id == hit.prim_id
                        && (r.t - r0.t).abs() <= tol(r0.t)
                        && (hit.t as f64 - r.t).abs() <= tol(r.t)
                });
                // A ray through an edge may report the neighbour across it, which the reference
                // misses by a rounding (within the kernels' edge tolerance): excused, counted.
                let at_edge = r0.u.min(r0.v).min(1.0 - r0.u - r0.v) < EDGE
                    && (hit.t as f64 - r0.t).abs() <= tol(r0.t);
                if !ok && at_edge {
                    assert!(scene.occluded1(ray, 0).unwrap());
                    self.edge_false_hits += 1;
                    return true;
                }
                assert!(
                    ok,
                    "hit {hit:?} but reference {:?} for {ray:?}",
                    &refs[..refs.len().min(3)]
                );
                assert!(scene.occluded1(ray, 0).unwrap());
                self.hits += 1;
            }
        }
        true
    }
}

pub fn build(meshes: Vec<Mesh>) -> Scene {
    build_for(meshes, Intersector::default())
}

/// A scene of `meshes` built with `intersector`, the other options default.
pub fn build_for(meshes: Vec<Mesh>, intersector: Intersector) -> Scene {
    let mut s = Scene::new();
    for m in meshes {
        s.add_mesh(m).unwrap();
    }
    s.build(&BuildOptions {
        intersector,
        ..BuildOptions::default()
    })
    .unwrap();
    s
}

/// A pinhole camera looking at the box `[lo, hi]` from the -z/+y side: `n x n` primary rays.
pub fn camera_rays(lo: [f32; 3], hi: [f32; 3], n: usize) -> Vec<Ray> {
    let c = [
        0.5 * (lo[0] + hi[0]),
        0.5 * (lo[1] + hi[1]),
        0.5 * (lo[2] + hi[2]),
    ];
    let r =
        0.5 * ((hi[0] - lo[0]).powi(2) + (hi[1] - lo[1]).powi(2) + (hi[2] - lo[2]).powi(2)).sqrt();
    let eye = [c[0] + 0.3 * r, c[1] + 0.5 * r, c[2] + 2.2 * r];
    let mut rays = Vec::with_capacity(n * n);
    for j in 0..n {
        for i in 0..n {
            let x = c[0] + r * (2.0 * (i as f32 + 0.5) / n as f32 - 1.0);
            let y = c[1] + r * (1.0 - 2.0 * (j as f32 + 0.5) / n as f32);
            let d = [x - eye[0], y - eye[1], c[2] - eye[2]];
            rays.push(Ray::new(eye, d));
        }
    }
    rays
}

/// `n` rays from uniform points of the box `[lo, hi]` in uniform directions of the cube (every
/// octant: packets of mixed signs, streams that fall apart into single rays), seed `seed`.
pub fn random_rays(lo: [f32; 3], hi: [f32; 3], n: usize, seed: u64) -> Vec<Ray> {
    let mut rng = Rng::new(seed);
    (0..n)
        .map(|_| {
            let o = [0, 1, 2].map(|a| rng.range(lo[a], hi[a]));
            let d = [0, 1, 2].map(|_| rng.range(-1.0, 1.0));
            Ray::new(o, d)
        })
        .collect()
}

/// Bounds of a mesh's vertices.
pub fn bounds(m: &Mesh) -> ([f32; 3], [f32; 3]) {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for v in m.vertices().unwrap() {
        for a in 0..3 {
            lo[a] = lo[a].min(v[a]);
            hi[a] = hi[a].max(v[a]);
        }
    }
    (lo, hi)
}

/// A mesh of separate triangles (no shared vertices), from their corners.
pub fn triangle_list(tris: &[[[f32; 3]; 3]]) -> Mesh {
    let v: Vec<[f32; 3]> = tris.iter().flatten().copied().collect();
    let idx: Vec<[u32; 3]> = (0..tris.len() as u32)
        .map(|t| [3 * t, 3 * t + 1, 3 * t + 2])
        .collect();
    Mesh::new(&v, &idx).unwrap()
}

/// A mesh scaled by `s` about the origin.
pub fn scaled(m: &Mesh, s: f32) -> Mesh {
    let v: Vec<[f32; 3]> = m
        .vertices()
        .unwrap()
        .iter()
        .map(|p| p.map(|c| c * s))
        .collect();
    Mesh::new(&v, m.triangles().unwrap()).unwrap()
}

/// The valid triangles of `meshes`, in scene order: what the kd-tree build receives.
pub fn valid_triangles(meshes: &[Mesh]) -> Vec<[glam::Vec3; 3]> {
    meshes
        .iter()
        .flat_map(|m| (0..m.triangle_count()).map(move |i| m.triangle(i)))
        .filter(kdray::geometry::mesh::is_valid_triangle)
        .collect()
}
