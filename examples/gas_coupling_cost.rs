//! The gas coupling's cost per particle on a scenario's state: steps the scenario 20 times, then
//! calls each of the three particle passes of a gas step 100 times and prints its time per
//! particle, with the gas period the scenario runs at (`GasField::every`, in DEM steps, and the
//! acoustic sub-steps of the last gas step). The step profile of `triboflow bench --profile`
//! gives these passes' share of a step; this gives their cost per call, which tells a change of
//! their cost from a change of how often they run.
//!
//! `RAYON_NUM_THREADS=1 cargo run --release --example gas_coupling_cost -- SCENARIO.ron`
//! (the scenario must list `porosity`, `di_felice_drag` and `gas`).

use std::path::Path;
use std::time::Instant;
use triboflow::scenario::Scenario;
use triboflow::systems::gas::{
    DiFeliceParams, GasField, GasParticleForces, PorosityParams, drag, update_porosity,
};
use triboflow::systems::state::Particles;
use triboflow::{Registry, Simulation};

const WARM_UP_STEPS: usize = 20;
const REPEATS: u32 = 100;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args()
        .nth(1)
        .ok_or("usage: gas_coupling_cost SCENARIO.ron")?;
    let loaded = Scenario::load(Path::new(&path), &Registry::builtin())?;
    let mut sim = Simulation::new(&loaded)?;
    for _ in 0..WARM_UP_STEPS {
        sim.step();
    }
    let world = &sim.world;
    let (Some(field), Some(porosity), Some(drag_params), Some(forces)) = (
        world.get_resource::<GasField>(),
        world.get_resource::<PorosityParams>(),
        world.get_resource::<DiFeliceParams>(),
        world.get_resource::<GasParticleForces>(),
    ) else {
        return Err("the scenario has no gas coupling (porosity, di_felice_drag, gas)".into());
    };
    let p: Particles = world.resource::<Particles>().clone();
    let (mut field, porosity, drag_params, mut forces) =
        (field.clone(), *porosity, *drag_params, forces.clone());
    println!(
        "particles {} gas cells {:?} gas every {} DEM steps, {} acoustic sub-steps",
        p.len(),
        field.grid.n,
        field.every,
        field.substeps_used
    );
    let per_particle =
        |t: Instant| t.elapsed().as_nanos() as f64 / (p.len() as f64 * REPEATS as f64);
    let t = Instant::now();
    for _ in 0..REPEATS {
        update_porosity(&mut field, &p, &porosity);
    }
    println!("update_porosity {:.1} ns per particle", per_particle(t));
    let t = Instant::now();
    for _ in 0..REPEATS {
        drag::drag_coefficients(&mut field, &p, &mut forces, true);
    }
    println!("drag_coefficients {:.1} ns per particle", per_particle(t));
    let t = Instant::now();
    for _ in 0..REPEATS {
        drag::particle_forces(&field, &p, &mut forces, &drag_params);
    }
    println!("particle_forces {:.1} ns per particle", per_particle(t));
    Ok(())
}
