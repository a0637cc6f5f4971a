//! The hot state of a run: dense arrays indexed 0..n, plus the tables they refer to. All SI
//! units. The index of a particle may change between steps (renumbering in cell order,
//! [`crate::renumber`]); its `id` never does.

use bevy_ecs::prelude::*;
use glam::DVec3;
use serde::{Deserialize, Serialize};

/// Mechanical and electrical properties of a solid.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Material {
    pub name: String,
    /// Young's modulus E \[Pa\].
    pub youngs_modulus: f64,
    /// Poisson ratio nu [-].
    pub poisson_ratio: f64,
    /// Density rho [kg/m^3].
    pub density: f64,
    /// Coulomb friction coefficient mu [-].
    pub friction: f64,
    /// Work function phi \[V\].
    pub work_function: f64,
}

impl Material {
    /// Shear modulus G = E / (2 (1 + nu)) \[Pa\].
    pub fn shear_modulus(&self) -> f64 {
        self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))
    }

    /// Rayleigh time step dt_R = pi R sqrt(rho/G) / (0.1631 nu + 0.8766) \[s\] for a sphere of
    /// radius `radius` made of this material.
    pub fn rayleigh_time_step(&self, radius: f64) -> f64 {
        std::f64::consts::PI * radius * (self.density / self.shear_modulus()).sqrt()
            / (0.1631 * self.poisson_ratio + 0.8766)
    }
}

/// A particle species: a material and a radius.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Species {
    pub name: String,
    pub material: Material,
    /// Radius R \[m\] of particles inserted of this species.
    pub radius: f64,
}

/// The species of the run; `Particles::species` indexes it.
#[derive(Resource, Clone, Debug, Default, Serialize, Deserialize)]
pub struct SpeciesTable {
    pub species: Vec<Species>,
}

/// Quasi-2D (centres in the x-y plane, the paper's set-up) or full 3D.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Dimension {
    /// Sphere centres at z = 0 with v_z = 0 and only omega_z; gas cells of depth `depth` \[m\].
    Quasi2d { depth: f64 },
    /// Unconstrained spheres in the box [0, width] x [0, height] x [0, depth].
    ThreeD,
}

impl Dimension {
    /// True for a quasi-2D bed (centres in the plane z = 0, motion in x and y, spin about z).
    pub fn is_quasi2d(self) -> bool {
        matches!(self, Dimension::Quasi2d { .. })
    }

    /// Number of translational degrees of freedom D_n (2 or 3), used by the granular temperature.
    pub fn degrees_of_freedom(self) -> usize {
        match self {
            Dimension::Quasi2d { .. } => 2,
            Dimension::ThreeD => 3,
        }
    }
}

/// The column: x in [0, width], y in [0, height] (gravity along -y), depth along z.
#[derive(Resource, Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Column {
    pub width: f64,
    pub height: f64,
    /// Extent along z \[m\]: the gas-cell depth D in quasi-2D, the box depth in 3D.
    pub depth: f64,
    pub dimension: Dimension,
}

/// Time keeping: the DEM step dt \[s\] and the number of steps done.
#[derive(Resource, Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Clock {
    pub dt: f64,
    pub step: u64,
}

impl Clock {
    /// Simulated time t = step * dt \[s\].
    pub fn time(&self) -> f64 {
        self.step as f64 * self.dt
    }
}

/// Softened stiffness: the Young's moduli of the dynamics are the real ones times this factor
/// f (scenario `stiffness_factor`; 1 = real). Models that must see the real material (charging:
/// real contact areas) correct by it.
#[derive(Resource, Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StiffnessFactor(pub f64);

/// Uniform body acceleration g [m/s^2] applied by the integrator (the `gravity` system).
#[derive(Resource, Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Gravity(pub DVec3);

/// Particle state as a struct of arrays, index i = 0..n: the order of insertion or of the input
/// file, or cell order once the neighbour system renumbers (`sort_every`; the `id` follows its
/// particle). `force` and `torque` accumulate during a step and are reset by the integrator.
#[derive(Resource, Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Particles {
    /// Stable identifier (from the input file, or 1..=n on insertion).
    pub id: Vec<u64>,
    /// Index into [`SpeciesTable`].
    pub species: Vec<u16>,
    /// Radius R \[m\].
    pub radius: Vec<f64>,
    /// Mass m \[kg\].
    pub mass: Vec<f64>,
    /// 1/m [1/kg].
    pub inv_mass: Vec<f64>,
    /// 1/I with I = (2/5) m R^2 [1/(kg m^2)].
    pub inv_inertia: Vec<f64>,
    /// Centre position x \[m\].
    pub position: Vec<DVec3>,
    /// Velocity v [m/s] (at the half step of the leapfrog scheme).
    pub velocity: Vec<DVec3>,
    /// Angular velocity omega [rad/s].
    pub angular_velocity: Vec<DVec3>,
    /// Force accumulated this step \[N\].
    pub force: Vec<DVec3>,
    /// Torque accumulated this step [N m].
    pub torque: Vec<DVec3>,
    /// Charge q \[C\].
    pub charge: Vec<f64>,
    /// Work function phi \[V\].
    pub work_function: Vec<f64>,
}

impl Particles {
    pub fn len(&self) -> usize {
        self.position.len()
    }

    pub fn is_empty(&self) -> bool {
        self.position.is_empty()
    }

    /// Appends a particle of `species` at rest, mass and inertia from its radius and density.
    pub fn push(
        &mut self,
        id: u64,
        species_index: u16,
        species: &Species,
        radius: f64,
        position: DVec3,
    ) {
        let mass = species.material.density * 4.0 / 3.0 * std::f64::consts::PI * radius.powi(3);
        self.id.push(id);
        self.species.push(species_index);
        self.radius.push(radius);
        self.mass.push(mass);
        self.inv_mass.push(1.0 / mass);
        self.inv_inertia.push(1.0 / (0.4 * mass * radius * radius));
        self.position.push(position);
        self.velocity.push(DVec3::ZERO);
        self.angular_velocity.push(DVec3::ZERO);
        self.force.push(DVec3::ZERO);
        self.torque.push(DVec3::ZERO);
        self.charge.push(0.0);
        self.work_function.push(species.material.work_function);
    }
}

/// A flat wall: the plane n . x = offset, with n the unit normal pointing into the domain.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Wall {
    pub name: String,
    pub normal: DVec3,
    pub offset: f64,
    pub material: Material,
    /// Grounded conductor: charge flowing into it is booked as charge to ground.
    pub conductive: bool,
}

impl Wall {
    /// Signed distance s = n . x - offset from the wall to a point (positive inside) \[m\].
    #[inline(always)]
    pub fn distance(&self, x: DVec3) -> f64 {
        self.normal.dot(x) - self.offset
    }

    /// A side wall of the column (left, right, front, back): its normal is perpendicular to y,
    /// the column's axis.
    pub fn is_side(&self) -> bool {
        self.normal.y == 0.0
    }
}

/// The walls of the run (few: 3-6 planes).
#[derive(Resource, Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Walls {
    pub walls: Vec<Wall>,
}

/// The other body of a contact.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Partner {
    Particle(u32),
    Wall(u16),
}

/// A contact that ended this step, with the largest contact area S_m [m^2] it reached.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ContactEnd {
    pub i: u32,
    pub partner: Partner,
    pub max_area: f64,
}

/// An increase dS [m^2] of the largest contact area of an ongoing contact this step.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AreaGain {
    pub i: u32,
    pub partner: Partner,
    pub gain: f64,
}

/// Contact events of the current step, written by the contact system in a fixed order (chunk
/// order, then particle order) and read by charge transfer. Recording is switched on by the
/// systems that need it, so that a neutral run pays nothing.
#[derive(Resource, Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ContactEvents {
    pub record_ends: bool,
    pub record_area_gains: bool,
    pub ended: Vec<ContactEnd>,
    pub area_gains: Vec<AreaGain>,
}

/// Contact counters: current contacts and cumulative collisions (contacts begun).
#[derive(Resource, Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ContactStats {
    /// Particle-particle contacts touching now.
    pub particle_contacts: u64,
    /// Particle-wall contacts touching now.
    pub wall_contacts: u64,
    /// Cumulative particle-particle collisions (contacts begun).
    pub particle_collisions: u64,
    /// Cumulative particle-wall collisions.
    pub wall_collisions: u64,
}

/// Held forces: forces that a system recomputes every k DEM steps (multi-rate: Coulomb, image, gas
/// drag) and that act on every step. Each such system holds its latest force here under its name
/// ([`HeldForces::refresh`]) instead of adding it to [`Particles::force`] on every step; the
/// integration pass adds their sum to the particle forces chunk by chunk inside its parallel loop.
/// (One serial pass per system per step cost about 4 % of the chargeable step on 2 threads:
/// doubling the three passes slowed `chargeable_50` by 2.5 % on 1 thread, 3.6 % on 2.) A component
/// system (see `components`) therefore sees in `Force` the forces added so far without the held
/// ones.
///
/// Derived state, not persisted: a source holds its force again when its entry does not match
/// it in length (the first step, a restart, a renumbering, which clears every entry).
#[derive(Resource, Clone, Debug, Default, PartialEq)]
pub struct HeldForces {
    /// (source name, its force by particle index \[N\]), in the order first held.
    sources: Vec<(&'static str, Vec<DVec3>)>,
    /// The sum of the sources, in that order \[N\] ...
    total: Vec<DVec3>,
    /// ... unless a source changed since it was taken.
    stale: bool,
}

impl HeldForces {
    /// Holds `force` (by particle index) as the force of source `name` from now on, when it
    /// `changed` or is not held yet for as many particles.
    pub fn refresh(&mut self, name: &'static str, changed: bool, force: &[DVec3]) {
        match self.sources.iter_mut().find(|(s, _)| *s == name) {
            Some((_, held)) if changed || held.len() != force.len() => {
                held.clear();
                held.extend_from_slice(force);
            }
            Some(_) => return,
            None => self.sources.push((name, force.to_vec())),
        }
        self.stale = true;
    }

    /// The sum of the held forces by particle index, the sources added in the order they were
    /// first held (`None` when nothing is held for `n` particles).
    pub fn total(&mut self, n: usize) -> Option<&[DVec3]> {
        if self.stale {
            self.total.clear();
            self.total.resize(n, DVec3::ZERO);
            for (_, f) in self.sources.iter().filter(|(_, f)| f.len() == n) {
                for (t, f) in self.total.iter_mut().zip(f) {
                    *t += *f;
                }
            }
            self.stale = false;
        }
        (self.total.len() == n && !self.sources.is_empty()).then_some(&self.total[..])
    }

    /// The held forces by source: (source name, its force by particle index \[N\]), in the
    /// order first held (read only; the blow-up check scans them for non-finite values).
    pub fn sources(&self) -> impl Iterator<Item = (&'static str, &[DVec3])> {
        self.sources.iter().map(|(name, f)| (*name, &f[..]))
    }

    /// Forgets every held force (their sources hold them again on their next step).
    pub fn clear(&mut self) {
        *self = HeldForces::default();
    }
}
