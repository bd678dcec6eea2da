//! Origins for secondary rays (shadow, bounce, ambient occlusion) after Wächter and Binder, "A
//! Fast and Robust Method for Avoiding Self-Intersection" (Ray Tracing Gems, 2019, ch. 6).
//!
//! A hit point carries rounding error proportional to its coordinates' magnitude, and the hit
//! test rounds a ray starting there by as much again: a fixed epsilon is too small far from the
//! origin (the shadow ray re-hits its own triangle: acne) and too large near it (it jumps over
//! nearby geometry: light leaks into creases). Moving the point along the geometric normal by a
//! fixed number of ulps *of the point's magnitude* scales with both.

/// Below this largest coordinate the point's magnitude says nothing of the rounding (a triangle
/// through the origin rounds like its vertices, not like the hit point), so a fixed offset is used.
const ORIGIN: f32 = 1.0 / 32.0;
/// The fixed offset along the unit normal near the origin.
const FLOAT_SCALE: f32 = 1.0 / 65536.0;
/// Ulps of the largest coordinate that the point moves along the unit normal elsewhere.
const INT_SCALE: f32 = 256.0;

/// The origin for a ray leaving the surface at hit point `p` on the side `ng` points to: `p`
/// moved along the geometric normal far enough that a ray from it does not hit the triangle `p`
/// lies on again, and little enough that it does not skip geometry a few hundred ulps away.
///
/// `ng` need not be normalised ([`Hit::ng`](crate::Hit::ng) is not); flip it first so that it
/// points to the side the new ray leaves (towards the viewer for reflection and shadow rays
/// from a two-sided surface, away from it for transmission). Start the new ray at `tnear = 0`.
///
/// The point moves by between 255 and 257 ulps of `max(|p[0]|, |p[1]|, |p[2]|)` along the unit
/// normal (each coordinate by `256 * n[i]` of those ulps, rounded), so the offset grows with
/// the distance from the origin as the rounding does. Where every coordinate is below 1/32 the
/// offset is a fixed 2^-16 along the unit normal instead (Wächter and Binder's float offset):
/// there the point's magnitude does not tell how far off the hit can be. Geometry finer than
/// that within 1/32 of the origin (a model at a 1e-6 scale) should be moved or scaled.
///
/// A non-finite `p` or `ng`, or a zero `ng`, returns `p` unchanged (there is no side to move
/// to); the C function `kdr_offset_ray_origin` reports those as errors instead.
///
/// ```
/// use kdray::{offset_ray_origin, BuildOptions, Mesh, Ray, Scene};
/// // A triangle far from the origin, tilted, lit by a light above it.
/// let v = [[1e5, 0.0, 1e5], [1e5 + 1.0, 0.1, 1e5], [1e5, 0.2, 1e5 + 1.0]];
/// let mut scene = Scene::new();
/// scene.add_mesh(Mesh::new(&v, &[[0, 1, 2]])?)?;
/// scene.build(&BuildOptions::default())?;
/// let eye = Ray::new([1e5 + 0.2, 10.0, 1e5 + 0.3], [0.0, -1.0, 0.0]);
/// let hit = scene.intersect1(&eye, 0)?;
/// let p = [0, 1, 2].map(|k| eye.org[k] + hit.t * eye.dir[k]);
/// // Face the normal towards the viewer (triangles are two-sided).
/// let dot: f32 = (0..3).map(|k| hit.ng[k] * eye.dir[k]).sum();
/// let ng = hit.ng.map(|c| if dot > 0.0 { -c } else { c });
/// let o = offset_ray_origin(p, ng);
/// assert_ne!(o, p);
/// // A shadow ray towards a light nearly in the plane of the triangle does not hit it again.
/// let light = [1e5 - 100.0, 1.0, 1e5 + 0.3];
/// let shadow = Ray { org: o, tnear: 0.0, dir: [0, 1, 2].map(|k| light[k] - o[k]), tfar: 1.0 };
/// assert!(!scene.occluded1(&shadow, 0)?);
/// # Ok::<(), kdray::Error>(())
/// ```
pub fn offset_ray_origin(p: [f32; 3], ng: [f32; 3]) -> [f32; 3] {
    if !p.iter().chain(ng.iter()).all(|c| c.is_finite()) {
        return p;
    }
    // In f64: an f32 normal's squared length can overflow or underflow.
    let len = ng.iter().map(|&c| f64::from(c).powi(2)).sum::<f64>().sqrt();
    if len == 0.0 {
        return p;
    }
    let n = ng.map(|c| (f64::from(c) / len) as f32);
    let m = p.iter().fold(0.0f32, |m, c| m.max(c.abs()));
    let step = if m < ORIGIN {
        FLOAT_SCALE
    } else {
        // The ulp of m: a power of two (m >= 1/32 is normal), so n[i] * step is exact and each
        // coordinate rounds once, by at most half an ulp of m.
        INT_SCALE * f32::from_bits(m.to_bits() & 0x7f80_0000) * f32::EPSILON
    };
    std::array::from_fn(|i| {
        let q = p[i] + n[i] * step;
        if q.is_finite() {
            q
        } else {
            f32::MAX.copysign(q)
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ulp(x: f32) -> f64 {
        f64::from(f32::from_bits(x.abs().to_bits() & 0x7f80_0000) * f32::EPSILON)
    }

    /// Moves between 255 and 257 ulps of the largest coordinate along the unit normal.
    #[test]
    fn moves_a_fixed_number_of_ulps_of_the_magnitude_along_the_normal() {
        let mut rng = crate::test_rng::TestRng::new(0x1234_5678_9abc_def1);
        let mut rnd = move || rng.signed();
        for scale in [0.05f32, 1.0, 3.0e2, 1e5, 1e7, 1e20] {
            for _ in 0..2000 {
                let p = [rnd() * scale, rnd() * scale, rnd() * scale];
                let ng = [rnd() * 1e3, rnd() * 1e3, rnd() * 1e3];
                let m = p.iter().fold(0.0f32, |m, c| m.max(c.abs()));
                if m < ORIGIN {
                    continue;
                }
                let q = offset_ray_origin(p, ng);
                let len = ng.iter().map(|&c| f64::from(c).powi(2)).sum::<f64>().sqrt();
                let along: f64 = (0..3)
                    .map(|i| (f64::from(q[i]) - f64::from(p[i])) * f64::from(ng[i]) / len)
                    .sum();
                let ulps = along / ulp(m);
                assert!(
                    (255.0..=257.0).contains(&ulps),
                    "{ulps} ulps for {p:?} {ng:?}"
                );
            }
        }
    }

    #[test]
    fn near_the_origin_the_offset_is_fixed() {
        let q = offset_ray_origin([0.0, 1e-3, -1e-9], [0.0, 0.0, -5.0]);
        assert_eq!(q, [0.0, 1e-3, -1e-9 - FLOAT_SCALE]);
        let q = offset_ray_origin([0.0; 3], [3.0, 4.0, 0.0]);
        assert_eq!(q, [0.6 * FLOAT_SCALE, 0.8 * FLOAT_SCALE, 0.0]);
    }

    #[test]
    fn degenerate_inputs_return_the_point_and_huge_ones_stay_finite() {
        let p = [1.0, 2.0, 3.0];
        assert_eq!(offset_ray_origin(p, [0.0; 3]), p);
        assert_eq!(offset_ray_origin(p, [f32::NAN, 0.0, 1.0]), p);
        assert_eq!(offset_ray_origin(p, [f32::INFINITY, 0.0, 1.0]), p);
        let q = offset_ray_origin([f32::NAN, 0.0, 0.0], [0.0, 0.0, 1.0]);
        assert!(q[0].is_nan());
        // A tiny or huge normal is normalised without overflow.
        assert_eq!(
            offset_ray_origin(p, [0.0, 0.0, 1e-40]),
            offset_ray_origin(p, [0.0, 0.0, 3e38])
        );
        let q = offset_ray_origin([f32::MAX, 0.0, 0.0], [1.0, 0.0, 0.0]);
        assert_eq!(q[0], f32::MAX);
        let q = offset_ray_origin([-1e30, 0.0, 0.0], [-1.0, 0.0, 0.0]);
        assert!(q[0] < -1e30);
    }
}
