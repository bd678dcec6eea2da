//! Instances, in every path (single rays, packets, streams; closest hit and occlusion), against
//! a brute force: the scene's own triangles and every instance's scene tested triangle by
//! triangle with the ray moved into its space by the instance's transform, the closest kept
//! (ties: own triangles, then the lower instance id). Transforms that translate, scale
//! unevenly, rotate and mirror. Then the rules: masks hide whole instances, instances are one
//! level deep, bad transforms and unbuilt scenes are refused, and a changed instanced scene
//! makes the instancing scene refuse to trace until it is built again. The instanced scenes'
//! masks and filters apply inside the instances: against a brute force over every kernel hit
//! with the same masks and an alpha-style filter that differs per instance.

mod common;
use common::brute::{KernelCandidate, brute_force_in, candidates_in, closest_key, key};
use common::*;
use kdray::instance::Transform;
use kdray::{
    BuildOptions, Candidate, ErrorKind, Filter, Hit, HitPacket16, INVALID_ID, Intersector, Ray,
    RayPacket16, Scene, TraceArgs,
};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

/// A 3x4 row-major transform: rotation by `angle` about the unit `axis`, then scaled by `s`
/// per axis, then moved by `t`.
fn affine(axis: [f32; 3], angle: f32, s: [f32; 3], t: [f32; 3]) -> [f32; 12] {
    let [x, y, z] = axis;
    let (sn, c) = angle.sin_cos();
    let k = 1.0 - c;
    let r = [
        [c + x * x * k, x * y * k - z * sn, x * z * k + y * sn],
        [y * x * k + z * sn, c + y * y * k, y * z * k - x * sn],
        [z * x * k - y * sn, z * y * k + x * sn, c + z * z * k],
    ];
    let mut m = [0.0; 12];
    for i in 0..3 {
        for j in 0..3 {
            m[4 * i + j] = s[i] * r[i][j];
        }
        m[4 * i + 3] = t[i];
    }
    m
}

/// The transforms the tests place instances with: identity, a move, uneven scales, rotations,
/// mirrors (negative determinant), and a mix.
fn transforms() -> Vec<[f32; 12]> {
    let n = |v: [f32; 3]| {
        let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        v.map(|c| c / l)
    };
    vec![
        affine([0.0, 0.0, 1.0], 0.0, [1.0; 3], [0.0; 3]),
        affine([0.0, 0.0, 1.0], 0.0, [1.0; 3], [3.0, 0.5, -2.0]),
        affine([0.0, 1.0, 0.0], 0.0, [2.0, 0.5, 3.0], [-3.0, 0.0, 1.0]),
        affine(n([1.0, 2.0, 3.0]), 0.9, [1.0; 3], [0.0, 3.0, 0.0]),
        affine([1.0, 0.0, 0.0], 0.0, [-1.0, 1.0, 1.0], [0.0, -3.0, 0.5]),
        affine(n([-2.0, 1.0, 0.5]), 2.4, [0.7, -1.3, 1.9], [2.5, 2.5, 2.5]),
        affine(
            n([0.0, 1.0, 1.0]),
            4.0,
            [-0.25, -0.25, -0.25],
            [-2.5, 2.0, -2.5],
        ),
    ]
}

/// Two scenes to instance: a sphere and a random soup (shared edges, slivers).
fn children(intersector: Intersector) -> Vec<Scene> {
    let mut rng = Rng::new(17);
    vec![
        build_for(vec![uv_sphere(10, [0.0, 0.0, 0.0], 0.8)], intersector),
        build_for(
            vec![soup(150, 1.5, &mut rng), grid(4, 2, 0.0, 1.0)],
            intersector,
        ),
    ]
}

/// Which child and transform each instance of [`parent`] has.
fn layout() -> Vec<(usize, [f32; 12])> {
    let t = transforms();
    (0..2 * t.len()).map(|k| (k % 2, t[k / 2])).collect()
}

/// A scene with a floor of its own (mesh 0) and an instance of each child under each
/// transform.
fn parent(children: &[Scene], intersector: Intersector) -> (Scene, Vec<u32>) {
    let mut s = Scene::new();
    s.add_mesh(grid(6, 1, -4.0, 10.0)).unwrap();
    let ids = layout()
        .iter()
        .map(|(c, m)| s.add_instance(&children[*c], m).unwrap())
        .collect();
    s.build(&BuildOptions {
        intersector,
        ..BuildOptions::default()
    })
    .unwrap();
    (s, ids)
}

/// The brute force of an instanced scene: own triangles, then each instance's, as documented.
fn reference(parent: &Scene, children: &[Scene], ids: &[u32], ray: &Ray, hidden: u32) -> Hit {
    let own = brute_force_in(parent, &parent.tie_order().unwrap(), ray);
    let mut best = if hidden & 1 != 0 { Hit::MISS } else { own };
    for (k, (c, m)) in layout().iter().enumerate() {
        if hidden >> (k + 1) & 1 != 0 || !ray.is_valid() {
            continue;
        }
        let t = Transform::new(m).unwrap();
        let child = &children[*c];
        let h = brute_force_in(child, &child.tie_order().unwrap(), &t.ray_to_child(ray));
        let takes = h.is_hit()
            && (!best.is_hit()
                || h.t < best.t
                || (h.t == best.t && best.inst_id != INVALID_ID && ids[k] < best.inst_id));
        if takes {
            best = Hit {
                ng: t.normal_to_world(h.ng),
                inst_id: ids[k],
                ..h
            };
        }
    }
    best
}

fn full_key(h: &Hit) -> ((u32, u32, u32, u32, u32), u32) {
    (key(h), if h.is_hit() { h.inst_id } else { INVALID_ID })
}

/// Rays over the whole layout: a camera's, and random ones from inside it in every direction.
fn rays() -> Vec<Ray> {
    let mut rays = camera_rays([-5.0, -4.0, -5.0], [5.0, 5.0, 5.0], 28);
    rays.extend(random_rays([-4.0, -3.5, -4.0], [4.0, 4.0, 4.0], 400, 3));
    // Along the axes and the planes between them (zero direction components: the slab tests'
    // infinite reciprocals), from origins on a lattice that the instances' boxes share planes
    // with.
    let dirs = [
        [1.0, 0.0, 0.0],
        [0.0, -1.0, 0.0],
        [0.0, 0.0, 1.0],
        [0.6, 0.0, -0.8],
    ];
    for k in 0..96 {
        let c = |m: i32| ((k * m % 17) as f32 - 8.0) * 0.5;
        let org = [c(3), c(5), c(7)];
        let dir = dirs[k as usize % 4];
        rays.push(Ray::new(org, dir));
        rays.push(Ray::new(
            [
                org[0] - 6.0 * dir[0],
                org[1] - 6.0 * dir[1],
                org[2] - 6.0 * dir[2],
            ],
            dir,
        ));
    }
    rays
}

/// Every path's answers for `rays`: closest hits and occlusion, one ray at a time, in packets of
/// 16 and as a stream.
struct Traced {
    single: Vec<Hit>,
    packet: Vec<Hit>,
    stream: Vec<Hit>,
    occluded1: Vec<bool>,
    occluded16: Vec<bool>,
    occluded_stream: Vec<bool>,
}

fn trace_paths(parent: &Scene, rays: &[Ray], args: TraceArgs) -> Traced {
    let n = rays.len();
    let mut t = Traced {
        single: rays
            .iter()
            .map(|r| parent.intersect1(r, args).unwrap())
            .collect(),
        packet: Vec::with_capacity(n),
        stream: vec![Hit::MISS; n],
        occluded1: rays
            .iter()
            .map(|r| parent.occluded1(r, args).unwrap())
            .collect(),
        occluded16: Vec::with_capacity(n),
        occluded_stream: vec![false; n],
    };
    parent.intersect_stream(rays, &mut t.stream, args).unwrap();
    parent
        .occluded_stream(rays, &mut t.occluded_stream, args)
        .unwrap();
    for chunk in rays.chunks(16) {
        let (p, valid) = RayPacket16::from_rays(chunk);
        let mut ph = HitPacket16::default();
        parent.intersect16(&valid, &p, &mut ph, args).unwrap();
        let mut po = [false; 16];
        parent.occluded16(&valid, &p, &mut po, args).unwrap();
        t.packet.extend((0..chunk.len()).map(|i| ph.get(i)));
        t.occluded16.extend(&po[..chunk.len()]);
    }
    t
}

impl Traced {
    /// Every path gave ray `k` the hit `want` and the occlusion `blocked`.
    fn check(&self, k: usize, r: &Ray, want: FullKey, blocked: bool) {
        assert_eq!(
            full_key(&self.single[k]),
            want,
            "intersect1 {r:?}: {:?}",
            self.single[k]
        );
        assert_eq!(
            full_key(&self.packet[k]),
            want,
            "intersect16 lane {} {r:?}",
            k % 16
        );
        assert_eq!(full_key(&self.stream[k]), want, "stream {r:?}");
        assert_eq!(self.occluded1[k], blocked, "occluded1 {r:?}");
        assert_eq!(self.occluded16[k], blocked, "occluded16 {r:?}");
        assert_eq!(self.occluded_stream[k], blocked, "occluded stream {r:?}");
    }
}

/// Every path against the reference, with ray mask `mask` (bit 0 of `hidden`: the own mesh is
/// hidden, bit k + 1: instance k).
fn check_paths(parent: &Scene, children: &[Scene], ids: &[u32], mask: u32, hidden: u32) {
    let rays = rays();
    let traced = trace_paths(parent, &rays, TraceArgs::default().with_mask(mask));
    let mut instanced = 0;
    for (k, r) in rays.iter().enumerate() {
        let want = reference(parent, children, ids, r, hidden);
        traced.check(k, r, full_key(&want), want.is_hit());
        assert_eq!(traced.single[k].ng, want.ng, "normal {r:?}");
        instanced += (want.is_hit() && want.inst_id != INVALID_ID) as usize;
    }
    assert!(
        instanced > rays.len() / 8,
        "{instanced} instance hits of {}",
        rays.len()
    );
}

#[test]
fn instances_match_the_brute_force_in_every_path() {
    for intersector in [Intersector::TriaccelPluecker, Intersector::Watertight] {
        let children = children(intersector);
        let (parent, ids) = parent(&children, intersector);
        assert_eq!(parent.info().unwrap().instances, ids.len() as u64);
        check_paths(&parent, &children, &ids, !0, 0);
    }
}

/// The world normal follows the transformed triangle's winding (mirrors flip it).
#[test]
fn normals_follow_the_transformed_triangles() {
    let children = children(Intersector::default());
    let (parent, _) = parent(&children, Intersector::default());
    let layout = layout();
    let mut checked = 0;
    for r in rays() {
        let h = parent.intersect1(&r, 0).unwrap();
        if !h.is_hit() || h.inst_id == INVALID_ID {
            continue;
        }
        let (c, m) = layout[(h.inst_id - 1) as usize];
        let tri = children[c].meshes()[h.geom_id as usize].triangle(h.prim_id as usize);
        let w = tri.map(|p| {
            glam::Vec3::new(
                m[0] * p.x + m[1] * p.y + m[2] * p.z + m[3],
                m[4] * p.x + m[5] * p.y + m[6] * p.z + m[7],
                m[8] * p.x + m[9] * p.y + m[10] * p.z + m[11],
            )
        });
        let n = (w[1] - w[0]).cross(w[2] - w[0]).normalize();
        let ng = glam::Vec3::from(h.ng).normalize();
        assert!(n.dot(ng) > 0.999, "{n} vs {ng} in instance {}", h.inst_id);
        // The hit point is on the world triangle.
        let p = glam::Vec3::from(r.org) + h.t * glam::Vec3::from(r.dir);
        let q = w[0] * (1.0 - h.u - h.v) + w[1] * h.u + w[2] * h.v;
        assert!((p - q).length() < 1e-3 * (1.0 + p.length()), "{p} vs {q}");
        checked += 1;
    }
    assert!(checked > 100, "{checked}");
}

#[test]
fn masks_hide_whole_instances() {
    let children = children(Intersector::default());
    let (mut parent, ids) = parent(&children, Intersector::default());
    // The floor and every third instance get bit 2 only.
    let mut hidden = 0u32;
    parent.set_mesh_mask(0, 0b10).unwrap();
    hidden |= 1;
    for (k, &id) in ids.iter().enumerate().filter(|(k, _)| k % 3 == 0) {
        parent.set_mesh_mask(id, 0b10).unwrap();
        hidden |= 1 << (k + 1);
    }
    check_paths(&parent, &children, &ids, 0b01, hidden);
    check_paths(&parent, &children, &ids, 0b11, 0);
    // A filter is per mesh: refused on an instance.
    let f: kdray::Filter = std::sync::Arc::new(|_: &kdray::Candidate| true);
    let e = parent.set_mesh_filter(ids[0], Some(f)).unwrap_err();
    assert!(e.message().contains("is an instance"), "{}", e.message());
}

#[test]
fn a_changed_instanced_scene_is_reported_until_the_scene_is_built_again() {
    let mut children = children(Intersector::default());
    let (mut parent, ids) = parent(&children, Intersector::default());
    let r = Ray::new([0.0, 5.0, 0.0], [0.0, -1.0, 0.0]);
    parent.intersect1(&r, 0).unwrap();
    // Rebuilt: every trace call refuses, naming the instance.
    children[0].build(&BuildOptions::default()).unwrap();
    let e = parent.intersect1(&r, 0).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::InvalidState);
    assert!(e.message().starts_with("instance "), "{}", e.message());
    assert!(parent.occluded1(&r, 0).is_err());
    let (p, valid) = RayPacket16::from_rays(&[r]);
    assert!(
        parent
            .intersect16(&valid, &p, &mut HitPacket16::default(), 0)
            .is_err()
    );
    assert!(parent.occluded16(&valid, &p, &mut [false; 16], 0).is_err());
    assert!(parent.intersect_stream(&[r], &mut [Hit::MISS], 0).is_err());
    assert!(parent.occluded_stream(&[r], &mut [false], 0).is_err());
    // Built again: it takes the child's new build and traces.
    parent.build(&BuildOptions::default()).unwrap();
    check_paths(&parent, &children, &ids, !0, 0);
    // A child given a mesh is unbuilt: the parent refuses, and cannot be built until the child is.
    children[1].add_mesh(grid(2, 0, 9.0, 1.0)).unwrap();
    assert_eq!(
        parent.intersect1(&r, 0).unwrap_err().kind(),
        ErrorKind::InvalidState
    );
    let e = parent.build(&BuildOptions::default()).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::InvalidState);
    assert!(e.message().contains("not built"), "{}", e.message());
    // The failed build changed nothing: still refusing, still unbuilt-by-staleness.
    assert!(parent.intersect1(&r, 0).is_err());
    children[1].build(&BuildOptions::default()).unwrap();
    parent.build(&BuildOptions::default()).unwrap();
    check_paths(&parent, &children, &ids, !0, 0);
    // A dropped child: the parent refuses to trace and to build.
    let gone = children.remove(0);
    drop(gone);
    assert!(parent.intersect1(&r, 0).is_err());
    assert!(parent.build(&BuildOptions::default()).is_err());
}

#[test]
fn bad_instances_are_refused_and_change_nothing() {
    let children = children(Intersector::default());
    let (mut parent, _) = parent(&children, Intersector::default());
    let id = [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0];
    let n = parent.meshes().len();
    let refused = |p: &mut Scene, child: &Scene, m: &[f32; 12], kind: ErrorKind, says: &str| {
        let e = p.add_instance(child, m).unwrap_err();
        assert_eq!(e.kind(), kind, "{}", e.message());
        assert!(
            e.message().contains(says),
            "{} does not say {says}",
            e.message()
        );
    };
    let mut nan = id;
    nan[5] = f32::NAN;
    refused(
        &mut parent,
        &children[0],
        &nan,
        ErrorKind::InvalidArgument,
        "element 5",
    );
    let mut flat = id;
    flat[10] = 0.0;
    refused(
        &mut parent,
        &children[0],
        &flat,
        ErrorKind::InvalidArgument,
        "determinant",
    );
    let mut huge = id;
    huge[0] = 1e-39;
    huge[5] = 1e-39;
    refused(
        &mut parent,
        &children[0],
        &huge,
        ErrorKind::InvalidArgument,
        "inverse",
    );
    refused(
        &mut parent,
        &Scene::new(),
        &id,
        ErrorKind::InvalidState,
        "not built",
    );
    // One level deep: a scene with instances cannot be instanced.
    let mut grand = Scene::new();
    refused(
        &mut grand,
        &parent,
        &id,
        ErrorKind::InvalidArgument,
        "one level",
    );
    assert_eq!(parent.meshes().len(), n);
    assert!(parent.is_built(), "a refused instance unbuilt the scene");
    // An instance id is not a mesh for update_vertices.
    let e = parent.update_vertices(1, &[[0.0; 3]]).unwrap_err();
    assert!(e.message().contains("is an instance"), "{}", e.message());
}

/// Many instances of one scene share it: the instancing scene's memory is its instances'
/// records and hierarchy, not copies.
#[test]
fn a_thousand_instances_share_their_scene() {
    let child = build_for(vec![uv_sphere(24, [0.0; 3], 0.4)], Intersector::default());
    let mut s = Scene::new();
    for k in 0..1000 {
        let (x, z) = ((k % 40) as f32, (k / 40) as f32);
        s.add_instance(
            &child,
            &[1.0, 0.0, 0.0, x, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, z],
        )
        .unwrap();
    }
    s.build(&BuildOptions::default()).unwrap();
    let info = s.info().unwrap();
    let one = child.info().unwrap().bytes_total;
    assert_eq!(info.instances, 1000);
    assert!(
        info.bytes_total < 1000 * one / 10,
        "{} vs {}",
        info.bytes_total,
        1000 * one
    );
    let h = s
        .intersect1(&Ray::new([13.0, 5.0, 7.0], [0.0, -1.0, 0.0]), 0)
        .unwrap();
    assert_eq!((h.inst_id, h.geom_id), (7 * 40 + 13, 0));
    assert!((h.t - 4.6).abs() < 1e-3, "{}", h.t);
}

/// The filters' decision: an alpha cut-out in the instanced scene's space (stripes across x,
/// shifted by the instance, so that each instance shows a different pattern) on child 0's
/// sphere, and every third triangle of child 1's soup gone (which third: by instance).
fn alpha(
    child: usize,
    inst: u32,
    geom_id: u32,
    prim_id: u32,
    org: [f32; 3],
    dir: [f32; 3],
    t: f32,
) -> bool {
    match (child, geom_id) {
        (0, 0) => {
            let x = org[0] + t * dir[0];
            ((x * 4.0).floor() as i64 + inst as i64).rem_euclid(3) != 0
        }
        (1, 0) => !(prim_id + inst).is_multiple_of(3),
        _ => true,
    }
}

/// Child 1's soup (mesh 0) is seen by rays with mask bit 1 only.
const SOUP_MASK: u32 = 0b10;

/// The children of [`children`] with [`alpha`] as their filters and [`SOUP_MASK`] on child 1's
/// soup.
fn hooked_children(intersector: Intersector) -> Vec<Scene> {
    let mut children = children(intersector);
    for (c, geom) in [(0usize, 0u32), (1, 0)] {
        let f: Filter = Arc::new(move |k: &Candidate| {
            assert_ne!(k.inst_id, INVALID_ID, "traced only through instances here");
            alpha(c, k.inst_id, k.geom_id, k.prim_id, k.org, k.dir, k.t)
        });
        children[c].set_mesh_filter(geom, Some(f)).unwrap();
    }
    children[1].set_mesh_mask(0, SOUP_MASK).unwrap();
    children
}

/// A hit as the tests compare them: [`key`] and the instance.
type FullKey = ((u32, u32, u32, u32, u32), u32);

/// What [`hooked_reference`] expects of a ray.
#[derive(Clone, Copy)]
struct Expected {
    hit: FullKey,
    blocked: bool,
}

/// The brute force with the children's masks and filters: every kernel hit in every instance,
/// kept when its mesh's mask meets `mask` and [`alpha`] takes it; the closest (ties as
/// documented), and whether any is kept (occlusion).
fn hooked_reference(
    parent: &Scene,
    children: &[Scene],
    ids: &[u32],
    ray: &Ray,
    mask: u32,
) -> Expected {
    let own = brute_force_in(parent, &parent.tie_order().unwrap(), ray);
    let mut best = full_key(&own);
    let mut any = own.is_hit();
    let t_of = |k: &FullKey| f32::from_bits(k.0.2);
    for (k, (c, m)) in layout().iter().enumerate() {
        if !ray.is_valid() {
            continue;
        }
        let r = Transform::new(m).unwrap().ray_to_child(ray);
        let child = &children[*c];
        let cands = candidates_in(child, &child.tie_order().unwrap(), &r);
        let keep = |h: &KernelCandidate| {
            child.mesh_mask(h.geom_id).unwrap() & mask != 0
                && alpha(*c, ids[k], h.geom_id, h.prim_id, r.org, r.dir, h.t)
        };
        any |= cands.iter().any(keep);
        let h = (closest_key(&cands, keep), ids[k]);
        if h.0.0 == u32::MAX {
            continue;
        }
        let takes = best.0.0 == u32::MAX
            || t_of(&h) < t_of(&best)
            || (t_of(&h) == t_of(&best) && best.1 != INVALID_ID && h.1 < best.1);
        if takes {
            best = h;
        }
    }
    if best.0.0 == u32::MAX {
        best = full_key(&Hit::MISS);
    }
    Expected {
        hit: best,
        blocked: any,
    }
}

/// Every path against [`hooked_reference`] with ray mask `mask`; returns how many rays the
/// filters or masks changed the hit of (against the same scene without them).
fn check_hooked_paths(
    parent: &Scene,
    children: &[Scene],
    plain: &[Scene],
    ids: &[u32],
    mask: u32,
) -> usize {
    let rays = rays();
    let traced = trace_paths(parent, &rays, TraceArgs::default().with_mask(mask));
    let mut changed = 0;
    for (k, r) in rays.iter().enumerate() {
        let Expected { hit, blocked } = hooked_reference(parent, children, ids, r, mask);
        traced.check(k, r, hit, blocked);
        changed += (hit != full_key(&reference(parent, plain, ids, r, 0))) as usize;
    }
    changed
}

#[test]
fn masks_and_filters_apply_inside_instances_in_every_path() {
    for intersector in [Intersector::TriaccelPluecker, Intersector::Watertight] {
        let plain = children(intersector);
        let children = hooked_children(intersector);
        let (parent, ids) = parent(&children, intersector);
        let n = rays().len();
        // Every mask bit: the filters alone; bit 0 only: the soup hidden as well.
        let filtered = check_hooked_paths(&parent, &children, &plain, &ids, !0);
        let masked = check_hooked_paths(&parent, &children, &plain, &ids, 0b01);
        assert!(
            filtered > n / 50,
            "{filtered} of {n} rays changed by the filters"
        );
        assert!(
            masked > filtered,
            "{masked} vs {filtered}: the soup's mask hid nothing"
        );
    }
}

/// What the filters of the next test saw: how often they ran, how many candidates did not carry
/// the ray their index names (moved into the instance's space), and the rays of the call.
#[derive(Default)]
struct Seen {
    calls: AtomicUsize,
    wrong: AtomicUsize,
    traced: std::sync::Mutex<Vec<Ray>>,
}

/// Inside an instance a filter is told the instance, its ray in the instanced scene's space and
/// its index in the call, on every path; setting a filter or a mask on the instanced scene is a
/// change of it, which the instancing scene must be built again for.
#[test]
fn filters_inside_instances_see_the_instance_and_the_ray_in_its_space() {
    let mut children = children(Intersector::default());
    let rays = Arc::new(rays());
    let layout = layout();
    let (mut parent, ids) = parent(&children, Intersector::default());
    let seen = Arc::new(Seen::default());
    let first = ids[0];
    for child in &mut children {
        let (seen, layout) = (seen.clone(), layout.clone());
        let f: Filter = Arc::new(move |c: &Candidate| {
            seen.calls.fetch_add(1, Ordering::Relaxed);
            let k = (c.inst_id - first) as usize;
            let r = seen.traced.lock().unwrap()[c.ray_index as usize];
            let want = Transform::new(&layout[k].1).unwrap().ray_to_child(&r);
            if (c.org, c.dir) != (want.org, want.dir) {
                seen.wrong.fetch_add(1, Ordering::Relaxed);
            }
            true
        });
        child.set_mesh_filter(0, Some(f)).unwrap();
    }
    // The change: the parent refuses until built again.
    let e = parent.intersect1(&rays[0], 0).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::InvalidState);
    parent.build(&BuildOptions::default()).unwrap();
    *seen.traced.lock().unwrap() = rays.to_vec();
    let mut hits = vec![Hit::MISS; rays.len()];
    parent.intersect_stream(&rays, &mut hits, 0).unwrap();
    let mut occ = vec![false; rays.len()];
    parent.occluded_stream(&rays, &mut occ, 0).unwrap();
    let streamed = seen.calls.load(Ordering::Relaxed);
    assert!(streamed > rays.len() / 8, "{streamed} filter calls");
    for chunk in rays.chunks(16) {
        *seen.traced.lock().unwrap() = chunk.to_vec();
        let (p, valid) = RayPacket16::from_rays(chunk);
        parent
            .intersect16(&valid, &p, &mut HitPacket16::default(), 0)
            .unwrap();
        parent.occluded16(&valid, &p, &mut [false; 16], 0).unwrap();
        for r in chunk {
            *seen.traced.lock().unwrap() = vec![*r];
            parent.intersect1(r, 0).unwrap();
            parent.occluded1(r, 0).unwrap();
        }
    }
    assert!(seen.calls.load(Ordering::Relaxed) > 2 * streamed);
    assert_eq!(
        seen.wrong.load(Ordering::Relaxed),
        0,
        "candidates with another ray than their index's"
    );
    // A mask set on a child is a change too.
    children[1].set_mesh_mask(1, 0b10).unwrap();
    assert_eq!(
        parent.occluded1(&rays[0], 0).unwrap_err().kind(),
        ErrorKind::InvalidState
    );
    parent.build(&BuildOptions::default()).unwrap();
    assert!(parent.occluded1(&rays[0], 0).is_ok());
}
