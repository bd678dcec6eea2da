//! Rays and hits, in the memory layout of the C ABI (`KdrRay`, `KdrHit`, `KdrRayPacket16`, ...),
//! so the C boundary passes them through without copying.

/// `geom_id` of a miss, and of "no triangle" everywhere.
pub const INVALID_ID: u32 = u32::MAX;

/// Per-call trace flags (bits).
pub mod flags {
    /// Default behaviour.
    pub const DEFAULT: u32 = 0;
    /// Inverse mailboxing off in the packet traversal. It is off by default: the flag is kept
    /// so that code written to the C contract (which names it) keeps its meaning, and it wins
    /// over [`MAILBOX`].
    pub const NO_MAILBOX: u32 = 1;
    /// Inverse mailboxing on (`docs/math.md`, section 6): a packet skips triangles it tested in an
    /// earlier leaf. Off by default because on this library's trees it saves few tests and costs
    /// more time than they do (README, "Figures"); results are the same bit for bit.
    pub const MAILBOX: u32 = 2;
    /// Every flag this version knows; other bits are rejected.
    pub const ALL: u32 = NO_MAILBOX | MAILBOX;
}

/// What a trace call is told besides its rays (`KdrTraceArgs` in C): its [`flags`] and its ray
/// mask. A mesh whose mask ([`crate::Scene::set_mesh_mask`]) shares no bit with `mask` is
/// invisible to the call's rays. A plain `u32` converts to the flags with every mask bit set, so
/// `scene.intersect1(&ray, 0)` traces with the defaults.
///
/// ```
/// use kdray::{TraceArgs, flags};
/// assert_eq!(TraceArgs::from(flags::MAILBOX), TraceArgs { flags: flags::MAILBOX, mask: !0 });
/// assert_eq!(TraceArgs::default().with_mask(2).mask, 2);
/// ```
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct TraceArgs {
    /// Trace flag bits (`KDR_TRACE_*`, [`flags`]); unknown bits are an error.
    pub flags: u32,
    /// The rays' visibility mask: all bits by default.
    pub mask: u32,
}

impl TraceArgs {
    /// The same arguments with ray mask `mask`.
    pub fn with_mask(self, mask: u32) -> TraceArgs {
        TraceArgs { mask, ..self }
    }
}

impl Default for TraceArgs {
    fn default() -> Self {
        TraceArgs {
            flags: flags::DEFAULT,
            mask: !0,
        }
    }
}

impl From<u32> for TraceArgs {
    fn from(flags: u32) -> Self {
        TraceArgs { flags, mask: !0 }
    }
}

/// A hit a trace call found and has not yet taken, as an intersection filter sees it
/// (`KdrCandidate` in C; [`crate::Scene::set_mesh_filter`]): the filter of the triangle's mesh
/// decides whether the ray takes it (in an occlusion call: whether it blocks the ray) or goes on
/// as if the triangle were not there.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Candidate {
    /// The ray's origin and direction, as the call was given them.
    pub org: [f32; 3],
    /// Distance of the hit along the ray.
    pub t: f32,
    pub dir: [f32; 3],
    /// Barycentrics of the hit, as a hit reports them.
    pub u: f32,
    pub v: f32,
    /// The triangle within its mesh, and the mesh.
    pub prim_id: u32,
    pub geom_id: u32,
    /// 1 in an occlusion call, 0 in a closest-hit call.
    pub occlusion: u32,
    /// Which ray of the call: 0 for a single ray, the lane (0-15) of a packet, the index in a
    /// stream.
    pub ray_index: u64,
    /// The instance the triangle is seen in ([`INVALID_ID`] for the traced scene's own meshes):
    /// in an instance, `org` and `dir` are the ray moved into the instanced scene's space (`t`,
    /// `u`, `v` are the same in both), and the filter is the instanced scene's mesh's.
    pub inst_id: u32,
}

/// A ray `org + t*dir`, `t` in the closed interval `[tnear, tfar]` (`KdrRay` in C).
/// `dir` need not be normalised: `t` is in units of its length.
///
/// The ray domain: every origin and direction component of magnitude at most 2^63 (`0x1p63f`,
/// about 9.2e18), the direction's largest component of magnitude at least 2^-63 (`0x1p-63f`,
/// about 1.1e-19; smaller components beside it, zero or subnormal, are fine), and
/// `tnear <= tfar` (neither NaN; `tnear == tfar` is an interval of one point, `tnear` may be
/// negative). A ray outside the domain (NaN and infinite components included) misses on every
/// path: the call succeeds, the hit has `t` infinite and invalid ids, and occlusion is 0. In
/// Rust: [`Ray::is_valid`], [`Ray::MAX_COMPONENT`], [`Ray::MIN_DIRECTION`].
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Ray {
    /// Origin.
    pub org: [f32; 3],
    /// Start of the interval (inclusive).
    pub tnear: f32,
    /// Direction; any length whose largest component lies in `[2^-63, 2^63]`.
    pub dir: [f32; 3],
    /// End of the interval (inclusive); +infinity for no limit. Hits beyond about 3.4e38
    /// (`f32::MAX` less 16 ulps) are not reached.
    pub tfar: f32,
}

impl Ray {
    /// A ray over `[0, +inf]`.
    ///
    /// ```
    /// use kdray::Ray;
    /// let mut r = Ray::new([0.0, 0.0, -1.0], [0.0, 0.0, 2.0]);
    /// assert_eq!((r.tnear, r.tfar), (0.0, f32::INFINITY));
    /// r.tnear = 0.5; // skip the first half unit of direction: a shadow ray's offset
    /// assert!(r.is_valid());
    /// ```
    pub fn new(org: [f32; 3], dir: [f32; 3]) -> Self {
        Ray {
            org,
            tnear: 0.0,
            dir,
            tfar: f32::INFINITY,
        }
    }

    /// A copy read a field at a time, one 4-byte load each: how every single-ray call reads
    /// its ray. Callers write a ray just before tracing it, often field by field (a C renderer
    /// filling a `KdrRay`). A load that spans several such stores cannot take its data from the
    /// store buffer and waits until they reach the cache; a load within one store of any width
    /// is forwarded. Block copies (`read_unaligned`, `Vec3::from`) load 8 or 16 bytes at once:
    /// that cost about 20 more cycles per `kdr_intersect1` of a ray that misses the scene, a
    /// quarter of such a call (`benches/embree.sh --call-cost`).
    #[inline(always)]
    pub(crate) fn load(&self) -> Ray {
        let f = crate::kernels::read_once::<f32>;
        Ray {
            org: [f(&self.org[0]), f(&self.org[1]), f(&self.org[2])],
            tnear: f(&self.tnear),
            dir: [f(&self.dir[0]), f(&self.dir[1]), f(&self.dir[2])],
            tfar: f(&self.tfar),
        }
    }

    /// Largest magnitude of an origin or direction component in the ray domain: 2^63. The
    /// walks and kernels multiply a ray component by another ray component (the Plücker moment
    /// `org x dir`, the edge bound's `max|dir| * |org - p|`) or by a reciprocal of one: with both
    /// factors at most 2^63 a product is at most 2^126 and a difference of two at most 2^127,
    /// below `f32::MAX` (`docs/math.md`, section 4), so no such term overflows and a hit test
    /// cannot pass by an infinity.
    pub const MAX_COMPONENT: f32 = 9_223_372_036_854_775_808.0;

    /// Smallest magnitude of the direction's largest component in the ray domain: 2^-63, so
    /// that the reciprocal of that component is at most 2^63 and a direction scaled to it keeps
    /// 24 bits (a subnormal one does not). Smaller components beside it (zero, subnormal) are
    /// in the domain.
    pub const MIN_DIRECTION: f32 = 1.0 / 9_223_372_036_854_775_808.0;

    /// The ray domain (see [`Ray`]): components of `org` and `dir` of magnitude at most
    /// [`Ray::MAX_COMPONENT`], the largest of `dir` at least [`Ray::MIN_DIRECTION`],
    /// `tnear <= tfar` (neither NaN). Every path decides it here or, for packets, in
    /// [`crate::kernels::valid_rays`] from the same constants; a ray outside it misses (no
    /// error).
    ///
    /// ```
    /// use kdray::Ray;
    /// assert!(Ray::new([0.0; 3], [1.0, 0.0, 0.0]).is_valid());
    /// assert!(!Ray::new([0.0; 3], [0.0; 3]).is_valid());
    /// assert!(!Ray::new([f32::NAN, 0.0, 0.0], [1.0, 0.0, 0.0]).is_valid());
    /// assert!(Ray::new([Ray::MAX_COMPONENT; 3], [1.0, 1e-40, 0.0]).is_valid());
    /// assert!(!Ray::new([0.0; 3], [3.4e38, 0.0, 0.0]).is_valid());
    /// assert!(!Ray::new([0.0; 3], [1e-30, 0.0, 0.0]).is_valid());
    /// let mut empty = Ray::new([0.0; 3], [1.0, 0.0, 0.0]);
    /// empty.tnear = 2.0;
    /// empty.tfar = 1.0;
    /// assert!(!empty.is_valid());
    /// ```
    #[inline]
    pub fn is_valid(&self) -> bool {
        // `<=` is false for NaN, so NaN and infinite components fail here.
        let small = |c: &f32| c.abs() <= Ray::MAX_COMPONENT;
        // Not `f32::max`, whose NaN rule costs instructions: the components are finite here.
        let max = |a: f32, b: f32| if a > b { a } else { b };
        let dm = max(max(self.dir[0].abs(), self.dir[1].abs()), self.dir[2].abs());
        self.org.iter().all(small)
            && self.dir.iter().all(small)
            && dm >= Ray::MIN_DIRECTION
            && self.tnear <= self.tfar
    }
}

/// The closest hit of a ray (`KdrHit` in C). On a miss `geom_id` is `INVALID_ID`
/// (`KDR_INVALID_ID` in C) and the rest is unspecified.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// The hit point is `org + t*dir`.
    pub t: f32,
    /// Barycentrics: the hit point is `(1-u-v)*v0 + u*v1 + v*v2`.
    pub u: f32,
    /// See `u`.
    pub v: f32,
    /// Geometric normal, in the direction of `cross(v1 - v0, v2 - v0)`; length unspecified.
    pub ng: [f32; 3],
    /// Triangle index within its mesh.
    pub prim_id: u32,
    /// Mesh id; [`INVALID_ID`] (`KDR_INVALID_ID` in C) on a miss. For a hit in an instance, the
    /// mesh's id in the instanced scene.
    pub geom_id: u32,
    /// For a hit in an instance ([`crate::Scene::add_instance`]), the instance's id in the
    /// scene traced; [`INVALID_ID`] for a hit on the scene's own meshes (and on a miss).
    pub inst_id: u32,
}

impl Hit {
    /// What a miss writes: `t` infinite, ids [`INVALID_ID`].
    pub const MISS: Hit = Hit {
        t: f32::INFINITY,
        u: 0.0,
        v: 0.0,
        ng: [0.0; 3],
        prim_id: INVALID_ID,
        geom_id: INVALID_ID,
        inst_id: INVALID_ID,
    };

    /// Whether a triangle was hit (`geom_id != INVALID_ID`).
    ///
    /// ```
    /// use kdray::{BuildOptions, Mesh, Ray, Scene};
    /// let (v0, v1, v2) = ([0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0]);
    /// let mut scene = Scene::new();
    /// scene.add_mesh(Mesh::new(&[v0, v1, v2], &[[0, 1, 2]])?)?;
    /// scene.build(&BuildOptions::default())?;
    /// let ray = Ray::new([0.5, 0.25, 3.0], [0.0, 0.0, -1.0]);
    /// let hit = scene.intersect1(&ray, 0)?;
    /// assert!(hit.is_hit());
    /// // The hit point from t, and again from the barycentrics.
    /// let p = [ray.org[0] + hit.t * ray.dir[0], ray.org[1] + hit.t * ray.dir[1]];
    /// let w = 1.0 - hit.u - hit.v;
    /// let q = [w * v0[0] + hit.u * v1[0] + hit.v * v2[0], w * v0[1] + hit.u * v1[1] + hit.v * v2[1]];
    /// assert!((p[0] - q[0]).abs() < 1e-6 && (p[1] - q[1]).abs() < 1e-6);
    /// # Ok::<(), kdray::Error>(())
    /// ```
    #[inline]
    pub fn is_hit(&self) -> bool {
        self.geom_id != INVALID_ID
    }
}

impl Default for Hit {
    fn default() -> Self {
        Hit::MISS
    }
}

/// 16 rays in SoA layout (a 4x4 tile in the sample renderer), 64-byte aligned
/// (`KdrRayPacket16` in C). Lane `i` of each array is ray `i`.
#[repr(C, align(64))]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RayPacket16 {
    pub org_x: [f32; 16],
    pub org_y: [f32; 16],
    pub org_z: [f32; 16],
    pub dir_x: [f32; 16],
    pub dir_y: [f32; 16],
    pub dir_z: [f32; 16],
    pub tnear: [f32; 16],
    pub tfar: [f32; 16],
}

impl RayPacket16 {
    /// Up to 16 rays in lanes `0..rays.len()`, with the `valid` mask that marks just those
    /// lanes active: how a renderer's list of rays goes into [`Scene::intersect16`] in chunks.
    ///
    /// [`Scene::intersect16`]: crate::Scene::intersect16
    ///
    /// ```
    /// use kdray::{Ray, RayPacket16};
    /// let rays = [Ray::new([0.0; 3], [0.0, 0.0, 1.0]); 3];
    /// let (p, valid) = RayPacket16::from_rays(&rays);
    /// assert_eq!(p.get(2), rays[2]);
    /// assert_eq!(valid.iter().filter(|&&v| v).count(), 3);
    /// ```
    ///
    /// # Panics
    /// If `rays` holds more than 16 rays.
    pub fn from_rays(rays: &[Ray]) -> (RayPacket16, [bool; 16]) {
        assert!(rays.len() <= 16, "{} rays for a 16-ray packet", rays.len());
        let mut p = RayPacket16::default();
        let mut valid = [false; 16];
        for (i, r) in rays.iter().enumerate() {
            p.set(i, r);
            valid[i] = true;
        }
        (p, valid)
    }

    /// Lane `i` as a ray (`i < 16`).
    ///
    /// ```
    /// use kdray::{Ray, RayPacket16};
    /// let mut p = RayPacket16::default();
    /// let r = Ray::new([1.0, 2.0, 3.0], [0.0, 0.0, -1.0]);
    /// p.set(5, &r);
    /// assert_eq!((p.org_y[5], p.dir_z[5], p.tfar[5]), (2.0, -1.0, f32::INFINITY));
    /// assert_eq!(p.get(5), r);
    /// ```
    #[inline]
    pub fn get(&self, i: usize) -> Ray {
        Ray {
            org: [self.org_x[i], self.org_y[i], self.org_z[i]],
            tnear: self.tnear[i],
            dir: [self.dir_x[i], self.dir_y[i], self.dir_z[i]],
            tfar: self.tfar[i],
        }
    }

    /// Sets lane `i` (`i < 16`).
    #[inline]
    pub fn set(&mut self, i: usize, r: &Ray) {
        self.org_x[i] = r.org[0];
        self.org_y[i] = r.org[1];
        self.org_z[i] = r.org[2];
        self.dir_x[i] = r.dir[0];
        self.dir_y[i] = r.dir[1];
        self.dir_z[i] = r.dir[2];
        self.tnear[i] = r.tnear;
        self.tfar[i] = r.tfar;
    }
}

/// Hits of 16 rays in SoA layout, 64-byte aligned (`KdrHitPacket16` in C).
#[repr(C, align(64))]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HitPacket16 {
    pub t: [f32; 16],
    pub u: [f32; 16],
    pub v: [f32; 16],
    pub ng_x: [f32; 16],
    pub ng_y: [f32; 16],
    pub ng_z: [f32; 16],
    pub prim_id: [u32; 16],
    pub geom_id: [u32; 16],
    pub inst_id: [u32; 16],
}

/// 16 misses.
impl Default for HitPacket16 {
    fn default() -> Self {
        HitPacket16 {
            t: [f32::INFINITY; 16],
            u: [0.0; 16],
            v: [0.0; 16],
            ng_x: [0.0; 16],
            ng_y: [0.0; 16],
            ng_z: [0.0; 16],
            prim_id: [INVALID_ID; 16],
            geom_id: [INVALID_ID; 16],
            inst_id: [INVALID_ID; 16],
        }
    }
}

impl HitPacket16 {
    /// Lane `i` as a hit (`i < 16`).
    ///
    /// ```
    /// use kdray::{Hit, HitPacket16};
    /// let mut h = HitPacket16::default();
    /// assert!((0..16).all(|i| !h.get(i).is_hit()));
    /// h.set(3, &Hit { t: 1.5, prim_id: 7, geom_id: 0, ..Hit::MISS });
    /// assert_eq!((h.t[3], h.prim_id[3]), (1.5, 7));
    /// ```
    #[inline]
    pub fn get(&self, i: usize) -> Hit {
        Hit {
            t: self.t[i],
            u: self.u[i],
            v: self.v[i],
            ng: [self.ng_x[i], self.ng_y[i], self.ng_z[i]],
            prim_id: self.prim_id[i],
            geom_id: self.geom_id[i],
            inst_id: self.inst_id[i],
        }
    }

    /// Sets lane `i` (`i < 16`).
    #[inline]
    pub fn set(&mut self, i: usize, h: &Hit) {
        self.t[i] = h.t;
        self.u[i] = h.u;
        self.v[i] = h.v;
        self.ng_x[i] = h.ng[0];
        self.ng_y[i] = h.ng[1];
        self.ng_z[i] = h.ng[2];
        self.prim_id[i] = h.prim_id;
        self.geom_id[i] = h.geom_id;
        self.inst_id[i] = h.inst_id;
    }
}
