//! Masks and an intersection filter from Rust. Shown in the README; run by `cargo test` (a
//! doctest of the crate).
use kdray::{BuildOptions, Candidate, Mesh, Ray, Scene, TraceArgs};
use std::sync::Arc;

fn main() -> Result<(), kdray::Error> {
    let tri = |z: f32| Mesh::new(&[[0.0, 0.0, z], [1.0, 0.0, z], [0.0, 1.0, z]], &[[0, 1, 2]]);
    let mut scene = Scene::new();
    let glass = scene.add_mesh(tri(1.0)?)?;
    let wall = scene.add_mesh(tri(2.0)?)?;
    scene.build(&BuildOptions::default())?;
    // Shadow rays (mask bit 2) do not see the glass; camera rays (bit 1) do.
    scene.set_mesh_mask(glass, 0b01)?;
    let ray = Ray::new([0.25, 0.25, 0.0], [0.0, 0.0, 1.0]);
    assert_eq!(
        scene
            .intersect1(&ray, TraceArgs::default().with_mask(0b10))?
            .geom_id,
        wall
    );
    // An alpha cut-out: the wall is transparent where u > 0.2.
    scene.set_mesh_filter(wall, Some(Arc::new(|c: &Candidate| c.u <= 0.2)))?;
    assert!(!scene.occluded1(&ray, TraceArgs::default().with_mask(0b10))?);
    Ok(())
}
