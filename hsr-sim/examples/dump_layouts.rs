//! Prints every scene of the matrix as `id x y z` lines (for plotting the layouts).
use hsr_sim::{Scene, SceneSpec};

fn main() {
    let seed = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(1);
    for spec in SceneSpec::matrix(seed) {
        let scene = Scene::generate(spec);
        for (k, s) in scene.strands.iter().enumerate() {
            for p in s.centreline.iter().step_by(5) {
                println!("{} {} {} {} {}", spec.id(), k, p.x, p.y, p.z);
            }
        }
        for a in &scene.attachments {
            println!(
                "{} A {} {} {} {} {}",
                spec.id(),
                a.a.x,
                a.a.y,
                a.b.x,
                a.b.y,
                a.radius_m
            );
        }
    }
}
