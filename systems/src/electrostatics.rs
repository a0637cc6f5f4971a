//! `coulomb_cutoff` and `image_force`: electrostatic forces between charged particles and with
//! grounded conducting walls (docs/physics.md section 4).
//!
//! - Coulomb, point charges at the centres, direct truncation at r_c:
//!   F_ij = q_i q_j / (4 pi eps0 r^2) n_ij for r < r_c (force on j, n_ij the unit vector from i to
//!   j: repulsive for like charges). In quasi-2D these are the forces of 3D spheres in the plane.
//! - Image force of a conducting wall at centre-to-wall distance s < r_c:
//!   |F| = q^2 / (4 pi eps0 (2 s)^2), towards the wall.
//!
//! Both may be recomputed every k DEM steps only (multi-rate, the scenario entry's `every`): the
//! force of the last update is stored ([`CoulombState::force`], [`ImageState::force`]) and added
//! to the particle forces on every step.
//!
//! ## Coulomb neighbour structure and kernel
//!
//! [`CoulombList`] is a half Verlet list over a cell grid of cell size r_c + skin, rebuilt when
//! the largest displacement since the last build exceeds half the skin. At a build the particles
//! are ordered by cell ("slots", `order[slot] = particle index`) so that the partners of a slot lie
//! close to it in memory; each row lists the partner slots b > a within r_c + skin, ascending, and
//! the rows are cut into `n / CHUNK` (rounded up) chunks of about equal cost, fixed by the list
//! (independent of the thread count). At an update the positions and charges are gathered into slot
//! order (one 32-byte record per slot), which also measures the displacements for the rebuild
//! check; the pair loop runs over the chunks of rows, in parallel. Each chunk adds the force on its
//! own rows and on their partners into a private window of slots `[chunk start, window_end)`; the
//! force on slot s is then the sum, in chunk order, of the windows that hold it, done per chunk of
//! slots as one contiguous run per window (in parallel), and the force on particle i that of its
//! slot. (The earlier sum particle by particle jumped between windows with a branch per window: 18
//! us of a 241 us update on 1 thread, 7-10 us this way; test `bed_coulomb_only`, minimum over 3000
//! updates. The gather and the final copy are serial loops: in parallel chunks the gather took
//! 4.4-5.0 us on 1 thread and 4.4-8.8 us on 2, serial 3.7-4.4 us.) The force on row a from its own
//! row is accumulated in L partial sums (pair k into lane k mod L) added in a fixed tree. Every sum
//! therefore has a fixed order: results are bit-identical on any thread count, without atomics.
//! Each pair's force is computed once and applied with opposite signs to the two particles, so
//! Newton's third law holds exactly pair by pair.
//!
//! The inner loop has no branch beyond the cut-off mask: the pair coefficient is
//! `select(0 < r^2 < r_c^2, k_e q_a q_b / (r^2 sqrt(r^2)), 0)`, with the correctly rounded square
//! root and division, so that every kernel gives the same bits. On this machine's AMD EPYC cores
//! that is 1.75x faster than the divider-free inverse square root (bit-level seed, four Newton
//! steps) it replaced, whose chain of 12 dependent operations the loop waited on (test
//! `bed_coulomb_only`, best of 5: 906 -> 517 us per update on 1 thread). It runs 4 pairs at a
//! time with AVX2 (+FMA),
//! detected at run time, else portable code of the same bits; 8 at a time with AVX-512 on
//! request (see `RowKernel::detect`). Each vector kernel gives the same bits as the portable code
//! of its lane count, and has a planar variant that skips the z terms (all exactly zero) when
//! every record has the same z.
//!
//! ## What bounds the update
//!
//! The square root and the division alone, 4 pairs per AVX2 instruction from precomputed r^2, are
//! the divider's throughput, the floor of any f64 kernel with this coefficient (criterion
//! `coulomb_divider_floor`). The pair loop runs at about 2 x that floor because each group's chain
//! (gather, r^2, square root, division, force, window update; about 65 cycles by the
//! instructions' latencies) is longer than the machine can overlap with the next groups. The
//! figures, and the alternatives measured and not kept (software pipelining, two passes per block
//! of groups, an f32 coefficient with a Newton step, clusters of Morton-ordered slots), are in
//! docs/PERFORMANCE.md ("What bounds the Coulomb update").

use crate::EPSILON_0;
use crate::parallel::{split_at_bounds, thread_share};
use crate::renumber::{Permutation, Renumber};
use crate::state::{Clock, HeldForces, Particles, Walls};
use bevy_ecs::prelude::*;
use glam::DVec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Coulomb constant k_e = 1 / (4 pi eps0) [N m^2 / C^2].
pub const COULOMB_CONSTANT: f64 = 1.0 / (4.0 * std::f64::consts::PI * EPSILON_0);

/// Rows of the Coulomb list per parallel chunk (fixed: independent of the thread count).
pub const CHUNK: usize = 256;

/// Coulomb force on particle j from particle i: q_i q_j / (4 pi eps0 r^2) n_ij \[N\], with
/// `d = x_j - x_i` (the formula, for tests and references).
pub fn coulomb_pair_force(q_i: f64, q_j: f64, d: DVec3) -> DVec3 {
    let r2 = d.length_squared();
    COULOMB_CONSTANT * q_i * q_j / r2 * (d / r2.sqrt())
}

/// Image force on a charge q at distance s from a grounded plane of unit normal `normal`
/// (pointing into the domain): -q^2 / (4 pi eps0 (2 s)^2) n \[N\].
pub fn image_pair_force(q: f64, s: f64, normal: DVec3) -> DVec3 {
    -(COULOMB_CONSTANT * q * q / (4.0 * s * s)) * normal
}

/// How the cut-off radius is given.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Cutoff {
    /// r_c in units of the largest particle radius of the species table.
    Radii(f64),
    /// r_c in metres.
    Absolute(f64),
}

impl Default for Cutoff {
    fn default() -> Self {
        Cutoff::Radii(10.0)
    }
}

impl Cutoff {
    /// r_c \[m\] given the largest particle radius.
    pub fn resolve(self, max_radius: f64) -> f64 {
        match self {
            Cutoff::Radii(k) => k * max_radius,
            Cutoff::Absolute(r) => r,
        }
    }

    pub fn validate(self) -> Result<(), String> {
        let v = match self {
            Cutoff::Radii(v) | Cutoff::Absolute(v) => v,
        };
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(format!("`cutoff` must be finite and > 0, got {v}"))
        }
    }
}

/// Parameters of the `coulomb_cutoff` system.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CoulombCutoff {
    /// Cut-off radius r_c: `Radii(10.0)` (default, the paper's 10 particle radii) or
    /// `Absolute(metres)`.
    pub cutoff: Cutoff,
    /// Verlet skin \[m\] of the Coulomb list as a fraction of r_c (default 0.05: the list holds
    /// pairs within 1.05 r_c and is rebuilt after a displacement of 0.025 r_c).
    pub skin_fraction: f64,
}

impl Default for CoulombCutoff {
    fn default() -> Self {
        CoulombCutoff {
            cutoff: Cutoff::default(),
            skin_fraction: 0.05,
        }
    }
}

impl CoulombCutoff {
    pub fn validate(&self) -> Result<(), String> {
        self.cutoff.validate()?;
        if !(self.skin_fraction.is_finite() && self.skin_fraction > 0.0) {
            return Err(format!(
                "`skin_fraction` must be finite and > 0, got {}",
                self.skin_fraction
            ));
        }
        Ok(())
    }
}

/// Parameters of the `image_force` system.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImageForce {
    /// Cut-off on the centre-to-wall distance s (same convention and default as Coulomb's).
    pub cutoff: Cutoff,
}

impl ImageForce {
    pub fn validate(&self) -> Result<(), String> {
        self.cutoff.validate()
    }
}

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
    fn still_valid(&self, p: &Particles, largest_displacement_squared: f64) -> bool {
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
        let grid = SlotGrid::new(&p.position, reach);
        let order = &grid.order;
        let pos: Vec<DVec3> = order.iter().map(|&i| p.position[i as usize]).collect();
        let rows: Vec<(Vec<u32>, Vec<u32>)> = (0..n.div_ceil(CHUNK))
            .into_par_iter()
            .map(|c| {
                let mut counts = Vec::with_capacity(CHUNK);
                let mut partners = Vec::new();
                for a in c * CHUNK..((c + 1) * CHUNK).min(n) {
                    let before = partners.len();
                    let xa = pos[a];
                    grid.for_each_later_cell(xa, a, |range| {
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
        self.order = grid.order;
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

/// A cell grid whose cells are contiguous runs of slots (particles sorted by cell).
struct SlotGrid {
    origin: DVec3,
    inv_cell: f64,
    dims: [usize; 3],
    cell_start: Vec<u32>,
    order: Vec<u32>,
}

impl SlotGrid {
    fn new(position: &[DVec3], cell: f64) -> Self {
        let n = position.len();
        let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
        for x in position {
            lo = lo.min(*x);
            hi = hi.max(*x);
        }
        if n == 0 {
            (lo, hi) = (DVec3::ZERO, DVec3::ZERO);
        }
        let extent = hi - lo;
        let mut cell = cell.max(1e-300);
        let count = |c: f64| -> [usize; 3] {
            [0, 1, 2].map(|k| ((extent[k] / c).floor() as usize + 1).max(1))
        };
        let mut dims = count(cell);
        while dims[0] * dims[1] * dims[2] > 8 * n + 64 {
            cell *= 1.5;
            dims = count(cell);
        }
        let mut grid = SlotGrid {
            origin: lo,
            inv_cell: 1.0 / cell,
            dims,
            cell_start: vec![0; dims[0] * dims[1] * dims[2] + 1],
            order: vec![0; n],
        };
        let cells: Vec<usize> = position
            .iter()
            .map(|x| grid.cell_of(grid.coords(*x)))
            .collect();
        for &c in &cells {
            grid.cell_start[c + 1] += 1;
        }
        for c in 0..grid.cell_start.len() - 1 {
            grid.cell_start[c + 1] += grid.cell_start[c];
        }
        let mut fill = grid.cell_start.clone();
        for (i, &c) in cells.iter().enumerate() {
            grid.order[fill[c] as usize] = i as u32;
            fill[c] += 1;
        }
        grid
    }

    fn coords(&self, x: DVec3) -> [usize; 3] {
        let r = (x - self.origin) * self.inv_cell;
        [0, 1, 2].map(|k| (r[k].max(0.0) as usize).min(self.dims[k] - 1))
    }

    fn cell_of(&self, c: [usize; 3]) -> usize {
        (c[2] * self.dims[1] + c[1]) * self.dims[0] + c[0]
    }

    /// Calls `f(slots)` for the slot runs of the neighbouring cells of `x` that can hold slots
    /// after `slot` (cells of index >= the own cell), each row of cells as one run.
    fn for_each_later_cell(
        &self,
        x: DVec3,
        slot: usize,
        mut f: impl FnMut(std::ops::Range<usize>),
    ) {
        let c = self.coords(x);
        let range = |k: usize| c[k].saturating_sub(1)..=(c[k] + 1).min(self.dims[k] - 1);
        for cz in range(2) {
            for cy in range(1) {
                let row = self.cell_of([0, cy, cz]);
                let (first, last) = (
                    row + c[0].saturating_sub(1),
                    row + (c[0] + 1).min(self.dims[0] - 1),
                );
                let start = (self.cell_start[first] as usize).max(slot + 1);
                let end = self.cell_start[last + 1] as usize;
                if start < end {
                    f(start..end);
                }
            }
        }
    }
}

/// State of the `coulomb_cutoff` system: its list and the force of the last update. Persisted in
/// checkpoints, so that a restart continues bit-identically.
#[derive(Resource, Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CoulombState {
    /// Update period k [DEM steps].
    pub every: u64,
    pub list: CoulombList,
    /// Coulomb force of the last update, by particle index \[N\].
    pub force: Vec<DVec3>,
    /// Number of updates so far.
    pub updates: u64,
    #[serde(skip)]
    scratch: Scratch,
}

/// Four doubles on a 32-byte boundary: (x, y, z, q) of a slot, or (F_x, F_y, F_z, 0).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[repr(C, align(32))]
struct Quad([f64; 4]);

/// Hot arrays reused across updates (not persisted).
#[derive(Clone, Debug, Default, PartialEq)]
struct Scratch {
    /// (x, y, z, q) in slot order.
    record: Vec<Quad>,
    /// Per-chunk force windows.
    windows: Vec<Vec<Quad>>,
    /// The force on each slot (the windows summed).
    by_slot: Vec<Quad>,
    /// `slot[i]`: the slot of particle i (the inverse of [`CoulombList::order`]) ...
    slot: Vec<u32>,
    /// ... of the list build with this number (`CoulombList::builds`; 0: none yet).
    slot_build: u64,
}

impl CoulombState {
    pub fn new(cutoff: f64, skin: f64, every: u64) -> Self {
        CoulombState {
            every: every.max(1),
            list: CoulombList::new(cutoff, skin),
            ..Default::default()
        }
    }

    /// Recomputes [`CoulombState::force`] at the current positions and charges, rebuilding the
    /// list first when it is empty or some particle moved more than skin/2 since its build
    /// (found by the gather of the positions, which then runs again on the new list).
    pub fn update(&mut self, p: &Particles) {
        let mut gathered = self.scratch.gather(&self.list, p);
        if !self
            .list
            .still_valid(p, gathered.largest_displacement_squared)
        {
            self.list.rebuild(p);
            gathered = self.scratch.gather(&self.list, p);
        }
        pair_forces(
            &self.list,
            RowKernel::detect(),
            gathered.planar,
            &mut self.scratch,
            &mut self.force,
        );
        self.updates += 1;
    }
}

/// What [`Scratch::gather`] found.
struct Gathered {
    /// All records have the same z (quasi-2D: every dz = 0 exactly, so the vector kernels skip
    /// the z terms, which leaves every result bit-identical: fma(0, 0, t) = t, s * 0 adds +-0).
    planar: bool,
    /// Largest squared displacement since the list build \[m^2\] (infinite when the list does
    /// not match the particles).
    largest_displacement_squared: f64,
}

impl Scratch {
    /// Gathers positions and charges into slot order (one serial pass, no slower than parallel
    /// chunks: see the module docs), measuring the displacements on the way.
    fn gather(&mut self, list: &CoulombList, p: &Particles) -> Gathered {
        let (n, order) = (p.len(), &list.order);
        if order.len() != n || list.reference_position.len() != n {
            return Gathered {
                planar: false,
                largest_displacement_squared: f64::INFINITY,
            };
        }
        self.record.resize(n, Quad::default());
        let z0 = order.first().map_or(0.0, |&i| p.position[i as usize].z);
        let (mut planar, mut largest) = (true, 0.0f64);
        let slots = self
            .record
            .iter_mut()
            .zip(order)
            .zip(&list.reference_position);
        for ((r, &i), x0) in slots {
            let (x, q) = (p.position[i as usize], p.charge[i as usize]);
            *r = Quad([x.x, x.y, x.z, q]);
            planar &= x.z == z0;
            largest = largest.max((x - *x0).length_squared());
        }
        if self.slot_build != list.builds || self.slot.len() != n {
            self.slot = Permutation::new(order.clone()).old_to_new;
            self.slot_build = list.builds;
        }
        Gathered {
            planar,
            largest_displacement_squared: largest,
        }
    }
}

/// Coulomb forces of all listed pairs within r_c into `out` (by particle index), from the
/// records of the last [`Scratch::gather`].
fn pair_forces(
    list: &CoulombList,
    kernel: RowKernel,
    planar: bool,
    scratch: &mut Scratch,
    out: &mut Vec<DVec3>,
) {
    let n = list.order.len();
    out.resize(n, DVec3::ZERO);
    let bounds = &list.chunk_start;
    let chunks = bounds.len() - 1;
    scratch.windows.resize(chunks, Vec::new());
    let rc2 = list.cutoff * list.cutoff;
    let record = &scratch.record;
    scratch
        .windows
        .par_iter_mut()
        .enumerate()
        .with_min_len(thread_share(chunks))
        .for_each(|(c, window)| {
            let (start, end) = (bounds[c] as usize, bounds[c + 1] as usize);
            window.clear();
            window.resize(list.window_end[c] as usize - start, Quad::default());
            for a in start..end {
                let row = &list.partner[list.row_start[a] as usize..list.row_start[a + 1] as usize];
                kernel.run(record, row, a, start, rc2, planar, window);
            }
        });
    // The force on slot s: the windows that hold it, summed in chunk order (from the first
    // window that reaches s's chunk to s's own), each window's overlap with a chunk of slots
    // added as one contiguous run.
    let (windows, window_end) = (&scratch.windows, &list.window_end);
    scratch.by_slot.resize(n, Quad::default());
    let slot_bounds: Vec<usize> = bounds.iter().map(|&b| b as usize).collect();
    split_at_bounds(&mut scratch.by_slot, &slot_bounds)
        .into_par_iter()
        .enumerate()
        .with_min_len(thread_share(chunks))
        .for_each(|(d, sum)| {
            let start = slot_bounds[d];
            sum.fill(Quad::default());
            for c in (0..=d).filter(|&c| window_end[c] as usize > start) {
                let w = &windows[c][start - slot_bounds[c]..];
                for (s, w) in sum.iter_mut().zip(w) {
                    for k in 0..4 {
                        s.0[k] += w.0[k];
                    }
                }
            }
        });
    let by_slot = &scratch.by_slot;
    for (f, &s) in out.iter_mut().zip(&scratch.slot) {
        let w = by_slot[s as usize].0;
        *f = DVec3::new(w[0], w[1], w[2]);
    }
}

/// The pair kernel of one row. The vector kernels do the same IEEE operations in the same order
/// as [`row_forces`] with the same lane count, so each gives the bits of its portable twin; the
/// lane count (the grouping of the partial sums of the force on a) is 8 with AVX-512, 4 with
/// AVX2, so those two differ in round-off (runs are bit-identical on any thread count, not
/// across CPU generations).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum RowKernel {
    Portable4,
    Portable8,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

impl RowKernel {
    /// The default kernel: 4 lanes, with AVX2 + FMA where the CPU has them, else the portable
    /// code of the same bits, so the forces are bit-identical on every machine. AVX-512 (8 lanes,
    /// other round-off) only on request: on a Skylake-SP core 512-bit arithmetic clocks the core
    /// down and slows the rest of the step (docs/PERFORMANCE.md, "AVX-512 Coulomb kernel").
    /// `TRIBOFLOW_COULOMB_KERNEL=portable|portable4|avx2|avx512` forces one, for measurements.
    fn detect() -> Self {
        let forced = std::env::var("TRIBOFLOW_COULOMB_KERNEL").ok();
        #[cfg(target_arch = "x86_64")]
        {
            let avx2 = is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma");
            let avx512 = is_x86_feature_detected!("avx512f");
            match forced.as_deref() {
                Some("portable") => return RowKernel::Portable8,
                Some("avx512") if avx512 => return RowKernel::Avx512,
                Some("portable4") => return RowKernel::Portable4,
                _ if avx2 => return RowKernel::Avx2,
                _ => {}
            }
        }
        match forced.as_deref() {
            Some("portable") => RowKernel::Portable8,
            _ => RowKernel::Portable4,
        }
    }

    /// The portable kernel that gives the same bits as this one.
    #[cfg(test)]
    fn portable_twin(self) -> Self {
        match self {
            RowKernel::Portable4 => RowKernel::Portable4,
            #[cfg(target_arch = "x86_64")]
            RowKernel::Avx2 => RowKernel::Portable4,
            _ => RowKernel::Portable8,
        }
    }

    /// Runs row `a`; `planar`: every record has the same z (the vector kernels may skip z).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn run(
        self,
        record: &[Quad],
        row: &[u32],
        a: usize,
        base: usize,
        rc2: f64,
        planar: bool,
        window: &mut [Quad],
    ) {
        match self {
            RowKernel::Portable4 => row_forces::<4>(record, row, a, base, rc2, window),
            RowKernel::Portable8 => row_forces::<8>(record, row, a, base, rc2, window),
            // SAFETY: the features were detected at run time; `row` holds slots < record.len()
            // whose offsets from `base` (and a's) index the window (see `coulomb_forces`).
            #[cfg(target_arch = "x86_64")]
            RowKernel::Avx2 if planar => unsafe {
                avx2::row_forces::<true>(record, row, a, base, rc2, window)
            },
            #[cfg(target_arch = "x86_64")]
            RowKernel::Avx2 => unsafe {
                avx2::row_forces::<false>(record, row, a, base, rc2, window)
            },
            #[cfg(target_arch = "x86_64")]
            RowKernel::Avx512 if planar => unsafe {
                avx512::row_forces::<true>(record, row, a, base, rc2, window)
            },
            #[cfg(target_arch = "x86_64")]
            RowKernel::Avx512 => unsafe {
                avx512::row_forces::<false>(record, row, a, base, rc2, window)
            },
        }
    }
}

/// The pairs of row a: force +F on each partner b and -F on a, with
/// F = select(0 < r^2 < rc^2, (k_e q_a q_b) / (r^2 sqrt(r^2)), 0) (x_b - x_a).
/// The force on a is accumulated in L partial sums (pair k of the row into lane k mod L), added
/// in a fixed tree at the end of the row.
#[inline(always)]
fn row_forces<const L: usize>(
    record: &[Quad],
    row: &[u32],
    a: usize,
    base: usize,
    rc2: f64,
    window: &mut [Quad],
) {
    let ra = record[a].0;
    let qa = ra[3] * COULOMB_CONSTANT;
    let mut acc = [[0.0f64; L]; 3];
    for (k, &b) in row.iter().enumerate() {
        let rb = record[b as usize].0;
        let (dx, dy, dz) = (rb[0] - ra[0], rb[1] - ra[1], rb[2] - ra[2]);
        let r2 = dz.mul_add(dz, dy.mul_add(dy, dx * dx));
        let s = (qa * rb[3]) / (r2 * r2.sqrt());
        let s = if r2 < rc2 && r2 > 0.0 { s } else { 0.0 };
        let f = [s * dx, s * dy, s * dz];
        let w = &mut window[b as usize - base].0;
        for c in 0..3 {
            w[c] += f[c];
            acc[c][k % L] += f[c];
        }
    }
    let w = &mut window[a - base].0;
    for c in 0..3 {
        w[c] -= lane_sum(&acc[c]);
    }
}

/// Sum of L = 4 or 8 lanes in a fixed tree: (l0 + l1) + (l2 + l3) [+ ((l4 + l5) + (l6 + l7))].
#[inline(always)]
fn lane_sum<const L: usize>(l: &[f64; L]) -> f64 {
    let four = |o: usize| (l[o] + l[o + 1]) + (l[o + 2] + l[o + 3]);
    if L == 8 { four(0) + four(4) } else { four(0) }
}

/// The slots of lanes k..k+L of a row, the missing ones (past the row's end) filled with a, whose
/// self-pair has r^2 = 0 and is masked out.
#[inline(always)]
fn group_slots<const L: usize>(row: &[u32], k: usize, a: usize) -> [usize; L] {
    // A whole group (all but the row's last) with one bounds check, not one per lane.
    if let Some(whole) = row.get(k..k + L) {
        return std::array::from_fn(|l| whole[l] as usize);
    }
    let mut g = [a; L];
    for (l, slot) in g.iter_mut().enumerate() {
        if let Some(&b) = row.get(k + l) {
            *slot = b as usize;
        }
    }
    g
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{COULOMB_CONSTANT, Quad, group_slots, lane_sum};
    use std::arch::x86_64::*;

    /// The two doubles at offset `o` of the records of slots `lo` and `hi`, as (lo, hi) halves of
    /// one vector. Built from 128-bit loads and an insert: on this machine's cores (AMD Zen) a
    /// cross-half shuffle of 256-bit vectors (`vperm2f128`) costs 8 micro-ops, and the 4x4
    /// transposes of the record loads and force stores needed seven of them per 4 pairs (with
    /// them the update took 563 us instead of 517, test `bed_coulomb_only`, best of 5).
    ///
    /// # Safety
    /// AVX2; `lo` and `hi` index the records at `rec`, `o` is 0 or 2.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn halves(rec: *const f64, lo: usize, hi: usize, o: usize) -> __m256d {
        // SAFETY: the caller's contract; records are 32-byte aligned, so offsets 0 and 2 are
        // 16-byte aligned.
        unsafe {
            let low = _mm256_castpd128_pd256(_mm_load_pd(rec.add(4 * lo + o)));
            _mm256_insertf128_pd(low, _mm_load_pd(rec.add(4 * hi + o)), 1)
        }
    }

    /// Adds the low half of `v` to the two doubles at offset `o` of window slot `lo` and the high
    /// half to those of slot `hi` (the inverse of [`halves`]).
    ///
    /// # Safety
    /// AVX2; `lo` and `hi` index the window at `win`, `o` is 0 or 2.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn add_halves(win: *mut f64, lo: usize, hi: usize, o: usize, v: __m256d) {
        // SAFETY: the caller's contract; window quads are 32-byte aligned.
        unsafe {
            for (slot, half) in [
                (lo, _mm256_castpd256_pd128(v)),
                (hi, _mm256_extractf128_pd(v, 1)),
            ] {
                let w = win.add(4 * slot + o);
                _mm_store_pd(w, _mm_add_pd(_mm_load_pd(w), half));
            }
        }
    }

    /// [`super::row_forces`]`::<4>` on 4-wide vectors. `PLANAR`: all records have the same z,
    /// so the z terms (all exactly zero) are skipped, with identical results.
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA; every slot of `row` must index `record`, and `slot - base`
    /// (also for `a`) must index `window`.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn row_forces<const PLANAR: bool>(
        record: &[Quad],
        row: &[u32],
        a: usize,
        base: usize,
        rc2: f64,
        window: &mut [Quad],
    ) {
        let rec = record.as_ptr() as *const f64;
        let win = window.as_mut_ptr() as *mut f64;
        let ra = record[a].0;
        let (xa, ya, za) = (
            _mm256_set1_pd(ra[0]),
            _mm256_set1_pd(ra[1]),
            _mm256_set1_pd(ra[2]),
        );
        let qa = _mm256_set1_pd(ra[3] * COULOMB_CONSTANT);
        let rc2 = _mm256_set1_pd(rc2);
        let zero = _mm256_setzero_pd();
        let (mut ax, mut ay, mut az) = (zero, zero, zero);
        for k in (0..row.len()).step_by(4) {
            let b = group_slots::<4>(row, k, a);
            // SAFETY (whole block): the slots index `record` and the window (caller's contract);
            // `Quad` is 32-byte aligned.
            unsafe {
                // Halves of the records: (x, y) at offset 0, (z, q) at offset 2 of each Quad.
                let xy02 = halves(rec, b[0], b[2], 0); // x0 y0 x2 y2
                let xy13 = halves(rec, b[1], b[3], 0); // x1 y1 x3 y3
                let zq02 = halves(rec, b[0], b[2], 2); // z0 q0 z2 q2
                let zq13 = halves(rec, b[1], b[3], 2); // z1 q1 z3 q3
                let dx = _mm256_sub_pd(_mm256_unpacklo_pd(xy02, xy13), xa);
                let dy = _mm256_sub_pd(_mm256_unpackhi_pd(xy02, xy13), ya);
                let q = _mm256_unpackhi_pd(zq02, zq13);
                let d2 = _mm256_fmadd_pd(dy, dy, _mm256_mul_pd(dx, dx));
                // Planar: dz = 0 exactly, fma(0, 0, d2) = d2 and the z force is +-0, which
                // leaves the (zero) z sums unchanged.
                let (dz, d2) = if PLANAR {
                    (zero, d2)
                } else {
                    let dz = _mm256_sub_pd(_mm256_unpacklo_pd(zq02, zq13), za);
                    (dz, _mm256_fmadd_pd(dz, dz, d2))
                };
                let r3 = _mm256_mul_pd(d2, _mm256_sqrt_pd(d2));
                let s = _mm256_div_pd(_mm256_mul_pd(qa, q), r3);
                let inside = _mm256_and_pd(
                    _mm256_cmp_pd(d2, rc2, _CMP_LT_OQ),
                    _mm256_cmp_pd(d2, zero, _CMP_GT_OQ),
                );
                let s = _mm256_and_pd(s, inside);
                let (fx, fy) = (_mm256_mul_pd(s, dx), _mm256_mul_pd(s, dy));
                ax = _mm256_add_pd(ax, fx);
                ay = _mm256_add_pd(ay, fy);
                let u02 = _mm256_unpacklo_pd(fx, fy); // fx0 fy0 fx2 fy2
                let u13 = _mm256_unpackhi_pd(fx, fy); // fx1 fy1 fx3 fy3
                add_halves(win, b[0] - base, b[2] - base, 0, u02);
                add_halves(win, b[1] - base, b[3] - base, 0, u13);
                if !PLANAR {
                    let fz = _mm256_mul_pd(s, dz);
                    az = _mm256_add_pd(az, fz);
                    // (fz, 0) onto (F_z, 0) of each slot.
                    let w02 = _mm256_unpacklo_pd(fz, zero); // fz0 0 fz2 0
                    let w13 = _mm256_unpackhi_pd(fz, zero); // fz1 0 fz3 0
                    add_halves(win, b[0] - base, b[2] - base, 2, w02);
                    add_halves(win, b[1] - base, b[3] - base, 2, w13);
                }
            }
        }
        let sum = |v: __m256d| {
            let mut l = [0.0f64; 4];
            // SAFETY: `l` has room for 4 doubles.
            unsafe { _mm256_storeu_pd(l.as_mut_ptr(), v) };
            lane_sum(&l)
        };
        let w = &mut window[a - base].0;
        w[0] -= sum(ax);
        w[1] -= sum(ay);
        w[2] -= sum(az);
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::{COULOMB_CONSTANT, Quad, group_slots, lane_sum};
    use std::arch::x86_64::*;

    /// The 128-bit lane `L` of `v`.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn lane<const L: i32>(v: __m512d) -> __m128d {
        _mm_castps_pd(_mm512_extractf32x4_ps::<L>(_mm512_castpd_ps(v)))
    }

    /// [`super::row_forces`]`::<8>` on 8-wide vectors. `PLANAR`: all records have the same z,
    /// so the z terms (all exactly zero) are skipped, with identical results.
    ///
    /// # Safety
    /// The CPU must have AVX-512F; every slot of `row` must index `record`, and `slot - base`
    /// (also for `a`) must index `window`.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn row_forces<const PLANAR: bool>(
        record: &[Quad],
        row: &[u32],
        a: usize,
        base: usize,
        rc2: f64,
        window: &mut [Quad],
    ) {
        let rec = record.as_ptr() as *const f64;
        let win = window.as_mut_ptr() as *mut f64;
        let ra = record[a].0;
        let (xa, ya, za) = (
            _mm512_set1_pd(ra[0]),
            _mm512_set1_pd(ra[1]),
            _mm512_set1_pd(ra[2]),
        );
        let qa = _mm512_set1_pd(ra[3] * COULOMB_CONSTANT);
        let rc2 = _mm512_set1_pd(rc2);
        let zero = _mm512_setzero_pd();
        // Two-source permutations of the 8 x 4 transposes (indices 8.. pick from the second source).
        let pick_lo = _mm512_setr_epi64(0, 1, 8, 9, 4, 5, 12, 13);
        let pick_hi = _mm512_setr_epi64(2, 3, 10, 11, 6, 7, 14, 15);
        let out_lo = _mm512_setr_epi64(0, 1, 8, 9, 2, 3, 10, 11);
        let out_hi = _mm512_setr_epi64(4, 5, 12, 13, 6, 7, 14, 15);
        let (mut ax, mut ay, mut az) = (zero, zero, zero);
        for k in (0..row.len()).step_by(8) {
            let b = group_slots::<8>(row, k, a);
            // SAFETY (whole block): the slots index `record` and the window (caller's contract);
            // `Quad` is 32-byte aligned, as the aligned loads and stores need.
            unsafe {
                let load = |l: usize| _mm256_load_pd(rec.add(4 * b[l]));
                let pair = |lo: usize, hi: usize| {
                    _mm512_insertf64x4::<1>(_mm512_castpd256_pd512(load(lo)), load(hi))
                };
                let (m0, m1, m2, m3) = (pair(0, 4), pair(1, 5), pair(2, 6), pair(3, 7));
                let t0 = _mm512_unpacklo_pd(m0, m1); // x0 x1 z0 z1 | x4 x5 z4 z5
                let t1 = _mm512_unpackhi_pd(m0, m1); // y0 y1 q0 q1 | y4 y5 q4 q5
                let t2 = _mm512_unpacklo_pd(m2, m3); // x2 x3 z2 z3 | x6 x7 z6 z7
                let t3 = _mm512_unpackhi_pd(m2, m3); // y2 y3 q2 q3 | y6 y7 q6 q7
                let dx = _mm512_sub_pd(_mm512_permutex2var_pd(t0, pick_lo, t2), xa);
                let dy = _mm512_sub_pd(_mm512_permutex2var_pd(t1, pick_lo, t3), ya);
                let q = _mm512_permutex2var_pd(t1, pick_hi, t3);
                let (dz, d2) = if PLANAR {
                    (zero, _mm512_fmadd_pd(dy, dy, _mm512_mul_pd(dx, dx)))
                } else {
                    let dz = _mm512_sub_pd(_mm512_permutex2var_pd(t0, pick_hi, t2), za);
                    let d2 =
                        _mm512_fmadd_pd(dz, dz, _mm512_fmadd_pd(dy, dy, _mm512_mul_pd(dx, dx)));
                    (dz, d2)
                };
                let r3 = _mm512_mul_pd(d2, _mm512_sqrt_pd(d2));
                let s = _mm512_div_pd(_mm512_mul_pd(qa, q), r3);
                let inside = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(d2, rc2)
                    & _mm512_cmp_pd_mask::<_CMP_GT_OQ>(d2, zero);
                let s = _mm512_maskz_mov_pd(inside, s);
                let (fx, fy) = (_mm512_mul_pd(s, dx), _mm512_mul_pd(s, dy));
                ax = _mm512_add_pd(ax, fx);
                ay = _mm512_add_pd(ay, fy);
                let u0 = _mm512_unpacklo_pd(fx, fy); // fx0 fy0 | fx2 fy2 | fx4 fy4 | fx6 fy6
                let u1 = _mm512_unpackhi_pd(fx, fy); // fx1 fy1 | fx3 fy3 | fx5 fy5 | fx7 fy7
                if PLANAR {
                    // Only (F_x, F_y) change: 128-bit updates of the window entries.
                    let add = |slot: usize, v: __m128d| {
                        let w = win.add(4 * (slot - base));
                        _mm_store_pd(w, _mm_add_pd(_mm_load_pd(w), v));
                    };
                    add(b[0], _mm512_castpd512_pd128(u0));
                    add(b[1], _mm512_castpd512_pd128(u1));
                    add(b[2], lane::<1>(u0));
                    add(b[3], lane::<1>(u1));
                    add(b[4], lane::<2>(u0));
                    add(b[5], lane::<2>(u1));
                    add(b[6], lane::<3>(u0));
                    add(b[7], lane::<3>(u1));
                } else {
                    let fz = _mm512_mul_pd(s, dz);
                    az = _mm512_add_pd(az, fz);
                    let u2 = _mm512_unpacklo_pd(fz, zero); // fz0 0 fz2 0 | fz4 0 fz6 0
                    let u3 = _mm512_unpackhi_pd(fz, zero); // fz1 0 fz3 0 | fz5 0 fz7 0
                    let e02 = _mm512_permutex2var_pd(u0, out_lo, u2);
                    let e46 = _mm512_permutex2var_pd(u0, out_hi, u2);
                    let o13 = _mm512_permutex2var_pd(u1, out_lo, u3);
                    let o57 = _mm512_permutex2var_pd(u1, out_hi, u3);
                    let add = |slot: usize, v: __m256d| {
                        let w = win.add(4 * (slot - base));
                        _mm256_store_pd(w, _mm256_add_pd(_mm256_load_pd(w), v));
                    };
                    add(b[0], _mm512_castpd512_pd256(e02));
                    add(b[1], _mm512_castpd512_pd256(o13));
                    add(b[2], _mm512_extractf64x4_pd::<1>(e02));
                    add(b[3], _mm512_extractf64x4_pd::<1>(o13));
                    add(b[4], _mm512_castpd512_pd256(e46));
                    add(b[5], _mm512_castpd512_pd256(o57));
                    add(b[6], _mm512_extractf64x4_pd::<1>(e46));
                    add(b[7], _mm512_extractf64x4_pd::<1>(o57));
                }
            }
        }
        let sum = |v: __m512d| {
            let mut l = [0.0f64; 8];
            // SAFETY: `l` has room for 8 doubles.
            unsafe { _mm512_storeu_pd(l.as_mut_ptr(), v) };
            lane_sum(&l)
        };
        let w = &mut window[a - base].0;
        w[0] -= sum(ax);
        w[1] -= sum(ay);
        if !PLANAR {
            w[2] -= sum(az);
        }
    }
}

/// State of the `image_force` system: the force of the last update. Persisted in checkpoints.
#[derive(Resource, Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ImageState {
    /// Cut-off on the centre-to-wall distance \[m\].
    pub cutoff: f64,
    /// Update period k [DEM steps].
    pub every: u64,
    /// Image force of the last update, by particle index \[N\].
    pub force: Vec<DVec3>,
}

impl ImageState {
    pub fn new(cutoff: f64, every: u64) -> Self {
        ImageState {
            cutoff,
            every: every.max(1),
            force: Vec::new(),
        }
    }

    /// Recomputes the image forces of the conducting walls at the current positions and charges.
    pub fn update(&mut self, p: &Particles, walls: &Walls) {
        let n = p.len();
        self.force.resize(n, DVec3::ZERO);
        let cutoff = self.cutoff;
        let conducting: Vec<_> = walls.walls.iter().filter(|w| w.conductive).collect();
        self.force
            .par_chunks_mut(CHUNK)
            .enumerate()
            .with_min_len(thread_share(n.div_ceil(CHUNK)))
            .for_each(|(c, out)| {
                for (k, f) in out.iter_mut().enumerate() {
                    let i = c * CHUNK + k;
                    let (x, q) = (p.position[i], p.charge[i]);
                    let mut sum = DVec3::ZERO;
                    for w in &conducting {
                        let s = w.distance(x);
                        if s > 0.0 && s < cutoff {
                            sum += image_pair_force(q, s, w.normal);
                        }
                    }
                    *f = sum;
                }
            });
    }
}

/// True on the steps where a period-`every` force is recomputed (also when its store does not
/// match the particle count, e.g. on the first step).
#[inline]
pub(crate) fn due(step: u64, every: u64, stored: usize, n: usize) -> bool {
    step.is_multiple_of(every.max(1)) || stored != n
}

/// System: Coulomb forces, recomputed on every `every`-th step and held ([`HeldForces`]: the
/// integration pass adds them on every step). Runs every step in
/// [`crate::StepSet::Electrostatics`].
pub fn coulomb_cutoff(
    clock: Res<Clock>,
    mut state: ResMut<CoulombState>,
    particles: Res<Particles>,
    mut held: ResMut<HeldForces>,
) {
    let p = &*particles;
    let updated = due(clock.step, state.every, state.force.len(), p.len());
    if updated {
        state.update(p);
    }
    held.refresh("coulomb_cutoff", updated, &state.force);
}

/// System: image forces of the conducting walls, recomputed on every `every`-th step and held
/// ([`HeldForces`]). Runs every step in [`crate::StepSet::Electrostatics`].
pub fn image_force(
    clock: Res<Clock>,
    walls: Res<Walls>,
    mut state: ResMut<ImageState>,
    particles: Res<Particles>,
    mut held: ResMut<HeldForces>,
) {
    let p = &*particles;
    let updated = due(clock.step, state.every, state.force.len(), p.len());
    if updated {
        state.update(p, &walls);
    }
    held.refresh("image_force", updated, &state.force);
}

/// Direct O(n^2) Coulomb sum over all pairs within `cutoff` (`f64::INFINITY`: untruncated), in
/// particle order: the reference for tests.
pub fn coulomb_reference(p: &Particles, cutoff: f64) -> Vec<DVec3> {
    let n = p.len();
    let mut f = vec![DVec3::ZERO; n];
    for i in 0..n {
        for j in i + 1..n {
            let d = p.position[j] - p.position[i];
            if d.length() < cutoff {
                let fij = coulomb_pair_force(p.charge[i], p.charge[j], d);
                f[j] += fij;
                f[i] -= fij;
            }
        }
    }
    f
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::state::{Material, Species, Wall};

    /// xorshift64*: a tiny deterministic generator for test configurations.
    struct Rng(u64);
    impl Rng {
        fn uniform(&mut self) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    fn species(radius: f64) -> Species {
        let material = Material {
            name: "m".into(),
            youngs_modulus: 8.9e9,
            poisson_ratio: 0.3,
            density: 1500.0,
            friction: 0.3,
            work_function: 5.9,
        };
        Species {
            name: "s".into(),
            material,
            radius,
        }
    }

    /// `n` particles of radius 50 um on a jittered square lattice of spacing 110 um in a `cols`
    /// wide block (quasi-2D, or 3D layers when `layers` > 1), charges +-(0.5..1.5) pC.
    fn cloud(n: usize, cols: usize, layers: usize, seed: u64) -> Particles {
        let mut rng = Rng(seed);
        let s = species(50e-6);
        let mut p = Particles::default();
        let per_layer = n.div_ceil(layers);
        for k in 0..n {
            let (layer, m) = (k / per_layer, k % per_layer);
            let jitter = DVec3::new(
                rng.uniform() - 0.5,
                rng.uniform() - 0.5,
                if layers > 1 { rng.uniform() - 0.5 } else { 0.0 },
            ) * 5e-6;
            let x = DVec3::new((m % cols) as f64, (m / cols) as f64, layer as f64) * 110e-6
                + DVec3::splat(60e-6)
                + jitter;
            let x = if layers > 1 {
                x
            } else {
                DVec3::new(x.x, x.y, 0.0)
            };
            p.push(k as u64 + 1, 0, &s, 50e-6, x);
            p.charge[k] =
                (0.5 + rng.uniform()) * 1e-12 * if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
        }
        p
    }

    fn forces(p: &Particles, cutoff: f64) -> Vec<DVec3> {
        let mut state = CoulombState::new(cutoff, 0.05 * cutoff, 1);
        state.update(p);
        state.force
    }

    /// Two-body force equals q_i q_j/(4 pi eps0 r^2) along n_ij, repulsive for like charges,
    /// exactly opposite on the two. Tolerance 4 ulp: the kernel computes k_e q_i q_j/(r^2 sqrt(r^2))
    /// times the separation, the formula k_e q_i q_j / r^2 times the unit vector (different rounding).
    #[test]
    fn two_body_coulomb_force_equals_the_formula() {
        let s = species(50e-6);
        for (qa, qb) in [(1e-12, 2e-12), (-1e-12, 3e-12), (-2e-12, -0.5e-12)] {
            let mut p = Particles::default();
            p.push(1, 0, &s, 50e-6, DVec3::new(1e-3, 2e-3, 0.0));
            p.push(
                2,
                0,
                &s,
                50e-6,
                DVec3::new(1.0e-3 + 120e-6, 2.0e-3 + 90e-6, 0.0),
            );
            p.charge = vec![qa, qb];
            let f = forces(&p, 500e-6);
            let d = p.position[1] - p.position[0];
            let r = d.length();
            assert!((r - 150e-6).abs() < 1e-18);
            let magnitude = qa * qb / (4.0 * std::f64::consts::PI * EPSILON_0 * r * r);
            let n = d / r;
            let expected = magnitude * n;
            assert!(
                (f[1] - expected).length() <= 4.0 * f64::EPSILON * expected.length(),
                "{:?} vs {expected:?}",
                f[1]
            );
            assert_eq!(f[0], -f[1], "Newton's third law, pair by pair");
            // Like charges repel: the force on particle 2 points away from particle 1.
            assert_eq!(f[1].dot(n) > 0.0, qa * qb > 0.0);
        }
    }

    /// Beyond the cut-off there is no force; just inside there is.
    #[test]
    fn coulomb_force_is_truncated_at_the_cutoff() {
        let s = species(50e-6);
        let mut p = Particles::default();
        p.push(1, 0, &s, 50e-6, DVec3::ZERO);
        p.push(
            2,
            0,
            &s,
            50e-6,
            DVec3::new(500e-6 * (1.0 + 1e-12), 0.0, 0.0),
        );
        p.charge = vec![1e-12, 1e-12];
        assert_eq!(forces(&p, 500e-6), vec![DVec3::ZERO; 2]);
        p.position[1].x = 500e-6 * (1.0 - 1e-12);
        assert!(forces(&p, 500e-6)[1].x > 0.0);
    }

    /// The list kernel equals the direct O(n^2) sum with the same cut-off, in 2D and 3D. Only the
    /// summation order differs, so each force agrees to a few ulp of the sum of the magnitudes
    /// of its terms (bounded here by 1e-13 of the largest force).
    #[test]
    fn list_kernel_equals_direct_sum() {
        for (p, rc) in [
            (cloud(900, 30, 1, 1), 500e-6),
            (cloud(1000, 10, 10, 2), 330e-6),
            (cloud(300, 20, 1, 3), 5e-3),
        ] {
            let f = forces(&p, rc);
            let reference = coulomb_reference(&p, rc);
            let scale = reference.iter().map(|f| f.length()).fold(0.0, f64::max);
            for (a, b) in f.iter().zip(&reference) {
                assert!((*a - *b).length() <= 1e-13 * scale, "{a:?} vs {b:?}");
            }
        }
    }

    /// Newton's third law: every pair force is applied with opposite signs, so the total force is
    /// zero up to the round-off of summing ~n * 40 terms: 1e-13 of the sum of |F_i|.
    #[test]
    fn coulomb_forces_sum_to_zero() {
        let p = cloud(2500, 40, 1, 4);
        let f = forces(&p, 500e-6);
        let total: DVec3 = f.iter().copied().sum();
        let scale: f64 = f.iter().map(|f| f.length()).sum();
        assert!(total.length() <= 1e-13 * scale, "{total:?} vs {scale}");
    }

    /// A quasi-2D bed of 2500 particles with r_c = 500 um and a 3D cloud of 1000 with
    /// r_c = 330 um, each with its Coulomb list built (skin 0.05 r_c).
    fn built_lists() -> [(Particles, CoulombList); 2] {
        [
            (cloud(2500, 40, 1, 8), 500e-6),
            (cloud(1000, 10, 10, 9), 330e-6),
        ]
        .map(|(p, rc)| {
            let mut list = CoulombList::new(rc, 0.05 * rc);
            list.rebuild(&p);
            (p, list)
        })
    }

    /// Each vector kernel gives the bits of its portable twin (same IEEE operations in the same
    /// order).
    #[test]
    fn vector_and_portable_kernels_agree_bitwise() {
        for (p, list) in built_lists() {
            let run = |kernel: RowKernel| {
                let (mut out, mut scratch) = (Vec::new(), Scratch::default());
                let planar = scratch.gather(&list, &p).planar;
                pair_forces(&list, kernel, planar, &mut scratch, &mut out);
                out
            };
            #[cfg(target_arch = "x86_64")]
            for (kernel, available) in [
                (RowKernel::Avx2, is_x86_feature_detected!("avx2")),
                (RowKernel::Avx512, is_x86_feature_detected!("avx512f")),
            ] {
                if available {
                    assert_eq!(run(kernel), run(kernel.portable_twin()), "{kernel:?}");
                }
            }
            let detected = RowKernel::detect();
            assert_eq!(run(detected), run(detected.portable_twin()));
        }
    }

    /// Bit-identical on 1 and 2 threads (fixed chunks, chunk-order reductions).
    #[test]
    fn coulomb_forces_are_identical_on_one_and_two_threads() {
        let p = cloud(2500, 40, 1, 5);
        let run = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| forces(&p, 500e-6))
        };
        assert_eq!(run(1), run(2));
    }

    /// The direct cut-off converges to the untruncated sum as r_c grows, and equals it (to
    /// round-off, 1e-13 of the largest force) once r_c exceeds the largest separation.
    /// Convergence is measured as the RMS force error over the central particles (those whose
    /// cut-off sphere fits in the cloud), which must fall by at least 2x from 5 to 20 radii.
    #[test]
    fn cutoff_sum_converges_to_the_untruncated_sum() {
        let p = cloud(1600, 40, 1, 6);
        let exact = coulomb_reference(&p, f64::INFINITY);
        let scale = exact.iter().map(|f| f.length()).fold(0.0, f64::max);
        let centre = DVec3::new(20.0, 20.0, 0.0) * 110e-6;
        let inner: Vec<usize> = (0..p.len())
            .filter(|&i| (p.position[i] - centre).length() < 1.0e-3)
            .collect();
        let rms = |rc: f64| {
            let f = forces(&p, rc);
            (inner
                .iter()
                .map(|&i| (f[i] - exact[i]).length_squared())
                .sum::<f64>()
                / inner.len() as f64)
                .sqrt()
        };
        let errors: Vec<f64> = [250e-6, 500e-6, 1000e-6]
            .iter()
            .map(|&rc| rms(rc))
            .collect();
        assert!(errors[2] < 0.5 * errors[0], "{errors:?}");
        let all = forces(&p, 1.0);
        for (a, b) in all.iter().zip(&exact) {
            assert!((*a - *b).length() <= 1e-13 * scale);
        }
    }

    /// After moving particles the list is rebuilt when needed and the forces stay equal to the
    /// direct sum (tolerance as in `list_kernel_equals_direct_sum`).
    #[test]
    fn list_follows_moving_particles() {
        let mut p = cloud(900, 30, 1, 7);
        let mut state = CoulombState::new(500e-6, 25e-6, 1);
        let mut rng = Rng(99);
        for round in 0..6 {
            for x in &mut p.position {
                *x += DVec3::new(rng.uniform() - 0.5, rng.uniform() - 0.5, 0.0)
                    * if round % 2 == 0 { 10e-6 } else { 60e-6 };
            }
            state.update(&p);
            let reference = coulomb_reference(&p, 500e-6);
            let scale = reference.iter().map(|f| f.length()).fold(0.0, f64::max);
            for (a, b) in state.force.iter().zip(&reference) {
                assert!((*a - *b).length() <= 1e-13 * scale);
            }
        }
        assert!(
            state.list.builds >= 3 && state.list.builds <= 6,
            "{}",
            state.list.builds
        );
    }

    /// A bed without particles (a fresh list, which is never built otherwise) gives no forces.
    #[test]
    fn no_particles_give_no_forces() {
        let mut state = CoulombState::new(500e-6, 25e-6, 1);
        state.update(&Particles::default());
        assert!(state.force.is_empty());
        assert_eq!((state.list.builds, state.list.chunk_start.len()), (1, 1));
    }

    /// The row chunks cover every row once, in order, and each costs (pairs + ROW_COST per row)
    /// the even share of the total within one row's cost, the finest a row boundary allows.
    #[test]
    fn row_chunks_have_balanced_costs() {
        for (p, list) in built_lists() {
            let (bounds, rows) = (&list.chunk_start, &list.row_start);
            assert_eq!(bounds.len(), p.len().div_ceil(CHUNK) + 1);
            assert_eq!((bounds[0], *bounds.last().unwrap() as usize), (0, p.len()));
            assert!(bounds.windows(2).all(|b| b[0] <= b[1]));
            let cost = |a: u32| rows[a as usize] as u64 + ROW_COST * a as u64;
            let row_max = (0..p.len() as u32)
                .map(|a| cost(a + 1) - cost(a))
                .max()
                .unwrap();
            let share = cost(p.len() as u32) as f64 / (bounds.len() - 1) as f64;
            for b in bounds.windows(2) {
                let c = (cost(b[1]) - cost(b[0])) as f64;
                assert!((c - share).abs() <= row_max as f64, "{c} vs {share}");
            }
        }
    }

    /// Image force equals q^2/(4 pi eps0 (2 s)^2) towards each conducting wall within the cut-off,
    /// nothing from insulating walls or beyond the cut-off. Tolerance 1e-15 relative: the kernel
    /// uses the rounded k_e = 1/(4 pi eps0) and 4 s^2 instead of (2 s)^2, about six roundings of
    /// half an ulp (1.1e-16) each.
    #[test]
    fn image_force_equals_the_formula() {
        let s = species(50e-6);
        let mut m = s.material.clone();
        m.work_function = 3.5;
        let wall = |name: &str, normal: DVec3, offset: f64, conductive: bool| Wall {
            name: name.into(),
            normal,
            offset,
            material: m.clone(),
            conductive,
        };
        let walls = Walls {
            walls: vec![
                wall("left", DVec3::X, 0.0, true),
                wall("right", -DVec3::X, -4e-3, true),
                wall("bottom", DVec3::Y, 0.0, false),
            ],
        };
        let mut p = Particles::default();
        p.push(1, 0, &s, 50e-6, DVec3::new(80e-6, 100e-6, 0.0));
        p.push(2, 0, &s, 50e-6, DVec3::new(2e-3, 100e-6, 0.0));
        p.push(3, 0, &s, 50e-6, DVec3::new(4e-3 - 300e-6, 1e-3, 0.0));
        p.charge = vec![-2e-12, 1e-12, 3e-12];
        let mut state = ImageState::new(500e-6, 1);
        state.update(&p, &walls);
        let magnitude = |q: f64, s: f64| {
            q * q / (4.0 * std::f64::consts::PI * EPSILON_0 * (2.0 * s) * (2.0 * s))
        };
        let expected = [
            DVec3::new(-magnitude(-2e-12, 80e-6), 0.0, 0.0),
            DVec3::ZERO,
            DVec3::new(magnitude(3e-12, 300e-6), 0.0, 0.0),
        ];
        for (f, e) in state.force.iter().zip(expected) {
            assert!((*f - e).length() <= 1e-15 * e.length(), "{f:?} vs {e:?}");
        }
    }
}

impl Renumber for CoulombState {
    /// The stored force moves; the list is rebuilt on the next update.
    fn renumber(&mut self, perm: &Permutation) {
        perm.gather(&mut self.force);
        self.list.reference_position.clear();
    }
}

impl Renumber for ImageState {
    fn renumber(&mut self, perm: &Permutation) {
        perm.gather(&mut self.force);
    }
}
