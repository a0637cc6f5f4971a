//! [`CoulombList`]: the half Verlet list of the Coulomb cut-off sum, over slots in cell order,
//! cut into chunks of equal cost.

use crate::cell_grid::CellGrid;
use crate::state::Particles;
use glam::DVec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::CHUNK;

/// The half Verlet list of the Coulomb forces, in cell-sorted slots (see the module docs).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CoulombList {
    /// Cut-off r_c \[m\].
    pub cutoff: f64,
    /// Skin \[m\]: pairs within r_c + skin are listed.
    pub skin: f64,
    /// `order[slot]` = particle index.
    pub order: Vec<u32>,
    /// Row a holds `partner[row_start[a]..row_start[a+1]]` (slots b > a, ascending).
    pub row_start: Vec<u32>,
    pub partner: Vec<u32>,
    /// The chunks of rows of the pair loop: chunk c is rows `chunk_start[c]..chunk_start[c+1]`,
    /// `n.div_ceil(CHUNK)` chunks of about equal cost (see [`ROW_COST`]).
    pub chunk_start: Vec<u32>,
    /// Per chunk of rows: one past the largest slot its pairs touch.
    pub window_end: Vec<u32>,
    /// Positions at the last build, in slot order \[m\].
    pub reference_position: Vec<DVec3>,
    /// Number of builds so far.
    pub builds: u64,
}

impl CoulombList {
    pub fn new(cutoff: f64, skin: f64) -> Self {
        CoulombList {
            cutoff,
            skin,
            ..Default::default()
        }
    }

    /// Number of listed pairs.
    pub fn pair_count(&self) -> usize {
        self.partner.len()
    }

    /// True when the list was built (`chunk_start` is set at every build) for these particles
    /// (same count) and no particle moved more than skin/2 since, given the largest squared
    /// displacement \[m^2\].
    pub(super) fn still_valid(&self, p: &Particles, largest_displacement_squared: f64) -> bool {
        let half_skin = 0.5 * self.skin;
        !self.chunk_start.is_empty()
            && self.order.len() == p.len()
            && largest_displacement_squared <= half_skin * half_skin
    }

    /// Rebuilds the list at the current positions.
    pub fn rebuild(&mut self, p: &Particles) {
        let n = p.len();
        let reach = self.cutoff + self.skin;
        let reach2 = reach * reach;
        let grid = CellGrid::new(&p.position, reach);
        let order = grid.order();
        let pos: Vec<DVec3> = order.iter().map(|&i| p.position[i as usize]).collect();
        let rows: Vec<(Vec<u32>, Vec<u32>)> = (0..n.div_ceil(CHUNK))
            .into_par_iter()
            .map(|c| {
                let mut counts = Vec::with_capacity(CHUNK);
                let mut partners = Vec::new();
                for a in c * CHUNK..((c + 1) * CHUNK).min(n) {
                    let before = partners.len();
                    let xa = pos[a];
                    grid.for_each_later_run(xa, a, |range| {
                        for b in range {
                            if b > a && (pos[b] - xa).length_squared() < reach2 {
                                partners.push(b as u32);
                            }
                        }
                    });
                    partners[before..].sort_unstable();
                    counts.push((partners.len() - before) as u32);
                }
                (counts, partners)
            })
            .collect();
        let mut row_start = Vec::with_capacity(n + 1);
        row_start.push(0u32);
        let mut partner = Vec::new();
        for (counts, partners) in rows {
            for c in counts {
                row_start.push(row_start.last().unwrap() + c);
            }
            partner.extend(partners);
        }
        let chunk_start = balanced_chunks(&row_start, n.div_ceil(CHUNK));
        self.window_end = chunk_start
            .windows(2)
            .map(|c| {
                let rows = c[0] as usize..c[1] as usize;
                let reach_end = partner
                    [row_start[rows.start] as usize..row_start[rows.end] as usize]
                    .iter()
                    .max()
                    .map_or(0, |&b| b + 1);
                reach_end.max(rows.end as u32)
            })
            .collect();
        self.chunk_start = chunk_start;
        self.reference_position = pos;
        self.order = grid.cell_order();
        self.row_start = row_start;
        self.partner = partner;
        self.builds += 1;
    }
}

/// Cost of a row of the pair loop beyond its pairs, in pairs (set-up, the last partial group,
/// the lane sums): 7.6 from the minimum chunk times of `bed_coulomb_only` on 1 thread (22.6 us
/// for 256 rows with 11008 pairs, 11.4 us for 196 rows with 5043).
pub const ROW_COST: u64 = 8;

/// `chunks` consecutive chunks of the rows of `row_start` (chunk starts, then the row count)
/// whose costs, pairs + [`ROW_COST`] per row, are as equal as row boundaries allow: on the
/// reference bed the last of 256-row chunks had half the pairs of the others, so on 2 threads
/// one thread waited for the other.
fn balanced_chunks(row_start: &[u32], chunks: usize) -> Vec<u32> {
    let rows = row_start.len() - 1;
    let cost = |a: usize| row_start[a] as u64 + ROW_COST * a as u64;
    let total = cost(rows);
    let mut start = Vec::with_capacity(chunks + 1);
    let mut a = 0;
    for k in 0..chunks as u64 {
        let target = total * k / chunks as u64;
        while cost(a) < target {
            a += 1;
        }
        start.push(a as u32);
    }
    start.push(rows as u32);
    start
}
