//! The force contract seen from a plug-in integrator: `explicit_euler` (this crate) against the
//! built-in leapfrog `integration`.

mod common;

use common::{build, by_id, run_steps};
use std::fmt::Write as _;
use triboflow::Simulation;

/// A lattice of 20 x 30 touching spheres (overlap 1 % of a diameter), charges of alternating
/// sign: 600 particles, so the contact pass has pairs across its chunks of 256.
fn lattice() -> String {
    let mut rows = String::new();
    let d = 0.99e-4;
    for j in 0..30 {
        for i in 0..20 {
            let k = j * 20 + i;
            let (species, q) = if (i + j) % 2 == 0 {
                ("a", 1e-14)
            } else {
                ("b", -1e-14)
            };
            let (x, y) = (1e-4 + i as f64 * d, 5e-5 + j as f64 * d);
            writeln!(rows, "{k},{x:e},{y:e},0,5e-5,{species},0,0,0,0,0,0,{q:e}").unwrap();
        }
    }
    rows
}

const WALLS: &str = r#"[(side: Left, material: "hi"), (side: Right, material: "hi"), (side: Bottom, material: "hi")]"#;

/// Every system that adds a force: contacts (pass 1 and 2), Coulomb and image forces held over
/// 5 steps, gas drag and pressure held by the gas, gravity.
const ALL_FORCES: &str = r#"(name: "neighbour_grid"), (name: "hertz_mindlin", params: (restitution: Some(0.9))),
    (name: "coulomb_cutoff", every: 5), (name: "image_force", every: 5),
    (name: "porosity"), (name: "di_felice_drag"), (name: "gas", params: (cells: (4, 12, 1), inlet_velocity: 0.05)),
    (name: "gravity"),"#;

fn velocity_bits(s: &Simulation) -> Vec<[u64; 3]> {
    s.particles()
        .velocity
        .iter()
        .map(|v| v.to_array().map(f64::to_bits))
        .collect()
}

/// From rest, one step of either integrator sets v = dt (F/m + g) with the same expression, so
/// the velocities after the first step are bit-identical exactly when both integrators received
/// the same complete force: contact pass 2 across chunks, the held Coulomb, image and gas forces.
/// The bed without Coulomb, image and gas shows that those forces change the velocities.
#[test]
fn a_plug_in_integrator_receives_every_force_of_the_step() {
    let dir = tempfile::tempdir().unwrap();
    let rows = lattice();
    let column = (2.2e-3, 6e-3);
    let step_once = |systems: &str, integrator: &str| {
        let mut s = build(
            dir.path(),
            &rows,
            column,
            WALLS,
            "RayleighFraction(0.2)",
            systems,
            integrator,
        );
        s.step();
        velocity_bits(&s)
    };
    let leapfrog = step_once(ALL_FORCES, "integration");
    let euler = step_once(ALL_FORCES, "explicit_euler");
    let differing = leapfrog.iter().zip(&euler).filter(|(a, b)| a != b).count();
    assert_eq!(
        differing, 0,
        "{differing} of 600 particles got a different force"
    );
    let contacts_only = step_once(
        r#"(name: "neighbour_grid"), (name: "hertz_mindlin", params: (restitution: Some(0.9))), (name: "gravity"),"#,
        "explicit_euler",
    );
    let changed = euler
        .iter()
        .zip(&contacts_only)
        .filter(|(a, b)| a != b)
        .count();
    assert!(
        changed > 550,
        "held forces changed only {changed} of 600 velocities"
    );
}

/// An elastic head-on collision of two equal spheres (Hertz, no damping, no friction effect):
/// the spheres exchange their velocities, so particle 0 leaves at -v0. Returns the rebound
/// velocity of particle 0 \[m/s\] for the fixed time steps 40, 20 and 10 ns.
fn head_on(integrator: &str) -> Vec<f64> {
    let dir = tempfile::tempdir().unwrap();
    let v0 = 0.1;
    let rows = format!(
        "0,1e-3,1e-3,0,5e-5,a,{v0:e},0,0,0,0,0,0\n1,1.102e-3,1e-3,0,5e-5,a,{:e},0,0,0,0,0,0\n",
        -v0
    );
    let t_end: f64 = 3e-5;
    [4e-8, 2e-8, 1e-8]
        .iter()
        .map(|&dt: &f64| {
            let s = build(
                dir.path(),
                &rows,
                (2.2e-3, 2e-3),
                "[]",
                &format!("Fixed({dt:e})"),
                r#"(name: "neighbour_grid"), (name: "hertz_mindlin"),"#,
                integrator,
            );
            let s = run_steps(s, (t_end / dt).round() as usize);
            s.particles().velocity[by_id(&s, 0)].x
        })
        .collect()
}

/// Error ratio e(dt) / e(dt/2) of consecutive entries.
fn ratios(errors: &[f64]) -> Vec<f64> {
    errors.windows(2).map(|w| w[0] / w[1]).collect()
}

/// Halving dt halves the explicit Euler error of the rebound velocity (first order: measured
/// 0.35, 0.16, 0.077 of v0, ratios 2.2 and 2.1: Euler gains energy in the contact) and
/// quarters the leapfrog's (second order: 2.5e-4, 5.8e-5, 1.5e-5 of v0, ratios 4.2 and 3.8). The
/// bounds [1.7, 2.5] and [3.2, 4.8] leave room for the discrete start of the contact.
#[test]
fn contact_case_agrees_to_the_integrators_order() {
    let v0 = 0.1;
    let error = |v: Vec<f64>| v.iter().map(|v| (v + v0).abs() / v0).collect::<Vec<_>>();
    let (euler, leapfrog) = (
        error(head_on("explicit_euler")),
        error(head_on("integration")),
    );
    for r in ratios(&euler) {
        assert!(
            (1.7..2.5).contains(&r),
            "Euler not first order: errors {euler:?}"
        );
    }
    for r in ratios(&leapfrog) {
        assert!(
            (3.2..4.8).contains(&r),
            "leapfrog not second order: errors {leapfrog:?}"
        );
    }
    assert!(leapfrog[0] < euler[0] / 100.0, "{leapfrog:?} vs {euler:?}");
}

/// Two opposite charges q, -q released from rest at r0 in free space (Coulomb's law, no
/// contact): the separation follows the radial Kepler fall r = r0 cos^2(eta),
/// t = sqrt(r0^3 / (2 K)) (eta + sin(eta) cos(eta)), K = k q^2 (1/m + 1/m). Returns the
/// separation error at eta = 1 (r = 0.29 r0) for N, 2N, 4N steps.
fn charged_fall(integrator: &str) -> Vec<f64> {
    let dir = tempfile::tempdir().unwrap();
    let (q, r0): (f64, f64) = (1e-12, 5e-4);
    let rows = format!(
        "0,1e-3,1e-3,0,5e-5,a,0,0,0,0,0,0,{q:e}\n1,1.5e-3,1e-3,0,5e-5,b,0,0,0,0,0,0,{:e}\n",
        -q
    );
    let m = 1500.0 * 4.0 / 3.0 * std::f64::consts::PI * 5e-5f64.powi(3);
    let k = 1.0 / (4.0 * std::f64::consts::PI * 8.854_187_812_8e-12);
    let kk = k * q * q * 2.0 / m;
    let eta: f64 = 1.0;
    let t = (r0.powi(3) / (2.0 * kk)).sqrt() * (eta + eta.sin() * eta.cos());
    let exact = r0 * eta.cos().powi(2);
    [500usize, 1000, 2000]
        .iter()
        .map(|&n| {
            let s = build(
                dir.path(),
                &rows,
                (2.5e-3, 2e-3),
                "[]",
                &format!("Fixed({:e})", t / n as f64),
                r#"(name: "coulomb_cutoff", params: (cutoff: Absolute(2e-3))),"#,
                integrator,
            );
            let s = run_steps(s, n);
            let p = s.particles();
            (p.position[by_id(&s, 1)] - p.position[by_id(&s, 0)]).length() - exact
        })
        .collect()
}

/// Both integrators converge to the Kepler fall at first order here (separation error at
/// eta = 1 measured 2.6e-6, 1.3e-6, 6.7e-7 m for Euler, -1.1e-6, -5.7e-7, -2.8e-7 m for the
/// leapfrog; ratios 2.0): the leapfrog takes the velocity of the input as the half-step velocity
/// v(-dt/2), so a start from rest is off by dt a(0) / 2 in velocity, an O(dt) error that
/// dominates its O(dt^2) truncation. The two bracket the exact separation. Bounds [1.8, 2.2].
#[test]
fn charged_case_agrees_to_the_integrators_order() {
    let (euler, leapfrog) = (charged_fall("explicit_euler"), charged_fall("integration"));
    for errors in [&euler, &leapfrog] {
        for r in ratios(errors) {
            assert!(
                (1.8..2.2).contains(&r),
                "not first order: errors {errors:?}"
            );
        }
    }
    assert!(
        euler.iter().zip(&leapfrog).all(|(e, l)| e * l < 0.0),
        "{euler:?} {leapfrog:?}"
    );
}
