//! Procedural scenes. The stand-ins have the paper's triangle counts and the character of its
//! models (a detailed scanned surface; a furnished room; a furnished multi-storey building), but
//! they are not those models: every report labels them "stand-in".

use kdray::Mesh;
use std::f32::consts::TAU;
use std::io::Write;
use std::path::Path;

/// Triangles being collected; `Mesh::new` at the end.
#[derive(Default)]
pub struct Builder {
    pub v: Vec<[f32; 3]>,
    pub t: Vec<[u32; 3]>,
}

impl Builder {
    pub fn mesh(&self) -> Mesh {
        Mesh::new(&self.v, &self.t).unwrap()
    }

    fn quad(&mut self, a: [f32; 3], b: [f32; 3], c: [f32; 3], d: [f32; 3]) {
        let i = self.v.len() as u32;
        self.v.extend_from_slice(&[a, b, c, d]);
        self.t.push([i, i + 1, i + 2]);
        self.t.push([i, i + 2, i + 3]);
    }

    /// An axis-aligned box: 12 triangles, every one axis-aligned.
    pub fn cuboid(&mut self, lo: [f32; 3], hi: [f32; 3]) {
        let p = |x: usize, y: usize, z: usize| {
            [[lo[0], hi[0]][x], [lo[1], hi[1]][y], [lo[2], hi[2]][z]]
        };
        self.quad(p(0, 0, 0), p(0, 1, 0), p(1, 1, 0), p(1, 0, 0));
        self.quad(p(0, 0, 1), p(1, 0, 1), p(1, 1, 1), p(0, 1, 1));
        self.quad(p(0, 0, 0), p(0, 0, 1), p(0, 1, 1), p(0, 1, 0));
        self.quad(p(1, 0, 0), p(1, 1, 0), p(1, 1, 1), p(1, 0, 1));
        self.quad(p(0, 0, 0), p(1, 0, 0), p(1, 0, 1), p(0, 0, 1));
        self.quad(p(0, 1, 0), p(0, 1, 1), p(1, 1, 1), p(1, 1, 0));
    }

    /// A box of half-size `h` centred on `c`, turned by `yaw` about y and `pitch` about its x:
    /// 12 triangles, in general none axis-aligned.
    pub fn turned_box(&mut self, c: [f32; 3], h: [f32; 3], yaw: f32, pitch: f32) {
        let (sy, cy) = yaw.sin_cos();
        let (sp, cp) = pitch.sin_cos();
        let p = |x: usize, y: usize, z: usize| {
            let l = [[-h[0], h[0]][x], [-h[1], h[1]][y], [-h[2], h[2]][z]];
            // pitch about x, then yaw about y
            let (ly, lz) = (cp * l[1] - sp * l[2], sp * l[1] + cp * l[2]);
            [
                c[0] + cy * l[0] + sy * lz,
                c[1] + ly,
                c[2] - sy * l[0] + cy * lz,
            ]
        };
        self.quad(p(0, 0, 0), p(0, 1, 0), p(1, 1, 0), p(1, 0, 0));
        self.quad(p(0, 0, 1), p(1, 0, 1), p(1, 1, 1), p(0, 1, 1));
        self.quad(p(0, 0, 0), p(0, 0, 1), p(0, 1, 1), p(0, 1, 0));
        self.quad(p(1, 0, 0), p(1, 1, 0), p(1, 1, 1), p(1, 0, 1));
        self.quad(p(0, 0, 0), p(1, 0, 0), p(1, 0, 1), p(0, 0, 1));
        self.quad(p(0, 1, 0), p(0, 1, 1), p(1, 1, 1), p(1, 1, 0));
    }

    /// A vertical cylinder with caps: `4 * seg` triangles; the caps (half) are axis-aligned,
    /// the sides only where a facet happens to face an axis.
    pub fn cylinder(&mut self, base: [f32; 3], r: f32, h: f32, seg: u32) {
        let at = |k: u32, y: f32| {
            let a = TAU * k as f32 / seg as f32;
            [base[0] + r * a.cos(), base[1] + y, base[2] + r * a.sin()]
        };
        let c0 = self.v.len() as u32;
        self.v.push(base);
        self.v.push([base[0], base[1] + h, base[2]]);
        for k in 0..seg {
            let (a0, a1, b0, b1) = (at(k, 0.0), at(k + 1, 0.0), at(k, h), at(k + 1, h));
            self.quad(a0, b0, b1, a1);
            let i = self.v.len() as u32;
            self.v.extend_from_slice(&[a0, a1, b0, b1]);
            self.t.push([c0, i + 1, i]);
            self.t.push([c0 + 1, i + 2, i + 3]);
        }
    }

    /// A UV sphere: `2 * seg * (seg / 2)` triangles (minus the degenerate pole ones kept as
    /// quads), none axis-aligned but the few facing an axis.
    pub fn sphere(&mut self, c: [f32; 3], r: f32, seg: u32) {
        let rings = seg / 2;
        let at = |i: u32, j: u32| {
            let th = std::f32::consts::PI * i as f32 / rings as f32;
            let ph = TAU * j as f32 / seg as f32;
            [
                c[0] + r * th.sin() * ph.cos(),
                c[1] + r * th.cos(),
                c[2] + r * th.sin() * ph.sin(),
            ]
        };
        for i in 0..rings {
            for j in 0..seg {
                self.quad(at(i, j), at(i, j + 1), at(i + 1, j + 1), at(i + 1, j));
            }
        }
    }
}

/// Small deterministic generator (xorshift64*), so scenes do not depend on a crate.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }
    /// Uniform in [0, 1).
    pub fn f(&mut self) -> f32 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        ((self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 40) as f32) / (1u64 << 24) as f32
    }
    pub fn range(&mut self, a: f32, b: f32) -> f32 {
        a + (b - a) * self.f()
    }
}

/// A torus of `n_major * n_minor * 2` triangles with a bumpy surface: the family of the growth
/// curves, and the 1M-triangle scene of `benches/build.rs`.
pub fn bumpy_torus(n_major: u32, n_minor: u32) -> Mesh {
    let mut v = Vec::with_capacity((n_major * n_minor) as usize);
    for i in 0..n_major {
        let a = TAU * i as f32 / n_major as f32;
        for j in 0..n_minor {
            let b = TAU * j as f32 / n_minor as f32;
            let r = 0.35
                + 0.03 * (7.0 * a).sin() * (11.0 * b).cos()
                + 0.01 * (53.0 * a + 29.0 * b).sin();
            let rr = 1.0 + r * b.cos();
            v.push([rr * a.cos(), rr * a.sin(), r * b.sin()]);
        }
    }
    let mut idx = Vec::with_capacity(2 * v.len());
    let at = |i: u32, j: u32| (i % n_major) * n_minor + (j % n_minor);
    for i in 0..n_major {
        for j in 0..n_minor {
            let (p, q, r, s) = (at(i, j), at(i + 1, j), at(i, j + 1), at(i + 1, j + 1));
            idx.push([p, q, s]);
            idx.push([p, s, r]);
        }
    }
    Mesh::new(&v, &idx).unwrap()
}

/// The growth family: a bumpy torus of about `n` triangles.
pub fn torus_of(n: u32) -> Mesh {
    let side = ((n as f64 / 2.0).sqrt().round() as u32).max(3);
    bumpy_torus(side, side)
}

/// Dragon stand-in: a (3, 2) torus-knot tube, scaly (fine bumps), coiled like a body:
/// `n_along * n_around * 2` triangles. 1700 x 256 gives 870,400 (the paper's Dragon: ~870k).
pub fn knot_tube(n_along: u32, n_around: u32) -> Mesh {
    let (p, q) = (3.0f32, 2.0f32);
    let curve = |s: f32| {
        let r = 2.0 + (q * s).cos();
        [r * (p * s).cos(), r * (p * s).sin(), -(q * s).sin()]
    };
    let mut v = Vec::with_capacity((n_along * n_around) as usize);
    for i in 0..n_along {
        let s = TAU * i as f32 / n_along as f32;
        let c = curve(s);
        let c1 = curve(s + 1e-3);
        let tan = super::normalize(super::sub(c1, c));
        // Frame: the tangent and the direction to the torus' core circle, orthogonalised.
        let core = [2.0 * (p * s).cos(), 2.0 * (p * s).sin(), 0.0];
        let to = super::sub(core, c);
        let dt = to[0] * tan[0] + to[1] * tan[1] + to[2] * tan[2];
        let n = super::normalize([
            to[0] - dt * tan[0],
            to[1] - dt * tan[1],
            to[2] - dt * tan[2],
        ]);
        let b = super::cross(tan, n);
        for j in 0..n_around {
            let a = TAU * j as f32 / n_around as f32;
            let r = 0.45
                + 0.05 * (40.0 * s).sin()
                + 0.012 * (900.0 * s + 9.0 * a).sin() * (17.0 * a).cos();
            let (sa, ca) = a.sin_cos();
            v.push([0, 1, 2].map(|k| c[k] + r * (ca * n[k] + sa * b[k])));
        }
    }
    let at = |i: u32, j: u32| (i % n_along) * n_around + (j % n_around);
    let mut idx = Vec::with_capacity(2 * v.len());
    for i in 0..n_along {
        for j in 0..n_around {
            let (a, b, c, d) = (at(i, j), at(i + 1, j), at(i, j + 1), at(i + 1, j + 1));
            idx.push([a, b, d]);
            idx.push([a, d, c]);
        }
    }
    Mesh::new(&v, &idx).unwrap()
}

/// Buddha stand-in: `levels` rounds of 1:4 midpoint subdivision of a real mesh (Bunny: 69,451 x
/// 16 = 1,111,216 at two levels; the paper's Buddha: ~1.09M), each new vertex displaced along
/// the smoothed normal by a small procedural relief of amplitude `amp` (of the box size), so
/// the detail is real geometry rather than flat facets.
pub fn subdivide(mesh: &Mesh, levels: u32, amp: f32) -> Mesh {
    use std::collections::HashMap;
    let mut v: Vec<[f32; 3]> = mesh.vertices().unwrap().to_vec();
    let mut t: Vec<[u32; 3]> = mesh.triangles().unwrap().to_vec();
    let original = v.len();
    for _ in 0..levels {
        let mut mid: HashMap<(u32, u32), u32> = HashMap::with_capacity(t.len() * 2);
        let mut nt = Vec::with_capacity(t.len() * 4);
        for &[a, b, c] in &t {
            let mut m = |x: u32, y: u32| {
                let key = (x.min(y), x.max(y));
                *mid.entry(key).or_insert_with(|| {
                    let (p, q) = (v[x as usize], v[y as usize]);
                    v.push([0, 1, 2].map(|k| 0.5 * (p[k] + q[k])));
                    v.len() as u32 - 1
                })
            };
            let (ab, bc, ca) = (m(a, b), m(b, c), m(c, a));
            nt.extend_from_slice(&[[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]);
        }
        t = nt;
    }
    // Area-weighted vertex normals of the subdivided mesh.
    let mut n = vec![[0.0f32; 3]; v.len()];
    for &[a, b, c] in &t {
        let f = super::cross(
            super::sub(v[b as usize], v[a as usize]),
            super::sub(v[c as usize], v[a as usize]),
        );
        for i in [a, b, c] {
            for k in 0..3 {
                n[i as usize][k] += f[k];
            }
        }
    }
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for p in &v {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let size = (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f32::max);
    let f = 60.0 / size;
    for i in original..v.len() {
        let l = (n[i][0] * n[i][0] + n[i][1] * n[i][1] + n[i][2] * n[i][2]).sqrt();
        if l == 0.0 {
            continue;
        }
        let p = v[i];
        let h =
            amp * size * ((f * p[0]).sin() * (f * 1.3 * p[1]).cos() + 0.5 * (f * 2.7 * p[2]).sin());
        v[i] = [0, 1, 2].map(|k| p[k] + h * n[i][k] / l);
    }
    Mesh::new(&v, &t).unwrap()
}

/// A chair: seat and legs axis-aligned boxes, the back tilted, a round cushion of `seg` facets.
fn chair(b: &mut Builder, x: f32, z: f32, yaw: f32, seg: u32) {
    let (s, c) = yaw.sin_cos();
    for (dx, dz) in [(-0.2, -0.2), (0.2, -0.2), (-0.2, 0.2), (0.2, 0.2)] {
        b.cylinder(
            [x + c * dx + s * dz, 0.0, z - s * dx + c * dz],
            0.02,
            0.45,
            8,
        );
    }
    b.cuboid([x - 0.23, 0.45, z - 0.23], [x + 0.23, 0.5, z + 0.23]);
    b.cylinder([x, 0.5, z], 0.2, 0.04, seg);
    b.turned_box(
        [x - s * 0.24, 0.8, z - c * 0.24],
        [0.22, 0.3, 0.02],
        yaw,
        -0.15,
    );
}

/// A bookshelf against a wall (x along the wall, its back at `z0`, books toward -z when
/// `facing` is -1): boards plus books, a few leaning.
fn shelf(b: &mut Builder, rng: &mut Rng, x0: f32, y0: f32, z0: f32, facing: f32, books: u32) {
    let (w, d, boards) = (1.2f32, 0.3f32, 5u32);
    let (za, zb) = if facing < 0.0 {
        (z0 - d, z0)
    } else {
        (z0, z0 + d)
    };
    b.cuboid([x0, y0, za], [x0 + 0.02, y0 + 2.0, zb]);
    b.cuboid([x0 + w - 0.02, y0, za], [x0 + w, y0 + 2.0, zb]);
    for k in 0..boards {
        let y = y0 + 0.4 * k as f32;
        b.cuboid([x0, y, za], [x0 + w, y + 0.02, zb]);
    }
    let per = books / (boards - 1);
    for k in 0..boards - 1 {
        let y = y0 + 0.4 * k as f32 + 0.02;
        let mut x = x0 + 0.03;
        for _ in 0..per {
            let bw = (w - 0.06) / per as f32;
            let h = rng.range(0.2, 0.34);
            let dd = rng.range(0.15, 0.25);
            if rng.f() < 0.1 {
                // A book pushed askew.
                b.turned_box(
                    [x + 0.5 * bw, y + 0.5 * h, 0.5 * (za + zb)],
                    [0.45 * bw, 0.5 * h, 0.5 * dd],
                    rng.range(-0.15, 0.15),
                    0.0,
                );
            } else {
                let zc = 0.5 * (za + zb);
                b.cuboid(
                    [x + 0.05 * bw, y, zc - 0.5 * dd],
                    [x + 0.95 * bw, y + h, zc + 0.5 * dd],
                );
            }
            x += bw;
        }
    }
}

/// Conference-room stand-in (the paper's Conference: 282k triangles): a 16 x 3.2 x 10 m room
/// with window bays and blinds, a long table with a laptop at every seat, 40 chairs with round
/// cushions, finely tessellated ceiling lamps, and walls of bookshelves whose book count fills
/// the budget up to about `target` triangles (a smaller `target` only thins the books, down to
/// none). Between a third and a half of the triangles are axis-aligned.
pub fn conference(target: usize) -> Mesh {
    let mut b = Builder::default();
    let mut rng = Rng::new(282);
    let (w, h, d) = (16.0f32, 3.2f32, 10.0f32);
    let t = 0.2;
    b.cuboid([-t, -t, -t], [w + t, 0.0, d + t]); // floor
    b.cuboid([-t, h, -t], [w + t, h + t, d + t]); // ceiling
    let small = target < 100_000;
    b.cuboid([-t, 0.0, -t], [0.0, h, d]); // walls
    b.cuboid([w, 0.0, -t], [w + t, h, d]);
    b.cuboid([-t, 0.0, d], [w + t, h, d + t]);
    // Front wall with 7 windows: pillars, sills, lintels, mullions.
    for k in 0..8 {
        let x = 2.0 * k as f32;
        b.cuboid([x, 0.0, -t], [x + 0.4, h, 0.0]);
        if k < 7 {
            b.cuboid([x + 0.4, 0.0, -t], [x + 2.0, 0.9, 0.0]);
            b.cuboid([x + 0.4, 2.6, -t], [x + 2.0, h, 0.0]);
            for m in 0..4 {
                let xm = x + 0.4 + 0.4 * m as f32;
                b.cuboid([xm, 0.9, -0.12], [xm + 0.03, 2.6, -0.08]);
            }
            // Venetian blind: slats tilted about x.
            for k in 0..if small { 4 } else { 60 } {
                let y = 2.55 - 0.028 * k as f32;
                b.turned_box([x + 1.2, y, 0.06], [0.78, 0.001, 0.012], 0.0, 0.6);
            }
        }
    }
    // Ceiling tiles, slightly recessed grid.
    for i in 0..32 {
        for k in 0..20 {
            let (x, z) = (0.5 * i as f32, 0.5 * k as f32);
            b.cuboid([x + 0.01, h - 0.02, z + 0.01], [x + 0.49, h, z + 0.49]);
        }
    }
    // Table: top, skirt and legs.
    b.cuboid([3.0, 0.72, 3.5], [13.0, 0.76, 6.5]);
    b.cuboid([3.1, 0.6, 3.6], [12.9, 0.72, 3.65]);
    b.cuboid([3.1, 0.6, 6.35], [12.9, 0.72, 6.4]);
    for x in [3.2f32, 6.5, 9.5, 12.8] {
        for z in [3.7f32, 6.3] {
            b.cylinder([x, 0.0, z], 0.05, 0.6, 24);
        }
    }
    // 40 chairs around it, slightly irregular, with round cushions; a laptop before each.
    let seg = if small { 16 } else { 256 };
    for k in 0..18 {
        let x = 3.5 + 9.0 * k as f32 / 17.0;
        chair(
            &mut b,
            x,
            3.0 + rng.range(-0.1, 0.1),
            rng.range(-0.2, 0.2),
            seg,
        );
        chair(
            &mut b,
            x,
            7.0 + rng.range(-0.1, 0.1),
            std::f32::consts::PI + rng.range(-0.2, 0.2),
            seg,
        );
        if !small {
            laptop(&mut b, x, 3.75, 1.0);
            laptop(&mut b, x, 6.25, -1.0);
        }
    }
    for z in [4.3f32, 5.7] {
        chair(&mut b, 2.5, z, -std::f32::consts::FRAC_PI_2, seg);
        chair(&mut b, 13.5, z, std::f32::consts::FRAC_PI_2, seg);
    }
    // 12 lamps: stem and a fine globe.
    for i in 0..4 {
        for k in 0..3 {
            let (x, z) = (2.0 + 4.0 * i as f32, 2.5 + 2.5 * k as f32);
            b.cylinder([x, 2.6, z], 0.01, 0.6, 16);
            b.sphere([x, 2.45, z], 0.18, if small { 16 } else { 96 });
        }
    }
    // Shelves: 13 along the back wall, 7 along the left one; books fill the budget (12
    // triangles each, 4 rows per shelf), plus the shelves' own 84.
    let shelves = 20usize;
    let left = target.saturating_sub(b.t.len() + shelves * 84) / 12;
    let books = (left / shelves / 4 * 4) as u32;
    for i in 0..13 {
        shelf(&mut b, &mut rng, 0.2 + 1.2 * i as f32, 0.0, d, -1.0, books);
    }
    for i in 0..7 {
        shelf_side(&mut b, &mut rng, 0.0, 0.0, 0.6 + 1.25 * i as f32, books);
    }
    b.mesh()
}

/// A laptop on the table (top at y = 0.76), facing +z (`facing` 1) or -z: base and keys
/// axis-aligned, the lid tilted. 83 boxes.
fn laptop(b: &mut Builder, x: f32, z: f32, facing: f32) {
    let y = 0.76;
    b.cuboid([x - 0.17, y, z - 0.12], [x + 0.17, y + 0.02, z + 0.12]);
    for r in 0..5 {
        for c in 0..16 {
            let kx = x - 0.15 + 0.019 * c as f32;
            let kz = z + facing * (-0.09 + 0.022 * r as f32);
            b.cuboid(
                [kx, y + 0.02, kz - 0.008],
                [kx + 0.016, y + 0.025, kz + 0.008],
            );
        }
    }
    b.turned_box(
        [x, y + 0.13, z - facing * 0.14],
        [0.17, 0.12, 0.006],
        if facing > 0.0 {
            0.0
        } else {
            std::f32::consts::PI
        },
        -0.25,
    );
}

/// Soda-Hall stand-in (the paper's Soda Hall: 2.2M triangles): `floors` storeys, each a grid of
/// `nx x nz` furnished rooms along corridors; walls with door openings, exterior walls with
/// windows; each room has desks, chairs, shelves of books. Mostly axis-aligned.
pub fn building(floors: u32, nx: u32, nz: u32) -> Mesh {
    let mut b = Builder::default();
    let mut rng = Rng::new(2_200_000);
    let (rw, rd, h, t) = (4.0f32, 5.0f32, 3.0f32, 0.15f32);
    let corridor = 2.0f32;
    // Rooms in pairs of rows facing a corridor: row pair p spans z in [p*(2rd+corridor), ..).
    let pair = 2.0 * rd + corridor;
    let w = nx as f32 * rw;
    let d = (nz / 2) as f32 * pair;
    for f in 0..floors {
        let y0 = f as f32 * h;
        b.cuboid([-t, y0 - t, -t], [w + t, y0, d + t]); // slab
        for row in 0..nz {
            let p = row / 2;
            let z0 = p as f32 * pair + if row % 2 == 0 { 0.0 } else { rd + corridor };
            // Corridor-side wall of this row, with a door per room.
            let zc = if row % 2 == 0 { z0 + rd } else { z0 };
            for i in 0..nx {
                let x0 = i as f32 * rw;
                b.cuboid([x0, y0, zc - 0.5 * t], [x0 + 2.6, y0 + h, zc + 0.5 * t]);
                b.cuboid(
                    [x0 + 3.6, y0, zc - 0.5 * t],
                    [x0 + rw, y0 + h, zc + 0.5 * t],
                );
                b.cuboid(
                    [x0 + 2.6, y0 + 2.1, zc - 0.5 * t],
                    [x0 + 3.6, y0 + h, zc + 0.5 * t],
                );
                // The door, ajar (not axis-aligned).
                b.turned_box(
                    [x0 + 2.65 + 0.45 * 0.7, y0 + 1.05, zc + 0.45 * 0.7],
                    [0.45, 1.05, 0.02],
                    -0.8,
                    0.0,
                );
                // Partition to the next room.
                b.cuboid(
                    [x0 + rw - 0.5 * t, y0, z0],
                    [x0 + rw + 0.5 * t, y0 + h, z0 + rd],
                );
                room(&mut b, &mut rng, x0, y0, z0, row % 2 == 0);
            }
            // Exterior wall of this row (z = 0 or z = d side, else the row pair's back), windows.
            let ze = if row % 2 == 0 { z0 } else { z0 + rd };
            for i in 0..nx {
                let x0 = i as f32 * rw;
                b.cuboid([x0, y0, ze - 0.5 * t], [x0 + 0.5, y0 + h, ze + 0.5 * t]);
                b.cuboid(
                    [x0 + 3.5, y0, ze - 0.5 * t],
                    [x0 + rw, y0 + h, ze + 0.5 * t],
                );
                b.cuboid(
                    [x0 + 0.5, y0, ze - 0.5 * t],
                    [x0 + 3.5, y0 + 0.9, ze + 0.5 * t],
                );
                b.cuboid(
                    [x0 + 0.5, y0 + 2.4, ze - 0.5 * t],
                    [x0 + 3.5, y0 + h, ze + 0.5 * t],
                );
                for m in 1..4 {
                    let xm = x0 + 0.5 + 0.75 * m as f32;
                    b.cuboid(
                        [xm - 0.02, y0 + 0.9, ze - 0.03],
                        [xm + 0.02, y0 + 2.4, ze + 0.03],
                    );
                }
            }
        }
        // Stairwell: a flight of steps per floor (axis-aligned) and a slanted stringer.
        for s in 0..18 {
            let x = w + 0.5 + 0.28 * s as f32;
            let y = y0 + (h / 18.0) * s as f32;
            b.cuboid([x, y, 0.0], [x + 0.28, y + h / 18.0, 1.2]);
        }
        b.turned_box([w + 3.0, y0 + 1.5, 0.0], [2.6, 0.05, 0.05], 0.0, 0.0);
    }
    b.cuboid(
        [-t, floors as f32 * h, -t],
        [w + t, floors as f32 * h + t, d + t],
    ); // roof
    b.mesh()
}

/// One office: 2 desks (top, legs, a drawer block), 2 chairs, 2 shelves, a monitor per desk.
fn room(b: &mut Builder, rng: &mut Rng, x0: f32, y0: f32, z0: f32, door_high_z: bool) {
    // Furniture in a local frame: walls at z0 (exterior side when door_high_z) and z0 + 5.
    let zin = if door_high_z { z0 + 0.8 } else { z0 + 4.2 };
    for k in 0..2 {
        let x = x0 + 0.3 + 1.8 * k as f32;
        let zt = if door_high_z { zin } else { zin - 0.8 };
        b.cuboid([x, y0 + 0.72, zt], [x + 1.5, y0 + 0.75, zt + 0.8]);
        for (dx, dz) in [(0.03, 0.03), (1.43, 0.03), (0.03, 0.73), (1.43, 0.73)] {
            b.cuboid(
                [x + dx, y0, zt + dz],
                [x + dx + 0.04, y0 + 0.72, zt + dz + 0.04],
            );
        }
        b.cuboid([x + 1.0, y0, zt + 0.1], [x + 1.4, y0 + 0.7, zt + 0.7]);
        for dr in 0..3 {
            let y = y0 + 0.05 + 0.22 * dr as f32;
            b.cuboid([x + 1.1, y + 0.08, zt + 0.08], [x + 1.3, y + 0.1, zt + 0.1]);
        }
        // Monitor, turned a little.
        b.turned_box(
            [x + 0.6, y0 + 1.0, zt + 0.4],
            [0.25, 0.18, 0.02],
            rng.range(-0.3, 0.3),
            0.0,
        );
        let zc = if door_high_z { zt + 1.1 } else { zt - 0.3 };
        let yaw = if door_high_z {
            std::f32::consts::PI
        } else {
            0.0
        } + rng.range(-0.4, 0.4);
        chair_at(b, x + 0.6, y0, zc, yaw);
    }
    // Shelves against the partition walls.
    let zs = if door_high_z { z0 + 2.6 } else { z0 + 1.2 };
    shelf_side(b, rng, x0 + 0.1, y0, zs, 44);
    shelf_side(b, rng, x0 + 3.6, y0, zs, 44);
}

fn chair_at(b: &mut Builder, x: f32, y0: f32, z: f32, yaw: f32) {
    let (s, c) = yaw.sin_cos();
    b.cuboid(
        [x - 0.22, y0 + 0.45, z - 0.22],
        [x + 0.22, y0 + 0.5, z + 0.22],
    );
    b.cylinder([x, y0, z], 0.03, 0.45, 8);
    b.cuboid([x - 0.3, y0, z - 0.03], [x + 0.3, y0 + 0.04, z + 0.03]);
    b.cuboid([x - 0.03, y0, z - 0.3], [x + 0.03, y0 + 0.04, z + 0.3]);
    b.turned_box(
        [x - s * 0.22, y0 + 0.8, z - c * 0.22],
        [0.2, 0.28, 0.02],
        yaw,
        -0.12,
    );
}

/// A shelf standing against a partition (x = const wall), books along z.
fn shelf_side(b: &mut Builder, rng: &mut Rng, x0: f32, y0: f32, z0: f32, books: u32) {
    let (dep, len, boards) = (0.3f32, 1.2f32, 5u32);
    b.cuboid([x0, y0, z0], [x0 + dep, y0 + 2.0, z0 + 0.02]);
    b.cuboid([x0, y0, z0 + len - 0.02], [x0 + dep, y0 + 2.0, z0 + len]);
    for k in 0..boards {
        let y = y0 + 0.4 * k as f32;
        b.cuboid([x0, y, z0], [x0 + dep, y + 0.02, z0 + len]);
    }
    let per = books / (boards - 1);
    for k in 0..boards - 1 {
        let y = y0 + 0.4 * k as f32 + 0.02;
        let bw = (len - 0.06) / per as f32;
        for m in 0..per {
            let z = z0 + 0.03 + bw * m as f32;
            let hgt = rng.range(0.2, 0.34);
            let dd = rng.range(0.15, 0.25);
            b.cuboid(
                [x0 + 0.02, y, z + 0.05 * bw],
                [x0 + 0.02 + dd, y + hgt, z + 0.95 * bw],
            );
        }
    }
}

/// Writes a mesh as Wavefront OBJ (for the Embree bench, which reads OBJ).
pub fn write_obj(mesh: &Mesh, path: &Path) {
    let f = std::fs::File::create(path).unwrap();
    let mut w = std::io::BufWriter::with_capacity(1 << 20, f);
    for p in mesh.vertices().unwrap() {
        writeln!(w, "v {} {} {}", p[0], p[1], p[2]).unwrap();
    }
    for t in mesh.triangles().unwrap() {
        writeln!(w, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1).unwrap();
    }
}
