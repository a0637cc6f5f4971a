//! How much of the charge a bed moves is moved by sustained contacts rather than impacts: runs a
//! scenario of the reference study from a bed state (a snapshot or `final_state.csv`, with its
//! velocities and charges), `WARMUP` steps to rebuild the contact history, then `STEPS` steps
//! with [`ChargeByDuration`], and prints the charge moved by the contacts that ended, binned by
//! how long they lasted, beside the Hertz impact time of two particles of the scenario.
//!
//! `cargo run --release --example charge_by_contact_duration -- SCENARIO STATE.csv [WARMUP] [STEPS]`
//! (defaults 20000 and 200000 steps).

mod common;

use triboflow::systems::charging::ChargeByDuration;
use triboflow::systems::state::{SpeciesTable, StiffnessFactor};

/// Bin edges [s] of the contact durations.
const EDGES: [f64; 8] = [1e-6, 3e-6, 1e-5, 3e-5, 1e-4, 3e-4, 1e-3, 1e-2];

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [scenario, state, rest @ ..] = args.as_slice() else {
        anyhow::bail!("usage: charge_by_contact_duration SCENARIO STATE.csv [WARMUP] [STEPS]");
    };
    let number = |k: usize, default: u64| -> anyhow::Result<u64> {
        Ok(rest
            .get(k)
            .map(|s| s.parse())
            .transpose()?
            .unwrap_or(default))
    };
    let (warmup, steps) = (number(0, 20_000)?, number(1, 200_000)?);
    let mut sim = common::simulation_from_state(scenario, state)?;
    for _ in 0..warmup {
        sim.step();
    }
    let mut ledger = ChargeByDuration::new(EDGES.to_vec());
    ledger.begin(&sim.world);
    let dt = sim.clock().dt;
    for _ in 0..steps {
        ledger.before_step(&sim.world);
        sim.step();
        ledger.after_step(&sim.world);
    }
    // Hertz impact time t_c = 2.868 (m*^2 / (R* E*^2 v))^(1/5) of two particles of the first
    // species at the scenario's (possibly softened) modulus.
    let species = &sim.world.resource::<SpeciesTable>().species[0];
    let f = sim.world.resource::<StiffnessFactor>().0;
    let (r, m) = (
        species.radius,
        species.material.density * 4.0 / 3.0 * std::f64::consts::PI * species.radius.powi(3),
    );
    let mat = &species.material;
    let e_star = f * mat.youngs_modulus / (2.0 * (1.0 - mat.poisson_ratio.powi(2)));
    let t_c = |v: f64| 2.868 * ((m / 2.0).powi(2) / (r / 2.0 * e_star * e_star * v)).powf(0.2);
    println!(
        "{} from {}: {warmup} warm-up steps, then {steps} steps of {dt:.3e} s ({:.4} s)",
        sim.scenario.name,
        state,
        steps as f64 * dt
    );
    println!(
        "Hertz impact time of two particles: {:.2e} s at 0.01 m/s, {:.2e} s at 0.1 m/s, {:.2e} s at 1 m/s",
        t_c(0.01),
        t_c(0.1),
        t_c(1.0)
    );
    let total: f64 = ledger.moved.iter().sum();
    println!("| contact duration [s] | contacts | charge moved [C] | share |");
    println!("| --- | ---: | ---: | ---: |");
    for (k, (moved, count)) in ledger.moved.iter().zip(&ledger.contacts).enumerate() {
        let lo = if k == 0 { 0.0 } else { EDGES[k - 1] };
        let range = match EDGES.get(k) {
            Some(hi) => format!("{lo:.0e} - {hi:.0e}"),
            None => format!("> {lo:.0e}"),
        };
        println!(
            "| {range} | {count} | {moved:.3e} | {:.3} |",
            moved / total.max(f64::MIN_POSITIVE)
        );
    }
    println!(
        "charge moved by contacts touching before the measurement: {:.3e} C; replay error {:.1e} C",
        ledger.moved_before_start, ledger.replay_error
    );
    for d in [1e-5, 1e-4, 1e-3] {
        println!(
            "share of the charge moved by contacts longer than {d:.0e} s: {:.3}",
            ledger.share_longer_than(d)
        );
    }
    Ok(())
}
