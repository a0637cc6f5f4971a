//! # triboflow-systems
//!
//! Components, resources and physics systems of triboflow. Pure computation: no files, no CLI.
//!
//! The hot state of a run lives in dense, index-ordered arrays held as ECS resources
//! ([`state::Particles`], [`neighbour::NeighbourList`], ...). Every physical effect is a bevy
//! system over those arrays, placed in one of the ordered [`StepSet`]s below; the ECS entities
//! (particles, walls, gas cells, see [`components`]) mirror the arrays and are synchronised at the
//! diagnostics rate (per-step gather/scatter through queries would cost more than the whole
//! contact step).
//!
//! One DEM step runs the sets in this order:
//!
//! 1. [`StepSet::NeighbourGrid`]  - cell grid and Verlet list with a skin
//! 2. [`StepSet::ContactForces`]  - Hertz + Mindlin-Deresiewicz contacts (particles and walls)
//! 3. [`StepSet::ChargeTransfer`] - contact electrification
//! 4. [`StepSet::Electrostatics`] - Coulomb and image forces
//! 5. [`StepSet::DragCoupling`]   - gas-particle forces and momentum sources
//! 6. [`StepSet::GasUpdate`]      - the volume-averaged gas
//! 7. [`StepSet::BodyForces`]     - user force systems, external fields
//! 8. [`StepSet::Integration`]    - leapfrog (velocity Verlet) update, constraint, force reset;
//!    the integrator gets every force of the step through one contract, [`forces::StepForces`]
//! 9. [`StepSet::Diagnostics`]    - observables, component synchronisation

use bevy_ecs::schedule::SystemSet;
use serde::{Deserialize, Serialize};

// The modules in the order of the step. First the state every phase works on, and the
// contract through which the forces reach the integrator:
pub mod components;
pub mod forces;
pub mod parallel;
pub mod params;
pub mod renumber;
pub mod state;

// 1. neighbour grid
pub mod cell_grid;
pub mod neighbour;

// 2. contact forces
pub mod contact;

// 3. charge transfer
pub mod charging;

// 4. Coulomb and image forces (cut-off sum with image charges; the whole grounded column)
pub mod coulomb_column;
pub mod electrostatics;

// 5.-6. drag coupling and the gas update
pub mod gas;

// 7. body forces: gravity is the acceleration `state::Gravity`, applied by the integrator; user
// force fields are plug-ins (examples/plugins).

// 8. integration
pub mod integrate;

// 9. diagnostics
pub mod diagnostics;

pub use glam::DVec3;
pub use params::{ParamDoc, Params};
/// `#[derive(Params)]`: see [`params`] and the derive's crate docs.
pub use triboflow_params_derive::Params;

// The derive's code names this crate `::triboflow_systems`, here too.
extern crate self as triboflow_systems;

/// The ordered phases of one DEM step (see the crate docs).
#[derive(
    SystemSet, Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize,
)]
pub enum StepSet {
    NeighbourGrid,
    ContactForces,
    ChargeTransfer,
    Electrostatics,
    DragCoupling,
    GasUpdate,
    BodyForces,
    Integration,
    Diagnostics,
}

impl StepSet {
    /// All sets in step order.
    pub const ORDER: [StepSet; 9] = [
        StepSet::NeighbourGrid,
        StepSet::ContactForces,
        StepSet::ChargeTransfer,
        StepSet::Electrostatics,
        StepSet::DragCoupling,
        StepSet::GasUpdate,
        StepSet::BodyForces,
        StepSet::Integration,
        StepSet::Diagnostics,
    ];

    /// Human-readable name of the phase.
    pub fn label(self) -> &'static str {
        match self {
            StepSet::NeighbourGrid => "neighbour grid",
            StepSet::ContactForces => "contact forces",
            StepSet::ChargeTransfer => "charge transfer",
            StepSet::Electrostatics => "Coulomb and image forces",
            StepSet::DragCoupling => "drag coupling",
            StepSet::GasUpdate => "gas update",
            StepSet::BodyForces => "body forces",
            StepSet::Integration => "integration",
            StepSet::Diagnostics => "diagnostics",
        }
    }
}

/// Vacuum permittivity eps0 [F/m].
pub const EPSILON_0: f64 = 8.854_187_812_8e-12;
