//! Axis-aligned boxes.

use glam::Vec3;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    pub min: Vec3,
    pub max: Vec3,
}

impl Aabb {
    /// The empty box: `min = +inf`, `max = -inf`, the identity of [`Aabb::union`].
    pub const EMPTY: Aabb = Aabb {
        min: Vec3::INFINITY,
        max: Vec3::NEG_INFINITY,
    };

    pub fn from_points(points: &[Vec3]) -> Aabb {
        points.iter().fold(Aabb::EMPTY, |b, &p| b.grow(p))
    }

    #[inline]
    pub fn grow(self, p: Vec3) -> Aabb {
        Aabb {
            min: self.min.min(p),
            max: self.max.max(p),
        }
    }

    /// This box grown by `m` on every side.
    #[inline]
    pub fn grown(self, m: f32) -> Aabb {
        Aabb {
            min: self.min - Vec3::splat(m),
            max: self.max + Vec3::splat(m),
        }
    }

    #[inline]
    pub fn union(self, o: Aabb) -> Aabb {
        Aabb {
            min: self.min.min(o.min),
            max: self.max.max(o.max),
        }
    }

    #[inline]
    pub fn intersection(self, o: Aabb) -> Aabb {
        Aabb {
            min: self.min.max(o.min),
            max: self.max.min(o.max),
        }
    }

    /// True when no point lies inside (a flat box, `min == max` on an axis, is not empty).
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.min.cmpgt(self.max).any()
    }

    #[inline]
    pub fn extent(&self) -> Vec3 {
        self.max - self.min
    }

    /// Surface area; 0 for an empty box.
    #[inline]
    pub fn area(&self) -> f32 {
        if self.is_empty() {
            return 0.0;
        }
        let e = self.extent();
        2.0 * (e.x * e.y + e.y * e.z + e.z * e.x)
    }

    /// Clips the ray's parametric interval `[tmin, tmax]` to the box (slab test). A zero
    /// direction component gives `inv_dir = ±inf`, and `0 * inf = NaN` where the origin lies on
    /// a face of that slab: the ray runs inside the closed slab, which then bounds nothing.
    #[inline]
    pub fn clip(&self, org: Vec3, inv_dir: Vec3, tmin: f32, tmax: f32) -> Option<(f32, f32)> {
        let (lo, hi) = self.slabs(org, inv_dir, tmin, tmax);
        (lo <= hi).then_some((lo, hi))
    }

    /// [`Aabb::clip`]'s interval, empty or not (`lo > hi`, or NaN), for a caller that widens it
    /// before it decides.
    #[inline]
    pub fn slabs(&self, org: Vec3, inv_dir: Vec3, tmin: f32, tmax: f32) -> (f32, f32) {
        let t0 = (self.min - org) * inv_dir;
        let t1 = (self.max - org) * inv_dir;
        let mut lo = tmin;
        let mut hi = tmax;
        for a in 0..3 {
            if t0[a].is_nan() || t1[a].is_nan() {
                continue;
            }
            lo = lo.max(t0[a].min(t1[a]));
            hi = hi.min(t0[a].max(t1[a]));
        }
        (lo, hi)
    }
}
