//! Checks of the 3D code paths (`dimension: ThreeD`, Front/Back walls, gas grids with nz > 1):
//! oblique impacts out of the x-y plane against the Hertz-Mindlin sliding-impact results, a
//! settled random packing, a fluidized bed holding up its weight, charge conservation, and
//! bit-identical results on 1 and 2 threads and across a checkpoint.

mod common;
use common::*;
use triboflow::run::{RunDir, RunOptions, run};
use triboflow::systems::DVec3;
use triboflow::systems::charging::ChargeLedger;
use triboflow::systems::gas::GasField;
use triboflow::systems::neighbour::NeighbourList;
use triboflow::systems::state::{ContactStats, Particles};

const R: f64 = 5e-5;
const MU: f64 = 0.3;

/// Steps until the bodies have touched and separated again; returns the particles after.
fn collide(sim: &mut triboflow::Simulation) -> Particles {
    let mut touched = false;
    for _ in 0..1_000_000 {
        sim.step();
        let s = *sim.world.resource::<ContactStats>();
        if s.particle_contacts + s.wall_contacts > 0 {
            touched = true;
        } else if touched {
            return sim.particles().clone();
        }
    }
    panic!("the bodies never separated");
}

const CONTACT_SYSTEMS: &str =
    r#"[(name: "neighbour_grid"), (name: "hertz_mindlin"), (name: "integration")]"#;

/// A sphere hits a wall at normal speed `v_n` with a tangential speed `v_t` along x; `normal`
/// picks the wall: the Front wall (z = 0, out of the plane) or the Bottom wall (y = 0).
fn wall_impact(front: bool, v_n: f64, v_t: f64) -> Particles {
    let dir = temp_dir();
    let (x, v) = if front {
        ([1e-3, 1e-3, R + 1e-7], [v_t, 0.0, -v_n])
    } else {
        ([1e-3, R + 1e-7, 1e-3], [v_t, -v_n, 0.0])
    };
    let rows = format!("{HEADER}{}", row(1, x, v));
    let case = Case {
        dimension: "ThreeD",
        column: (2e-3, 2e-3, 2e-3),
        walls: r#"[(side: Bottom, material: "wall"), (side: Front, material: "wall")]"#,
        rows: &rows,
        time_step: "Fixed(2e-10)",
        systems: CONTACT_SYSTEMS,
        ..Default::default()
    };
    collide(&mut case.build(dir.path()))
}

/// An elastic sphere striking a wall at a large angle slides during the whole contact (its
/// contact point slips at v_t, far above the 3.5 mu (1 + e) v_n a full contact can take away),
/// so the friction impulse is mu times the normal impulse m (1 + e) v_n whatever the tangential
/// stiffness: the tangential speed drops by dv_t = 2 mu v_n and the spin grows to
/// omega = 5/2 dv_t / R (I = 2/5 m R^2). Against the Front wall (normal +z) with v_t along +x,
/// the friction force -F_t x acts at r = -R z: torque r x F = +R F_t y, so omega_y > 0.
#[test]
fn oblique_wall_impact_out_of_the_plane_slides_with_the_coulomb_impulse_and_spins() {
    let (v_n, v_t) = (0.1, 1.0);
    let p = wall_impact(true, v_n, v_t);
    let (v, w) = (p.velocity[0], p.angular_velocity[0]);
    // Normal restitution of the undamped Hertz contact: 1 (to 1e-3, the time step's error).
    assert!((v.z / v_n - 1.0).abs() < 1e-3, "restitution {}", v.z / v_n);
    let dv_t = v_t - v.x;
    // Friction impulse mu (1 + e) m v_n: exact in gross sliding; 0.5 % bounds the step error of
    // the contact start and end and the 1e-3 of the restitution.
    let expected = MU * 2.0 * v_n;
    assert!(
        (dv_t / expected - 1.0).abs() < 5e-3,
        "tangential change {dv_t} m/s, mu (1 + e) v_n = {expected} m/s"
    );
    assert!(
        (w.y * R / (2.5 * dv_t) - 1.0).abs() < 1e-9,
        "spin {w:?}: omega_y R = {}, 5/2 dv_t = {}",
        w.y * R,
        2.5 * dv_t
    );
    // Nothing leaves the plane of incidence.
    assert!(
        v.y.abs() < 1e-12 && w.x.abs() < 1e-9 && w.z.abs() < 1e-9,
        "{v:?} {w:?}"
    );
    // The same impact on the Bottom wall (normal +y) gives the same numbers: the z direction is
    // treated as y is (rotation invariance of the force law, to round-off).
    let q = wall_impact(false, v_n, v_t);
    let (vb, wb) = (q.velocity[0], q.angular_velocity[0]);
    assert!(
        (vb.x - v.x).abs() < 1e-12 && (vb.y - v.z).abs() < 1e-12,
        "{vb:?} vs {v:?}"
    );
    assert!((wb.z + w.y).abs() < 1e-9 * w.y.abs(), "{wb:?} vs {w:?}");
}

/// Two equal elastic spheres, touching along `axis` (z: out of the plane; y: in it) and
/// approaching at relative speed v_n = 0.1 m/s, with a relative tangential speed v_t = 0.5 m/s
/// along x: gross sliding throughout (a full contact takes 7 mu v_n = 0.21 m/s of slip away).
fn pair_impact(dimension: &str, axis: usize) -> Particles {
    let dir = temp_dir();
    let (v_n, v_t) = (0.1, 0.5);
    let centre = [1e-3, 1e-3, if dimension == "ThreeD" { 1e-3 } else { 0.0 }];
    let (mut a, mut b) = (centre, centre);
    a[axis] -= R;
    b[axis] += R;
    let (mut va, mut vb) = ([v_t / 2.0, 0.0, 0.0], [-v_t / 2.0, 0.0, 0.0]);
    va[axis] = v_n / 2.0;
    vb[axis] = -v_n / 2.0;
    let rows = format!("{HEADER}{}{}", row(1, a, va), row(2, b, vb));
    let case = Case {
        dimension,
        column: (2e-3, 2e-3, 2e-3),
        rows: &rows,
        time_step: "Fixed(2e-10)",
        systems: CONTACT_SYSTEMS,
        ..Default::default()
    };
    collide(&mut case.build(dir.path()))
}

/// The oblique pair impact along z (out of the plane) gives, to the bit, the velocities and
/// spins of the same impact along y in 3D and in the quasi-2D plane kernel, with the axes
/// exchanged: z is treated as y is. Its friction impulse is the Coulomb one: with J_t the
/// tangential impulse on one sphere (from its spin, J_t = I |dw| / R, I = 2/5 m R^2, exact: the
/// friction force alone exerts a torque) and J_n the normal one (|dp|^2 = J_n^2 + J_t^2), the
/// ratio is mu to 1 %: the contact normal turns by v_t t_c / 2R = 0.5 % during the contact, so
/// the split of the impulse into normal and tangential parts is that uncertain. Momentum is
/// conserved to round-off and both spheres spin alike.
#[test]
fn oblique_pair_impact_along_z_slides_with_the_coulomb_impulse() {
    let p = pair_impact("ThreeD", 2);
    let (a, b) = (p.velocity[0], p.velocity[1]);
    assert!((a + b).length() < 1e-12, "momentum {:?}", a + b);
    let (wa, wb) = (p.angular_velocity[0], p.angular_velocity[1]);
    assert!(
        (wa - wb).length() < 1e-9 * wa.length(),
        "spins {wa:?} {wb:?}"
    );
    let m = p.mass[0];
    let dp = m * (a - DVec3::new(0.25, 0.0, 0.05));
    let j_t = 0.4 * m * R * wa.length();
    let j_n = (dp.length_squared() - j_t * j_t).sqrt();
    assert!(
        (j_t / j_n / MU - 1.0).abs() < 1e-2,
        "J_t / J_n = {}",
        j_t / j_n
    );
    // Friction turns the spin about -y (r = +R z, F = -F_t x on the lower sphere).
    assert!(wa.y < 0.0 && wa.x == 0.0 && wa.z == 0.0, "{wa:?}");
    let swap = |v: DVec3| DVec3::new(v.x, v.z, v.y);
    for dimension in ["ThreeD", "Quasi2d"] {
        let q = pair_impact(dimension, 1);
        for k in 0..2 {
            assert_eq!(swap(q.velocity[k]), p.velocity[k], "{dimension}");
            assert_eq!(
                q.angular_velocity[k].z, -p.angular_velocity[k].y,
                "{dimension}"
            );
        }
    }
}

/// Solid fraction of the spheres in the box `lo..hi`, by sampling a regular grid of points.
fn solid_fraction(p: &Particles, lo: DVec3, hi: DVec3) -> f64 {
    let cell = 2.0 * R;
    let dims = ((hi - lo) / cell).ceil().as_uvec3() + 1;
    let index = |x: DVec3| {
        let c = ((x - lo) / cell)
            .floor()
            .max(DVec3::ZERO)
            .as_uvec3()
            .min(dims - 1);
        ((c.z * dims.y + c.y) * dims.x + c.x) as usize
    };
    let mut cells = vec![Vec::new(); (dims.x * dims.y * dims.z) as usize];
    for (k, x) in p.position.iter().enumerate() {
        if x.cmpge(lo - cell).all() && x.cmple(hi + cell).all() {
            cells[index(x.clamp(lo, hi))].push(k);
        }
    }
    let n = 60;
    let (mut inside, mut total) = (0u64, 0u64);
    for i in 0..n {
        for j in 0..n {
            for k in 0..n {
                let f = (DVec3::new(i as f64, j as f64, k as f64) + 0.5) / n as f64;
                let x = lo + f * (hi - lo);
                let c = ((x - lo) / cell).floor().as_ivec3();
                let mut hit = false;
                'search: for dz in -1..=1 {
                    for dy in -1..=1 {
                        for dx in -1..=1 {
                            let q = c + glam::IVec3::new(dx, dy, dz);
                            if q.cmplt(glam::IVec3::ZERO).any() || q.cmpge(dims.as_ivec3()).any() {
                                continue;
                            }
                            let q = q.as_uvec3();
                            for &m in &cells[((q.z * dims.y + q.y) * dims.x + q.x) as usize] {
                                if (p.position[m] - x).length_squared() < p.radius[m].powi(2) {
                                    hit = true;
                                    break 'search;
                                }
                            }
                        }
                    }
                }
                inside += hit as u64;
                total += 1;
            }
        }
    }
    inside as f64 / total as f64
}

/// 2000 frictional spheres (mu = 0.3, restitution 0.5) poured into a 1.5 x 1.5 mm box settle
/// into a random packing: in the bulk (3 R from the walls, 4 R below the surface) its solid
/// fraction lies between random loose packing (0.55, Onoda & Liniger 1990) and random close
/// packing (0.64, Scott & Kilgour 1969) — frictional spheres poured under gravity pack near 0.6
/// (Silbert 2010) — and no overlap exceeds 1 % of a radius.
#[test]
fn settled_3d_packing_is_a_random_packing_without_deep_overlaps() {
    let dir = temp_dir();
    let text = format!(
        r#"Scenario(
    version: 1, name: "packing_3d", seed: 23, dimension: ThreeD,
    column: (width: 1.5e-3, height: 6e-3, depth: 1.5e-3),
    materials: {MATERIALS},
    species: [(name: "a", material: "particle", radius: 5e-5)],
    walls: [(side: Left, material: "wall"), (side: Right, material: "wall"), (side: Bottom, material: "wall"),
            (side: Front, material: "wall"), (side: Back, material: "wall")],
    particles: Insert(count: 2000, region: (min: (0, 0, 0), max: (1.5e-3, 5e-3, 1.5e-3))),
    stiffness_factor: 1e-3,
    time_step: RayleighFraction(0.3),
    duration: 0.1,
    systems: [
        (name: "neighbour_grid", params: (sort_every: Some(1000))),
        (name: "hertz_mindlin", params: (restitution: Some(0.5))),
        (name: "gravity"),
        (name: "integration"),
    ],
)"#
    );
    let mut sim = build(&text, dir.path().to_path_buf());
    let end = 0.1;
    while sim.clock().time() < end {
        sim.step();
    }
    let p = sim.particles().clone();
    let speed = p.velocity.iter().map(|v| v.length()).fold(0.0, f64::max);
    assert!(
        speed < 1e-2,
        "the bed has not settled: max speed {speed} m/s"
    );
    let top = p.position.iter().map(|x| x.y).fold(0.0, f64::max);
    let lo = DVec3::splat(3.0 * R);
    let hi = DVec3::new(1.5e-3 - 3.0 * R, top - 4.0 * R, 1.5e-3 - 3.0 * R);
    let phi = solid_fraction(&p, lo, hi);
    eprintln!("3D packing: bed top {top:e} m, bulk solid fraction {phi:.4}");
    assert!(phi > 0.55 && phi < 0.64, "solid fraction {phi}");
    let list = sim
        .world
        .resource::<triboflow::systems::neighbour::NeighbourList>();
    let deepest = list
        .touching_pairs()
        .map(|(i, j)| p.radius[i] + p.radius[j] - (p.position[i] - p.position[j]).length())
        .fold(0.0, f64::max);
    assert!(deepest < 0.01 * R, "overlap {deepest:e} m");
}

/// The 3D chargeable bed of the tests below: `n` spheres of the study's two species (5.9 V and
/// 4.1 V) inserted in a 1.2 x 1.5 x 0.8 mm box of a 1.2 x 6 x 0.8 mm column with all five walls
/// conducting (3.5 V steel), softened (E x 0.01), `systems` between the neighbour grid and
/// diagnostics.
fn chargeable_3d(n: usize, systems: &str, duration: f64) -> String {
    format!(
        r#"Scenario(
    version: 1, name: "chargeable_3d", seed: 5, dimension: ThreeD,
    column: (width: 1.2e-3, height: 6e-3, depth: 0.8e-3),
    {CHARGEABLE_SPECIES}
    walls: [(side: Left, material: "steel", conductive: true), (side: Right, material: "steel", conductive: true),
            (side: Bottom, material: "steel", conductive: true), (side: Front, material: "steel", conductive: true),
            (side: Back, material: "steel", conductive: true)],
    particles: Insert(count: {n}, region: (min: (0, 0, 0), max: (1.2e-3, 1.5e-3, 0.8e-3))),
    stiffness_factor: 0.01,
    time_step: RayleighFraction(0.3),
    duration: {duration:e},
    systems: [
        (name: "neighbour_grid", params: (sort_every: Some(1000))),
        {systems}
        (name: "diagnostics", every: 250),
    ],
    output: (snapshot_interval: Some(0.0025), checkpoint_steps: Some(3000)),
)"#
    )
}

/// Contacts with restitution 0.9, charging, Coulomb and image forces every 10 steps, gas on a
/// 3 x 15 x 2 grid (cells of 0.4 mm) at the superficial velocity `inlet` [m/s], gravity.
fn coupled_3d(inlet: f64) -> String {
    format!(
        r#"(name: "hertz_mindlin", params: (restitution: Some(0.9))),
        (name: "condenser_charging"),
        (name: "coulomb_cutoff", every: 10),
        (name: "image_force", every: 10),
        (name: "porosity"),
        (name: "di_felice_drag"),
        (name: "gas", params: (cells: (3, 15, 2), inlet_velocity: {inlet:e})),
        (name: "gravity"),
        (name: "integration"),"#
    )
}

/// Charge is conserved in 3D as in quasi-2D: the sum of the particle charges plus the charge to
/// ground (which now includes the Front and Back walls) is zero to the round-off of the
/// transfers (each rounds three numbers of size <= max|q| by half an ulp: 4 N eps max|q| after N
/// transfers).
#[test]
fn charging_conserves_charge_in_3d() {
    let dir = temp_dir();
    let mut sim = build(
        &chargeable_3d(400, &coupled_3d(0.05), 1.0),
        dir.path().to_path_buf(),
    );
    for _ in 0..40_000 {
        sim.step();
    }
    let p = sim.particles();
    let ledger = *sim.world.resource::<ChargeLedger>();
    let stats = *sim.world.resource::<ContactStats>();
    let transfers = (stats.particle_collisions + stats.wall_collisions) as f64;
    let q_max = p.charge.iter().fold(0.0f64, |m, q| m.max(q.abs()));
    let total = p.charge.iter().sum::<f64>() + ledger.total();
    assert!(
        stats.wall_collisions > 100 && stats.particle_collisions > 1000,
        "{stats:?}"
    );
    assert!(ledger.to_ground != 0.0, "the walls took no charge");
    assert!(
        total.abs() <= 4.0 * transfers * f64::EPSILON * q_max,
        "total charge {total} C ({transfers} transfers, max|q| {q_max} C)"
    );
    // Out-of-plane wall contacts charge too: particles touching the Front or Back wall exist.
    let z_walls = p
        .position
        .iter()
        .zip(&p.radius)
        .filter(|(x, r)| x.z < 1.01 * **r || x.z > 0.8e-3 - 1.01 * **r)
        .count();
    assert!(z_walls > 0, "no particle at the Front or Back wall");
}

/// Runs `scenario` into `dir/name` with `threads` threads (stopping after `max_steps` if set);
/// returns timeseries.csv and final_state.csv.
fn run_files(scenario: &str, dir: &std::path::Path, name: &str, threads: usize) -> [String; 2] {
    let mut sim = build(scenario, dir.to_path_buf());
    let out = RunDir::create(&dir.join(name)).unwrap();
    run(
        &mut sim,
        &out,
        &RunOptions {
            threads,
            ..Default::default()
        },
    )
    .unwrap();
    ["timeseries.csv", "final_state.csv"].map(|f| std::fs::read_to_string(out.file(f)).unwrap())
}

/// The coupled chargeable 3D bed (contacts, charging, Coulomb and image forces, a 3 x 15 x 2 gas
/// grid) gives bit-identical files on 1 and 2 threads, and a run stopped at a step and resumed
/// from its checkpoint gives the files of the uninterrupted run.
#[test]
fn coupled_3d_run_is_bit_identical_on_one_and_two_threads_and_across_a_checkpoint() {
    let dir = temp_dir();
    let scenario = chargeable_3d(300, &coupled_3d(0.1), 0.01);
    let one = run_files(&scenario, dir.path(), "one", 1);
    let two = run_files(&scenario, dir.path(), "two", 2);
    assert!(one[0].lines().count() > 20, "{}", one[0]);
    assert!(one[0].contains("pressure_drop") && one[0].contains("positive_charge"));
    assert!(one == two, "1 and 2 threads differ");
    // Stopped after 11111 steps (between checkpoints), resumed from the last checkpoint.
    let mut sim = build(&scenario, dir.path().to_path_buf());
    let out = RunDir::create(&dir.path().join("split")).unwrap();
    let stop = RunOptions {
        threads: 2,
        max_steps: Some(11_111),
        ..Default::default()
    };
    assert_eq!(run(&mut sim, &out, &stop).unwrap().steps, 11_111);
    drop(sim);
    let mut resumed =
        triboflow::cli::resume_simulation(&out.0, None, &triboflow::Registry::builtin()).unwrap();
    run(
        &mut resumed,
        &out,
        &RunOptions {
            threads: 1,
            ..Default::default()
        },
    )
    .unwrap();
    let split = ["timeseries.csv", "final_state.csv"]
        .map(|f| std::fs::read_to_string(out.file(f)).unwrap());
    assert!(
        split == one,
        "the resumed run differs from the uninterrupted one"
    );
}

/// 1200 spheres (W/A = 9.63 Pa) fluidized at v_g = 30 mm/s (about 5 U_mf)
/// in a 1.2 x 8 x 0.8 mm column on a 3 x 20 x 2 gas grid: the gas carries the bed, so the
/// time-averaged pressure drop equals the bed weight per area plus the gas column's weight per
/// area, to 3 % as in quasi-2D (tests/gas.rs): the share of the bed that rests on the base in
/// collisions and the wall friction on the moving bed, in a column only 12 particles wide
/// (measured: +2.3 %). The gas slips at the four side walls: with no-slip walls their shear on the
/// gas adds to the pressure drop (measured: +3.4 % in this narrow column, 4 cells across).
#[test]
fn fluidized_3d_bed_pressure_drop_equals_bed_weight_per_area() {
    let dir = temp_dir();
    let n = 1200;
    let text = format!(
        r#"Scenario(
    version: 1, name: "fluidized_3d", seed: 9, dimension: ThreeD,
    column: (width: 1.2e-3, height: 8e-3, depth: 0.8e-3),
    materials: {MATERIALS},
    species: [(name: "a", material: "particle", radius: 5e-5)],
    walls: [(side: Left, material: "wall"), (side: Right, material: "wall"), (side: Bottom, material: "wall"),
            (side: Front, material: "wall"), (side: Back, material: "wall")],
    particles: Insert(count: {n}, region: (min: (0, 0, 0), max: (1.2e-3, 4e-3, 0.8e-3))),
    stiffness_factor: 1e-3,
    time_step: Fixed(1e-6),
    duration: 1.0,
    systems: [
        (name: "neighbour_grid"),
        (name: "hertz_mindlin", params: (restitution: Some(0.9))),
        (name: "porosity"), (name: "di_felice_drag"),
        (name: "gas", every: 2, params: (cells: (3, 20, 2), inlet_velocity: 0.03, side_walls: FreeSlip)),
        (name: "gravity"), (name: "integration"),
    ],
)"#
    );
    let mut sim = build(&text, dir.path().to_path_buf());
    let area = 1.2e-3 * 0.8e-3;
    let g = 9.81;
    let (mut dp_sum, mut gas_weight_sum, mut count) = (0.0, 0.0, 0);
    for step in 1..=100_000u64 {
        sim.step();
        if step > 30_000 && step % 100 == 0 {
            let f = sim.world.resource::<GasField>();
            dp_sum += f.pressure_drop();
            gas_weight_sum += f.total_mass() * g / area;
            count += 1;
        }
    }
    let p = sim.particles();
    let weight = p.mass.iter().sum::<f64>() * g / area;
    let (dp, gas_weight) = (dp_sum / count as f64, gas_weight_sum / count as f64);
    let top = p.position.iter().map(|x| x.y).fold(0.0, f64::max);
    eprintln!(
        "3D fluidized bed: dp {dp:.4} Pa, W/A {weight:.4} Pa + gas {gas_weight:.4} Pa, ratio {:.4}, top {top:e} m",
        dp / (weight + gas_weight)
    );
    assert!(
        (dp / (weight + gas_weight) - 1.0).abs() < 0.03,
        "dp {dp} Pa vs {} Pa",
        weight + gas_weight
    );
}

/// Two elastic spheres rattle at 1 m/s between the Left and Right walls, 50 nm from each other
/// and from the walls, so that their pair stays in the neighbour list all along (skin 2 um,
/// more than their widest gap, when both press into their walls), and the test rebuilds the
/// list every 7 steps, in the middle of contacts and between them. Every meeting of the pair
/// must be booked as one collision: the pass books a pair apart only where its block's "may
/// touch" mask says it may have been touching (laid out from the histories at each list build,
/// then set by each pass), so a mask that missed a touching pair would leave the collision open
/// and the next meeting uncounted. The meetings are counted here from the touching contacts of
/// each step.
#[test]
fn every_meeting_of_a_listed_pair_is_one_collision_across_list_builds() {
    let dir = temp_dir();
    let (wall_gap, pair_gap) = (5e-8, 5e-8);
    let width = 4.0 * R + 2.0 * wall_gap + pair_gap;
    let (y, z) = (5e-4, 5e-4);
    let rows = format!(
        "{HEADER}{}{}",
        row(1, [R + wall_gap, y, z], [1.0, 0.0, 0.0]),
        row(2, [width - R - wall_gap, y, z], [-1.0, 0.0, 0.0])
    );
    let case = Case {
        dimension: "ThreeD",
        column: (width, 1e-3, 1e-3),
        rows: &rows,
        walls: r#"[(side: Left, material: "particle"), (side: Right, material: "particle")]"#,
        time_step: "Fixed(2e-9)",
        systems: r#"[(name: "neighbour_grid", params: (skin: Some(2e-6))),
            (name: "hertz_mindlin"), (name: "integration")]"#,
        ..Default::default()
    };
    let mut sim = case.build(dir.path());
    let (mut meetings, mut builds_in_contact, mut touching) = (0u64, 0, false);
    for step in 0..100_000 {
        if step % 7 == 6 {
            sim.world
                .resource_scope(|world, mut list: bevy_ecs::prelude::Mut<NeighbourList>| {
                    list.rebuild(world.resource::<Particles>())
                });
            builds_in_contact += u32::from(touching);
        }
        sim.step();
        let now = sim.world.resource::<ContactStats>().particle_contacts > 0;
        meetings += u64::from(now && !touching);
        touching = now;
    }
    let list = sim.world.resource::<NeighbourList>();
    assert_eq!(list.partner, [1], "the pair is listed");
    assert!(meetings >= 100, "only {meetings} meetings");
    assert!(
        builds_in_contact >= 100,
        "only {builds_in_contact} list builds during a contact"
    );
    let stats = *sim.world.resource::<ContactStats>();
    assert_eq!(stats.particle_collisions, meetings);
}
