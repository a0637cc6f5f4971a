//! `porosity`: the porosity eps of every gas cell from the particles (docs/physics.md section 1).
//!
//! Each sphere's volume V_p = (4/3) pi R^3 is spread onto the cell centres around its centre with
//! cloud-in-cell (tent, area/volume-weighted) weights that sum to 1, weight falling outside the
//! grid going to the nearest cell: the solid volume given to the cells sums to the particles'
//! volume exactly (conservative), and eps changes continuously as a particle moves.
//!
//! - `Volume` (default, the choice of docs/physics.md section 1): eps = 1 - sum_p w_pc V_p / (dx dy D), D the cell depth
//!   (quasi-2D: D = the column depth; 3D: dz).
//! - `Hoomans` (quasi-2D only): the disc areas pi R^2 are spread instead, eps_2D = 1 - sum w A_p /
//!   (dx dy), and eps = 1 - 2/sqrt(pi sqrt 3) (1 - eps_2D)^1.5.
//!
//! The same is done onto the velocity faces with the face weights (see `field`): the face
//! porosity eps_f = 1 - sum_p w_pf V_p / V_f of the face control volumes, the gas volume fraction
//! of the face momentum and mass fluxes.
//!
//! The gas sees max(eps, min_porosity): a cell may be over-filled by the smoothing near dense
//! packings (and eps -> 0 makes the drag eps^(1-chi) and p = m c^2/eps blow up); the default floor
//! 0.3 lies below every real packing of equal spheres in the quasi-2D convention (hexagonal
//! monolayer with D = d: eps = 1 - pi/(3 sqrt 3) = 0.395), so it acts only on smoothing artefacts.
//! The raw value is kept in `GasField::raw_porosity`.

use super::field::{ChunkDeposit, GasField, Nodes};
use crate::Params;
use crate::parallel::map_chunks;
use crate::state::Particles;
use bevy_ecs::prelude::*;
use serde::{Deserialize, Serialize};

/// How the solid fraction of a cell is defined.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum PorosityMapping {
    /// eps = 1 - sum V_sphere / (dx dy D).
    #[default]
    Volume,
    /// Hoomans et al.: eps = 1 - 2/sqrt(pi sqrt 3) (1 - eps_2D)^1.5 from the disc area fraction.
    Hoomans,
}

/// Parameters of the `porosity` system.
#[derive(Resource, Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Params)]
#[serde(default, deny_unknown_fields)]
pub struct PorosityParams {
    /// `Volume` (eps = 1 - sum V/(dx dy D)) or `Hoomans` (quasi-2D only).
    #[param(unit = "-", default = PorosityMapping::Volume)]
    pub mapping: PorosityMapping,
    /// Lower bound of the porosity the gas sees.
    #[param(unit = "-", default = 0.3, above = 0.0, below = 1.0)]
    pub min_porosity: f64,
}

/// Hoomans mapping of a 2D (area) porosity to a 3D one.
pub fn hoomans(eps_2d: f64) -> f64 {
    let solid = (1.0 - eps_2d).max(0.0);
    1.0 - 2.0 / (std::f64::consts::PI * 3f64.sqrt()).sqrt() * solid * solid.sqrt()
}

/// Solid deposited by the particles: per cell and per face of every active axis.
pub struct SolidDeposit {
    /// Solid volume (Hoomans: disc area) per cell [m^3] ([m^2]).
    pub cells: Vec<f64>,
    /// The same per face of axis a with the face weights.
    pub faces: [Vec<f64>; 3],
}

/// Solid volume (or, for `Hoomans`, disc area) deposited in every cell and on every face: per
/// fixed particle chunk into its own part of the cell and face arrays ([`ChunkDeposit`], in
/// parallel), the parts added in chunk order (deterministic on any thread count). Each sums to the particles' total volume (area).
pub fn deposit_solid(field: &GasField, p: &Particles, mapping: PorosityMapping) -> SolidDeposit {
    if field.grid.n[2] == 1 {
        deposit_solid_k::<4>(field, p, mapping)
    } else {
        deposit_solid_k::<8>(field, p, mapping)
    }
}

fn deposit_solid_k<const K: usize>(
    field: &GasField,
    p: &Particles,
    mapping: PorosityMapping,
) -> SolidDeposit {
    let grid = field.grid;
    let active = [grid.active(0), grid.active(1), grid.active(2)];
    let face_len = |a: usize| if active[a] { grid.faces(a) } else { 0 };
    // Per chunk: each particle's solid amount, cell stencil and face stencils (the cell stencil
    // again on inactive axes, unused), then the parts of the cell and face arrays they reach.
    let parts = map_chunks(p.len(), |range| {
        let stencils: Vec<(f64, Nodes<K>, [Nodes<K>; 3])> = range
            .map(|i| {
                let r = p.radius[i];
                let amount = match mapping {
                    PorosityMapping::Volume => 4.0 / 3.0 * std::f64::consts::PI * r * r * r,
                    PorosityMapping::Hoomans => std::f64::consts::PI * r * r,
                };
                let w = grid.point_weights(p.position[i]);
                let cell: Nodes<K> = grid.cell_nodes(&w);
                let faces = [0, 1, 2].map(|a| {
                    if active[a] {
                        grid.face_nodes(a, &w)
                    } else {
                        cell
                    }
                });
                (amount, cell, faces)
            })
            .collect();
        let mut cells = ChunkDeposit::spanning(stencils.iter().map(|s| &s.1));
        let mut faces = [0, 1, 2].map(|a| {
            ChunkDeposit::spanning(stencils.iter().filter(|_| active[a]).map(|s| &s.2[a]))
        });
        for (amount, cell, face) in &stencils {
            cells.deposit(cell, *amount);
            for a in 0..3 {
                if active[a] {
                    faces[a].deposit(&face[a], *amount);
                }
            }
        }
        (cells, faces)
    });
    let mut total = SolidDeposit {
        cells: vec![0.0; grid.cells()],
        faces: [0, 1, 2].map(|a| vec![0.0; face_len(a)]),
    };
    for (cells, faces) in &parts {
        cells.add_to(&mut total.cells);
        for a in 0..3 {
            if active[a] {
                faces[a].add_to(&mut total.faces[a]);
            }
        }
    }
    total
}

/// Sets `raw_porosity`, `porosity` and `face_porosity` of the field from the particles.
pub fn update_porosity(field: &mut GasField, p: &Particles, params: &PorosityParams) {
    let solid = deposit_solid(field, p, params.mapping);
    let grid = field.grid;
    // Solid per unit measure: volume per volume, or (Hoomans) disc area per cell area.
    let per_volume = |amount: f64, volume: f64| match params.mapping {
        PorosityMapping::Volume => 1.0 - amount / volume,
        PorosityMapping::Hoomans => hoomans(1.0 - amount / (volume / grid.h[2])),
    };
    for c in 0..grid.cells() {
        let eps = per_volume(solid.cells[c], grid.volume());
        field.raw_porosity[c] = eps;
        field.porosity[c] = eps.max(params.min_porosity);
    }
    for a in 0..3 {
        if solid.faces[a].is_empty() {
            continue;
        }
        for ((_, ijk), (eps_f, amount)) in grid
            .faces_ijk(a)
            .zip(field.face_porosity[a].iter_mut().zip(&solid.faces[a]))
        {
            let along = ijk[a];
            *eps_f = per_volume(*amount, grid.face_volume(a, along)).max(params.min_porosity);
        }
    }
}
