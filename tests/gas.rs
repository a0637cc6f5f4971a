//! docs/physics.md section 8 checks of the gas phase (`porosity`, `di_felice_drag`, `gas`): the empty column
//! (outlet at p0, hydrostatic gas head, uniform flow), a frozen packed bed against the model's own
//! Di Felice prediction of dp(v_g), a fluidized bed holding up its weight, the momentum exchange
//! balance, a settling sphere at its Di Felice terminal velocity, gas mass conservation, and
//! bit-identical results on 1 and 2 threads.
//!
//! Every scenario is built from text through the registry, as a user's scenario would be.

use std::path::Path;
use triboflow::scenario::Scenario;
use triboflow::systems::DVec3;
use triboflow::systems::gas::{GasField, GasParticleForces, di_felice_coefficient};
use triboflow::{Registry, Simulation};

const R: f64 = 5e-5;
const RHO_P: f64 = 1500.0;
const G: f64 = 9.81;
const MU: f64 = 1.8e-5;
const P0: f64 = 101_325.0;
/// c^2 = R T / M of the default gas [m^2/s^2].
const C2: f64 = 8.314_462_618 * 293.0 / 0.0288;

fn sphere_volume() -> f64 {
    4.0 / 3.0 * std::f64::consts::PI * R.powi(3)
}

fn sphere_mass() -> f64 {
    RHO_P * sphere_volume()
}

/// A scenario over the particles of `csv` (id,x,y,z,radius rows).
struct Case<'a> {
    column: (f64, f64, f64),
    csv: String,
    walls: &'a str,
    time_step: f64,
    stiffness_factor: f64,
    systems: String,
}

impl Case<'_> {
    fn build(&self, dir: &Path) -> Simulation {
        std::fs::write(dir.join("particles.csv"), &self.csv).unwrap();
        let text = format!(
            r#"Scenario(
    version: 1, name: "gas_test", dimension: Quasi2d,
    column: (width: {w:e}, height: {h:e}, depth: {d:e}),
    materials: [
        (name: "particle", youngs_modulus: 8.9e9, poisson_ratio: 0.3, density: 1500, friction: 0.3),
        (name: "steel", youngs_modulus: 210e9, poisson_ratio: 0.3, density: 7800, friction: 0.3),
    ],
    species: [(name: "a", material: "particle", radius: 5e-5)],
    walls: {walls},
    particles: Csv(path: "particles.csv"),
    time_step: Fixed({dt:e}),
    duration: 1.0,
    stiffness_factor: {k:e},
    systems: {systems},
)"#,
            w = self.column.0,
            h = self.column.1,
            d = self.column.2,
            walls = self.walls,
            dt = self.time_step,
            k = self.stiffness_factor,
            systems = self.systems,
        );
        let registry = Registry::builtin();
        let loaded = Scenario::parse(&text, "gas_test.ron", dir.to_path_buf(), &registry)
            .unwrap_or_else(|e| panic!("{e}"));
        Simulation::new(&loaded).unwrap_or_else(|e| panic!("{e:#}"))
    }
}

impl Default for Case<'_> {
    fn default() -> Self {
        Case {
            column: (4e-3, 32e-3, 1e-4),
            csv: String::from("id,x,y,z,radius\n"),
            walls: "[]",
            time_step: 5e-7,
            stiffness_factor: 1.0,
            systems: String::new(),
        }
    }
}

fn csv_of(points: &[DVec3]) -> String {
    let mut s = String::from("id,x,y,z,radius\n");
    for (k, x) in points.iter().enumerate() {
        s += &format!("{},{:e},{:e},0,{:e}\n", k + 1, x.x, x.y, R);
    }
    s
}

/// Deterministic pseudo-random numbers in [0, 1).
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn temp_dir() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

fn field(sim: &Simulation) -> &GasField {
    sim.world.resource::<GasField>()
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

// ---------------------------------------------------------------------------------------------
// Empty column.

fn empty_column(side_walls: &str, steps: u64) -> Simulation {
    let dir = temp_dir();
    // The core wants at least one particle; without `porosity` and `di_felice_drag` (and without
    // integration) the gas does not see it.
    let case = Case {
        csv: csv_of(&[DVec3::new(2e-3, 1e-3, 0.0)]),
        systems: format!(
            r#"[(name: "gas", params: (cells: (10, 80, 1), inlet_velocity: 0.05, side_walls: {side_walls})), (name: "gravity")]"#
        ),
        ..Default::default()
    };
    let mut sim = case.build(dir.path());
    for _ in 0..steps {
        sim.step();
    }
    sim
}

#[test]
fn empty_column_keeps_p0_at_the_outlet_a_hydrostatic_head_and_uniform_flow() {
    // 2 ms = 18 acoustic crossings of the column, from the discrete hydrostatic state with
    // u = v_g: what remains is the compressible adjustment (density, hence u, varies by
    // g h / c^2 = 4e-6 over the column) and the acoustic ringing it excites.
    let sim = empty_column("FreeSlip", 4000);
    let f = field(&sim);
    let g = f.grid;
    let rho0 = P0 / C2;
    let top = f.row_pressure(g.n[1] - 1);
    // The outlet plane holds p0: the top row sits half a cell of gas head above it. Acoustic
    // ringing of amplitude rho c dU, dU = v_g g h/c^2 = 2e-7 m/s the compressible velocity
    // adjustment, i.e. 7e-5 Pa, bounds the difference: 1e-4 Pa.
    assert!(
        (top - P0 - rho0 * G * 0.5 * g.h[1]).abs() < 1e-3,
        "top row {top} Pa"
    );
    // Hydrostatic head rho g h = 0.376 Pa over the 32 mm column: the discrete balance is exact
    // up to g h/c^2 (4e-6); 1e-3 Pa (0.3 %) bounds the ringing as above.
    let head = f.pressure_drop();
    let expected = rho0 * G * 32e-3;
    assert!(
        (head - expected).abs() < 1e-3,
        "pressure drop {head} Pa, rho g h = {expected} Pa"
    );
    // Uniform flow at the inlet velocity: u_y = v_g rho_in/rho within 1e-4 (density varies by
    // 4e-6, ringing 1e-6 m/s), no transverse flow.
    let uy = &f.velocity[1];
    let worst = uy.iter().map(|u| (u - 0.05).abs()).fold(0.0, f64::max);
    assert!(worst < 5e-6, "u_y deviates from v_g by {worst} m/s");
    let ux = f.velocity[0].iter().map(|u| u.abs()).fold(0.0, f64::max);
    assert!(ux < 1e-9, "transverse velocity {ux} m/s");
    eprintln!(
        "empty column: top row - p0 - rho g h/2 = {:e} Pa, dp = {head} Pa (rho g h = {expected}), max |u_y - v_g| = {worst:e}, max |u_x| = {ux:e}",
        top - P0 - rho0 * G * 0.5 * g.h[1]
    );
    assert_eq!(
        sim.last("inlet_velocity"),
        None,
        "no diagnostics in this scenario"
    );
}

#[test]
fn empty_column_with_no_slip_walls_carries_the_inlet_flux_in_every_row() {
    // From uniform flow, the no-slip walls slow the gas next to them (a Poiseuille profile
    // develops over W^2/nu ~ 1 s); the superficial flux of every row stays rho_in v_g / rho.
    let sim = empty_column("NoSlip", 4000);
    let f = field(&sim);
    let g = f.grid;
    for j in 1..=g.n[1] {
        let row: Vec<f64> = (0..g.n[0])
            .map(|i| f.velocity[1][g.face(1, [i, j, 0])])
            .collect();
        let flux = mean(&row);
        if j == g.n[1] / 2 {
            eprintln!(
                "no-slip column: mid-row mean u_y - v_g = {:e} m/s, wall {} centre {}",
                flux - 0.05,
                row[0],
                row[g.n[0] / 2]
            );
        }
        // The wall cells decelerate by ~0.015 m/s over the viscous time dx^2/nu ~ 10 ms; the
        // compressible lag of the rows is that change times (acoustic / viscous time, 0.1 ms / 10
        // ms), ~1.5e-4 m/s, ringing: 2e-4 m/s (0.4 %) bounds it.
        assert!((flux - 0.05).abs() < 2e-4, "row {j}: mean u_y {flux}");
        if j == g.n[1] / 2 {
            assert!(
                row[0] < row[g.n[0] / 2],
                "no-slip: wall cell {} not slower than the centre {}",
                row[0],
                row[g.n[0] / 2]
            );
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Packed bed.

/// Di Felice pressure drop of a uniform frozen bed of porosity `eps` filling [0, h] at
/// superficial velocity `v_g` (mass flux rho_in v_g set at the inlet), p0 at the top:
/// dp/dy = -((1 - eps)/(eps V_p)) f_d(eps, u = G/(rho eps), rho) - rho g, integrated with RK4
/// from the top down, the inlet density found by fixed-point iteration.
fn di_felice_bed_pressure_drop(eps: f64, h: f64, v_g: f64) -> f64 {
    let slope = |p: f64, mass_flux: f64| -> f64 {
        let rho = p / C2;
        let u = mass_flux / (rho * eps);
        let f_d = di_felice_coefficient(2.0 * R, eps, u, rho, MU) * u;
        -((1.0 - eps) / (eps * sphere_volume())) * f_d - rho * G
    };
    let mut p_in = P0;
    for _ in 0..6 {
        let mass_flux = p_in / C2 * v_g;
        let steps = 2000;
        let dy = -h / steps as f64;
        let mut p = P0;
        for _ in 0..steps {
            let k1 = slope(p, mass_flux);
            let k2 = slope(p + 0.5 * dy * k1, mass_flux);
            let k3 = slope(p + 0.5 * dy * k2, mass_flux);
            let k4 = slope(p + dy * k3, mass_flux);
            p += dy / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        }
        p_in = p;
    }
    p_in - P0
}

#[test]
fn packed_bed_below_minimum_fluidization_follows_the_di_felice_prediction() {
    // A frozen square lattice of spheres (pitch d = 0.1 mm) filling a 4 mm x 8 mm column:
    // 16 spheres per 0.4 mm cell, so the cloud-in-cell porosity is uniform,
    // eps = 1 - 16 V_p/(dx dy D) = 0.476, and the flow is 1D. No integration: the bed is frozen.
    let dir = temp_dir();
    let mut pts = Vec::new();
    for j in 0..80 {
        for i in 0..40 {
            pts.push(DVec3::new(
                (i as f64 + 0.5) * 1e-4,
                (j as f64 + 0.5) * 1e-4,
                0.0,
            ));
        }
    }
    let eps = 1.0 - 16.0 * sphere_volume() / (4e-4 * 4e-4 * 1e-4);
    for v_g in [1e-3, 4e-3] {
        let case = Case {
            column: (4e-3, 8e-3, 1e-4),
            csv: csv_of(&pts),
            systems: format!(
                r#"[(name: "porosity"), (name: "di_felice_drag"),
                    (name: "gas", params: (cells: (10, 20, 1), inlet_velocity: {v_g:e}, side_walls: FreeSlip)),
                    (name: "gravity")]"#
            ),
            ..Default::default()
        };
        let mut sim = case.build(dir.path());
        // Pressure diffuses through the bed with D = p0 / (eps K) ~ 1.8 m^2/s (K the drag per
        // volume and velocity): (8 mm)^2 / D = 36 us; 1 ms is 28 of these.
        for _ in 0..2000 {
            sim.step();
        }
        let f = field(&sim);
        assert!(
            f.porosity.iter().all(|e| (e - eps).abs() < 1e-12),
            "lattice porosity not uniform"
        );
        let dp = f.pressure_drop();
        let expected = di_felice_bed_pressure_drop(eps, 8e-3, v_g);
        eprintln!(
            "packed bed v_g = {v_g}: dp = {dp} Pa, Di Felice {expected} Pa, ratio - 1 = {:e}",
            dp / expected - 1.0
        );
        // The discrete 1D steady state carries the same drag: the remaining differences are
        // the quadrature of the density variation (dp/p0 ~ 2e-4, squared) and the inlet density
        // of the mass flux; 1e-4 relative bounds them.
        assert!(
            (dp / expected - 1.0).abs() < 1e-4,
            "v_g = {v_g}: dp = {dp} Pa, Di Felice {expected} Pa"
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Fluidized bed, momentum exchange, mass conservation, determinism.

/// A loose jittered triangular lattice of `n` spheres in the lower part of a column `width` wide.
fn loose_bed(n: usize, width: f64, seed: u64) -> Vec<DVec3> {
    let pitch = 1.1 * 2.0 * R;
    let per_row = ((width - 3.0 * R) / pitch).floor() as usize;
    let mut rng = Lcg(seed);
    (0..n)
        .map(|k| {
            let (i, j) = (k % per_row, k / per_row);
            let jitter = 0.04 * R * (rng.next() - 0.5);
            let x = 1.05 * R + (i as f64 + 0.5 * (j % 2) as f64) * pitch + jitter;
            DVec3::new(x, 1.05 * R + j as f64 * pitch * 0.9, 0.0)
        })
        .collect()
}

/// A small softened fluidized bed: `n` spheres in a 2 mm x 10 mm column (5 x 25 gas cells),
/// Young's moduli x 1e-3 so that dt = 1e-6 s (0.28 of the Rayleigh step), restitution 0.9,
/// the gas stepped every 2 DEM steps (its sub-steps from the acoustic limit).
fn small_bed(n: usize, v_g: f64) -> Case<'static> {
    Case {
        column: (2e-3, 10e-3, 1e-4),
        csv: csv_of(&loose_bed(n, 2e-3, 7)),
        walls: r#"[(side: Left, material: "steel"), (side: Right, material: "steel"), (side: Bottom, material: "steel")]"#,
        time_step: 1e-6,
        stiffness_factor: 1e-3,
        systems: format!(
            r#"[(name: "neighbour_grid"), (name: "hertz_mindlin", params: (restitution: Some(0.9))),
                (name: "porosity"), (name: "di_felice_drag"),
                (name: "gas", every: 2, params: (cells: (5, 25, 1), inlet_velocity: {v_g:e})),
                (name: "gravity"), (name: "integration")]"#
        ),
    }
}

#[test]
fn fluidized_bed_pressure_drop_equals_bed_weight_per_area() {
    // 300 spheres (W/A = 11.56 Pa) at v_g = 30 mm/s, 5 U_mf (Di Felice, eps = 0.4: 6.3 mm/s):
    // the bed expands and bubbles; dp is averaged over 0.03-0.15 s, after the start-up.
    let dir = temp_dir();
    let n = 300;
    let mut sim = small_bed(n, 0.03).build(dir.path());
    let area = 2e-3 * 1e-4;
    let (mut dp_sum, mut gas_weight_sum, mut support_sum, mut count) = (0.0, 0.0, 0.0, 0);
    let mut window_means = Vec::new();
    let mut window = (0.0, 0);
    for step in 1..=150_000u64 {
        sim.step();
        if step > 30_000 && step % 100 == 0 {
            let f = field(&sim);
            let dp = f.pressure_drop();
            dp_sum += dp;
            gas_weight_sum += f.total_mass() * G / area;
            let forces = sim.world.resource::<GasParticleForces>();
            support_sum += forces
                .drag
                .iter()
                .chain(&forces.pressure)
                .map(|x| x.y)
                .sum::<f64>();
            count += 1;
            window.0 += dp;
            window.1 += 1;
            if window.1 == 100 {
                window_means.push(window.0 / 100.0);
                window = (0.0, 0);
            }
        }
    }
    let c = count as f64;
    let weight = n as f64 * sphere_mass() * G / area;
    let gas_weight = gas_weight_sum / c;
    let dp = dp_sum / c;
    let support = support_sum / c / (n as f64 * sphere_mass() * G);
    let spread = window_means.iter().map(|m| (m - dp).powi(2)).sum::<f64>()
        / (window_means.len() - 1) as f64;
    eprintln!(
        "fluidized bed: mean dp {dp:.4} Pa, W/A {weight:.4} Pa + gas weight/A {gas_weight:.4} Pa, ratio {:.4}; \
         gas forces carry {support:.4} of the weight; 10 ms window means {window_means:.3?} (std error {:.3} Pa)",
        dp / (weight + gas_weight),
        (spread / window_means.len() as f64).sqrt()
    );
    // dp A = sum (f_d + f_p) + gas weight holds at every gas step up to the change of the gas
    // momentum (the pressure forces on gas and particles add up to -grad p): 0.5 % bounds the
    // sampled average.
    let carried = support * weight + gas_weight;
    assert!(
        (dp / carried - 1.0).abs() < 5e-3,
        "dp {dp} Pa vs gas-carried weight {carried} Pa"
    );
    // What the gas does not carry rests on the base and walls in collisions: ~1 % in this dense
    // bubbling bed. The 10 ms window means scatter by ~0.05 Pa (std error 0.02 Pa, 0.2 %), so
    // "a few per cent", 3 %, is the contact share plus a wide margin.
    assert!(
        (dp / (weight + gas_weight) - 1.0).abs() < 0.03,
        "dp {dp} Pa vs {} Pa",
        weight + gas_weight
    );
    assert!(
        support > 0.95 && support < 1.01,
        "gas forces carry {support} of the weight"
    );
}

#[test]
fn momentum_exchange_between_particles_and_gas_balances_to_round_off() {
    // At every gas step: sum over particles of the drag = minus the sum over faces of the gas
    // momentum source (both built from the same beta_p, weights and sub-step-averaged velocity).
    let dir = temp_dir();
    let mut sim = small_bed(300, 0.05).build(dir.path());
    let mut worst: f64 = 0.0;
    for step in 1..=4000u64 {
        sim.step();
        if step % 500 == 0 {
            let drag = sim.world.resource::<GasParticleForces>().total_drag();
            let f = field(&sim);
            let source = f.total_momentum_source();
            let scale: f64 = sim
                .world
                .resource::<GasParticleForces>()
                .drag
                .iter()
                .map(|d| d.length())
                .sum();
            let cells: DVec3 = (0..f.grid.cells()).map(|c| f.cell_momentum_source(c)).sum();
            // Sums of ~1e3 terms of either sign: round-off ~ 1e-16 x sqrt(N) x the sum of magnitudes.
            let error = (drag + source).length() / scale;
            let error_cells = (drag + cells).length() / scale;
            assert!(
                error < 1e-13 && error_cells < 1e-13,
                "step {step}: drag {drag} vs source {source} ({error:e}, cells {error_cells:e})"
            );
            assert!(scale > 0.0);
            worst = worst.max(error).max(error_cells);
        }
    }
    eprintln!("momentum exchange: largest |sum f_d + sum S| / sum |f_d| = {worst:e}");
}

#[test]
fn gas_mass_is_conserved_to_round_off() {
    // Inflow - outflow = change of the gas mass in the column, with moving particles changing the
    // porosity at every gas step (the gas mass of a cell is the conserved variable).
    let dir = temp_dir();
    let mut sim = small_bed(300, 0.05).build(dir.path());
    sim.step();
    sim.step();
    let f = field(&sim);
    let (m0, in0, out0) = (f.total_mass(), f.mass_in, f.mass_out);
    for _ in 0..20_000 {
        sim.step();
    }
    let f = field(&sim);
    let change = f.total_mass() - m0;
    let net = (f.mass_in - in0) - (f.mass_out - out0);
    // 10^4 gas sub-steps x 125 cells of updates m += dt dm, each rounding at 1e-16 relative of
    // the column mass: a random walk of ~1e-16 x sqrt(1.25e6) ~ 1e-13 of the mass; 1e-11 bounds it.
    let error = (change - net).abs() / m0;
    eprintln!(
        "gas mass: change {change:e} kg, inflow - outflow {net:e} kg, error {error:e} of the mass {m0:e} kg"
    );
    assert!(net.abs() > 1e-6 * m0, "the test must exchange mass");
    assert!(error < 1e-11, "mass balance error {error:e}");
}

#[test]
fn coupled_run_is_bit_identical_on_one_and_two_threads() {
    let dir = temp_dir();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut sim = small_bed(300, 0.05).build(dir.path());
            for _ in 0..3000 {
                sim.step();
            }
            let f = field(&sim).clone();
            (
                sim.particles().clone(),
                f,
                sim.world.resource::<GasParticleForces>().clone(),
            )
        })
    };
    let (p1, f1, g1) = run(1);
    let (p2, f2, g2) = run(2);
    assert!(
        p1.position
            .iter()
            .zip(&p2.position)
            .all(|(a, b)| a.to_array().map(f64::to_bits) == b.to_array().map(f64::to_bits))
    );
    assert!(p1 == p2, "particles differ");
    assert!(
        f1.pressure
            .iter()
            .zip(&f2.pressure)
            .all(|(a, b)| a.to_bits() == b.to_bits()),
        "gas pressure differs"
    );
    assert!(f1 == f2, "gas field differs");
    assert!(g1 == g2, "gas forces differ");
}

// ---------------------------------------------------------------------------------------------
// Single settling sphere.

#[test]
fn single_sphere_settles_at_its_di_felice_terminal_velocity() {
    // One sphere released in still gas in a tall 1D column (1 x 50 cells of 2 mm): no porosity
    // system (eps = 1), one-way coupling so the gas stays at rest; drag plus the pressure-gradient
    // force of the hydrostatic gas (buoyancy). Terminal velocity from
    // m g = rho_g V_p g + f_d(eps = 1, v_t), solved by bisection.
    let dir = temp_dir();
    let case = Case {
        column: (2e-3, 100e-3, 1e-4),
        csv: csv_of(&[DVec3::new(1e-3, 95e-3, 0.0)]),
        time_step: 1e-5,
        systems: r#"[(name: "di_felice_drag", params: (two_way: false)),
                     (name: "gas", params: (cells: (1, 50, 1), inlet_velocity: 0.0, substeps: 2)),
                     (name: "gravity"), (name: "integration")]"#
            .into(),
        ..Default::default()
    };
    let mut sim = case.build(dir.path());
    let (mut v_prev, mut v) = (0.0, 0.0);
    for step in 1..=25_000u64 {
        sim.step();
        if step == 24_000 {
            v_prev = -sim.particles().velocity[0].y;
        }
        v = -sim.particles().velocity[0].y;
    }
    let y = sim.particles().position[0].y;
    let rho_g = field(&sim).interpolate_cells(&field(&sim).density, sim.particles().position[0]);
    let balance = |v: f64| {
        sphere_mass() * G
            - rho_g * sphere_volume() * G
            - di_felice_coefficient(2.0 * R, 1.0, v, rho_g, MU) * v
    };
    let (mut lo, mut hi) = (0.0, 10.0);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if balance(mid) > 0.0 {
            lo = mid
        } else {
            hi = mid
        }
    }
    let v_t = 0.5 * (lo + hi);
    eprintln!(
        "settling sphere: v = {v} m/s (10 ms earlier {v_prev}), Di Felice terminal {v_t} m/s, at y = {y} m"
    );
    assert!(y > 5e-3, "the sphere reached the base");
    // 0.25 s is 7 relaxation times v_t/g: the approach residual is e^-7 ~ 1e-3 of v_t at worst
    // (the drag is nonlinear, the true decay faster); rho_g varies by 1e-5 along the fall.
    assert!(
        (v / v_t - 1.0).abs() < 2e-3,
        "settling velocity {v} m/s vs terminal {v_t} m/s"
    );
    assert!((v - v_prev).abs() < 1e-3 * v_t, "not yet terminal");
}

// ---------------------------------------------------------------------------------------------
// Minimum-fluidization analysis.

/// Synthetic ramp 0 -> 16 -> 0 mm/s (20 ms at rest, 0.4 s up, 50 ms held, 0.4 s down, 30 ms at
/// rest; a sample every ms): dp = head + k v below U_MF, the plateau W/A + head above, plus a
/// +-0.2 Pa wiggle. Written as `dir/timeseries.csv`.
const UMF_HEAD: f64 = 0.37;
const UMF_WEIGHT: f64 = 48.1;
const UMF_BREAK: f64 = 6e-3;

fn write_synthetic_ramp(dir: &Path) {
    let k = UMF_WEIGHT / UMF_BREAK;
    let mut csv = String::from("time,inlet_velocity,pressure_drop,bed_weight_pressure\n");
    for s in 0..=900 {
        let t = s as f64 * 1e-3;
        let v = if t < 0.02 {
            0.0
        } else if t < 0.42 {
            0.016 * (t - 0.02) / 0.4
        } else if t < 0.47 {
            0.016
        } else if t < 0.87 {
            0.016 * (0.87 - t) / 0.4
        } else {
            0.0
        };
        let dp = UMF_HEAD + (k * v).min(UMF_WEIGHT) + 0.2 * (s as f64 * 0.7).sin();
        csv += &format!("{t:e},{v:e},{dp:e},{UMF_WEIGHT:e}\n");
    }
    std::fs::write(dir.join("timeseries.csv"), csv).unwrap();
}

#[test]
fn umf_analysis_recovers_the_intersection_of_packed_bed_line_and_plateau() {
    // The analysis must give U_mf to within the bin width (0.64 mm/s) and the files.
    let dir = temp_dir();
    write_synthetic_ramp(dir.path());
    let curve = triboflow::plugins::gas::umf_curve(dir.path()).unwrap();
    eprintln!(
        "umf analysis: up {:?}, down {:?}, head {}, plateau {}",
        curve.u_mf_up, curve.u_mf_down, curve.head, curve.plateau
    );
    for u in [curve.u_mf_up.unwrap(), curve.u_mf_down.unwrap()] {
        assert!((u - UMF_BREAK).abs() < 0.64e-3, "U_mf {u}");
    }
    assert!((curve.head - UMF_HEAD).abs() < 0.2);
    assert!(dir.path().join("umf.csv").exists() && dir.path().join("umf.png").exists());
    let text = std::fs::read_to_string(dir.path().join("umf.csv")).unwrap();
    assert!(text.starts_with("inlet_velocity,pressure_drop,direction,samples"));
    assert!(text.contains(",up,") && text.contains(",down,"));
}

/// Runs the `triboflow` binary with `args`: (success, stdout, stderr).
fn triboflow_cli(args: &[&std::ffi::OsStr]) -> (bool, String, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_triboflow"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn umf_command_writes_the_curve_and_prints_the_synthetic_break() {
    // `triboflow umf RUN_DIR` on the synthetic ramp. Tolerance: the wiggle (|dp error| <= 0.2
    // Pa in every window) and the head estimate (a mean of the wiggle, also <= 0.2 Pa) shift the
    // fitted slope k = sum v (dp - head) / sum v^2 by at most 0.4 Pa sum v / sum v^2. Over the
    // packed-bed windows (v up to 0.7 U_mf = 4.2 mm/s, uniformly spread) sum v / sum v^2 =
    // mean v / mean v^2 ~ 2.1 mm/s / 5.9 (mm/s)^2 = 0.36 s/mm, so |dk| <= 0.14 Pa/(mm/s) =
    // 1.8 % of k = 8.02 Pa/(mm/s), and U_mf = W/k moves by at most 1.8 % = 0.11 mm/s: allowed
    // 0.12 mm/s (2 %), well inside the 0.64 mm/s window width.
    let dir = temp_dir();
    write_synthetic_ramp(dir.path());
    let (ok, stdout, stderr) = triboflow_cli(&["umf".as_ref(), dir.path().as_os_str()]);
    assert!(ok, "triboflow umf failed: {stderr}");
    eprintln!("{stdout}");
    let mm_per_s = |prefix: &str| -> f64 {
        let line = stdout
            .lines()
            .find_map(|l| l.strip_prefix(prefix))
            .unwrap_or_else(|| panic!("no `{prefix}` in {stdout}"));
        line.split_whitespace().next().unwrap().parse().unwrap()
    };
    for leg in ["U_mf increasing v_g: ", "U_mf decreasing v_g: "] {
        let u = mm_per_s(leg) * 1e-3;
        assert!(
            (u - UMF_BREAK).abs() < 0.02 * UMF_BREAK,
            "{leg}{u} m/s, synthetic break {UMF_BREAK} m/s"
        );
    }
    assert!(stdout.contains("plateau: "));
    // The printed figures are those of the library function, and the files are there.
    let curve = triboflow::plugins::gas::umf_curve(dir.path()).unwrap();
    assert!((mm_per_s("U_mf increasing v_g: ") - curve.u_mf_up.unwrap() * 1e3).abs() < 1e-4);
    assert_eq!(
        triboflow::cli::umf(dir.path()).unwrap(),
        stdout,
        "the binary prints triboflow::cli::umf"
    );
    let rows = std::fs::read_to_string(dir.path().join("umf.csv")).unwrap();
    assert!(rows.lines().count() > 20, "{rows}");
    assert!(dir.path().join("umf.png").exists());
}

#[test]
fn umf_command_names_a_missing_run_directory_timeseries_or_column() {
    let dir = temp_dir();
    let missing = dir.path().join("no_such_run");
    let (ok, _, stderr) = triboflow_cli(&["umf".as_ref(), missing.as_os_str()]);
    assert!(!ok);
    assert!(
        stderr.contains("run directory") && stderr.contains("does not exist"),
        "{stderr}"
    );
    let err = format!("{:#}", triboflow::cli::umf(dir.path()).unwrap_err());
    assert!(err.contains("has no timeseries.csv"), "{err}");
    // A run without the gas: no `inlet_velocity` column.
    std::fs::write(
        dir.path().join("timeseries.csv"),
        "time,kinetic_energy\n0,0\n1e-3,0\n",
    )
    .unwrap();
    let (ok, _, stderr) = triboflow_cli(&["umf".as_ref(), dir.path().as_os_str()]);
    assert!(!ok);
    assert!(
        stderr.contains("no column `inlet_velocity`") && stderr.contains("`gas` system"),
        "{stderr}"
    );
    assert!(!dir.path().join("umf.csv").exists());
}

#[test]
fn gas_field_vtk_is_a_rectilinear_grid_with_the_cell_data() {
    let sim = empty_column("FreeSlip", 10);
    let dir = temp_dir();
    let path = dir.path().join("gas.vtk");
    let column = *sim.world.resource::<triboflow::systems::state::Column>();
    triboflow::plugins::gas::write_gas_vtk(field(&sim), &column, &path).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.contains("DATASET RECTILINEAR_GRID") && text.contains("DIMENSIONS 11 81 2"));
    assert!(text.contains("CELL_DATA 800"));
    for name in [
        "SCALARS pressure",
        "SCALARS porosity",
        "SCALARS gas_density",
        "VECTORS gas_velocity",
        "VECTORS momentum_source",
    ] {
        assert!(text.contains(name), "{name} missing");
    }
    assert!(!path.with_extension("vtk.tmp").exists());
}

#[test]
fn coupled_run_resumed_from_saved_state_continues_bit_identically() {
    // The gas field and the held particle forces are persisted: a run saved at step 1500 and
    // rebuilt from its state reproduces the uninterrupted run exactly.
    let dir = temp_dir();
    let case = small_bed(300, 0.05);
    let mut straight = case.build(dir.path());
    for _ in 0..3000 {
        straight.step();
    }
    let mut first = case.build(dir.path());
    for _ in 0..1500 {
        first.step();
    }
    let state = first.save_state().unwrap();
    let mut resumed = case.build(dir.path());
    resumed.load_state(&state).unwrap();
    for _ in 0..1500 {
        resumed.step();
    }
    assert!(
        straight.particles() == resumed.particles(),
        "particles differ after resuming"
    );
    assert!(
        field(&straight) == field(&resumed),
        "gas field differs after resuming"
    );
}
