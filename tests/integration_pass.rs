//! The integration pass finishes two jobs of other systems chunk by chunk: the contact forces of
//! the pairs that cross a chunk boundary (pass 2 of `hertz_mindlin`) and the largest
//! displacement for the next rebuild check. These tests show that doing them there changes no
//! bit against doing them on their own.

mod common;
use bevy_ecs::prelude::*;
use triboflow::Simulation;
use triboflow::systems::DVec3;
use triboflow::systems::StepSet;
use triboflow::systems::forces::StepForces;
use triboflow::systems::neighbour::NeighbourList;
use triboflow::systems::state::{Column, Particles};

/// A packed bed of 600 particles (more than two chunks of 256, so that many contact pairs cross
/// a chunk boundary): a square lattice 0.1 % closer than touching, random velocities up to
/// 0.1 m/s, gravity, walls, friction, renumbered in cell order.
fn bed() -> Simulation {
    let dir = common::temp_dir();
    let mut rows = String::from(common::HEADER);
    let mut seed = 12345u64;
    let mut uniform = || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    for k in 0..600 {
        let (x, y) = (
            50e-6 + 99.9e-6 * (k % 20) as f64,
            50e-6 + 99.9e-6 * (k / 20) as f64,
        );
        let (vx, vy) = (0.2 * uniform(), 0.2 * uniform());
        rows += &common::row(k, [x, y, 0.0], [vx, vy, 0.0]);
    }
    std::fs::write(dir.path().join("particles.csv"), rows).unwrap();
    let text = r#"Scenario(
    version: 1, name: "integration_pass", dimension: Quasi2d,
    column: (width: 2e-3, height: 8e-3, depth: 1e-4),
    materials: [(name: "p", youngs_modulus: 8.9e9, poisson_ratio: 0.3, density: 1500, friction: 0.3)],
    species: [(name: "a", material: "p", radius: 5e-5)],
    walls: [(side: Left, material: "p"), (side: Right, material: "p"), (side: Bottom, material: "p")],
    particles: Csv(path: "particles.csv"),
    stiffness_factor: 0.01,
    time_step: RayleighFraction(0.3),
    duration: 1.0,
    systems: [
        (name: "neighbour_grid", params: (sort_every: Some(200))),
        (name: "hertz_mindlin", params: (restitution: Some(0.9))),
        (name: "gravity"),
        (name: "integration"),
    ],
)"#;
    common::build(text, dir.path().to_path_buf())
}

/// Adds the pending cross-chunk contact forces right after the contact pass, as the component
/// mirror does.
fn complete_now(mut list: ResMut<NeighbourList>, mut p: ResMut<Particles>, column: Res<Column>) {
    let p = &mut *p;
    StepForces::take_contacts(Some(&mut list), &p.radius, column.dimension.is_quasi2d())
        .apply_all(&mut p.force, &mut p.torque);
}

/// Marks the particles changed after the integration, so that the next rebuild check cannot use
/// the displacement the integration found and computes it itself.
fn touch_particles(mut p: ResMut<Particles>) {
    p.set_changed();
}

/// The number of particles whose positions differ in any bit.
fn differing(a: &Simulation, b: &Simulation) -> usize {
    let bits = |s: &Simulation| -> Vec<[u64; 3]> {
        s.particles()
            .position
            .iter()
            .map(|x| x.to_array().map(f64::to_bits))
            .collect()
    };
    let (a, b) = (bits(a), bits(b));
    assert_eq!(a.len(), b.len());
    a.iter().zip(&b).filter(|(x, y)| x != y).count()
}

const STEPS: usize = 3000;

#[test]
fn contact_forces_completed_before_the_integration_give_the_same_bits() {
    let mut deferred = bed();
    let mut early = bed();
    early.schedule.add_systems(
        complete_now
            .after(StepSet::ContactForces)
            .before(StepSet::Integration),
    );
    let mut crossing = 0;
    for _ in 0..STEPS {
        deferred.step();
        early.step();
        let list = deferred.world.resource::<NeighbourList>();
        crossing += list
            .column_pair
            .iter()
            .filter(|&&k| list.pair_force[k as usize].force != DVec3::ZERO)
            .count();
    }
    // Touching pairs crossed chunk boundaries, so a force added twice or not at all would show.
    assert!(crossing > 1000, "only {crossing} cross-chunk contacts");
    assert!(deferred.world.resource::<NeighbourList>().builds > 1);
    assert_eq!(differing(&deferred, &early), 0);
}

#[test]
fn rebuild_check_uses_the_displacement_found_by_the_integration() {
    let mut fused = bed();
    let mut recomputed = bed();
    recomputed
        .schedule
        .add_systems(touch_particles.after(StepSet::Integration));
    for _ in 0..STEPS {
        fused.step();
        recomputed.step();
        let list = fused.world.resource::<NeighbourList>();
        let p = fused.particles();
        let direct = list.largest_displacement_squared(0, &p.position);
        let (found, _) = list.moved.expect("integration recorded the displacement");
        assert_eq!(found.to_bits(), direct.to_bits());
    }
    let builds = |s: &Simulation| s.world.resource::<NeighbourList>().builds;
    assert!(builds(&fused) > 2, "the bed never needed a rebuild");
    assert_eq!(builds(&fused), builds(&recomputed));
    assert_eq!(differing(&fused, &recomputed), 0);
}
