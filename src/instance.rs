//! Instances: entries of a scene that are other built scenes under 3x4 affine transforms, one
//! level deep, with a bounding volume hierarchy over their world boxes on top of the scene's own
//! structures. A ray (or a packet's lanes) reaching an instance's box is moved into the instanced
//! scene's space (`t`, `u`, `v` do not change under an affine map of the ray) and traced through
//! that scene's own structures and kernels: packets stay packets. A hit reports the instance's id
//! (`inst_id`) and the instanced scene's mesh and triangle ids.
//!
//! A scene publishes its build ([`Published`]) for the scenes that instance it: each build
//! replaces it and counts a generation, and a change that unbuilds the scene (a mesh added,
//! vertices updated, the scene dropped) withdraws it. An instancing scene takes the published
//! build when it is built, and a trace call finds out, by one atomic load per call, when any
//! instanced scene has changed since: it then checks its own instances and refuses to trace
//! (`InvalidState`) until it is rebuilt.
//!
//! Ties (equal `t`) go to the scene's own triangles, then to the instance of lower id.

use crate::error::{Error, ErrorKind, Result, try_vec};
use crate::geometry::Aabb;
use crate::ray::{Hit, HitPacket16, INVALID_ID, Ray, RayPacket16};
use crate::scene::Accel;
use crate::traverse::hooks::{Hooks, MeshHooks, NoHooks};
use glam::Vec3;
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// Counts every change of a scene that other scenes instance: an instancing scene whose last
/// check saw this value need not look at its instances.
static EPOCH: AtomicU64 = AtomicU64::new(1);

/// A built scene as the scenes that instance it trace it: its build and its meshes' masks and
/// filters (which apply inside its instances).
#[derive(Clone, Debug)]
pub(crate) struct Snapshot {
    pub accel: Arc<Accel>,
    pub hooks: Arc<MeshHooks>,
}

/// A scene's current build, as the scenes that instance it see it.
#[derive(Debug, Default)]
pub struct Published {
    generation: AtomicU64,
    build: Mutex<Option<Snapshot>>,
}

impl Published {
    /// Publishes `build` (`None`: the scene is unbuilt or gone) as a new generation.
    pub(crate) fn publish(self: &Arc<Self>, build: Option<Snapshot>) {
        *self.build.lock().unwrap_or_else(|e| e.into_inner()) = build;
        self.generation.fetch_add(1, Ordering::Release);
        // Only scenes that somebody instances need to wake the instancing scenes' checks.
        if Arc::strong_count(self) > 1 {
            EPOCH.fetch_add(1, Ordering::Release);
        }
    }

    /// The current build and its generation.
    fn current(&self) -> (Option<Snapshot>, u64) {
        let b = self.build.lock().unwrap_or_else(|e| e.into_inner());
        (b.clone(), self.generation.load(Ordering::Acquire))
    }
}

/// A 3x4 affine transform, row-major: `x' = m[0] x + m[1] y + m[2] z + m[3]`, then the rows of
/// `y'` and `z'`, with its inverse, both in single precision (the inverse computed in double).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transform {
    /// Instanced scene's space to the instancing scene's ("world").
    pub to_world: [f32; 12],
    /// World to the instanced scene's space.
    pub to_child: [f32; 12],
    /// -1 for a transform that mirrors (negative determinant), else 1.
    pub orientation: f32,
}

impl Transform {
    /// The transform `m`, refused when a value is not finite or it has no inverse (its
    /// determinant is 0, or its inverse overflows single precision).
    ///
    /// ```
    /// use kdray::instance::Transform;
    /// let t = Transform::new(&[2.0, 0.0, 0.0, 1.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 2.0, 0.0])?;
    /// assert_eq!(t.to_child[0], 0.5);
    /// assert!(Transform::new(&[0.0; 12]).is_err());
    /// # Ok::<(), kdray::Error>(())
    /// ```
    pub fn new(m: &[f32; 12]) -> Result<Transform> {
        if let Some(i) = m.iter().position(|x| !x.is_finite()) {
            return Err(Error::invalid_argument(format!(
                "transform (xfm) element {i} is {}, not a finite number",
                m[i]
            )));
        }
        let a = |r: usize, c: usize| m[4 * r + c] as f64;
        let cof = |r0: usize, r1: usize, c0: usize, c1: usize| {
            a(r0, c0) * a(r1, c1) - a(r0, c1) * a(r1, c0)
        };
        // The adjugate of the linear part, row by row (inverse = adjugate / det).
        let adj = [
            [cof(1, 2, 1, 2), -cof(0, 2, 1, 2), cof(0, 1, 1, 2)],
            [-cof(1, 2, 0, 2), cof(0, 2, 0, 2), -cof(0, 1, 0, 2)],
            [cof(1, 2, 0, 1), -cof(0, 2, 0, 1), cof(0, 1, 0, 1)],
        ];
        let det = a(0, 0) * adj[0][0] + a(0, 1) * adj[1][0] + a(0, 2) * adj[2][0];
        if det == 0.0 || !det.is_finite() {
            return Err(Error::invalid_argument(format!(
                "transform (xfm) has determinant {det}: it has no inverse"
            )));
        }
        let mut inv = [0.0f32; 12];
        for r in 0..3 {
            let row = [adj[r][0] / det, adj[r][1] / det, adj[r][2] / det];
            let t = -(row[0] * a(0, 3) + row[1] * a(1, 3) + row[2] * a(2, 3));
            for (c, x) in [row[0], row[1], row[2], t].into_iter().enumerate() {
                inv[4 * r + c] = x as f32;
            }
        }
        if let Some(i) = inv.iter().position(|x| !x.is_finite()) {
            return Err(Error::invalid_argument(format!(
                "transform (xfm) has an inverse with element {i} = {}: too close to singular",
                inv[i]
            )));
        }
        Ok(Transform {
            to_world: *m,
            to_child: inv,
            orientation: if det < 0.0 { -1.0 } else { 1.0 },
        })
    }

    /// The world ray in the instanced scene's space: the same `t` names the same point. Plain
    /// single-precision arithmetic, the same for every path (the hits stay bit-identical).
    #[inline]
    pub fn ray_to_child(&self, r: &Ray) -> Ray {
        let m = &self.to_child;
        let lin =
            |v: [f32; 3], k: usize| m[4 * k] * v[0] + m[4 * k + 1] * v[1] + m[4 * k + 2] * v[2];
        Ray {
            org: [0, 1, 2].map(|k| lin(r.org, k) + m[4 * k + 3]),
            tnear: r.tnear,
            dir: [0, 1, 2].map(|k| lin(r.dir, k)),
            tfar: r.tfar,
        }
    }

    /// [`Transform::ray_to_child`] for the origins and directions of all 16 lanes of a packet
    /// (the same arithmetic, in rows the compiler makes vector instructions of).
    #[inline]
    fn rows_to_child(&self, rays: &RayPacket16) -> ChildRows {
        let m = &self.to_child;
        let (o, d) = (
            [&rays.org_x, &rays.org_y, &rays.org_z],
            [&rays.dir_x, &rays.dir_y, &rays.dir_z],
        );
        let mut c = ChildRows {
            org: [[0.0; 16]; 3],
            dir: [[0.0; 16]; 3],
        };
        for k in 0..3 {
            let (a, b, e, t) = (m[4 * k], m[4 * k + 1], m[4 * k + 2], m[4 * k + 3]);
            for i in 0..16 {
                c.org[k][i] = a * o[0][i] + b * o[1][i] + e * o[2][i] + t;
                c.dir[k][i] = a * d[0][i] + b * d[1][i] + e * d[2][i];
            }
        }
        c
    }

    /// A geometric normal of the instanced scene in world space, along the cross product of the
    /// transformed triangle's edges as every `ng` is: by the inverse transpose, turned over by a
    /// mirroring transform (its length unspecified, as every `ng`'s).
    #[inline]
    pub fn normal_to_world(&self, n: [f32; 3]) -> [f32; 3] {
        let m = &self.to_child;
        let s = self.orientation;
        [0, 1, 2].map(|c| s * (m[c] * n[0] + m[4 + c] * n[1] + m[8 + c] * n[2]))
    }

    /// The world box of the child-space box `b`: its eight corners transformed, grown for the
    /// rounding of the rays' transforms, so that no ray whose child-space copy enters `b`
    /// misses it.
    fn box_to_world(&self, b: &Aabb) -> Aabb {
        let m = &self.to_world;
        let mut w = Aabb::EMPTY;
        for k in 0..8 {
            let p = [
                if k & 1 == 0 { b.min.x } else { b.max.x },
                if k & 2 == 0 { b.min.y } else { b.max.y },
                if k & 4 == 0 { b.min.z } else { b.max.z },
            ];
            let q = [0, 1, 2].map(|r| {
                m[4 * r] as f64 * p[0] as f64
                    + m[4 * r + 1] as f64 * p[1] as f64
                    + m[4 * r + 2] as f64 * p[2] as f64
                    + m[4 * r + 3] as f64
            });
            w = w.grow(Vec3::new(q[0] as f32, q[1] as f32, q[2] as f32));
        }
        let size = w.extent().max_element();
        let magnitude = w.min.abs().max(w.max.abs()).max_element();
        w.grown(1e-4 * size + 64.0 * f32::EPSILON * magnitude)
    }
}

/// An instance as a scene holds it before it is built: its id, the scene it instances and the
/// transform.
#[derive(Clone, Debug)]
pub struct InstanceDef {
    pub geom_id: u32,
    pub child: Arc<Published>,
    pub transform: Transform,
}

/// An instance in a built scene: the instanced scene's build as it was then.
#[derive(Debug)]
struct Item {
    geom_id: u32,
    child: Arc<Accel>,
    /// The instanced scene's masks and filters, as they were when it was built or they last
    /// changed (a change publishes a new generation: the instancing scene must be built again).
    hooks: Arc<MeshHooks>,
    link: Arc<Published>,
    generation: u64,
    transform: Transform,
}

/// A node of the top-level hierarchy: a box and either two children (`count == 0`, at `first`
/// and `first + 1`) or the items `first..first + count`.
#[derive(Clone, Copy, Debug)]
struct Node {
    bounds: Aabb,
    first: u32,
    count: u32,
}

/// The instances of a built scene and the hierarchy over their world boxes.
#[derive(Debug)]
pub struct Instances {
    items: Vec<Item>,
    nodes: Vec<Node>,
    /// The [`EPOCH`] at which every item was last seen current.
    checked: AtomicU64,
}

/// Most items in a leaf of the top-level hierarchy.
const LEAF_ITEMS: usize = 2;

/// The lanes of a packet reaching an instance are traced through it one by one where its scene
/// has a wide BVH: its single-ray walk rejects a ray that crosses the instance's box but misses
/// its triangles in a node or two, where the kd-tree's packet walk steps through cells that are
/// not tight (measured on the bench's instanced grid, at a glance and close up, against packets
/// from 8 and 12 lanes up; see the README). Without one, packets of at least this many lanes go
/// through the kd-tree as packets (the threshold mixed-sign packets use), fewer one by one.
const MIN_PACKET_LANES: u32 = crate::traverse::packet::DEFAULT_MIXED_MIN_LANES;

impl Item {
    /// Lane `i`'s hit `h` in this instance, taken into `best` where it beats the lane's hit
    /// there (its reach then shortened to it).
    #[inline]
    fn offer(&self, h: &Hit, i: usize, best: &mut HitPacket16, work: &mut Work) {
        if h.is_hit() && takes(h, self.geom_id, &best.get(i)) {
            best.set(i, &world_hit(h, self));
            work.shorten(i, h.t);
        }
    }

    /// Whether the packet lanes `reached` are traced through the instance as a packet.
    #[inline]
    fn as_packet(&self, reached: u32) -> bool {
        self.child.structures.wide.is_none() && reached.count_ones() >= MIN_PACKET_LANES
    }
}

/// `$body` with `$h` bound to the hooks rays of mask `$mask` (occlusion rays or not) meet inside
/// instance `$it`: its scene's masks and filters, told the instance's id. Without any, the
/// child's traversal compiled without hooks, as for the scene itself.
macro_rules! in_child {
    ($it:expr, $mask:expr, $occlusion:expr, $h:ident => $body:expr) => {
        match $it.hooks.for_instance($mask, $occlusion, $it.geom_id) {
            None => {
                let $h = NoHooks;
                $body
            }
            Some($h) => $body,
        }
    };
}

impl Instances {
    /// The instances of `defs`, with the instanced scenes' current builds. An instanced scene
    /// that is not built (or is gone) is [`ErrorKind::InvalidState`]; one that has instances of
    /// its own is [`ErrorKind::InvalidArgument`] (instances are one level deep).
    pub fn build(defs: &[InstanceDef]) -> Result<Option<Instances>> {
        if defs.is_empty() {
            return Ok(None);
        }
        let epoch = EPOCH.load(Ordering::Acquire);
        let mut items = try_vec::<Item>(defs.len(), "the instances")?;
        let mut boxes = try_vec::<Aabb>(defs.len(), "the instance boxes")?;
        for d in defs {
            let (build, generation) = d.child.current();
            let Some(Snapshot {
                accel: child,
                hooks,
            }) = build
            else {
                return Err(Error::new(
                    ErrorKind::InvalidState,
                    format!(
                        "instance {}: the scene it instances is not built (or was destroyed)",
                        d.geom_id
                    ),
                ));
            };
            if child.instances.is_some() {
                return Err(Error::invalid_argument(format!(
                    "instance {}: the scene it instances has instances of its own (instances \
                     are one level deep)",
                    d.geom_id
                )));
            }
            boxes.push(d.transform.box_to_world(&child.structures.bounds));
            items.push(Item {
                geom_id: d.geom_id,
                child,
                hooks,
                link: d.child.clone(),
                generation,
                transform: d.transform,
            });
        }
        let mut order: Vec<u32> = try_vec(items.len(), "the instance order")?;
        order.extend(0..items.len() as u32);
        let mut nodes = try_vec::<Node>(2 * items.len(), "the instance hierarchy")?;
        nodes.push(Node {
            bounds: Aabb::EMPTY,
            first: 0,
            count: 0,
        });
        split(&mut nodes, 0, &boxes, &mut order, 0);
        // Items in leaf order, so that a leaf's are consecutive.
        let mut slots: Vec<Option<Item>> = items.into_iter().map(Some).collect();
        let mut items = try_vec::<Item>(slots.len(), "the instances")?;
        items.extend(
            order
                .iter()
                .map(|&i| slots[i as usize].take().expect("each item once")),
        );
        Ok(Some(Instances {
            items,
            nodes,
            checked: AtomicU64::new(epoch),
        }))
    }

    /// Bytes held: items and nodes (not the instanced scenes, which are shared).
    pub fn bytes(&self) -> usize {
        self.items.capacity() * std::mem::size_of::<Item>()
            + self.nodes.capacity() * std::mem::size_of::<Node>()
    }

    pub fn len(&self) -> usize {
        self.items.len()
    }

    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// [`ErrorKind::InvalidState`] when an instanced scene changed since this scene was built.
    /// One atomic load while nothing instanced changed.
    #[inline]
    pub fn check(&self) -> Result<()> {
        let epoch = EPOCH.load(Ordering::Acquire);
        if epoch == self.checked.load(Ordering::Relaxed) {
            return Ok(());
        }
        for it in &self.items {
            if it.link.generation.load(Ordering::Acquire) != it.generation {
                return Err(Error::new(
                    ErrorKind::InvalidState,
                    format!(
                        "instance {}: the scene it instances was rebuilt, changed or destroyed \
                         since this scene was built; build this scene again",
                        it.geom_id
                    ),
                ));
            }
        }
        self.checked.store(epoch, Ordering::Relaxed);
        Ok(())
    }

    /// The closest hit of `ray` (ray mask `mask`) in the instances, into `best` (which holds
    /// the scene's own hit, or a miss) when closer; instances `hidden` (by their id) from the
    /// ray are skipped.
    pub fn intersect1(&self, ray: &Ray, mask: u32, best: &mut Hit, hidden: &dyn Fn(u32) -> bool) {
        if !ray.is_valid() {
            return;
        }
        let reach = Cell::new(reach_of(ray, best));
        self.walk(ray, &reach, &mut |it| {
            if hidden(it.geom_id) {
                return false;
            }
            let mut r = it.transform.ray_to_child(ray);
            r.tfar = reach.get();
            let h = in_child!(it, mask, false, hk => it.child.intersect1(&r, hk));
            if h.is_hit() && takes(&h, it.geom_id, best) {
                *best = world_hit(&h, it);
                reach.set(h.t);
            }
            false
        });
    }

    /// Whether anything in the instances not `hidden` from `ray` (ray mask `mask`) blocks it.
    pub fn occluded1(&self, ray: &Ray, mask: u32, hidden: &dyn Fn(u32) -> bool) -> bool {
        if !ray.is_valid() {
            return false;
        }
        let reach = Cell::new(ray.tfar);
        self.walk(ray, &reach, &mut |it| {
            !hidden(it.geom_id) && {
                let r = it.transform.ray_to_child(ray);
                in_child!(it, mask, true, hk => it.child.occluded1(&r, hk))
            }
        })
    }

    /// The items whose boxes `ray` enters within `[tnear, reach]`, nearer subtrees first, to
    /// `visit` until it returns true (then true); `reach` is read at every box (the closest hit
    /// so far). Only the box test prunes: every item reached is visited. Both children of a node
    /// are tested when it is visited; the farther is stacked with its entry distance, and
    /// skipped when taken from the stack if the reach has come closer than that since.
    fn walk(&self, ray: &Ray, reach: &Cell<f32>, visit: &mut dyn FnMut(&Item) -> bool) -> bool {
        let org = Vec3::from(ray.org);
        let inv = Vec3::from(ray.dir).recip();
        let enter = |i: usize| {
            self.nodes[i]
                .bounds
                .clip(org, inv, ray.tnear, reach.get())
                .map(|(t, _)| t)
        };
        let mut stack = [(0u32, 0f32); 64];
        let mut sp = 0;
        let mut node = 0usize;
        if enter(node).is_none() {
            return false;
        }
        loop {
            let n = &self.nodes[node];
            if n.count == 0 {
                let (a, b) = (n.first as usize, n.first as usize + 1);
                match (enter(a), enter(b)) {
                    (Some(ta), Some(tb)) => {
                        let (near, far, t) = if tb < ta { (b, a, ta) } else { (a, b, tb) };
                        stack[sp] = (far as u32, t);
                        sp += 1;
                        node = near;
                        continue;
                    }
                    (Some(_), None) => {
                        node = a;
                        continue;
                    }
                    (None, Some(_)) => {
                        node = b;
                        continue;
                    }
                    (None, None) => {}
                }
            } else {
                for it in &self.items[n.first as usize..(n.first + n.count) as usize] {
                    if visit(it) {
                        return true;
                    }
                }
            }
            loop {
                if sp == 0 {
                    return false;
                }
                sp -= 1;
                let (k, t) = stack[sp];
                // Entered at `t` within the reach it had then: still entered within the
                // current one exactly when `t` is within it.
                if t <= reach.get() {
                    node = k as usize;
                    break;
                }
            }
        }
    }
}

/// The interval end a ray's instanced copy is traced to: its `tfar`, or its closest hit so far
/// (inclusive, so that a tie at that `t` is found and decided by [`takes`]).
#[inline]
fn reach_of(ray: &Ray, best: &Hit) -> f32 {
    if best.is_hit() && best.t < ray.tfar {
        best.t
    } else {
        ray.tfar
    }
}

/// Whether a hit `h` in instance `inst` beats `best`: closer, or as close and of a lower
/// instance id (the scene's own triangles, `inst_id` = INVALID_ID, win ties).
#[inline]
fn takes(h: &Hit, inst: u32, best: &Hit) -> bool {
    !best.is_hit()
        || h.t < best.t
        || (h.t == best.t && best.inst_id != INVALID_ID && inst < best.inst_id)
}

/// A hit in `it`'s scene as the instancing scene reports it.
#[inline]
fn world_hit(h: &Hit, it: &Item) -> Hit {
    Hit {
        ng: it.transform.normal_to_world(h.ng),
        inst_id: it.geom_id,
        ..*h
    }
}

/// Builds the subtree of node `at` over `order[..]` (indices into `boxes`), whose items start
/// at `offset` in leaf order: median split on the longest axis of the centres' box.
fn split(nodes: &mut Vec<Node>, at: usize, boxes: &[Aabb], order: &mut [u32], offset: u32) {
    let bounds = order
        .iter()
        .fold(Aabb::EMPTY, |b, &i| b.union(boxes[i as usize]));
    if order.len() <= LEAF_ITEMS {
        nodes[at] = Node {
            bounds,
            first: offset,
            count: order.len() as u32,
        };
        return;
    }
    let centre = |i: u32| {
        let b = &boxes[i as usize];
        (b.min + b.max) * 0.5
    };
    let cb = order.iter().fold(Aabb::EMPTY, |b, &i| b.grow(centre(i)));
    let axis = cb.extent().max_position();
    let mid = order.len() / 2;
    order.select_nth_unstable_by(mid, |&a, &b| centre(a)[axis].total_cmp(&centre(b)[axis]));
    let first = nodes.len();
    let blank = Node {
        bounds: Aabb::EMPTY,
        first: 0,
        count: 0,
    };
    // Room was reserved for 2n nodes, more than a tree of n items in leaves of 1-2 needs.
    nodes.push(blank);
    nodes.push(blank);
    nodes[at] = Node {
        bounds,
        first: first as u32,
        count: 0,
    };
    let (lo, hi) = order.split_at_mut(mid);
    split(nodes, first, boxes, lo, offset);
    split(nodes, first + 1, boxes, hi, offset + mid as u32);
}

/// What the packet forms are told of a call's rays besides the rays.
#[derive(Clone, Copy)]
pub struct LaneRays<'a> {
    /// The rays' visibility mask.
    pub mask: u32,
    /// The call's index of lane 0 (what filters are told, plus the lane).
    pub base: usize,
    /// Whether the instance of an id is hidden from the rays (by the instancing scene's mask).
    pub hidden: &'a dyn Fn(u32) -> bool,
}

/// The packet forms, lane by lane at the top level and as packets in each instanced scene.
impl Instances {
    /// The closest hits of the lanes `lanes` of `rays` in the instances, into `best` (the
    /// scene's own hits, or misses) where closer. The lanes that reach an instance's box are
    /// traced through its scene as one packet.
    pub fn intersect16(
        &self,
        rays: &RayPacket16,
        lanes: u32,
        mailbox: bool,
        best: &mut HitPacket16,
        lane_rays: LaneRays<'_>,
    ) {
        let LaneRays { mask, base, hidden } = lane_rays;
        let valid = valid_lanes(rays, lanes);
        // The active lanes' closest hits so far, as `reach_of` makes of them; the other lanes of
        // `best` are the caller's, possibly never written, and not read.
        let mut reach = rays.tfar;
        for i in bits(valid) {
            if best.geom_id[i] != INVALID_ID && best.t[i] < reach[i] {
                reach[i] = best.t[i];
            }
        }
        let mut work = Work::new(rays, valid, reach);
        self.walk16(&mut work, &mut |it, reached, work| {
            if hidden(it.geom_id) {
                return;
            }
            in_child!(it, mask, false, hk => {
                let rows = it.transform.rows_to_child(rays);
                // Each lane's interval ends at its reach, kept as its closest hit (the value
                // `reach_of` gives).
                if it.as_packet(reached) {
                    let mut child = RayPacket16::default();
                    for i in bits(reached) {
                        child.set(i, &rows.ray(i, rays.tnear[i], work.reach[i]));
                    }
                    let mut h = HitPacket16::default();
                    it.child
                        .intersect16_lanes(&child, reached, mailbox, hk.based(base), &mut h);
                    for i in bits(reached) {
                        it.offer(&h.get(i), i, best, work);
                    }
                } else {
                    for i in bits(reached) {
                        let r = rows.ray(i, rays.tnear[i], work.reach[i]);
                        let h = it.child.intersect1(&r, hk.based(base + i));
                        it.offer(&h, i, best, work);
                    }
                }
            });
        });
    }

    /// The lanes of `lanes` that something in the instances blocks.
    pub fn occluded16(
        &self,
        rays: &RayPacket16,
        lanes: u32,
        mailbox: bool,
        lane_rays: LaneRays<'_>,
    ) -> u32 {
        let LaneRays { mask, base, hidden } = lane_rays;
        let valid = valid_lanes(rays, lanes);
        let mut work = Work::new(rays, valid, rays.tfar);
        let mut blocked = 0u32;
        self.walk16(&mut work, &mut |it, reached, work| {
            if hidden(it.geom_id) {
                return;
            }
            let rows = it.transform.rows_to_child(rays);
            let b = in_child!(it, mask, true, hk => {
                if it.as_packet(reached) {
                    let mut child = RayPacket16::default();
                    for i in bits(reached) {
                        child.set(i, &rows.ray(i, rays.tnear[i], rays.tfar[i]));
                    }
                    it.child
                        .occluded16_lanes(&child, reached, mailbox, hk.based(base))
                } else {
                    bits(reached)
                        .filter(|&i| {
                            let r = rows.ray(i, rays.tnear[i], rays.tfar[i]);
                            it.child.occluded1(&r, hk.based(base + i))
                        })
                        .map(|i| 1u32 << i)
                        .sum()
                }
            });
            blocked |= b;
            work.active &= !b;
        });
        blocked
    }

    /// The packet walk: the lanes (of `work.active`) whose rays enter a node's box within their
    /// reach go on below it; `visit` gets each item with the lanes that reached its leaf, and
    /// may shorten their reach ([`Work::shorten`]) or retire lanes. Both children of a node are
    /// tested when it is visited, the nearer (as the lowest lane entering either sees them)
    /// visited first; the other is stacked with its lanes and tested again when taken from the
    /// stack only if a reach was shortened meanwhile.
    fn walk16(&self, work: &mut Work, visit: &mut dyn FnMut(&Item, u32, &mut Work)) {
        let mut stack = [Stacked::default(); 64];
        let mut sp = 0;
        let mut node = 0usize;
        let mut lanes = work.enter(&self.nodes[0].bounds, work.active).bits;
        if lanes == 0 {
            return;
        }
        loop {
            let n = self.nodes[node];
            if n.count == 0 {
                let (a, b) = (n.first as usize, n.first as usize + 1);
                let ea = work.enter(&self.nodes[a].bounds, lanes);
                let eb = work.enter(&self.nodes[b].bounds, lanes);
                let first = (ea.bits | eb.bits).trailing_zeros() as usize;
                let ((near, nl), (far, fl)) = if first < 16 && eb.at(first) < ea.at(first) {
                    ((b, eb.bits), (a, ea.bits))
                } else {
                    ((a, ea.bits), (b, eb.bits))
                };
                match (nl != 0, fl != 0) {
                    (true, far_too) => {
                        if far_too {
                            stack[sp] = Stacked {
                                node: far as u32,
                                lanes: fl,
                                shortened: work.shortened,
                            };
                            sp += 1;
                        }
                        (node, lanes) = (near, nl);
                        continue;
                    }
                    (false, true) => {
                        (node, lanes) = (far, fl);
                        continue;
                    }
                    (false, false) => {}
                }
            } else {
                for it in &self.items[n.first as usize..(n.first + n.count) as usize] {
                    let l = lanes & work.active;
                    if l != 0 {
                        visit(it, l, work);
                    }
                }
            }
            loop {
                if sp == 0 || work.active == 0 {
                    return;
                }
                sp -= 1;
                let s = stack[sp];
                let mut l = s.lanes & work.active;
                if l != 0 && s.shortened != work.shortened {
                    l = work.enter(&self.nodes[s.node as usize].bounds, l).bits;
                }
                if l != 0 {
                    (node, lanes) = (s.node as usize, l);
                    break;
                }
            }
        }
    }
}

/// A node of the top level left for later, with the lanes that entered it then.
#[derive(Clone, Copy, Default)]
struct Stacked {
    node: u32,
    lanes: u32,
    /// [`Work::shortened`] when it was stacked.
    shortened: u32,
}

/// The lanes of a packet that enter a box, and where each enters it.
struct Entered16 {
    bits: u32,
    lo: [f32; 16],
}

impl Entered16 {
    /// Where lane `i` enters the box; infinity if it does not.
    #[inline]
    fn at(&self, i: usize) -> f32 {
        if self.bits >> i & 1 != 0 {
            self.lo[i]
        } else {
            f32::INFINITY
        }
    }
}

/// A packet's origins and directions moved into an instance's space, row by row.
struct ChildRows {
    org: [[f32; 16]; 3],
    dir: [[f32; 16]; 3],
}

impl ChildRows {
    /// Lane `i`'s ray in the instance's space, its interval `[tnear, tfar]`.
    #[inline]
    fn ray(&self, i: usize, tnear: f32, tfar: f32) -> Ray {
        Ray {
            org: [self.org[0][i], self.org[1][i], self.org[2][i]],
            tnear,
            dir: [self.dir[0][i], self.dir[1][i], self.dir[2][i]],
            tfar,
        }
    }
}

/// A packet's lanes at the top level: origins, reciprocal directions, intervals, each axis a
/// row of 16 lanes, so that a box is tested against all of them in a loop the compiler turns
/// into vector instructions.
struct Work {
    org: [[f32; 16]; 3],
    inv: [[f32; 16]; 3],
    tnear: [f32; 16],
    reach: [f32; 16],
    active: u32,
    /// Counts the reaches shortened ([`Work::shorten`]).
    shortened: u32,
    /// Whether a lane's direction has a component of infinite reciprocal ([`Work::enter_in`]).
    flat: bool,
}

impl Work {
    /// The lanes `active` of `rays`, each reaching as far as `reach` says (a row): every
    /// lane's values computed, row by row, without a branch on any (an inactive lane's may be
    /// memory the caller never wrote), and the inactive lanes' ignored.
    fn new(rays: &RayPacket16, active: u32, reach: [f32; 16]) -> Work {
        let dir = [&rays.dir_x, &rays.dir_y, &rays.dir_z];
        let mut inv = [[0.0; 16]; 3];
        let mut infinite = 0u32;
        for (inv, dir) in inv.iter_mut().zip(dir) {
            for (r, d) in inv.iter_mut().zip(dir) {
                *r = 1.0 / d;
            }
            for (i, r) in inv.iter().enumerate() {
                infinite |= (r.is_infinite() as u32) << i;
            }
        }
        Work {
            org: [rays.org_x, rays.org_y, rays.org_z],
            inv,
            tnear: rays.tnear,
            reach,
            active,
            shortened: 0,
            flat: infinite & active != 0,
        }
    }

    /// Lane `i`'s reach shortened to `t` (a closer hit).
    #[inline]
    fn shorten(&mut self, i: usize, t: f32) {
        self.reach[i] = t;
        self.shortened = self.shortened.wrapping_add(1);
    }

    /// The lanes of `lanes` whose rays enter `b` within `[tnear, reach]`: [`Aabb::clip`]'s
    /// slab test (a slab whose distance is NaN bounds nothing), for all 16 lanes at once and
    /// without branches (lanes not asked about are tested too, and ignored).
    #[inline]
    fn enter(&self, b: &Aabb, lanes: u32) -> Entered16 {
        if self.flat {
            self.enter_in::<true>(b, lanes)
        } else {
            self.enter_in::<false>(b, lanes)
        }
    }

    /// [`Work::enter`]; `FLAT`: whether a lane's direction has a zero (or subnormal) component,
    /// whose infinite reciprocal makes a distance NaN where the origin lies on a slab's plane.
    #[inline(always)]
    fn enter_in<const FLAT: bool>(&self, b: &Aabb, lanes: u32) -> Entered16 {
        let mut lo = self.tnear;
        let mut hi = self.reach;
        for a in 0..3 {
            let (org, inv) = (&self.org[a], &self.inv[a]);
            for i in 0..16 {
                // Every lane stored: the loop stays one of vector selects.
                (lo[i], hi[i]) =
                    Aabb::slab::<FLAT>((lo[i], hi[i]), (b.min[a], b.max[a]), org[i], inv[i]);
            }
        }
        let mut inside = 0u32;
        for i in 0..16 {
            inside |= ((lo[i] <= hi[i]) as u32) << i;
        }
        Entered16 {
            bits: inside & lanes,
            lo,
        }
    }
}

/// The lanes of `lanes` whose rays are valid ([`Ray::is_valid`]); no other lane is read.
fn valid_lanes(rays: &RayPacket16, lanes: u32) -> u32 {
    bits(lanes)
        .filter(|&i| rays.get(i).is_valid())
        .map(|i| 1u32 << i)
        .sum()
}

/// The set bits of `b`, low to high.
fn bits(mut b: u32) -> impl Iterator<Item = usize> {
    std::iter::from_fn(move || {
        (b != 0).then(|| {
            let i = b.trailing_zeros() as usize;
            b &= b - 1;
            i
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The slab test written with branches, axis by axis, a NaN slab skipped: the reference.
    fn reference_clip(b: &Aabb, org: Vec3, inv: Vec3, tmin: f32, tmax: f32) -> Option<(f32, f32)> {
        let t0 = (b.min - org) * inv;
        let t1 = (b.max - org) * inv;
        let (mut lo, mut hi) = (tmin, tmax);
        for a in 0..3 {
            if t0[a].is_nan() || t1[a].is_nan() {
                continue;
            }
            lo = lo.max(t0[a].min(t1[a]));
            hi = hi.min(t0[a].max(t1[a]));
        }
        (lo <= hi).then_some((lo, hi))
    }

    /// The 16-lane slab test and the single-ray one ([`Aabb::clip`], in both of its forms)
    /// decide every ray as the reference does, rays in a face's plane (a zero direction
    /// component, the origin on the plane: NaN distances) included.
    #[test]
    fn the_packet_box_test_is_the_scalar_clip() {
        let b = Aabb {
            min: Vec3::new(0.0, -1.0, 2.0),
            max: Vec3::new(1.0, 0.5, 4.0),
        };
        let coords = [-1.0f32, 0.0, 0.25, 0.5, 1.0, 2.0, 3.0, 4.0, 5.0];
        let dirs = [-1.0f32, -0.0, 0.0, 0.5, 1.0];
        let mut seed = 9u32;
        let mut pick = |n: usize| {
            seed = seed.wrapping_mul(1664525).wrapping_add(1013904223);
            (seed >> 8) as usize % n
        };
        let (mut flat, mut entered) = (0, 0);
        for _ in 0..400 {
            let mut rays = RayPacket16::default();
            for i in 0..16 {
                let org = [0; 3].map(|_| coords[pick(coords.len())]);
                let mut dir = [0; 3].map(|_| dirs[pick(dirs.len())]);
                if dir.iter().all(|&c| c == 0.0) {
                    dir[pick(3)] = 1.0;
                }
                rays.set(i, &Ray::new(org, dir));
                rays.tfar[i] = [f32::INFINITY, 1.5, 0.0][pick(3)];
            }
            let lanes = pick(1 << 16) as u32;
            let w = Work::new(&rays, lanes, rays.tfar);
            flat += w.flat as usize;
            let e = w.enter(&b, lanes);
            for i in bits(lanes) {
                let r = rays.get(i);
                let (org, inv) = (Vec3::from(r.org), Vec3::from(r.dir).recip());
                let want = reference_clip(&b, org, inv, r.tnear, r.tfar);
                assert_eq!(e.bits >> i & 1 != 0, want.is_some(), "{r:?}");
                // The single-ray form, in both of its forms where the ray allows.
                assert_eq!(b.clip(org, inv, r.tnear, r.tfar), want, "{r:?}");
                if inv.is_finite() {
                    let mut k = (r.tnear, r.tfar);
                    for a in 0..3 {
                        k = Aabb::slab::<false>(k, (b.min[a], b.max[a]), org[a], inv[a]);
                    }
                    assert_eq!((k.0 <= k.1).then_some(k), want, "{r:?}");
                }
                if let Some((t, _)) = want {
                    assert_eq!(e.at(i), t, "{r:?}");
                    entered += 1;
                }
            }
        }
        assert!(flat > 300 && entered > 200, "{flat} {entered}");
    }

    /// A packet's rows moved into an instance's space are each lane's ray moved alone, bit for
    /// bit.
    #[test]
    fn rows_move_as_their_rays_do() {
        let t = Transform::new(&[
            0.3, -1.7, 0.2, 5.0, 1.1, 0.4, -0.9, -2.5, 0.05, 0.6, 2.2, 1e3,
        ])
        .unwrap();
        let mut rays = RayPacket16::default();
        for i in 0..16 {
            let f = i as f32;
            rays.set(
                i,
                &Ray::new(
                    [f * 0.37 - 3.0, 1e4 / (f + 1.0), -f * f],
                    [f.sin(), f.cos(), 0.3],
                ),
            );
        }
        let rows = t.rows_to_child(&rays);
        for i in 0..16 {
            let r = rays.get(i);
            assert_eq!(rows.ray(i, r.tnear, r.tfar), t.ray_to_child(&r));
        }
    }
}
