//! Instances from Rust: one built scene placed twice, one copy mirrored. Shown in the README; run
//! by `cargo test` (a doctest of the crate).
use kdray::{BuildOptions, INVALID_ID, Mesh, Ray, Scene};

fn main() -> Result<(), kdray::Error> {
    let mut tree = Scene::new();
    tree.add_mesh(Mesh::new(
        &[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
        &[[0, 1, 2]],
    )?)?;
    tree.build(&BuildOptions::default())?;
    let mut forest = Scene::new();
    let ground = forest.add_mesh(Mesh::new(
        &[[-9.0, -1.0, -9.0], [9.0, -1.0, -9.0], [0.0, -1.0, 9.0]],
        &[[0, 1, 2]],
    )?)?;
    // 3x4 row-major transforms: moved to z = 5, and mirrored in x onto x in [3, 4].
    let a = forest.add_instance(
        &tree,
        &[1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 5.0],
    )?;
    let b = forest.add_instance(
        &tree,
        &[-1.0, 0.0, 0.0, 4.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 5.0],
    )?;
    forest.build(&BuildOptions::default())?;
    let hit = |x: f32| forest.intersect1(&Ray::new([x, 0.25, 0.0], [0.0, 0.0, 1.0]), 0);
    assert_eq!((hit(0.25)?.inst_id, hit(0.25)?.t), (a, 5.0));
    assert_eq!(hit(3.75)?.inst_id, b);
    assert!(
        hit(3.75)?.ng[2] < 0.0,
        "the mirrored copy's winding is turned over"
    );
    let down = forest.intersect1(&Ray::new([0.0, 0.0, 0.0], [0.0, -1.0, 0.0]), 0)?;
    assert_eq!((down.geom_id, down.inst_id), (ground, INVALID_ID));
    Ok(())
}
