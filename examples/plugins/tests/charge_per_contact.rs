//! `charge_per_contact`, a charge-transfer plug-in of this crate, on single collisions: the
//! charge it moves is exact.

mod common;

use common::{build, by_id, run_steps};

/// A head-on collision at 0.1 m/s of particle 0 (species `sp0`) with particle 1 (`sp1`), damped
/// (restitution 0.9), run for 30 us, long after the contact ended; returns the two charges.
fn collide(sp0: &str, sp1: &str) -> (f64, f64) {
    let dir = tempfile::tempdir().unwrap();
    let rows = format!(
        "0,1e-3,1e-3,0,5e-5,{sp0},0.1,0,0,0,0,0,0\n1,1.102e-3,1e-3,0,5e-5,{sp1},-0.1,0,0,0,0,0,0\n"
    );
    let s = build(
        dir.path(),
        &rows,
        (2.2e-3, 2e-3),
        "[]",
        "Fixed(2e-8)",
        r#"(name: "neighbour_grid"), (name: "hertz_mindlin", params: (restitution: Some(0.9))),
        (name: "charge_per_contact", params: (charge: 3e-16)),"#,
        "integration",
    );
    let s = run_steps(s, 1500);
    let p = s.particles();
    assert!(
        p.velocity[by_id(&s, 0)].x < 0.0,
        "the particles did not collide"
    );
    (p.charge[by_id(&s, 0)], p.charge[by_id(&s, 1)])
}

/// One contact between a 5.9 V (`a`) and a 4.1 V (`b`) particle moves dq = 3e-16 C: the higher
/// work function ends at exactly -dq, the lower at +dq.
#[test]
fn one_contact_moves_the_fixed_charge_to_the_lower_work_function() {
    assert_eq!(collide("a", "b"), (-3e-16, 3e-16));
    assert_eq!(collide("b", "a"), (3e-16, -3e-16));
}

/// Equal work functions exchange nothing.
#[test]
fn like_particles_stay_neutral() {
    assert_eq!(collide("a", "a"), (0.0, 0.0));
}
