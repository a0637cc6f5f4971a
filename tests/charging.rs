//! docs/physics.md section 8 checks of contact electrification and electrostatics, through the public API
//! (scenario text -> `Simulation` -> steps): the closed form of repeated wall impacts, the
//! particle-pair equilibrium, charge conservation, the Coulomb and image formulas, Newton's third
//! law, determinism, checkpoint continuation, and that charging alone moves nothing.
//!
//! The multi-rate figures of docs/charging.md come from `examples/multi_rate_error.rs`.

mod common;
use common::*;
use std::path::Path;
use triboflow::Simulation;
use triboflow::systems::DVec3;
use triboflow::systems::EPSILON_0;
use triboflow::systems::charging::{ChargeLedger, CondenserCharging, surface_area};
use triboflow::systems::electrostatics::{coulomb_pair_force, image_pair_force};
use triboflow::systems::state::{ContactEvents, ContactStats, HeldForces, Particles};

const R: f64 = 5e-5;

/// A quasi-2D scenario with the reference study's two species (high_phi 5.9 V, low_phi 4.1 V)
/// and walls of steel (3.5 V; `conductive` as given), particles from `rows` (CSV with header).
struct Setup {
    column: (f64, f64),
    walls: String,
    rows: String,
    time_step: String,
    systems: String,
    gravity: bool,
}

impl Setup {
    fn new(
        column: (f64, f64),
        walls: &str,
        rows: &str,
        time_step: &str,
        systems: &str,
        gravity: bool,
    ) -> Self {
        Setup {
            column,
            walls: walls.into(),
            rows: rows.into(),
            time_step: time_step.into(),
            systems: systems.into(),
            gravity,
        }
    }

    fn text(&self, dir: &Path) -> String {
        std::fs::write(dir.join("particles.csv"), &self.rows).unwrap();
        let gravity = if self.gravity {
            r#"(name: "gravity"),"#
        } else {
            ""
        };
        format!(
            r#"Scenario(
    version: 1, name: "charging_test", dimension: Quasi2d,
    column: (width: {w:e}, height: {h:e}, depth: 1e-4),
    {species}
    walls: {walls},
    particles: Csv(path: "particles.csv"),
    time_step: {ts},
    duration: 1.0,
    systems: [{gravity} {systems}],
)"#,
            species = CHARGEABLE_SPECIES,
            w = self.column.0,
            h = self.column.1,
            walls = self.walls,
            ts = self.time_step,
            systems = self.systems,
        )
    }

    fn build(&self, dir: &Path) -> Simulation {
        build(&self.text(dir), dir.to_path_buf())
    }
}

/// A CSV row: id, position, velocity, species, charge.
fn particle(id: u64, x: [f64; 2], v: [f64; 2], species: &str, q: f64) -> String {
    format!(
        "{id},{:e},{:e},0,5e-5,{species},{:e},{:e},0,0,0,0,{q:e}\n",
        x[0], x[1], v[0], v[1]
    )
}

const CONTACTS: &str =
    r#"(name: "neighbour_grid"), (name: "hertz_mindlin"), (name: "integration")"#;

/// Steps until `impacts` contact-end events have been seen; returns per impact the largest area
/// S_m and the charges after it.
fn record_impacts(sim: &mut Simulation, impacts: usize) -> Vec<(f64, Vec<f64>)> {
    let mut out = Vec::new();
    for _ in 0..50_000_000 {
        sim.step();
        for e in &sim.world.resource::<ContactEvents>().ended.clone() {
            out.push((e.max_area, sim.particles().charge.clone()));
        }
        if out.len() >= impacts {
            return out;
        }
    }
    panic!("only {} impacts", out.len());
}

/// docs/physics.md section 3: repeated identical impacts of one particle on a conducting wall follow
/// q_n = q_eq + (q_0 - q_eq) (1 - k_s S xi z_pw/(eps0 A))^n with q_eq = -eps0 A (phi_p - phi_w)/(xi z_pw):
/// -6.42e-13 C for 4.1 V and -2.57e-12 C for 5.9 V against the 3.5 V column.
///
/// The particle bounces elastically (no gravity, no damping) between the conducting floor and
/// ceiling of a short column, so every impact is the same. Checks and tolerances:
/// - each impact is the model's affine map with that impact's own S_m, to round-off (1e-12 of
///   q_eq: a few ulp per step of the recurrence);
/// - the closed form with the first impact's S holds within the spread of S_m between impacts
///   (the discrete-time peak of the overlap varies by ~(omega dt)^2; measured here, then used as
///   the tolerance: |q_n - closed_n| <= n (max|S_k - S_0|/S_0) (1 - r) |q_0 - q_eq| + round-off);
/// - the limit is q_eq: the Aitken extrapolation of the last three impacts equals docs/physics.md's
///   value to its three printed digits (5e-3 relative), and the computed q_eq within the effect
///   of the S spread on the extrapolation (~|q_n - q_eq| spread / (1 - r)).
#[test]
fn repeated_wall_impacts_follow_the_closed_form() {
    let model = CondenserCharging::default();
    for (species, phi, spec_q_eq) in [("low_phi", 4.1, -6.42e-13), ("high_phi", 5.9, -2.57e-12)] {
        let dir = temp_dir();
        let q0 = 2e-13;
        let rows = format!(
            "{HEADER}{}",
            particle(1, [2e-3, R + 5e-6], [0.0, 5.0], species, q0)
        );
        let setup = Setup::new(
            (4e-3, 2.0 * R + 10e-6),
            r#"[(side: Bottom, material: "steel", conductive: true), (side: Top, material: "steel", conductive: true)]"#,
            &rows,
            "Fixed(5e-9)",
            &format!(r#"{CONTACTS}, (name: "condenser_charging")"#),
            false,
        );
        let mut sim = setup.build(dir.path());
        let impacts = record_impacts(&mut sim, 300);
        let area = surface_area(R);
        let q_eq = model.wall_equilibrium_charge(phi, 3.5, R);
        assert!(
            (q_eq / spec_q_eq - 1.0).abs() < 5e-3,
            "{q_eq} vs docs/physics.md {spec_q_eq}"
        );
        let s0 = impacts[0].0;
        let spread = impacts
            .iter()
            .map(|(s, _)| (s - s0).abs() / s0)
            .fold(0.0, f64::max);
        assert!(
            spread < 1e-3,
            "impacts are not identical: S spread {spread}"
        );
        let ratio = model.wall_impact_ratio(s0, R);
        let mut previous = q0;
        for (n, (s, q)) in impacts.iter().enumerate() {
            let q = q[0];
            let step_map = q_eq + (previous - q_eq) * model.wall_impact_ratio(*s, R);
            assert!(
                (q - step_map).abs() <= 1e-12 * q_eq.abs(),
                "impact {n}: {q} vs {step_map}"
            );
            let closed = q_eq + (q0 - q_eq) * ratio.powi(n as i32 + 1);
            let tol =
                (n + 1) as f64 * spread * (1.0 - ratio) * (q0 - q_eq).abs() + 1e-12 * q_eq.abs();
            assert!(
                (q - closed).abs() <= tol,
                "impact {n}: {q} vs closed form {closed} (tol {tol})"
            );
            previous = q;
        }
        let k = impacts.len() - 3;
        let (a, b, c) = (impacts[k].1[0], impacts[k + 1].1[0], impacts[k + 2].1[0]);
        let aitken = c - (c - b) * (c - b) / ((c - b) - (b - a));
        assert!(
            (aitken / spec_q_eq - 1.0).abs() < 5e-3,
            "{species}: extrapolated q_eq {aitken} vs docs/physics.md {spec_q_eq}"
        );
        // Aitken is exact for a constant ratio; a ratio varying by (1 - r) spread between impacts
        // moves the estimate by about |c - q_eq| spread / (1 - r) (allowed twice that).
        let aitken_tol = 2.0 * (c - q_eq).abs() * spread / (1.0 - ratio) + 1e-12 * q_eq.abs();
        assert!(
            (aitken - q_eq).abs() <= aitken_tol,
            "{species}: extrapolated q_eq {aitken} vs {q_eq} (tol {aitken_tol})"
        );
        // Everything that left the particle went to ground.
        let ledger = *sim.world.resource::<ChargeLedger>();
        assert!((sim.particles().charge[0] + ledger.to_ground - q0).abs() <= 1e-12 * q_eq.abs());
        assert!(area > 0.0);
    }
}

/// docs/physics.md section 3: a pair of unlike particles pressed together repeatedly goes to dV = 0, i.e.
/// phi_i - phi_j = (z_pp/eps0)(q_j/A_j - q_i/A_i): with a neutral start q_low = -q_high =
/// eps0 A (5.9 - 4.1)/(2 z_pp) = 9.63e-13 C. The two particles bounce between each other and two
/// insulating walls (which exchange no charge), for both timings. After 400 collisions the
/// geometric approach (factor 1 - 2 k_s S z_pp/(eps0 A) ~ 0.98 per collision here) leaves < 1e-3 of
/// the initial distance: tolerance 2e-3 relative. The pair's total charge stays zero to
/// round-off (1e-25 C: ~400 transfers of 1e-14 C at a few ulp each).
#[test]
fn unlike_pair_pressed_together_goes_to_the_equilibrium_of_its_dv() {
    for timing in ["PerCollision", "Incremental"] {
        let dir = temp_dir();
        let gap = 4e-6;
        let rows = format!(
            "{HEADER}{}{}",
            particle(1, [R + gap, 1e-3], [5.0, 0.0], "high_phi", 0.0),
            particle(2, [3.0 * R + 3.0 * gap, 1e-3], [-5.0, 0.0], "low_phi", 0.0)
        );
        let setup = Setup::new(
            (4.0 * R + 4.0 * gap, 2e-3),
            r#"[(side: Left, material: "steel"), (side: Right, material: "steel")]"#,
            &rows,
            "Fixed(5e-9)",
            &format!(r#"{CONTACTS}, (name: "condenser_charging", params: (timing: {timing}))"#),
            false,
        );
        let mut sim = setup.build(dir.path());
        // Counted by the contact statistics: with incremental timing no contact ends are recorded.
        while sim.world.resource::<ContactStats>().particle_collisions < 400 {
            sim.step();
            let q = &sim.particles().charge;
            assert!(
                (q[0] + q[1]).abs() < 1e-25,
                "{timing}: pair charge {}",
                q[0] + q[1]
            );
        }
        let q_eq = EPSILON_0 * surface_area(R) * (5.9 - 4.1) / (2.0 * 260e-9);
        let q = &sim.particles().charge;
        assert!(
            (q[1] / q_eq - 1.0).abs() < 2e-3,
            "{timing}: q_low {} vs {q_eq}",
            q[1]
        );
        assert!(
            (q[0] / -q_eq - 1.0).abs() < 2e-3,
            "{timing}: q_high {} vs {}",
            q[0],
            -q_eq
        );
        assert_eq!(
            sim.world.resource::<ChargeLedger>().to_ground,
            0.0,
            "insulating walls ground nothing"
        );
    }
}

/// A small chargeable bed: `n` particles of the two species (alternating) on a square lattice
/// with 5 um gaps and random velocities of up to 0.5 m/s per component (collisions from the
/// first steps), falling under gravity in a conducting column.
fn chargeable_bed(n: usize, extra_systems: &str) -> (tempfile::TempDir, Setup) {
    let mut rows = String::from(HEADER);
    let mut seed = 12345u64;
    let mut uniform = move || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    for k in 0..n {
        let (col, row) = (k % 36, k / 36);
        let x = [1.0e-4 + col as f64 * 1.05e-4, 1.0e-4 + row as f64 * 1.05e-4];
        let v = [uniform() - 0.5, uniform() - 0.5];
        rows += &particle(
            k as u64 + 1,
            x,
            v,
            if k % 2 == 0 { "high_phi" } else { "low_phi" },
            0.0,
        );
    }
    let systems = format!(
        r#"(name: "neighbour_grid"), (name: "hertz_mindlin", params: (restitution: Some(0.9))), {extra_systems} (name: "integration"), (name: "diagnostics", every: 100)"#
    );
    let dir = temp_dir();
    let walls = r#"[(side: Left, material: "steel", conductive: true), (side: Right, material: "steel", conductive: true), (side: Bottom, material: "steel", conductive: true)]"#;
    (
        dir,
        Setup::new((4e-3, 8e-3), walls, &rows, "Fixed(3.4e-8)", &systems, true),
    )
}

const ELECTRIC: &str =
    r#"(name: "condenser_charging"), (name: "coulomb_cutoff"), (name: "image_force"),"#;

/// docs/physics.md section 3: the sum of all particle charges plus the charge to ground is constant
/// (zero here) to round-off, at every sample of a 256-particle run with charging, Coulomb and
/// image forces (thousands of particle-particle and wall transfers). Tolerance: each transfer
/// rounds three numbers of size <= max|q| by half an ulp, so after N transfers the sum may be off
/// by ~N eps max|q|; we allow 4 N eps max|q| with N the number of collisions so far. The
/// timeseries column net_charge + charge_to_ground is checked the same way.
#[test]
fn total_charge_is_conserved_to_round_off() {
    let (dir, setup) = chargeable_bed(256, ELECTRIC);
    let mut sim = setup.build(dir.path());
    let mut checked = 0;
    for step in 1..=20_000 {
        sim.step();
        if step % 1000 == 0 {
            let p = sim.particles();
            let ledger = *sim.world.resource::<ChargeLedger>();
            let stats = *sim.world.resource::<ContactStats>();
            let transfers = (stats.particle_collisions + stats.wall_collisions) as f64;
            let q_max = p.charge.iter().fold(0.0f64, |m, q| m.max(q.abs()));
            let total: f64 = p.charge.iter().sum::<f64>() + ledger.total();
            assert!(
                transfers > 100.0,
                "too few collisions to test anything: {transfers}"
            );
            assert!(
                total.abs() <= 4.0 * transfers * f64::EPSILON * q_max,
                "step {step}: total charge {total} C ({transfers} transfers, max|q| {q_max})"
            );
            let net = sim.last("net_charge").unwrap() + sim.last("charge_to_ground").unwrap();
            assert!(
                net.abs() <= 4.0 * transfers * f64::EPSILON * q_max,
                "timeseries: {net}"
            );
            assert!(
                sim.last("positive_charge").unwrap() > 0.0
                    && sim.last("negative_charge").unwrap() < 0.0
            );
            checked += 1;
        }
    }
    assert_eq!(checked, 20);
    // The high work function species charges negative on average, the low one positive against it.
    assert!(sim.last("mean_charge_high_phi").unwrap() < sim.last("mean_charge_low_phi").unwrap());
}

/// A run with charging but without electrostatic forces moves every particle exactly as the
/// neutral run does (charge is a passenger): positions bit-identical after 5000 steps.
#[test]
fn charging_without_forces_changes_no_trajectory() {
    let (dir_a, neutral) = chargeable_bed(256, "");
    let (dir_b, charged) = chargeable_bed(256, r#"(name: "condenser_charging"),"#);
    let (mut a, mut b) = (neutral.build(dir_a.path()), charged.build(dir_b.path()));
    for _ in 0..5000 {
        a.step();
        b.step();
    }
    assert!(
        b.particles().charge.iter().any(|q| *q != 0.0),
        "nothing charged"
    );
    assert_eq!(a.particles().position, b.particles().position);
    assert_eq!(a.particles().velocity, b.particles().velocity);
}

/// Same scenario on 1 and 2 threads: bit-identical particles (positions, velocities, charges)
/// with charging, Coulomb and image forces.
#[test]
fn chargeable_run_is_bit_identical_on_one_and_two_threads() {
    let run = |threads: usize| {
        let (dir, setup) = chargeable_bed(256, ELECTRIC);
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                let mut sim = setup.build(dir.path());
                for _ in 0..3000 {
                    sim.step();
                }
                sim.particles().clone()
            })
    };
    let (one, two) = (run(1), run(2));
    assert!(one.charge.iter().any(|q| *q != 0.0));
    assert_eq!(one, two);
}

/// A checkpoint (the persisted resources, including the charge ledger and the stored multi-rate
/// forces) continues bit-identically: 1500 + 1500 steps through save/resume equal 3000 steps.
#[test]
fn checkpoint_resume_continues_bit_identically() {
    let extra = r#"(name: "condenser_charging"), (name: "coulomb_cutoff", every: 7), (name: "image_force", every: 7),"#;
    let (dir, setup) = chargeable_bed(128, extra);
    let text = setup.text(dir.path());
    let registry = triboflow::Registry::builtin();
    let loaded =
        triboflow::Scenario::parse(&text, "test.ron", dir.path().to_path_buf(), &registry).unwrap();
    let mut straight = Simulation::new(&loaded).unwrap();
    let mut first = Simulation::new(&loaded).unwrap();
    for _ in 0..1500 {
        straight.step();
        first.step();
    }
    let state = first.save_state().unwrap();
    let mut resumed = Simulation::resume(&loaded, &state).unwrap();
    for _ in 0..1500 {
        straight.step();
        resumed.step();
    }
    assert!(straight.particles().charge.iter().any(|q| *q != 0.0));
    assert_eq!(straight.particles(), resumed.particles());
    assert_eq!(
        straight.world.resource::<ChargeLedger>(),
        resumed.world.resource::<ChargeLedger>()
    );
}

/// Forces of one step without integration (the integrator would reset them): what the systems
/// added to the particle forces plus what they hold for the integration pass to add.
fn forces_of(rows: &str, systems: &str, walls: &str) -> Particles {
    forces_in((4e-3, 4e-3), rows, systems, walls)
}

/// [`forces_of`] in a column of `column` (width, height) [m].
fn forces_in(column: (f64, f64), rows: &str, systems: &str, walls: &str) -> Particles {
    let dir = temp_dir();
    let setup = Setup::new(column, walls, rows, "Fixed(3.4e-8)", systems, false);
    let mut sim = setup.build(dir.path());
    sim.step();
    let mut p = sim.particles().clone();
    let n = p.len();
    let mut held = sim.world.resource_mut::<HeldForces>();
    for (f, h) in p.force.iter_mut().zip(held.total(n).expect("forces held")) {
        *f += *h;
    }
    p
}

/// docs/physics.md section 4: two-body Coulomb force q_i q_j/(4 pi eps0 r^2) n_ij (repulsive for like
/// charges), exactly opposite on the two bodies; nothing beyond r_c = 10 R. Tolerance 1e-15
/// relative: the kernel evaluates k_e q_i q_j y^3 d with y = 1/sqrt(r^2) to within 2 ulp, the
/// formula divides by r^2 and r: a handful of roundings of 1.1e-16.
#[test]
fn coulomb_force_equals_the_formula() {
    for (qa, qb, d) in [
        (1e-12, 2e-12, [120e-6, 90e-6]),
        (-1e-12, 3e-12, [-300e-6, 200e-6]),
        (-2e-12, -0.5e-12, [0.0, 101e-6]),
    ] {
        let rows = format!(
            "{HEADER}{}{}",
            particle(1, [1e-3, 1e-3], [0.0; 2], "high_phi", qa),
            particle(2, [1e-3 + d[0], 1e-3 + d[1]], [0.0; 2], "low_phi", qb)
        );
        let p = forces_of(&rows, r#"(name: "coulomb_cutoff")"#, "[]");
        let expected = coulomb_pair_force(qa, qb, p.position[1] - p.position[0]);
        let r = (p.position[1] - p.position[0]).length();
        let magnitude = qa * qb / (4.0 * std::f64::consts::PI * EPSILON_0 * r * r);
        assert!((expected.length() - magnitude.abs()).abs() <= 1e-15 * magnitude.abs());
        assert!(
            (p.force[1] - expected).length() <= 1e-15 * expected.length(),
            "{:?} vs {expected:?}",
            p.force[1]
        );
        assert_eq!(p.force[0], -p.force[1], "Newton's third law");
        assert_eq!(
            p.force[1].dot(p.position[1] - p.position[0]) > 0.0,
            qa * qb > 0.0,
            "like charges repel"
        );
    }
    let rows = format!(
        "{HEADER}{}{}",
        particle(1, [1e-3, 1e-3], [0.0; 2], "high_phi", 1e-12),
        particle(
            2,
            [1e-3 + 10.0 * R * 1.0001, 1e-3],
            [0.0; 2],
            "low_phi",
            1e-12
        )
    );
    let p = forces_of(&rows, r#"(name: "coulomb_cutoff")"#, "[]");
    assert_eq!(
        p.force,
        vec![DVec3::ZERO; 2],
        "beyond the default cut-off of 10 radii"
    );
}

/// docs/physics.md section 4: image force q^2/(4 pi eps0 (2 s)^2) towards each conducting wall within the
/// cut-off; none from insulating walls. Tolerance 1e-15 relative (k_e rounded once, 4 s^2 vs (2s)^2).
#[test]
fn image_force_equals_the_formula() {
    let rows = format!(
        "{HEADER}{}{}{}",
        particle(1, [80e-6, 2e-3], [0.0; 2], "high_phi", -2e-12),
        particle(2, [2e-3, 3e-4], [0.0; 2], "low_phi", 1e-12),
        particle(3, [4e-3 - 3e-4, 3e-3], [0.0; 2], "low_phi", 3e-12)
    );
    let walls = r#"[(side: Left, material: "steel", conductive: true), (side: Right, material: "steel", conductive: true), (side: Bottom, material: "steel")]"#;
    let p = forces_of(&rows, r#"(name: "image_force")"#, walls);
    let expected = [
        image_pair_force(-2e-12, 80e-6, DVec3::X),
        DVec3::ZERO,
        image_pair_force(3e-12, 3e-4, -DVec3::X),
    ];
    let formula =
        |q: f64, s: f64| q * q / (4.0 * std::f64::consts::PI * EPSILON_0 * (2.0 * s) * (2.0 * s));
    assert!(
        (expected[0].x + formula(-2e-12, 80e-6)).abs() <= 1e-15 * formula(-2e-12, 80e-6),
        "towards the left wall"
    );
    assert!(
        (expected[2].x - formula(3e-12, 3e-4)).abs() <= 1e-15 * formula(3e-12, 3e-4),
        "towards the right wall"
    );
    for (f, e) in p.force.iter().zip(expected) {
        assert!((*f - e).length() <= 1e-15 * e.length(), "{f:?} vs {e:?}");
    }
}

/// docs/physics.md section 8: Newton's third law exact — the Coulomb forces of a 2000-particle charged bed
/// sum to zero up to the round-off of summing ~40 terms per particle (1e-13 of sum |F_i|), and
/// they equal the direct O(n^2) sum with the same cut-off (summation order differs: 1e-12 of the
/// largest force).
#[test]
fn coulomb_forces_obey_newtons_third_law_and_match_the_direct_sum() {
    let mut rows = String::from(HEADER);
    for k in 0..2000 {
        let x = [
            6e-5 + (k % 36) as f64 * 1.1e-4,
            6e-5 + (k / 36) as f64 * 1.05e-4,
        ];
        let q = if k % 3 == 0 { 1.3e-12 } else { -0.8e-12 };
        rows += &particle(
            k as u64 + 1,
            x,
            [0.0; 2],
            if k % 2 == 0 { "high_phi" } else { "low_phi" },
            q,
        );
    }
    // 56 rows of 36: the bed reaches y = 5.9 mm, inside a 4 mm x 6 mm column.
    let p = forces_in((4e-3, 6e-3), &rows, r#"(name: "coulomb_cutoff")"#, "[]");
    let total: DVec3 = p.force.iter().copied().sum();
    let scale: f64 = p.force.iter().map(|f| f.length()).sum();
    assert!(total.length() <= 1e-13 * scale, "{total:?} vs {scale}");
    let reference = triboflow::systems::electrostatics::coulomb_reference(&p, 10.0 * R);
    let largest = reference.iter().map(|f| f.length()).fold(0.0, f64::max);
    for (a, b) in p.force.iter().zip(&reference) {
        assert!((*a - *b).length() <= 1e-12 * largest);
    }
}

/// Multi-rate: with `every: k` the force computed on step 0 is applied unchanged on steps
/// 1..k-1 and recomputed on step k (checked on a moving pair, without integration of forces:
/// positions advance by the initial velocities only through a separate run).
#[test]
fn multi_rate_applies_the_stored_force_between_updates() {
    let dir = temp_dir();
    let rows = format!(
        "{HEADER}{}{}",
        particle(1, [1e-3, 1e-3], [0.0; 2], "high_phi", 1e-12),
        particle(2, [1.2e-3, 1e-3], [0.0; 2], "low_phi", 1e-12)
    );
    let systems = r#"(name: "coulomb_cutoff", every: 5), (name: "integration")"#;
    let setup = Setup::new((4e-3, 4e-3), "[]", &rows, "Fixed(1e-6)", systems, false);
    let mut sim = setup.build(dir.path());
    let m = sim.particles().mass[1];
    let dt = sim.clock().dt;
    let mut kicks = Vec::new();
    for _ in 0..11 {
        let v0 = sim.particles().velocity[1];
        let x = sim.particles().position.clone();
        sim.step();
        kicks.push((
            (sim.particles().velocity[1] - v0) * m / dt,
            coulomb_pair_force(1e-12, 1e-12, x[1] - x[0]),
        ));
    }
    for (step, (applied, fresh)) in kicks.iter().enumerate() {
        let stored = kicks[step - step % 5].1;
        assert!(
            (*applied - stored).length() <= 1e-9 * stored.length(),
            "step {step}: {applied:?} vs stored {stored:?}"
        );
        if step % 5 != 0 {
            assert!(
                (*applied - *fresh).length() > 1e-9 * fresh.length(),
                "step {step} recomputed"
            );
        }
    }
}
