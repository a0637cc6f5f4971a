//! docs/physics.md section 8 checks of the contact model: Hertz restitution and contact time
//! (particle-particle and particle-wall), friction and the 5/7 rolling law, free fall.

mod common;
use common::*;
use triboflow::systems::neighbour::NeighbourList;
use triboflow::systems::state::{ContactStats, Particles};

const R: f64 = 5e-5;
const E: f64 = 8.9e9;
const NU: f64 = 0.3;
const RHO: f64 = 1500.0;

fn mass() -> f64 {
    RHO * 4.0 / 3.0 * std::f64::consts::PI * R.powi(3)
}

/// Hertz contact time t_c = 2.868 (m*^2 / (R* E*^2 v))^(1/5) of an elastic impact at relative
/// speed v (Johnson, Contact Mechanics, eq. 11.24; docs/physics.md rounds the constant to 2.87).
fn hertz_contact_time(m_star: f64, r_star: f64, e_star: f64, v: f64) -> f64 {
    2.868 * (m_star * m_star / (r_star * e_star * e_star * v)).powf(0.2)
}

/// Steps an impact until the bodies separate; returns (contact time, velocities after).
fn impact(case: &Case, dir: &std::path::Path) -> (f64, Particles) {
    let mut sim = case.build(dir);
    let dt = sim.clock().dt;
    let (mut touching_steps, mut touched) = (0u64, false);
    for _ in 0..1_000_000 {
        sim.step();
        let s = *sim.world.resource::<ContactStats>();
        if s.particle_contacts + s.wall_contacts > 0 {
            touching_steps += 1;
            touched = true;
        } else if touched {
            break;
        }
    }
    assert!(touched, "the bodies never touched");
    (touching_steps as f64 * dt, sim.particles().clone())
}

/// Runs a sphere's normal impact on the floor at speed `v`: it must rebound elastically
/// (restitution 1 to 1e-3) after the Hertz contact time (to `time_tolerance`, relative).
fn assert_elastic_wall_impact(case: &Case, dir: &std::path::Path, v: f64, time_tolerance: f64) {
    let (t_c, p) = impact(case, dir);
    let e_star = E / (2.0 * (1.0 - NU * NU));
    let expected = hertz_contact_time(mass(), R, e_star, v);
    let e = p.velocity[0].y / v;
    assert!((e - 1.0).abs() < 1e-3, "restitution {e}");
    assert!(
        (t_c / expected - 1.0).abs() < time_tolerance,
        "contact time {t_c:e} s, Hertz {expected:e} s"
    );
}

const CONTACT_SYSTEMS: &str =
    r#"[(name: "neighbour_grid"), (name: "hertz_mindlin"), (name: "integration")]"#;

#[test]
fn hertz_particle_pair_is_elastic_with_the_hertz_contact_time() {
    let dir = temp_dir();
    let v = 0.5;
    let rows = format!(
        "{HEADER}{}{}",
        row(1, [1e-3, 1e-3, 0.0], [v, 0.0, 0.0]),
        row(2, [1e-3 + 2.0 * R + 1e-6, 1e-3, 0.0], [-v, 0.0, 0.0])
    );
    let case = Case {
        rows: &rows,
        systems: CONTACT_SYSTEMS,
        time_step: "Fixed(2e-10)",
        ..Default::default()
    };
    let (t_c, p) = impact(&case, dir.path());
    let e_star = E / (2.0 * (1.0 - NU * NU));
    let expected = hertz_contact_time(mass() / 2.0, R / 2.0, e_star, 2.0 * v);
    // Restitution of an elastic Hertz impact is 1; leapfrog conserves energy to O(dt^2) and
    // dt = t_c/2600 here, so 1e-3 (docs/physics.md) is a loose bound.
    let e = (p.velocity[1].x - p.velocity[0].x) / (2.0 * v);
    assert!((e - 1.0).abs() < 1e-3, "restitution {e}");
    // Contact time is resolved to one step (dt/t_c = 4e-4); 0.5 % covers that and the
    // rounding of the Hertz constant.
    assert!(
        (t_c / expected - 1.0).abs() < 5e-3,
        "contact time {t_c:e} s, Hertz {expected:e} s"
    );
}

/// The contact kernel reads the particle arrays without bounds checks, relying on the pairs it
/// was given being checked (i < j < n) at each list build: a list whose pair points past the
/// particles must stop the run, not be read out of bounds.
#[test]
#[should_panic(expected = "out of order")]
fn neighbour_list_pointing_past_the_particles_is_refused() {
    let dir = temp_dir();
    let rows = format!(
        "{HEADER}{}{}",
        row(1, [1e-3, 1e-3, 0.0], [0.0; 3]),
        row(2, [1e-3 + 2.0 * R + 1e-6, 1e-3, 0.0], [0.0; 3])
    );
    let case = Case {
        rows: &rows,
        systems: CONTACT_SYSTEMS,
        time_step: "Fixed(2e-10)",
        ..Default::default()
    };
    let mut sim = case.build(dir.path());
    sim.step();
    let mut list = sim.world.resource_mut::<NeighbourList>();
    assert_eq!(list.partner, [1], "the two particles are listed");
    list.partner[0] = 7;
    list.builds += 1;
    sim.step();
}

#[test]
fn hertz_particle_wall_is_elastic_with_the_hertz_contact_time() {
    let dir = temp_dir();
    let v = 0.5;
    let rows = format!("{HEADER}{}", row(1, [1e-3, R + 1e-6, 0.0], [0.0, -v, 0.0]));
    let case = Case {
        rows: &rows,
        walls: r#"[(side: Bottom, material: "wall")]"#,
        systems: CONTACT_SYSTEMS,
        time_step: "Fixed(2e-10)",
        ..Default::default()
    };
    assert_elastic_wall_impact(&case, dir.path(), v, 5e-3);
}

#[test]
fn wall_contact_is_found_after_the_particle_crossed_many_skins() {
    // Wall contacts are evaluated only for the particle-wall pairs near enough at the last list
    // build (R + skin/2). This particle starts 8 skins above the floor, so it reaches the floor
    // only through list rebuilds: a candidate list that was not refreshed would let it pass
    // through (no contact).
    let dir = temp_dir();
    let (v, skin) = (0.5, 5e-6);
    let rows = format!(
        "{HEADER}{}",
        row(1, [1e-3, R + 8.0 * skin, 0.0], [0.0, -v, 0.0])
    );
    let systems = format!(
        r#"[(name: "neighbour_grid", params: (skin: Some({skin:e}))), (name: "hertz_mindlin"), (name: "integration")]"#
    );
    let case = Case {
        rows: &rows,
        walls: r#"[(side: Bottom, material: "wall")]"#,
        systems: &systems,
        time_step: "Fixed(2e-9)",
        ..Default::default()
    };
    // dt = t_c/480: elastic rebound to 1e-3 and the contact time to 1 % (one step is 0.2 %).
    assert_elastic_wall_impact(&case, dir.path(), v, 1e-2);
}

#[test]
fn tsuji_damping_gives_the_requested_restitution() {
    // The Tsuji polynomial alpha(e) is a fit (LAMMPS `damping tsuji`); its restitution for a
    // Hertz contact is within ~2 % of the requested e over 0.5..0.95.
    let dir = temp_dir();
    let v = 0.5;
    let rows = format!("{HEADER}{}", row(1, [1e-3, R + 1e-6, 0.0], [0.0, -v, 0.0]));
    let systems = r#"[(name: "neighbour_grid"), (name: "hertz_mindlin", params: (restitution: Some(0.7))), (name: "integration")]"#;
    let case = Case {
        rows: &rows,
        walls: r#"[(side: Bottom, material: "wall")]"#,
        systems,
        time_step: "Fixed(2e-10)",
        ..Default::default()
    };
    let (_, p) = impact(&case, dir.path());
    let e = p.velocity[0].y / v;
    assert!((e - 0.7).abs() < 0.02, "restitution {e}");
}

/// The inverse restitution alpha(e) of the Tsuji contact must end for every requested e, also
/// where the contact is overdamped (a restitution of 1e-300 hung the fuzz test: the contact
/// never ended): alpha(0.01) reproduces e = 0.01 to the bisection's 1e-9, e falls with alpha
/// to 0 for an overdamped contact (alpha 3: no rebound), and the tiniest e gives a finite alpha
/// whose restitution is below 1e-6 (e(2.196) = 8e-8, the last contact ending within the
/// integration's bound).
#[test]
fn tsuji_inverse_ends_for_every_restitution() {
    use triboflow::systems::contact::{tsuji_alpha, tsuji_restitution};
    let alpha = tsuji_alpha(0.01);
    assert!(
        (tsuji_restitution(alpha) - 0.01).abs() < 1e-9,
        "alpha {alpha}"
    );
    assert!(tsuji_restitution(2.0) < 0.01 && tsuji_restitution(2.0) > 0.0);
    assert_eq!(tsuji_restitution(3.0), 0.0);
    let tiniest = tsuji_alpha(1e-300);
    assert!(
        tiniest.is_finite() && tiniest > 2.0 && tiniest < 3.0,
        "alpha {tiniest}"
    );
    assert!(tsuji_restitution(tiniest) < 1e-6);
}

#[test]
fn sliding_sphere_decelerates_at_mu_g_and_rolls_at_five_sevenths() {
    let dir = temp_dir();
    let (g, mu, v0) = (9.81, 0.3, 0.1);
    // Rest the sphere at its static Hertz overlap delta = (m g / (4/3 E* sqrt(R)))^(2/3).
    let e_star = E / (2.0 * (1.0 - NU * NU));
    let delta = (mass() * g / (4.0 / 3.0 * e_star * R.sqrt())).powf(2.0 / 3.0);
    let rows = format!(
        "{HEADER}{}",
        row(1, [0.5e-3, R - delta, 0.0], [v0, 0.0, 0.0])
    );
    let systems = r#"[(name: "neighbour_grid"), (name: "hertz_mindlin", params: (restitution: Some(0.5))), (name: "gravity"), (name: "integration")]"#;
    let case = Case {
        rows: &rows,
        column: (0.1, 4e-3, 1e-4),
        walls: r#"[(side: Bottom, material: "wall")]"#,
        systems,
        ..Default::default()
    };
    let mut sim = case.build(dir.path());
    let dt = sim.clock().dt;
    let speed_at = |sim: &mut triboflow::Simulation, t: f64| {
        while sim.clock().time() < t {
            sim.step();
        }
        sim.particles().velocity[0].x
    };
    // Slip lasts v0 / (3.5 mu g) = 9.7 ms; measure the deceleration between 1 and 6 ms.
    let (v1, v2) = (speed_at(&mut sim, 1e-3), speed_at(&mut sim, 6e-3));
    let decel = (v1 - v2) / 5e-3;
    // The friction force is exactly mu F_n while slipping; F_n = m g up to the decaying normal
    // oscillation, so the deceleration is mu g within 0.5 %.
    assert!(
        (decel / (mu * g) - 1.0).abs() < 5e-3,
        "deceleration {decel} m/s^2, mu g = {}",
        mu * g
    );
    // After rolling starts, v is 5/7 v0; average 10 ms of the residual tangential vibration.
    let mut sum = 0.0;
    let mut n = 0.0;
    speed_at(&mut sim, 20e-3);
    while sim.clock().time() < 30e-3 {
        sim.step();
        sum += sim.particles().velocity[0].x;
        n += 1.0;
    }
    let v_final = sum / n;
    // Rolling resistance is absent, so the classic law holds to the vibration's average: 0.5 %.
    assert!(
        (v_final / (5.0 / 7.0 * v0) - 1.0).abs() < 5e-3,
        "rolling speed {v_final}, 5/7 v0 = {}",
        5.0 / 7.0 * v0
    );
    let omega = sim.particles().angular_velocity[0].z;
    assert!(
        (-omega * R / v_final - 1.0).abs() < 1e-2,
        "rolls without slip: omega R = {}, v = {v_final}",
        -omega * R
    );
    assert!(dt > 0.0);
}

#[test]
fn free_fall_follows_the_parabola() {
    let dir = temp_dir();
    let rows = format!("{HEADER}{}", row(1, [1e-3, 3e-3, 0.0], [0.0, 0.0, 0.0]));
    let systems = r#"[(name: "neighbour_grid"), (name: "hertz_mindlin"), (name: "gravity"), (name: "integration")]"#;
    let case = Case {
        rows: &rows,
        column: (4e-3, 0.1, 1e-4),
        systems,
        ..Default::default()
    };
    let mut sim = case.build(dir.path());
    let dt = sim.clock().dt;
    while sim.clock().time() < 0.01 {
        sim.step();
    }
    let t = sim.clock().time();
    let drop = 3e-3 - sim.particles().position[0].y;
    // Leapfrog is exact for constant acceleration up to the half-step start: the drop is
    // g t (t + dt)/2, i.e. a relative offset dt/t = 3.4e-6 from g t^2 / 2.
    let expected = 0.5 * 9.81 * t * (t + dt);
    assert!(
        (drop / expected - 1.0).abs() < 1e-9,
        "drop {drop}, expected {expected}"
    );
    assert!((drop / (0.5 * 9.81 * t * t) - 1.0).abs() < 1e-5);
    assert!((sim.particles().velocity[0].y + 9.81 * t).abs() < 1e-9);
}

/// The quasi-2D bed runs the plane contact kernel, a 3D bed the space kernel. On a bed whose
/// spheres all lie in one plane z = 0 with in-plane motion, the space kernel's extra terms are
/// exact zeros, so both must give bit-identical trajectories (a falling, colliding heap of 120
/// spheres, 20000 steps, with friction, damping and walls). Any difference in the two code paths
/// beyond the dropped zeros shows up here.
#[test]
fn plane_and_space_kernels_agree_bit_for_bit_on_a_planar_bed() {
    let mut rows = String::from(HEADER);
    let mut seed = 12345u64;
    let mut unit = || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    for k in 0..120u64 {
        let (cx, cy) = ((k % 12) as f64, (k / 12) as f64);
        let x = [
            (1.5e-4 + cx * 1.4e-4 + 2e-5 * unit()),
            1.5e-4 + cy * 1.3e-4 + 2e-5 * unit(),
            0.0,
        ];
        rows += &row(k + 1, x, [0.5 * (unit() - 0.5), 0.5 * (unit() - 0.5), 0.0]);
    }
    let systems = r#"[(name: "neighbour_grid"), (name: "hertz_mindlin", params: (restitution: Some(0.7))), (name: "gravity"), (name: "integration")]"#;
    let walls = "[(side: Left, material: \"wall\"), (side: Right, material: \"wall\"), (side: Bottom, material: \"wall\")]";
    let state = |dimension: &str| {
        let dir = temp_dir();
        let case = Case {
            dimension,
            rows: &rows,
            column: (1.9e-3, 4e-3, 1e-4),
            walls,
            systems,
            ..Default::default()
        };
        let mut sim = case.build(dir.path());
        for _ in 0..20000 {
            sim.step();
        }
        let collisions = sim.world.resource::<ContactStats>().particle_collisions;
        (sim.particles().clone(), collisions)
    };
    let (plane, c_plane) = state("Quasi2d");
    let (space, c_space) = state("ThreeD");
    assert!(
        c_plane > 100,
        "only {c_plane} collisions: the test proves little"
    );
    assert_eq!(c_plane, c_space);
    assert_eq!(plane.position, space.position);
    assert_eq!(plane.velocity, space.velocity);
    assert_eq!(plane.angular_velocity, space.angular_velocity);
}

/// The kernel's factored constants (k_n = (4/3) E* sqrt(R*) sqrt(delta), eta_n = alpha
/// sqrt(m* (4/3) E* sqrt(R*)) delta^(1/4), k_t = 8 G* sqrt(R*) sqrt(delta)) against the module's
/// equations written out with a = sqrt(R* delta): normal force, damping, first tangential spring
/// increment and contact area. The two forms differ only in rounding order, so the tolerance is
/// 1e-13 relative (a few hundred ulps at most for the chained square roots).
#[test]
fn factored_force_law_matches_the_hertz_mindlin_equations() {
    use triboflow::systems::DVec3;
    use triboflow::systems::contact::{
        ContactCoefficients, ContactConstants, Overlap, hertz_mindlin_force, tsuji_alpha,
    };
    let c = ContactCoefficients {
        e_star: E / (2.0 * (1.0 - NU * NU)),
        g_star: E / (2.0 * (1.0 + NU)) / (2.0 * (2.0 - NU)),
        friction: 0.3,
        damping_alpha: tsuji_alpha(0.9),
    };
    let (r_star, m_star, delta, dt) = (0.5 * R, 0.5 * mass(), 1e-7, 3.4e-8);
    let (v_n, v_t) = (-0.02, 1e-4);
    let n = DVec3::X;
    let v_c = DVec3::new(v_n, v_t, 0.0);
    let mut spring = DVec3::ZERO;
    let k = ContactConstants::new(&c, r_star, m_star);
    let res = hertz_mindlin_force(&k, 0.5, Overlap::new(delta), n, v_c, dt, &mut spring);

    let a = (r_star * delta).sqrt();
    let k_n = 4.0 / 3.0 * c.e_star * a;
    let eta_n = c.damping_alpha * (m_star * k_n).sqrt();
    let f_n = k_n * delta - eta_n * v_n;
    let k_t = 8.0 * c.g_star * a;
    let spring_expected = k_t * v_t * dt;
    let f_t = spring_expected + 0.5 * eta_n * v_t;
    assert!(f_t.abs() < c.friction * f_n, "the test case must not slide");
    let close = |got: f64, want: f64, what: &str| {
        assert!(
            (got / want - 1.0).abs() < 1e-13,
            "{what}: kernel {got:e}, equations {want:e}"
        );
    };
    close(-res.force.x, f_n, "normal force on i");
    close(res.force.y, f_t, "tangential force on i");
    close(spring.y, spring_expected, "tangential spring");
    close(res.area, std::f64::consts::PI * a * a, "contact area");
    assert_eq!(res.force.z, 0.0);
}
