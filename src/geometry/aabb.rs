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
        let mut i = (tmin, tmax);
        for a in 0..3 {
            i = Aabb::slab::<true>(i, (self.min[a], self.max[a]), org[a], inv_dir[a]);
        }
        i
    }

    /// One axis of [`Aabb::slabs`]: the interval `(lo, hi)` (neither NaN) of a ray with origin
    /// `org` and reciprocal direction `inv` on that axis, clipped to the slab `(min, max)`; a
    /// slab whose distance is NaN bounds nothing. `FLAT`: whether that can happen (`inv`
    /// infinite); without it the NaN test is left out. Selects on values, no branches, so that
    /// a loop of it over lanes is one of vector instructions.
    #[inline(always)]
    pub fn slab<const FLAT: bool>(
        (lo, hi): (f32, f32),
        (min, max): (f32, f32),
        org: f32,
        inv: f32,
    ) -> (f32, f32) {
        let t0 = (min - org) * inv;
        let t1 = (max - org) * inv;
        let (near, far) = if t0 < t1 { (t0, t1) } else { (t1, t0) };
        let (near, far) = if !FLAT || (!t0.is_nan() && !t1.is_nan()) {
            (near, far)
        } else {
            (lo, hi)
        };
        (
            if near > lo { near } else { lo },
            if far < hi { far } else { hi },
        )
    }
}

/// The bin of a box coordinate's scaled offset `x` (`(c - lo) * B / extent`: finite, or NaN),
/// clamped to `0..B`: what the binned builds (the kd-tree's FAST levels, the wide BVH's) sort a
/// box into, `B` a power of two. One conversion instruction: the clamp has made `x` a float the
/// conversion cannot overflow on.
#[inline(always)]
pub fn bin_index<const B: usize>(x: f32) -> usize {
    const { assert!(B.is_power_of_two()) };
    // `max` turns NaN into 0; the clamped value is finite and in range for the conversion.
    let c = x.max(0.0).min((B - 1) as f32);
    // SAFETY: `c` is finite and in [0, B - 1], representable as u32.
    let i = (unsafe { c.to_int_unchecked::<u32>() }) as usize;
    // A no-op on `i <= B - 1` that tells the compiler the index is in range: the bins' arrays
    // are then indexed without a check.
    i & (B - 1)
}
