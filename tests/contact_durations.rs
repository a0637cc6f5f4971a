//! `ChargeByDuration`, the measurement that books the charge each contact moved by how long the
//! contact lasted: on a floor with one impact (a contact of about the Hertz impact time) and one
//! particle resting under its weight until gravity is reversed (a sustained contact), each
//! contact's charge must land in its duration bin, equal to the charge its particle carries
//! (each had one contact), with a replay of the transfers that is exact.

mod common;
use common::*;
use triboflow::systems::DVec3;
use triboflow::systems::charging::ChargeByDuration;
use triboflow::systems::state::Gravity;

#[test]
fn impacts_and_sustained_contacts_are_booked_apart() {
    let (r, rho, e, nu, g) = (5e-5, 1500.0, 8.9e9, 0.3, 9.81);
    let mass = rho * 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
    let e_star = e / (2.0 * (1.0 - nu * nu));
    let delta = (3.0 * mass * g / (4.0 * e_star * f64::sqrt(r))).powf(2.0 / 3.0);
    let rows = format!(
        "{HEADER}{}{}",
        row(1, [1e-3, r - delta, 0.0], [0.0; 3]),
        row(2, [3e-3, r + 1e-7, 0.0], [0.0, -0.5, 0.0])
    );
    let dir = temp_dir();
    let case = Case {
        rows: &rows,
        walls: r#"[(side: Bottom, material: "wall", conductive: true)]"#,
        systems: r#"[(name: "neighbour_grid"), (name: "hertz_mindlin"),
            (name: "condenser_charging"), (name: "gravity"), (name: "integration")]"#,
        time_step: "RayleighFraction(0.1)",
        ..Default::default()
    };
    let mut sim = case.build(dir.path());
    let mut ledger = ChargeByDuration::new(vec![1e-6, 1e-5]);
    let step = |sim: &mut triboflow::Simulation, ledger: &mut ChargeByDuration| {
        ledger.before_step(&sim.world);
        sim.step();
        ledger.after_step(&sim.world);
    };
    // 2000 steps (2.2e-5 s): particle 2 hits the floor at 0.5 m/s and rebounds after the Hertz
    // time (7.5e-7 s); particle 1 stays on the floor.
    for _ in 0..2000 {
        step(&mut sim, &mut ledger);
    }
    assert_eq!(ledger.contacts, [1, 0, 0], "only the impact has ended");
    // Gravity reversed: particle 1 leaves the floor within a few contact times.
    sim.world.resource_mut::<Gravity>().0 = DVec3::new(0.0, g, 0.0);
    for _ in 0..500 {
        step(&mut sim, &mut ledger);
    }
    assert_eq!(ledger.contacts, [1, 0, 1]);
    let q = sim.particles().charge.clone();
    let index = |id: u64| sim.particles().id.iter().position(|&i| i == id).unwrap();
    let (q_rest, q_impact) = (q[index(1)], q[index(2)]);
    assert!(
        q_rest < 0.0 && q_impact < 0.0,
        "5.9 V particles on a 3.5 V floor charge negative"
    );
    assert_eq!(ledger.replay_error, 0.0);
    assert_eq!(ledger.moved, [-q_impact, 0.0, -q_rest]);
    assert_eq!(ledger.moved_before_start, 0.0);
    let share = ledger.share_longer_than(1e-5);
    assert!((share - q_rest / (q_rest + q_impact)).abs() < 1e-15);
}
