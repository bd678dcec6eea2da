//! Mesh input through `kdr_scene_add_triangles` with arbitrary vertices, indices, strides and
//! counts (including counts whose byte size overflows, which must be refused before anything is
//! read), several meshes per scene, then a build with arbitrary options and rays of arbitrary
//! values (NaN, infinities, denormals, 1e38). Some meshes are added with
//! `kdr_scene_add_shared_triangles` instead (the same checks; the scene then reads the arrays in
//! place, which stay alive until it is destroyed). Some meshes are hostile shapes made from a
//! few bytes (fans, needles through one point, coincident triangles: issue 16), whose build must
//! stay within the reference budget.
#![no_main]

#[path = "common.rs"]
mod common;
use common::*;
use kdray::ffi::*;
use libfuzzer_sys::fuzz_target;

/// A hostile shape of up to 4,000 triangles from a few bytes: a polygon fan (one n-gon as an
/// OBJ loader triangulates it), a disc fan around a hub, needles crossing near one point, or
/// copies of one triangle; scaled and moved by fuzzed floats (which may make it invalid).
fn hostile(b: &mut Bytes) -> (Vec<f32>, Vec<u32>) {
    let kind = b.u8() % 4;
    let n = 3 + (u16::from_le_bytes([b.u8(), b.u8()]) % 4000) as usize;
    let (scale, shift) = (b.f32(), b.f32());
    let mut seed = b.u32() as u64 | 1;
    let mut rnd = || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 40) as f32 / (1u64 << 24) as f32 - 0.5
    };
    let mut v: Vec<[f32; 3]> = Vec::new();
    let mut idx: Vec<u32> = Vec::new();
    let ring = |i: usize, n: usize| {
        let a = std::f32::consts::TAU * i as f32 / n as f32;
        [a.cos(), a.sin(), 0.0]
    };
    match kind {
        0 => {
            v.extend((0..n).map(|i| ring(i, n)));
            idx.extend((1..n as u32 - 1).flat_map(|i| [0, i, i + 1]));
        }
        1 => {
            v.push([0.0; 3]);
            v.extend((0..n).map(|i| ring(i, n)));
            idx.extend((0..n as u32).flat_map(|i| [0, 1 + i, 1 + (i + 1) % n as u32]));
        }
        2 => {
            for i in 0..n as u32 {
                let c = [rnd() * 1e-3, rnd() * 1e-3, rnd() * 1e-3];
                let d = [rnd(), rnd(), rnd()];
                let w = [rnd(), rnd(), rnd()];
                v.push([0, 1, 2].map(|a| c[a] - d[a]));
                v.push([0, 1, 2].map(|a| c[a] + d[a]));
                v.push([0, 1, 2].map(|a| c[a] + d[a] + 0.01 * w[a]));
                idx.extend([3 * i, 3 * i + 1, 3 * i + 2]);
            }
        }
        _ => {
            v.extend([[0.1, 0.2, 0.3], [1.0, 0.1, 0.2], [0.3, 0.9, 0.5]]);
            idx.extend((0..n).flat_map(|_| [0, 1, 2]));
        }
    }
    let flat = v.iter().flatten().map(|c| c * scale + shift).collect();
    (flat, idx)
}

/// The arrays of meshes added with `kdr_scene_add_shared_triangles`, which the scenes read in
/// place: kept until every scene is destroyed.
type Kept = Vec<(Vec<f32>, Vec<u32>)>;

/// A call that adds a mesh from strided vertices and indices.
type AddFn =
    unsafe extern "C" fn(*mut KdrScene, *const f32, usize, usize, *const u32, usize, *mut u32) -> KdrStatus;

/// The copying call, or the shared-buffer one (which takes and checks the same arguments).
fn add_fn(shared: bool) -> AddFn {
    if shared {
        kdr_scene_add_shared_triangles
    } else {
        kdr_scene_add_triangles
    }
}

/// Whether the mesh was added. Its arrays go to `kept` (a shared mesh reads them later).
fn add_mesh(s: &Scene, b: &mut Bytes, next_id: &mut u32, kept: &mut Kept) -> bool {
    if let Some(&m) = b.0.first().filter(|&&m| m >= 240) {
        b.u8();
        let (vertices, indices) = hostile(b);
        let mut id = 777;
        // SAFETY: live scene; the buffers hold the counts at 12 bytes per vertex, and are kept
        // alive and unchanged until the scenes are destroyed.
        let st = no_internal(unsafe {
            add_fn(m >= 248)(
                s.0,
                vertices.as_ptr(),
                vertices.len() / 3,
                12,
                indices.as_ptr(),
                indices.len() / 3,
                &mut id,
            )
        });
        kept.push((vertices, indices));
        if st == KdrStatus::KDR_OK {
            assert_eq!(id, *next_id, "mesh ids are 0, 1, 2, ... in call order");
            *next_id += 1;
        }
        return st == KdrStatus::KDR_OK;
    }
    let vertex_count = (b.u8() % 24) as usize;
    let stride = (b.u8() % 40) as usize;
    let triangle_count = (b.u8() % 24) as usize;
    let mode = b.u8();
    // The buffers always hold what the counts claim at the stride (or at 12 bytes when the
    // stride is invalid and must be refused first), so a call that reads them stays in bounds.
    let floats_per_vertex = stride.max(12).div_ceil(4);
    let vertices: Vec<f32> = (0..vertex_count * floats_per_vertex)
        .map(|_| b.f32())
        .collect();
    let indices: Vec<u32> = (0..3 * triangle_count)
        .map(|_| {
            let x = b.u8();
            match x {
                // Mostly in range, sometimes just past it, sometimes anything.
                0..=199 => (x as usize % vertex_count.max(1)) as u32,
                200..=249 => vertex_count as u32 + (x - 200) as u32,
                _ => u32::MAX - (x - 250) as u32,
            }
        })
        .collect();
    let (vc, tc, vp, ip) = match mode % 8 {
        // Counts so large that their byte size overflows: refused before any read.
        0 => (
            usize::MAX,
            triangle_count,
            vertices.as_ptr(),
            indices.as_ptr(),
        ),
        1 => (
            vertex_count,
            usize::MAX / 2 + 1,
            vertices.as_ptr(),
            indices.as_ptr(),
        ),
        // NULL with a count of zero is allowed; NULL with a count is an error.
        2 => (0, triangle_count, std::ptr::null(), indices.as_ptr()),
        3 => (vertex_count, 0, vertices.as_ptr(), std::ptr::null()),
        4 => (
            vertex_count.max(1),
            triangle_count,
            std::ptr::null(),
            indices.as_ptr(),
        ),
        _ => (
            vertex_count,
            triangle_count,
            vertices.as_ptr(),
            indices.as_ptr(),
        ),
    };
    // Keep in-bounds reads: with an in-range stride the buffer covers `vc` vertices.
    let stride_arg = if mode % 8 == 0 {
        stride.max(12) & !3
    } else if stride >= 12 && stride % 4 == 0 {
        stride
    } else if mode & 8 != 0 {
        stride // below 12 or not a multiple of 4: refused
    } else {
        12
    };
    let mut id = 777;
    // SAFETY: live scene; where the counts are small, the buffers hold them at this stride
    // (floats_per_vertex * 4 >= stride_arg); huge counts overflow and are refused unread. The
    // buffers are kept alive and unchanged until the scenes are destroyed.
    let add = add_fn(mode & 16 != 0);
    let st = no_internal(unsafe { add(s.0, vp, vc, stride_arg, ip, tc, &mut id) });
    kept.push((vertices, indices));
    if st == KdrStatus::KDR_OK {
        assert_eq!(id, *next_id, "mesh ids are 0, 1, 2, ... in call order");
        *next_id += 1;
        true
    } else {
        assert_eq!(id, 777, "failed call wrote its out-pointer");
        false
    }
}

fuzz_target!(|data: &[u8]| {
    let mut b = Bytes(data);
    // Declared before the scene: dropped after it.
    let mut kept = Kept::new();
    let s = Scene::new();
    let meshes = 1 + b.u8() % 3;
    let mut next_id = 0;
    for _ in 0..meshes {
        add_mesh(&s, &mut b, &mut next_id, &mut kept);
    }
    let built = build(&s, &mut b) == KdrStatus::KDR_OK;
    trace(&s, &mut b, built);
    if built && b.u8() & 1 != 0 {
        // Adding to a built scene unbuilds it; tracing it is then an error until rebuilt.
        // A failed add changes nothing, and a failed build leaves a built scene built.
        let added = add_mesh(&s, &mut b, &mut next_id, &mut kept);
        let rebuilt = build(&s, &mut b) == KdrStatus::KDR_OK;
        trace(&s, &mut b, rebuilt || !added);
    }
    instanced(&s, &mut b);
});

/// The scene (if built) instanced twice under fuzzed transforms in a scene of its own, traced
/// through every call (which must agree); then the child rebuilt, after which the instancing
/// scene must refuse to trace until it is built again.
fn instanced(s: &Scene, b: &mut Bytes) {
    let parent = Scene::new();
    let mut placed = false;
    for _ in 0..2 {
        let xfm: [f32; 12] = std::array::from_fn(|_| b.f32());
        let mut id = 0;
        // SAFETY: live scenes, 12 floats, a valid out-pointer.
        let st = no_internal(unsafe { kdr_scene_add_instance(parent.0, s.0, xfm.as_ptr(), &mut id) });
        placed |= st == KdrStatus::KDR_OK;
    }
    if !placed {
        return;
    }
    // SAFETY: live scene, default options.
    let built = no_internal(unsafe { kdr_scene_build(parent.0, std::ptr::null()) }) == KdrStatus::KDR_OK;
    trace(&parent, b, built);
    if built && b.u8() & 1 != 0 {
        // SAFETY: live scene, default options.
        if no_internal(unsafe { kdr_scene_build(s.0, std::ptr::null()) }) == KdrStatus::KDR_OK {
            trace(&parent, b, false);
        }
    }
}
