//! Blow-up detection: the run loop ([`crate::run`]) stops a run whose state is no longer
//! physical and says where, instead of running on to its end time with NaN in every output.
//!
//! A state is blown up when
//! - a particle's position, velocity, angular velocity, force, torque or charge, a held force
//!   (Coulomb, image, gas: [`HeldForces`]) or the gas drag on a particle ([`GasParticleForces`])
//!   is not finite;
//! - a gas value (pressure, density, mass, porosity, face velocity of a cell or face) is not
//!   finite;
//! - two listed particles overlap by delta = R_i + R_j - |x_i - x_j| more than
//!   `checks.max_overlap` (default 0.05) times the smaller radius, or a particle overlaps a wall
//!   by delta = R - s (s its centre's distance from the wall) more than that times its radius.
//!
//! **When it is checked.** The whole state is read (never written: the check changes no bit of
//! a run) every [`CHECK_EVERY`] steps, at every diagnostics sample (so a `stop_when` condition
//! is only ever evaluated on a state that passed), before every snapshot and checkpoint and at
//! the end, before `final_state.csv`. A period cannot miss a non-finite value: once a position,
//! velocity or charge is NaN or infinite it stays so (x += dt v, v += dt F/m and q += dq keep
//! it), so it is found at the next check, at most `CHECK_EVERY - 1` steps after it appeared, and
//! a checkpoint or output is never written from it. An overlap is a state, not a lasting mark:
//! a transient overlap beyond the limit between two checks is missed, but the time step that
//! caused it leaves ever faster particles (the energy a too-coarse contact creates), which the
//! checks see as deeper overlaps or non-finite values. One check of the 2500-particle reference
//! bed reads 2500 particles, its listed pairs and the gas cells once, serially; estimated (not
//! measured) at a few tens of microseconds, against the 1024 steps of about 60 us each between
//! two checks, it is below 0.1 % of the run.
//!
//! **The likely cause** named in the report compares the time step with the Hertz contact time
//! t_c = 2.868 (m*^2 / (R* E*^2 v))^(1/5) (Johnson, Contact Mechanics, eq. 11.24) of the
//! stiffest, lightest contact of the run (every species pair and species-wall pair, at the
//! dynamics' Young's moduli) at the largest impact speed seen, v = 2 x the largest particle speed
//! found by the checks and the `max_speed` samples (two of the fastest particles head-on), and
//! gives the gas's acoustic Courant number of its last sub-step (stable below 1).

use crate::hooks::TimeSeries;
use bevy_ecs::prelude::World;
use glam::DVec3;
use std::fmt;
use triboflow_systems::cell_grid::CellGrid;
use triboflow_systems::contact::ContactCoefficients;
use triboflow_systems::gas::{GasField, GasParticleForces};
use triboflow_systems::neighbour::NeighbourList;
use triboflow_systems::state::{
    Clock, Column, HeldForces, Material, Particles, SpeciesTable, Walls,
};

/// Steps between two checks of the whole state when no sample, snapshot or checkpoint is due.
pub const CHECK_EVERY: u64 = 1024;

/// Contacts resolved in fewer steps than this at the largest impact speed seen make the time
/// step the likely cause of a blow-up.
const FEW_STEPS_PER_CONTACT: f64 = 5.0;

/// What is wrong with a state, and where.
#[derive(Clone, Debug, PartialEq)]
pub struct Problem {
    /// `particle 17`, `particles 17 and 42`, `particle 3 and wall bottom`, `gas cell 12 (2, 1, 0)`.
    pub location: String,
    /// `velocity`, `charge`, `force (held coulomb_cutoff)`, `gas pressure`, `overlap`, ...
    pub quantity: String,
    /// The offending value as text.
    pub value: String,
    /// True when the problem lies in the gas field.
    pub in_gas: bool,
}

/// A blown-up state: the step and time it was found at, the problem and its likely cause.
#[derive(Clone, Debug, PartialEq)]
pub struct BlowUp {
    pub step: u64,
    pub time: f64,
    pub problem: Problem,
    /// The step of the last check that passed.
    pub last_good_step: u64,
    /// The likely cause, with the figures it rests on.
    pub cause: String,
}

impl fmt::Display for BlowUp {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        write!(
            f,
            "blow-up at step {} (t = {:.6e} s; the last check, at step {}, passed): {} of {} is {}; likely cause: {}",
            self.step,
            self.time,
            self.last_good_step,
            self.problem.quantity,
            self.problem.location,
            self.problem.value,
            self.cause
        )
    }
}

/// The blow-up check of one run: its overlap limit, the largest particle speed seen so far and
/// the step of the last check that passed.
#[derive(Clone, Debug)]
pub struct Health {
    max_overlap: f64,
    largest_speed: f64,
    last_good_step: u64,
}

impl Health {
    /// The check of the run of `world` (overlaps above `max_overlap` of a radius are a
    /// blow-up), with the largest speed of its `max_speed` samples so far (a resumed run
    /// remembers the speeds of its earlier invocations).
    pub fn new(world: &World, max_overlap: f64) -> Self {
        let ts = world.resource::<TimeSeries>();
        let sampled = ts
            .header
            .iter()
            .position(|c| c == "max_speed")
            .map_or(0.0, |k| {
                ts.rows
                    .iter()
                    .map(|r| r[k])
                    .filter(|v| v.is_finite())
                    .fold(0.0, f64::max)
            });
        Health {
            max_overlap,
            largest_speed: sampled,
            last_good_step: world.resource::<Clock>().step,
        }
    }

    /// Checks the state of `world` (reading it only); on a blow-up, says where and why.
    pub fn check(&mut self, world: &World) -> Result<(), Box<BlowUp>> {
        let clock = *world.resource::<Clock>();
        match find_problem(world, self.max_overlap) {
            Ok(speed) => {
                self.largest_speed = self.largest_speed.max(speed);
                self.last_good_step = clock.step;
                Ok(())
            }
            Err(problem) => Err(Box::new(BlowUp {
                step: clock.step,
                time: clock.time(),
                cause: likely_cause(world, self.largest_speed, &problem),
                problem,
                last_good_step: self.last_good_step,
            })),
        }
    }
}

fn vec_text(v: DVec3) -> String {
    format!("({:e}, {:e}, {:e})", v.x, v.y, v.z)
}

/// Reads the whole state of `world` (module docs); returns the largest particle speed [m/s] of a
/// sound state, or the first problem found: particles in index order, quantity by quantity,
/// then held forces, the gas field, and last the largest overlap beyond `max_overlap`.
pub fn find_problem(world: &World, max_overlap: f64) -> Result<f64, Problem> {
    let p = world.resource::<Particles>();
    let particle = |i: usize, quantity: &str, value: String| Problem {
        location: format!("particle {}", p.id[i]),
        quantity: quantity.to_string(),
        value,
        in_gas: false,
    };
    let vectors: [(&str, &[DVec3]); 5] = [
        ("position", &p.position),
        ("velocity", &p.velocity),
        ("angular_velocity", &p.angular_velocity),
        ("force", &p.force),
        ("torque", &p.torque),
    ];
    for (quantity, values) in vectors {
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            return Err(particle(i, quantity, vec_text(values[i])));
        }
    }
    if let Some(i) = p.charge.iter().position(|q| !q.is_finite()) {
        return Err(particle(i, "charge", format!("{:e} C", p.charge[i])));
    }
    // Held forces of another length are not applied (a source holds its force again first).
    if let Some(held) = world.get_resource::<HeldForces>() {
        for (source, force) in held.sources().filter(|(_, f)| f.len() == p.len()) {
            if let Some(i) = force.iter().position(|f| !f.is_finite()) {
                let quantity = format!("force (held {source})");
                return Err(particle(i, &quantity, vec_text(force[i])));
            }
        }
    }
    if let Some(gas) = world.get_resource::<GasParticleForces>()
        && gas.total.len() == p.len()
        && let Some(i) = gas.total.iter().position(|f| !f.is_finite())
    {
        return Err(particle(
            i,
            "force (gas drag and pressure gradient)",
            vec_text(gas.total[i]),
        ));
    }
    if let Some(field) = world.get_resource::<GasField>() {
        gas_problem(field)?;
    }
    overlap_problem(world, p, max_overlap)?;
    Ok(p.velocity.iter().map(|v| v.length()).fold(0.0, f64::max))
}

/// The first non-finite gas value: cell arrays, then the face velocities of each axis.
fn gas_problem(f: &GasField) -> Result<(), Problem> {
    let cells: [(&str, &[f64]); 4] = [
        ("gas pressure", &f.pressure),
        ("gas density", &f.density),
        ("gas mass", &f.mass),
        ("gas porosity", &f.porosity),
    ];
    for (quantity, values) in cells {
        if let Some(c) = values.iter().position(|v| !v.is_finite()) {
            let [i, j, k] = f.grid.coords(c);
            return Err(Problem {
                location: format!("gas cell {c} ({i}, {j}, {k})"),
                quantity: quantity.into(),
                value: format!("{:e}", values[c]),
                in_gas: true,
            });
        }
    }
    for (a, axis) in ["x", "y", "z"].iter().enumerate() {
        if let Some(face) = f.velocity[a].iter().position(|v| !v.is_finite()) {
            return Err(Problem {
                location: format!("gas {axis}-face {face}"),
                quantity: "gas velocity".into(),
                value: format!("{:e} m/s", f.velocity[a][face]),
                in_gas: true,
            });
        }
    }
    Ok(())
}

/// The deepest overlap beyond `max_overlap` (fraction of the smaller radius) among the pairs of
/// the neighbour list (the pairs the contact pass computes; none without a built list) and the
/// particle-wall pairs.
fn overlap_problem(world: &World, p: &Particles, max_overlap: f64) -> Result<(), Problem> {
    let n = p.len();
    // (fraction, location) of the deepest overlap found.
    let mut deepest: Option<(f64, String)> = None;
    let mut consider = |fraction: f64, location: &dyn Fn() -> String| {
        if fraction > max_overlap && deepest.as_ref().is_none_or(|(d, _)| fraction > *d) {
            deepest = Some((fraction, location()));
        }
    };
    if let Some(list) = world.get_resource::<NeighbourList>()
        && list.row_start.len() == n + 1
    {
        for i in 0..n {
            let rows = list.row_start[i] as usize..list.row_start[i + 1] as usize;
            for &j in &list.partner[rows] {
                let j = j as usize;
                let delta = p.radius[i] + p.radius[j] - (p.position[i] - p.position[j]).length();
                consider(delta / p.radius[i].min(p.radius[j]), &|| {
                    format!("particles {} and {}", p.id[i], p.id[j])
                });
            }
        }
    }
    if let Some(walls) = world.get_resource::<Walls>() {
        for w in &walls.walls {
            for i in 0..n {
                let delta = p.radius[i] - w.distance(p.position[i]);
                consider(delta / p.radius[i], &|| {
                    format!("particle {} and wall {}", p.id[i], w.name)
                });
            }
        }
    }
    match deepest {
        None => Ok(()),
        Some((fraction, location)) => Err(Problem {
            location,
            quantity: "overlap".into(),
            value: format!(
                "{:.3} % of the smaller radius (limit checks.max_overlap = {} %)",
                100.0 * fraction,
                100.0 * max_overlap
            ),
            in_gas: false,
        }),
    }
}

/// Hertz contact time t_c = 2.868 (m*^2 / (R* E*^2 v))^(1/5) \[s\] of an elastic impact at
/// relative speed `v` [m/s], reduced mass `m_star` \[kg\], reduced radius `r_star` \[m\] and
/// effective modulus `e_star` \[Pa\] (Johnson, Contact Mechanics, eq. 11.24).
pub fn hertz_contact_time(m_star: f64, r_star: f64, e_star: f64, v: f64) -> f64 {
    2.868 * (m_star * m_star / (r_star * e_star * e_star * v)).powf(0.2)
}

/// The shortest Hertz contact time \[s\] at impact speed `v` of every species pair and every
/// species-wall pair (species at their radius, moduli of the dynamics), with what it is.
pub fn shortest_contact_time(
    species: &SpeciesTable,
    walls: &[Material],
    v: f64,
) -> Option<(f64, String)> {
    let mass = |m: &Material, r: f64| m.density * 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
    let mut best: Option<(f64, String)> = None;
    let mut consider = |t: f64, what: &dyn Fn() -> String| {
        if best.as_ref().is_none_or(|(b, _)| t < *b) {
            best = Some((t, what()));
        }
    };
    for (k, a) in species.species.iter().enumerate() {
        let ma = mass(&a.material, a.radius);
        for b in &species.species[k..] {
            let mb = mass(&b.material, b.radius);
            let e = ContactCoefficients::between(&a.material, &b.material, None).e_star;
            let r_star = a.radius * b.radius / (a.radius + b.radius);
            let t = hertz_contact_time(ma * mb / (ma + mb), r_star, e, v);
            consider(t, &|| format!("{}-{}", a.name, b.name));
        }
        for w in walls {
            let e = ContactCoefficients::between(&a.material, w, None).e_star;
            let t = hertz_contact_time(ma, a.radius, e, v);
            consider(t, &|| format!("{}-wall ({})", a.name, w.name));
        }
    }
    best
}

/// The likely cause of `problem` (module docs): the time step against the Hertz contact time at
/// the largest impact speed seen, and the gas's acoustic Courant number.
fn likely_cause(world: &World, largest_speed: f64, problem: &Problem) -> String {
    let dt = world.resource::<Clock>().dt;
    let walls: Vec<Material> = world
        .get_resource::<Walls>()
        .map(|w| w.walls.iter().map(|w| w.material.clone()).collect())
        .unwrap_or_default();
    let v = 2.0 * largest_speed;
    let contact = if v > 0.0 {
        shortest_contact_time(world.resource::<SpeciesTable>(), &walls, v)
    } else {
        None
    };
    let gas = world.get_resource::<GasField>().map(|f| f.courant);
    let gas_text = gas.map(|c| {
        format!(
            "the gas's acoustic Courant number at its last sub-step was {c:.3} (stable below 1)"
        )
    });
    let contact_text = contact.as_ref().map(|(t_c, what)| {
        format!(
            "dt = {dt:.3e} s resolves the shortest contact ({what}, Hertz t_c = {t_c:.3e} s at the largest impact speed seen, 2 x {largest_speed:.3e} m/s) in {:.1} steps",
            t_c / dt
        )
    });
    let few_steps = contact
        .as_ref()
        .is_some_and(|(t_c, _)| t_c / dt < FEW_STEPS_PER_CONTACT);
    let gas_unstable = gas.is_some_and(|c| c >= 1.0 || c.is_nan());
    let verdict = if problem.in_gas || gas_unstable {
        "the gas step (lower the gas `cfl`, raise `max_gas_speed` above the fastest gas, or give the gas entry a smaller `every`)"
    } else if few_steps {
        "the time step is too large for the impacts of this run (give each contact at least 10-20 steps: lower time_step)"
    } else {
        "neither the time step nor the gas step stands out: look at the forces of the run's systems (charges, fields, inlet velocity)"
    };
    let figures: Vec<String> = [contact_text, gas_text].into_iter().flatten().collect();
    if figures.is_empty() {
        format!("{verdict} (no particle had moved at the earlier checks)")
    } else {
        format!("{verdict}; {}", figures.join("; "))
    }
}

/// Refuses initial particles (from a file or inserted) whose centre lies outside the column
/// ([0, width] x [0, height], and [0, depth] in 3D), or that overlap beyond the limit
/// ([`check_overlaps`]). `place(&[i])` / `place(&[i, j])` names where particle i (pair i, j)
/// comes from in the message (file and line of a particle file).
pub fn check_initial_particles(
    p: &Particles,
    column: &Column,
    walls: &Walls,
    max_overlap: f64,
    place: &dyn Fn(&[usize]) -> String,
) -> anyhow::Result<()> {
    let three_d = !column.dimension.is_quasi2d();
    for (i, x) in p.position.iter().enumerate() {
        let inside = (0.0..=column.width).contains(&x.x)
            && (0.0..=column.height).contains(&x.y)
            && (!three_d || (0.0..=column.depth).contains(&x.z));
        if !inside {
            let extent = if three_d {
                format!(
                    "[0, {:e}] x [0, {:e}] x [0, {:e}] m",
                    column.width, column.height, column.depth
                )
            } else {
                format!("[0, {:e}] x [0, {:e}] m", column.width, column.height)
            };
            anyhow::bail!(
                "{}: particle {} at {} lies outside the column {extent}",
                place(&[i]),
                p.id[i],
                vec_text(*x)
            );
        }
    }
    check_overlaps(p, walls, max_overlap, place)
}

/// Refuses particles that overlap another particle by more than `max_overlap` times the smaller
/// radius, or a wall by more than `max_overlap` times their radius, found over every pair of
/// neighbouring cells of a cell grid (not the neighbour list: the particles of a file, or of a
/// checkpoint, may not be those of its list). `place` as in [`check_initial_particles`].
pub fn check_overlaps(
    p: &Particles,
    walls: &Walls,
    max_overlap: f64,
    place: &dyn Fn(&[usize]) -> String,
) -> anyhow::Result<()> {
    let limit = |fraction: f64| {
        format!(
            "{:.3} % of the smaller radius (limit checks.max_overlap = {} %)",
            100.0 * fraction,
            100.0 * max_overlap
        )
    };
    for w in &walls.walls {
        for i in 0..p.len() {
            let fraction = (p.radius[i] - w.distance(p.position[i])) / p.radius[i];
            if fraction > max_overlap {
                anyhow::bail!(
                    "{}: particle {} overlaps wall {} by {}",
                    place(&[i]),
                    p.id[i],
                    w.name,
                    limit(fraction)
                );
            }
        }
    }
    let r_max = p.radius.iter().copied().fold(0.0, f64::max);
    let grid = CellGrid::new(&p.position, 2.0 * r_max);
    for i in 0..p.len() {
        let mut found: Option<(usize, f64)> = None;
        grid.for_each_near(p.position[i], |j| {
            if j > i && found.is_none() {
                let delta = p.radius[i] + p.radius[j] - (p.position[i] - p.position[j]).length();
                let fraction = delta / p.radius[i].min(p.radius[j]);
                if fraction > max_overlap {
                    found = Some((j, fraction));
                }
            }
        });
        if let Some((j, fraction)) = found {
            anyhow::bail!(
                "{}: particles {} and {} overlap by {}",
                place(&[i, j]),
                p.id[i],
                p.id[j],
                limit(fraction)
            );
        }
    }
    Ok(())
}
