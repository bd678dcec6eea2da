//! Mesh input through `kdr_scene_add_triangles` with arbitrary vertices, indices, strides and
//! counts (including counts whose byte size overflows, which must be refused before anything is
//! read), several meshes per scene, then a build with arbitrary options and rays of arbitrary
//! values (NaN, infinities, denormals, 1e38).
#![no_main]

#[path = "common.rs"]
mod common;
use common::*;
use kdray::ffi::*;
use libfuzzer_sys::fuzz_target;

/// Whether the mesh was added.
fn add_mesh(s: &Scene, b: &mut Bytes, next_id: &mut u32) -> bool {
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
    // (floats_per_vertex * 4 >= stride_arg); huge counts overflow and are refused unread.
    let st =
        no_internal(unsafe { kdr_scene_add_triangles(s.0, vp, vc, stride_arg, ip, tc, &mut id) });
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
    let s = Scene::new();
    let meshes = 1 + b.u8() % 3;
    let mut next_id = 0;
    for _ in 0..meshes {
        add_mesh(&s, &mut b, &mut next_id);
    }
    let built = build(&s, &mut b) == KdrStatus::KDR_OK;
    trace(&s, &mut b, built);
    if built && b.u8() & 1 != 0 {
        // Adding to a built scene unbuilds it; tracing it is then an error until rebuilt.
        // A failed add changes nothing, and a failed build leaves a built scene built.
        let added = add_mesh(&s, &mut b, &mut next_id);
        let rebuilt = build(&s, &mut b) == KdrStatus::KDR_OK;
        trace(&s, &mut b, rebuilt || !added);
    }
});
