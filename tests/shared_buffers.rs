//! Shared buffers (issue 30): a mesh over the caller's arrays ([`Mesh::shared`]; in C
//! `kdr_scene_add_shared_triangles`, covered by `c_tests/test_api.c`) is read in place, never
//! copied, and traced with the same hits, bit for bit, as a copy of it on every path,
//! intersector and structure set; moved with [`Scene::set_shared_buffers`]; its indices checked
//! when it is added and again at each build.

mod common;
use common::brute::key;
use common::*;
use kdray::{
    BuildOptions, ErrorKind, HitPacket16, Intersector, Mesh, MeshBuffers, Ray, RayPacket16, Scene,
    StructureSet,
};
use std::sync::Arc;
use std::sync::atomic::{AtomicU32, Ordering};

/// A renderer's arrays: vertices, and indices it may rewrite (atomics: a test changes them
/// between builds while the scene holds them).
struct Arrays {
    vertices: Vec<[f32; 3]>,
    indices: Vec<[AtomicU32; 3]>,
}

impl Arrays {
    fn of(m: &Mesh) -> Arc<Arrays> {
        Arc::new(Arrays {
            vertices: m.vertices().unwrap().to_vec(),
            indices: m
                .triangles()
                .unwrap()
                .iter()
                .map(|t| t.map(AtomicU32::new))
                .collect(),
        })
    }
}

impl MeshBuffers for Arrays {
    fn vertex_count(&self) -> usize {
        self.vertices.len()
    }
    fn triangle_count(&self) -> usize {
        self.indices.len()
    }
    fn vertex(&self, i: usize) -> [f32; 3] {
        self.vertices[i]
    }
    fn indices(&self, t: usize) -> [u32; 3] {
        self.indices[t]
            .each_ref()
            .map(|i| i.load(Ordering::Relaxed))
    }
}

/// A sphere, a floor under it and a soup of slivers through both: shared edges and vertices,
/// and triangles of every orientation.
fn meshes() -> Vec<Mesh> {
    let mut rng = Rng::new(30);
    vec![
        uv_sphere(16, [0.0; 3], 1.0),
        grid(10, 1, -1.2, 4.0),
        soup(300, 2.5, &mut rng),
    ]
}

fn scene(meshes: &[Mesh], shared: bool, options: &BuildOptions) -> Scene {
    let mut s = Scene::new();
    for m in meshes {
        let m = if shared {
            Mesh::shared(Arrays::of(m)).unwrap()
        } else {
            m.clone()
        };
        s.add_mesh(m).unwrap();
    }
    s.build(options).unwrap();
    s
}

fn rays() -> Vec<Ray> {
    let mut rays = random_rays([-2.0; 3], [2.0; 3], 400, 11);
    rays.extend(camera_rays([-1.5; 3], [1.5; 3], 20));
    rays
}

/// Every path's hits of `a` and `b`, compared bit for bit.
fn assert_same_hits(a: &Scene, b: &Scene, rays: &[Ray], what: &str) {
    for (i, r) in rays.iter().enumerate() {
        let (ha, hb) = (a.intersect1(r, 0).unwrap(), b.intersect1(r, 0).unwrap());
        assert_eq!(key(&ha), key(&hb), "{what}: intersect1 of ray {i}");
        assert_eq!(
            ha.ng.map(f32::to_bits),
            hb.ng.map(f32::to_bits),
            "{what}: ng {i}"
        );
        assert_eq!(
            a.occluded1(r, 0).unwrap(),
            b.occluded1(r, 0).unwrap(),
            "{what}: occluded1 of ray {i}"
        );
    }
    for chunk in rays.chunks(16) {
        let (p, valid) = RayPacket16::from_rays(chunk);
        let (mut ha, mut hb) = (HitPacket16::default(), HitPacket16::default());
        a.intersect16(&valid, &p, &mut ha, 0).unwrap();
        b.intersect16(&valid, &p, &mut hb, 0).unwrap();
        let bits = |h: &HitPacket16| {
            (
                h.t.map(f32::to_bits),
                h.u.map(f32::to_bits),
                h.v.map(f32::to_bits),
                h.prim_id,
                h.geom_id,
            )
        };
        assert_eq!(bits(&ha), bits(&hb), "{what}: intersect16");
        let (mut oa, mut ob) = ([false; 16], [false; 16]);
        a.occluded16(&valid, &p, &mut oa, 0).unwrap();
        b.occluded16(&valid, &p, &mut ob, 0).unwrap();
        assert_eq!(oa, ob, "{what}: occluded16");
    }
    let mut ha = vec![kdray::Hit::MISS; rays.len()];
    let mut hb = ha.clone();
    a.intersect_stream(rays, &mut ha, 0).unwrap();
    b.intersect_stream(rays, &mut hb, 0).unwrap();
    for (i, (x, y)) in ha.iter().zip(&hb).enumerate() {
        assert_eq!(key(x), key(y), "{what}: stream ray {i}");
    }
    let (mut oa, mut ob) = (vec![false; rays.len()], vec![false; rays.len()]);
    a.occluded_stream(rays, &mut oa, 0).unwrap();
    b.occluded_stream(rays, &mut ob, 0).unwrap();
    assert_eq!(oa, ob, "{what}: occluded stream");
}

#[test]
fn shared_meshes_trace_as_copies_on_every_path() {
    let meshes = meshes();
    let rays = rays();
    let mut hits = 0;
    for intersector in Intersector::ALL {
        for structures in [
            StructureSet::BOTH,
            StructureSet::KD_TREE,
            StructureSet::WIDE_BVH,
        ] {
            let o = BuildOptions {
                intersector,
                structures,
                ..Default::default()
            };
            let (a, b) = (scene(&meshes, false, &o), scene(&meshes, true, &o));
            let what = format!("{intersector:?}, {structures:?}");
            assert_same_hits(&a, &b, &rays, &what);
            hits += rays
                .iter()
                .filter(|r| b.intersect1(r, 0).unwrap().is_hit())
                .count();
            // The shared scene holds no copy of the meshes: exactly their bytes fewer.
            let (ia, ib) = (a.info().unwrap(), b.info().unwrap());
            let copies: usize = meshes.iter().map(Mesh::bytes).sum();
            assert!(copies > 0 && b.meshes().iter().all(|m| m.bytes() == 0));
            assert_eq!(ia.bytes_total - ib.bytes_total, copies as u64, "{what}");
            assert_eq!(ia.triangles, ib.triangles);
        }
    }
    // The rays meet the meshes: the comparisons were of hits, not of misses alone.
    assert!(hits > 1000, "{hits}");
}

#[test]
fn moved_buffers_trace_as_a_fresh_scene() {
    let meshes = meshes();
    let rays = rays();
    let o = BuildOptions::default();
    let mut s = scene(&meshes, true, &o);
    for frame in 1..4 {
        // The renderer's next frame, in new arrays: the sphere squashed and moved.
        let moved: Vec<[f32; 3]> = meshes[0]
            .vertices()
            .unwrap()
            .iter()
            .map(|p| [p[0] * 1.1, p[1] * 0.8 + 0.1 * frame as f32, p[2]])
            .collect();
        let m = Mesh::new(&moved, meshes[0].triangles().unwrap()).unwrap();
        s.set_shared_buffers(0, Arrays::of(&m)).unwrap();
        assert!(!s.is_built());
        s.build(&o).unwrap();
        let mut fresh = meshes.clone();
        fresh[0] = m;
        assert_same_hits(&scene(&fresh, false, &o), &s, &rays, "moved");
    }
    // A copied mesh moves onto shared buffers the same way.
    let mut c = scene(&meshes, false, &o);
    c.set_shared_buffers(2, Arrays::of(&meshes[2])).unwrap();
    c.build(&o).unwrap();
    assert!(c.meshes()[2].is_shared());
    assert_same_hits(&scene(&meshes, false, &o), &c, &rays, "copy made shared");
}

#[test]
fn indices_are_checked_when_added_and_at_each_build() {
    let meshes = meshes();
    let o = BuildOptions::default();
    let arrays = Arrays::of(&meshes[1]);
    let n = arrays.vertices.len() as u32;
    // At the add: the first bad triangle named, nothing added.
    arrays.indices[5][1].store(n, Ordering::Relaxed);
    let mut s = Scene::new();
    s.add_mesh(meshes[0].clone()).unwrap();
    let e = Mesh::shared(arrays.clone()).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::InvalidGeometry);
    assert!(e.message().contains("triangle 5"), "{}", e.message());
    // Fixed, added, built; then broken while the scene holds it: the next build refuses,
    // naming the mesh and the triangle, and the scene stays as it was built.
    arrays.indices[5][1].store(0, Ordering::Relaxed);
    let id = s.add_mesh(Mesh::shared(arrays.clone()).unwrap()).unwrap();
    s.build(&o).unwrap();
    arrays.indices[7][2].store(n + 3, Ordering::Relaxed);
    let e = s.build(&o).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::InvalidGeometry);
    let msg = e.message();
    assert!(
        msg.contains(&format!("mesh {id}")) && msg.contains("triangle 7"),
        "{msg}"
    );
    assert!(s.is_built());
    // Traced meanwhile (the caller's bug): the triangle reads no vertex out of range; rays
    // near its edges are decided from NaN corners, and miss it.
    for r in rays() {
        s.intersect1(&r, 0).unwrap();
    }
    arrays.indices[7][2].store(1, Ordering::Relaxed);
    s.build(&o).unwrap();
}

#[test]
fn other_counts_and_copying_updates_are_refused() {
    let meshes = meshes();
    let o = BuildOptions::default();
    let mut s = scene(&meshes, true, &o);
    let e = s.set_shared_buffers(0, Arrays::of(&meshes[1])).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::InvalidArgument);
    assert!(e.message().contains("vertices and"), "{}", e.message());
    let e = s
        .update_vertices(0, meshes[0].vertices().unwrap())
        .unwrap_err();
    assert_eq!(e.kind(), ErrorKind::InvalidArgument);
    assert!(
        e.message().contains("set_shared_buffers"),
        "{}",
        e.message()
    );
    let e = s.set_shared_buffers(9, Arrays::of(&meshes[1])).unwrap_err();
    assert!(e.message().contains("geom_id 9"), "{}", e.message());
    // Nothing changed: still built, still shared.
    assert!(s.is_built() && s.meshes().iter().all(Mesh::is_shared));
}
