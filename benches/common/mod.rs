//! Shared by the paper benches: the workload (pinhole camera, 4x4 tiles, one shadow ray per hit,
//! 2 threads, packets), statistics (median and spread), and the procedural scenes that stand in
//! for the paper's models we have no copy of. Every generator is deterministic, so a figure
//! can be re-measured on the same triangles.

#![allow(dead_code)] // each bench binary uses a different part

pub mod scenes;

use kdray::{Hit, HitPacket16, Ray, RayPacket16, Scene};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::time::Instant;

/// Tracing threads, as in the paper's and the Embree bench's workload.
pub const THREADS: usize = 2;

pub fn scenes_dir() -> PathBuf {
    std::env::var_os("KDRAY_SCENES")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/scenes"))
}

/// Where generated meshes (OBJ for the Embree bench) and smoke-mode charts go.
pub fn out_dir() -> PathBuf {
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target"));
    let d = target.join("paper");
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Median with the full range of repeated measurements.
#[derive(Clone, Copy, Debug)]
pub struct Spread {
    pub median: f64,
    pub min: f64,
    pub max: f64,
}

impl Spread {
    pub fn of(v: &[f64]) -> Spread {
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        Spread {
            median: s[s.len() / 2],
            min: s[0],
            max: s[s.len() - 1],
        }
    }
    pub fn map(self, f: impl Fn(f64) -> f64) -> Spread {
        let (a, b) = (f(self.min), f(self.max));
        Spread {
            median: f(self.median),
            min: a.min(b),
            max: a.max(b),
        }
    }
    /// "12.3 [11.9..12.8]"
    pub fn fmt(self, decimals: usize) -> String {
        format!(
            "{:.*} [{:.*}..{:.*}]",
            decimals, self.median, decimals, self.min, decimals, self.max
        )
    }
}

pub fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
pub fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
pub fn normalize(v: [f32; 3]) -> [f32; 3] {
    let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    v.map(|c| c / l)
}

pub fn bounds(scene: &Scene) -> ([f32; 3], [f32; 3]) {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for m in scene.meshes() {
        for v in m.vertices().unwrap() {
            for k in 0..3 {
                lo[k] = lo[k].min(v[k]);
                hi[k] = hi[k].max(v[k]);
            }
        }
    }
    (lo, hi)
}

/// Pinhole camera (40-degree field of view) and point light.
#[derive(Clone, Copy, Debug)]
pub struct View {
    pub eye: [f32; 3],
    fwd: [f32; 3],
    right: [f32; 3],
    up: [f32; 3],
    pub light: [f32; 3],
    /// Shadow rays start this far from the hit (1e-4 of the scene's size).
    pub eps: f32,
    pub size: u32,
}

impl View {
    /// Looking from `eye` at `at`; `scale` sets the shadow-ray offset.
    pub fn look_at(eye: [f32; 3], at: [f32; 3], light: [f32; 3], scale: f32, size: u32) -> View {
        let fwd = normalize(sub(at, eye));
        let right = normalize(cross(fwd, [0.0, 1.0, 0.0]));
        let up = cross(right, fwd);
        let s = (20.0f32).to_radians().tan();
        View {
            eye,
            fwd,
            right: right.map(|x| x * s),
            up: up.map(|x| x * s),
            light,
            eps: 1e-4 * scale,
            size,
        }
    }

    /// The framing of `benches/packet.rs`: the box from the front (+z), slightly from above,
    /// the light above and to the right of the camera.
    pub fn framing(scene: &Scene, size: u32) -> View {
        let (lo, hi) = bounds(scene);
        let c = [0, 1, 2].map(|k| 0.5 * (lo[k] + hi[k]));
        let r = (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f32::max);
        let eye = [c[0] + 0.1 * r, c[1] + 0.2 * r, c[2] + 1.5 * r];
        let light = [c[0] + r, c[1] + 2.0 * r, c[2] + 1.5 * r];
        View::look_at(eye, c, light, r, size)
    }

    pub fn primary(&self, x: u32, y: u32) -> Ray {
        let px = 2.0 * (x as f32 + 0.5) / self.size as f32 - 1.0;
        let py = 1.0 - 2.0 * (y as f32 + 0.5) / self.size as f32;
        let d = [0, 1, 2].map(|k| self.fwd[k] + px * self.right[k] + py * self.up[k]);
        Ray::new(self.eye, d)
    }

    /// Shadow ray from the hit of `r` toward the light (not normalised: t in (0, 1)).
    pub fn shadow(&self, r: &Ray, h: &Hit) -> Ray {
        let p = [0, 1, 2].map(|k| r.org[k] + h.t * r.dir[k]);
        let d = sub(self.light, p);
        let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        Ray {
            org: p,
            tnear: self.eps / len,
            dir: d,
            tfar: 1.0 - self.eps / len,
        }
    }

    pub fn tiles(&self) -> usize {
        (self.size as usize / 4).pow(2)
    }

    pub fn tile(&self, t: usize) -> [Ray; 16] {
        let per_row = self.size as usize / 4;
        let (tx, ty) = ((t % per_row) as u32 * 4, (t / per_row) as u32 * 4);
        std::array::from_fn(|i| self.primary(tx + i as u32 % 4, ty + i as u32 / 4))
    }
}

/// One tile: primary packet, then the shadow packet of its hits. Calls `seen` with each
/// primary hit. Returns the rays traced.
pub fn trace_tile(
    scene: &Scene,
    view: &View,
    t: usize,
    flags: u32,
    mut seen: impl FnMut(usize, &Hit),
) -> u64 {
    let tile = view.tile(t);
    let mut rp = RayPacket16::default();
    for (i, r) in tile.iter().enumerate() {
        rp.set(i, r);
    }
    let mut hp = HitPacket16::default();
    scene.intersect16(&[true; 16], &rp, &mut hp, flags).unwrap();
    let mut valid = [false; 16];
    let mut sp = RayPacket16::default();
    for i in 0..16 {
        let h = hp.get(i);
        seen(i, &h);
        if h.is_hit() {
            valid[i] = true;
            sp.set(i, &view.shadow(&tile[i], &h));
        }
    }
    let mut o = [false; 16];
    scene.occluded16(&valid, &sp, &mut o, flags).unwrap();
    16 + valid.iter().filter(|&&v| v).count() as u64
}

/// This thread's CPU time so far, in seconds (Linux: `/proc/thread-self/schedstat`, whose first
/// field is nanoseconds on the CPU); `None` elsewhere.
pub fn thread_cpu() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    Some(s.split_whitespace().next()?.parse::<f64>().ok()? * 1e-9)
}

/// One traced frame.
#[derive(Clone, Copy, Debug)]
pub struct Frame {
    /// Wall clock.
    pub secs: f64,
    /// CPU seconds of the tracing threads over `THREADS`: the wall time the frame would take
    /// if other load on the machine only stole time slices (0 where unknown).
    pub cpu_secs: f64,
    pub rays: u64,
}

/// One frame with packets on `THREADS` threads.
pub fn render(scene: &Scene, view: &View, flags: u32) -> Frame {
    let next = AtomicUsize::new(0);
    let rays = AtomicU64::new(0);
    let cpu_ns = AtomicU64::new(0);
    let n = view.tiles();
    const CHUNK: usize = 64; // tiles a thread takes at once
    let t0 = Instant::now();
    std::thread::scope(|s| {
        for _ in 0..THREADS {
            s.spawn(|| {
                let mut count = 0;
                let c0 = thread_cpu();
                loop {
                    let start = next.fetch_add(CHUNK, Ordering::Relaxed);
                    if start >= n {
                        break;
                    }
                    for t in start..(start + CHUNK).min(n) {
                        count += trace_tile(scene, view, t, flags, |_, _| {});
                    }
                }
                rays.fetch_add(count, Ordering::Relaxed);
                if let (Some(a), Some(b)) = (c0, thread_cpu()) {
                    cpu_ns.fetch_add(((b - a) * 1e9) as u64, Ordering::Relaxed);
                }
            });
        }
    });
    Frame {
        secs: t0.elapsed().as_secs_f64(),
        cpu_secs: cpu_ns.into_inner() as f64 * 1e-9 / THREADS as f64,
        rays: rays.into_inner(),
    }
}

/// Axis-aligned in the TriAccel sense: the normal, computed as `TriAccel::new` does (double
/// precision from the single-precision vertices), has two zero components.
pub fn is_axis_aligned(p: [[f32; 3]; 3]) -> bool {
    let d = |i: usize, k: usize| p[i][k] as f64 - p[0][k] as f64;
    let n = [
        d(1, 1) * d(2, 2) - d(1, 2) * d(2, 1),
        d(1, 2) * d(2, 0) - d(1, 0) * d(2, 2),
        d(1, 0) * d(2, 1) - d(1, 1) * d(2, 0),
    ];
    n.iter().filter(|&&c| c == 0.0).count() >= 2 && n.iter().any(|&c| c != 0.0)
}

/// Least-squares slope of log(y) against log(x): the growth exponent of y ~ x^k.
pub fn growth_exponent(points: &[(f64, f64)]) -> f64 {
    let n = points.len() as f64;
    let (lx, ly): (Vec<f64>, Vec<f64>) = points.iter().map(|&(x, y)| (x.ln(), y.ln())).unzip();
    let mx = lx.iter().sum::<f64>() / n;
    let my = ly.iter().sum::<f64>() / n;
    let sxy: f64 = lx.iter().zip(&ly).map(|(x, y)| (x - mx) * (y - my)).sum();
    let sxx: f64 = lx.iter().map(|x| (x - mx) * (x - mx)).sum();
    sxy / sxx
}

/// CPU model, cores and the kernel ISA in use, for the head of every report.
pub fn machine() -> String {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let model = info
        .lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split(':').nth(1))
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    let load: Vec<&str> = load.split_whitespace().take(3).collect();
    format!(
        "{model}, {cores} logical cores, kdray ISA {}, load average {}",
        kdray::kernels::isa_name(),
        load.join(" ")
    )
}

/// The `KDRAY_ISA` values a bench runs its child processes with (the kernel width is chosen once
/// per process): the one `KDRAY_ISA` forces, else every width this CPU has, widest first.
pub fn child_isas() -> Vec<String> {
    use kdray::kernels::dispatch::{CpuFeatures, Isa};
    if let Some(v) = std::env::var("KDRAY_ISA").ok().filter(|v| !v.is_empty()) {
        return vec![v];
    }
    let cpu = CpuFeatures::detect();
    Isa::ALL
        .iter()
        .rev()
        .filter(|&&i| cpu.has(i))
        .map(|i| match i {
            Isa::Sse41 => "sse".to_string(),
            other => other.name().to_string(),
        })
        .collect()
}
