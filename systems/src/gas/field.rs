//! The gas grid and the gas state as dense arrays in grid order ([`GasField`]), and the
//! particle-to-grid weights shared by the porosity, the drag and its momentum source.
//!
//! Grid: `n = [nx, ny, nz]` cells of size `h = [dx, dy, dz]` over the column
//! [0, width] x [0, height] x [0, depth] (quasi-2D: nz = 1 and dz = D, the cell depth). Cell
//! (i, j, k) has index `i + nx (j + ny k)`. The grid is staggered (MAC): porosity, gas mass,
//! density and pressure live at cell centres; velocity component a lives on the faces normal to
//! axis a, face (i, j, k) of axis a lying at coordinate `i_a h_a` along a and at cell centres
//! along the other axes, index `i + (nx + [a = 0]) (j + (ny + [a = 1]) k)`.
//!
//! Faces of axis y: j = 0 is the inlet (prescribed mass flux), j = ny the outlet (free, pressure
//! p0 in a ghost cell above). Faces of axes x and z: the first and last are walls (u = 0); an axis
//! with a single cell (x with nx = 1, z in quasi-2D) carries no velocity at all.
//!
//! Every face of an active axis is a node of the particle stencils, boundary faces included: face
//! f has the control volume V_f = V (interior) or V/2 (boundary, the half cell next to it), so that
//! the tent weights of a particle onto the faces partition its volume among control volumes that
//! tile the column. The face porosity eps_f = 1 - sum_p w_pf V_p / V_f is built with the same
//! weights that interpolate the pressure gradient to the particles, which makes the pressure force
//! on gas and particles add up exactly to -grad p over the column (see `solver`).

use glam::DVec3;
use serde::{Deserialize, Serialize};

/// Molar gas constant R [J/(mol K)].
pub const GAS_CONSTANT: f64 = 8.314_462_618;

/// The nodes of an array of `dims` (x fastest) as (index, (i, j, k)) in index order.
#[inline(always)]
fn index_order(dims: [usize; 3]) -> impl Iterator<Item = (usize, [usize; 3])> {
    let [nx, ny, nz] = dims;
    (0..nz)
        .flat_map(move |k| (0..ny).flat_map(move |j| (0..nx).map(move |i| [i, j, k])))
        .enumerate()
}

/// The uniform gas grid.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GasGrid {
    /// Cells along x, y, z.
    pub n: [usize; 3],
    /// Cell size along x, y, z \[m\].
    pub h: [f64; 3],
    /// Lower corner of the grid \[m\] (quasi-2D: z0 = -D/2, so that the particle plane z = 0 is
    /// the middle of the cell layer).
    pub origin: DVec3,
    /// 1/h [1/m].
    pub inv_h: [f64; 3],
}

/// Weights of one axis of a cloud-in-cell stencil: two (index, weight) pairs (the same index
/// with weights (1, 0) where the stencil is clamped at the end of the range).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AxisWeights {
    pub index: [u32; 2],
    pub weight: [f64; 2],
}

impl AxisWeights {
    /// Linear (tent) weights of coordinate `s` (in units of the node spacing, node m at s = m)
    /// onto the nodes lo..=hi. Weight that would fall on a node outside the range is given to the
    /// nearest node of the range, so that the weights always sum to 1 (conservative deposit).
    #[inline(always)]
    pub fn tent(s: f64, lo: u32, hi: u32) -> AxisWeights {
        // Branches instead of floor() (a libm call without SSE4.1), 32-bit conversions (64-bit
        // unsigned ones take a dozen instructions on x86-64).
        if lo >= hi || s <= lo as f64 {
            return AxisWeights {
                index: [lo, lo],
                weight: [1.0, 0.0],
            };
        }
        if s >= hi as f64 {
            return AxisWeights {
                index: [hi, hi],
                weight: [1.0, 0.0],
            };
        }
        // lo < s < hi <= u32::MAX: truncation is floor and in range.
        let i0 = unsafe { s.to_int_unchecked::<u32>() };
        let f = s - i0 as f64;
        AxisWeights {
            index: [i0, i0 + 1],
            weight: [1.0 - f, f],
        }
    }
}

/// Cloud-in-cell weights of a point onto up to 8 nodes (cells, or the faces of one axis): the
/// tensor product of three [`AxisWeights`] on a node array with strides `(1, stride[0],
/// stride[0] stride[1])`; `flat` (a single node layer along z) uses only the first z entry.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stencil {
    pub axes: [AxisWeights; 3],
    pub stride: [usize; 2],
    pub flat: bool,
}

impl Stencil {
    /// Calls `f(node index, weight)` for every node of the stencil (4 in a flat grid, 8 in 3D).
    #[inline(always)]
    pub fn for_each(&self, mut f: impl FnMut(usize, f64)) {
        let [ax, ay, az] = &self.axes;
        let layers = if self.flat { 1 } else { 2 };
        for c in 0..layers {
            for b in 0..2 {
                let base =
                    self.stride[0] * (ay.index[b] as usize + self.stride[1] * az.index[c] as usize);
                let wbc = ay.weight[b] * az.weight[c];
                f(base + ax.index[0] as usize, ax.weight[0] * wbc);
                f(base + ax.index[1] as usize, ax.weight[1] * wbc);
            }
        }
    }

    /// Sum of `w_k values[index_k]`.
    #[inline(always)]
    pub fn interpolate(&self, values: &[f64]) -> f64 {
        let mut acc = 0.0;
        self.for_each(|k, w| acc += w * values[k]);
        acc
    }

    /// `values[index_k] += w_k x`.
    #[inline(always)]
    pub fn deposit(&self, values: &mut [f64], x: f64) {
        self.for_each(|k, w| values[k] += w * x);
    }

    /// The (index, weight) pairs.
    pub fn entries(&self) -> Vec<(usize, f64)> {
        let mut v = Vec::with_capacity(8);
        self.for_each(|k, w| v.push((k, w)));
        v
    }
}

/// A cloud-in-cell stencil with a fixed number of nodes K (4 on a flat grid, 8 in 3D), for the
/// hot particle loops: node indices and weights precomputed, loops unrolled.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Nodes<const K: usize> {
    pub index: [usize; K],
    pub weight: [f64; K],
}

impl<const K: usize> Nodes<K> {
    /// The tensor product of the axis weights on a node array of strides (1, s0, s0 s1); K = 4
    /// uses only the first z entry (a single layer).
    #[inline(always)]
    pub fn new(ax: &AxisWeights, ay: &AxisWeights, az: &AxisWeights, stride: [usize; 2]) -> Self {
        let mut index = [0; K];
        let mut weight = [0.0; K];
        for c in 0..K / 4 {
            for b in 0..2 {
                let base = stride[0] * (ay.index[b] as usize + stride[1] * az.index[c] as usize);
                let wbc = ay.weight[b] * az.weight[c];
                for a in 0..2 {
                    let k = 4 * c + 2 * b + a;
                    index[k] = base + ax.index[a] as usize;
                    weight[k] = ax.weight[a] * wbc;
                }
            }
        }
        Nodes { index, weight }
    }

    /// Sum of `w_k values[index_k]`.
    #[inline(always)]
    pub fn interpolate(&self, values: &[f64]) -> f64 {
        let mut acc = 0.0;
        for k in 0..K {
            acc += self.weight[k] * values[self.index[k]];
        }
        acc
    }

    /// `values[index_k] += w_k x`.
    #[inline(always)]
    pub fn deposit(&self, values: &mut [f64], x: f64) {
        for k in 0..K {
            values[self.index[k]] += self.weight[k] * x;
        }
    }
}

/// The deposits of one particle chunk onto a node array, kept only over the index range
/// `start..start + values.len()` that the chunk's stencils reach. Particles are renumbered by
/// position (`neighbour_grid`'s `sort_every`), so a chunk of 256 reaches a small part of the
/// grid: adding every chunk's part in chunk order costs O(particles) instead of O(chunks x
/// nodes), and gives the sums of whole-grid chunk buffers bit for bit (their other entries are
/// exact zeros, and adding +0.0 changes no sum).
pub struct ChunkDeposit {
    start: usize,
    values: Vec<f64>,
}

impl ChunkDeposit {
    /// A zeroed part covering every node of `stencils` (empty if there are none).
    pub fn spanning<'a, const K: usize>(stencils: impl IntoIterator<Item = &'a Nodes<K>>) -> Self {
        let (mut lo, mut hi) = (usize::MAX, 0);
        for s in stencils {
            for &k in &s.index {
                lo = lo.min(k);
                hi = hi.max(k + 1);
            }
        }
        let start = lo.min(hi);
        ChunkDeposit {
            start,
            values: vec![0.0; hi - start],
        }
    }

    /// `values[index_k] += w_k x` (the node indices of the whole array).
    #[inline(always)]
    pub fn deposit<const K: usize>(&mut self, nodes: &Nodes<K>, x: f64) {
        for k in 0..K {
            self.values[nodes.index[k] - self.start] += nodes.weight[k] * x;
        }
    }

    /// Adds this part into the whole array `total`.
    pub fn add_to(&self, total: &mut [f64]) {
        let part = &mut total[self.start..self.start + self.values.len()];
        for (acc, x) in part.iter_mut().zip(&self.values) {
            *acc += x;
        }
    }
}

/// The axis weights of one point, from which its cell stencil and the face stencils of every
/// axis are assembled (the transverse weights of a face stencil are the cell weights).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointWeights {
    /// Cell-centred weights per axis.
    pub cell: [AxisWeights; 3],
    /// Weights onto the faces along each axis, boundary faces included (meaningful for active
    /// axes).
    pub face: [AxisWeights; 3],
}

impl GasGrid {
    /// The grid of `n` cells over a column of the given extents; `quasi2d` centres the single
    /// cell layer on z = 0.
    pub fn new(n: [usize; 3], width: f64, height: f64, depth: f64, quasi2d: bool) -> GasGrid {
        let n = if quasi2d { [n[0], n[1], 1] } else { n };
        let h = [
            width / n[0] as f64,
            height / n[1] as f64,
            depth / n[2] as f64,
        ];
        let origin = DVec3::new(0.0, 0.0, if quasi2d { -0.5 * depth } else { 0.0 });
        GasGrid {
            n,
            h,
            origin,
            inv_h: h.map(|v| 1.0 / v),
        }
    }

    pub fn cells(&self) -> usize {
        self.n[0] * self.n[1] * self.n[2]
    }

    #[inline(always)]
    pub fn cell(&self, i: usize, j: usize, k: usize) -> usize {
        i + self.n[0] * (j + self.n[1] * k)
    }

    /// (i, j, k) of a cell index.
    #[inline(always)]
    pub fn coords(&self, c: usize) -> [usize; 3] {
        [
            c % self.n[0],
            (c / self.n[0]) % self.n[1],
            c / (self.n[0] * self.n[1]),
        ]
    }

    /// Every cell's (index, (i, j, k)) in index order, without the integer divisions of
    /// [`GasGrid::coords`] (the serial gas loops visit every cell each sub-step).
    #[inline(always)]
    pub fn cells_ijk(&self) -> impl Iterator<Item = (usize, [usize; 3])> + use<> {
        index_order(self.n)
    }

    /// Every face of axis a as (index, (i, j, k)) in index order (see [`GasGrid::cells_ijk`]).
    #[inline(always)]
    pub fn faces_ijk(&self, a: usize) -> impl Iterator<Item = (usize, [usize; 3])> + use<> {
        index_order(self.face_dims(a))
    }

    /// Face counts of axis a: n with n_a + 1.
    #[inline(always)]
    pub fn face_dims(&self, a: usize) -> [usize; 3] {
        let mut d = self.n;
        d[a] += 1;
        d
    }

    /// Index step between neighbouring faces of axis a along a.
    #[inline(always)]
    pub fn face_stride(&self, a: usize) -> usize {
        let d = self.face_dims(a);
        [1, d[0], d[0] * d[1]][a]
    }

    pub fn faces(&self, a: usize) -> usize {
        let d = self.face_dims(a);
        d[0] * d[1] * d[2]
    }

    #[inline(always)]
    pub fn face(&self, a: usize, c: [usize; 3]) -> usize {
        let d = self.face_dims(a);
        c[0] + d[0] * (c[1] + d[1] * c[2])
    }

    /// Control volume of face index `i` along axis a: V inside, V/2 on the boundary [m^3].
    #[inline(always)]
    pub fn face_volume(&self, a: usize, i: usize) -> f64 {
        if i == 0 || i == self.n[a] {
            0.5 * self.volume()
        } else {
            self.volume()
        }
    }

    /// Cell volume V = dx dy dz [m^3].
    pub fn volume(&self) -> f64 {
        self.h[0] * self.h[1] * self.h[2]
    }

    /// Area of a face of axis a [m^2].
    pub fn area(&self, a: usize) -> f64 {
        self.volume() / self.h[a]
    }

    /// Whether axis a carries a velocity: y always, x and z when they have two cells or more.
    #[inline(always)]
    pub fn active(&self, a: usize) -> bool {
        a == 1 || self.n[a] >= 2
    }

    /// The faces of axis a whose velocity is solved (the others are walls or the inlet):
    /// y: 1..=ny (the outlet is free), x and z: 1..=n-1.
    #[inline(always)]
    pub fn free_faces(&self, a: usize) -> (usize, usize) {
        if a == 1 {
            (1, self.n[1])
        } else {
            (1, self.n[a].saturating_sub(1))
        }
    }

    /// The axis weights of point x (see [`PointWeights`]).
    #[inline(always)]
    pub fn point_weights(&self, x: DVec3) -> PointWeights {
        let r = (x - self.origin).to_array();
        let s = [
            r[0] * self.inv_h[0],
            r[1] * self.inv_h[1],
            r[2] * self.inv_h[2],
        ];
        let n = [self.n[0] as u32, self.n[1] as u32, self.n[2] as u32];
        let cell = [
            AxisWeights::tent(s[0] - 0.5, 0, n[0] - 1),
            AxisWeights::tent(s[1] - 0.5, 0, n[1] - 1),
            AxisWeights::tent(s[2] - 0.5, 0, n[2] - 1),
        ];
        let face = [
            AxisWeights::tent(s[0], 0, n[0]),
            AxisWeights::tent(s[1], 0, n[1]),
            AxisWeights::tent(s[2], 0, n[2]),
        ];
        PointWeights { cell, face }
    }

    /// The K-node cell stencil of a point (K = 4 on a flat grid, else 8).
    #[inline(always)]
    pub fn cell_nodes<const K: usize>(&self, w: &PointWeights) -> Nodes<K> {
        Nodes::new(&w.cell[0], &w.cell[1], &w.cell[2], [self.n[0], self.n[1]])
    }

    /// The K-node stencil of a point onto the free faces of axis a.
    #[inline(always)]
    pub fn face_nodes<const K: usize>(&self, a: usize, w: &PointWeights) -> Nodes<K> {
        let mut axes = w.cell;
        axes[a] = w.face[a];
        let d = self.face_dims(a);
        Nodes::new(&axes[0], &axes[1], &axes[2], [d[0], d[1]])
    }

    /// The cell stencil of a point from its weights.
    #[inline(always)]
    pub fn cell_stencil_of(&self, w: &PointWeights) -> Stencil {
        Stencil {
            axes: w.cell,
            stride: [self.n[0], self.n[1]],
            flat: self.n[2] == 1,
        }
    }

    /// The stencil onto the free faces of axis a of a point from its weights.
    #[inline(always)]
    pub fn face_stencil_of(&self, a: usize, w: &PointWeights) -> Stencil {
        let mut axes = w.cell;
        axes[a] = w.face[a];
        let d = self.face_dims(a);
        Stencil {
            axes,
            stride: [d[0], d[1]],
            flat: d[2] == 1,
        }
    }

    /// Cell-centred cloud-in-cell weights of a point (conservative: they sum to 1).
    #[inline(always)]
    pub fn cell_stencil(&self, x: DVec3) -> Stencil {
        self.cell_stencil_of(&self.point_weights(x))
    }

    /// Weights of a point onto the free faces of axis a (they sum to 1; axis a must be active).
    #[inline(always)]
    pub fn face_stencil(&self, a: usize, x: DVec3) -> Stencil {
        self.face_stencil_of(a, &self.point_weights(x))
    }

    /// Centre of cell c \[m\].
    pub fn cell_centre(&self, c: usize) -> DVec3 {
        let ijk = self.coords(c);
        self.origin
            + DVec3::new(
                (ijk[0] as f64 + 0.5) * self.h[0],
                (ijk[1] as f64 + 0.5) * self.h[1],
                (ijk[2] as f64 + 0.5) * self.h[2],
            )
    }
}

/// Properties of the (ideal, isothermal) gas.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GasProperties {
    /// Molar mass M [kg/mol].
    pub molar_mass: f64,
    /// Temperature T \[K\].
    pub temperature: f64,
    /// Dynamic viscosity mu_g [Pa s].
    pub viscosity: f64,
    /// Outlet pressure p0 \[Pa\].
    pub outlet_pressure: f64,
}

/// The defaults of the `gas` system's parameters (air at 293 K and 1 atm).
impl Default for GasProperties {
    fn default() -> Self {
        super::solver::GasParams::default().properties()
    }
}

impl GasProperties {
    /// Isothermal sound speed squared c^2 = R T / M [m^2/s^2] (p = rho c^2).
    pub fn sound_speed_squared(&self) -> f64 {
        GAS_CONSTANT * self.temperature / self.molar_mass
    }

    /// Density at pressure p [kg/m^3].
    pub fn density(&self, p: f64) -> f64 {
        p / self.sound_speed_squared()
    }
}

/// The gas state in grid order (struct of arrays). Cell arrays have `grid.cells()` entries, face
/// arrays of axis a `grid.faces(a)`.
#[derive(bevy_ecs::prelude::Resource, Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GasField {
    pub grid: GasGrid,
    pub gas: GasProperties,
    /// Porosity eps seen by the gas (clamped from below, see `porosity`) [-].
    pub porosity: Vec<f64>,
    /// Porosity before the clamp [-] (diagnostics).
    pub raw_porosity: Vec<f64>,
    /// Face porosity eps_f = 1 - sum_p w_pf V_p / V_f on the faces of axis a (clamped like the
    /// cell porosity) [-]: the gas volume fraction of the face control volumes.
    pub face_porosity: [Vec<f64>; 3],
    /// Gas mass per cell volume m = eps rho_g [kg/m^3]: the conserved variable.
    pub mass: Vec<f64>,
    /// Gas density rho_g = m / eps [kg/m^3].
    pub density: Vec<f64>,
    /// Pressure p = rho_g c^2 \[Pa\].
    pub pressure: Vec<f64>,
    /// Interstitial gas velocity component a on the faces of axis a [m/s].
    pub velocity: [Vec<f64>; 3],
    /// Sum over particles of w_pf beta_p on the faces of axis a [kg/s] (linearised drag).
    pub drag_coefficient: [Vec<f64>; 3],
    /// Sum over particles of w_pf beta_p v_p,a on the faces of axis a \[N\].
    pub drag_particle_momentum: [Vec<f64>; 3],
    /// Momentum source on the gas from the drag, -sum_p w_pf beta_p (u_f - v_p,a), on the faces of
    /// axis a \[N\], averaged over the acoustic sub-steps of the last gas step.
    pub momentum_source: [Vec<f64>; 3],
    /// Pressure gradient component a on the faces of axis a [Pa/m] (0 on walls and the inlet).
    pub pressure_gradient: [Vec<f64>; 3],
    /// Face velocity and pressure gradient averaged over the sub-steps of the last gas step (what
    /// the particles feel until the next one).
    pub mean_velocity: [Vec<f64>; 3],
    pub mean_pressure_gradient: [Vec<f64>; 3],
    /// Current superficial inlet velocity v_g [m/s].
    pub inlet_velocity: f64,
    /// Cumulative gas mass that entered at the base \[kg\].
    pub mass_in: f64,
    /// Cumulative gas mass that left at the top \[kg\].
    pub mass_out: f64,
    /// Gas (coupling) step dt_f \[s\], its period in DEM steps and its number of acoustic sub-steps
    /// (each of dt_f / substeps).
    pub dt: f64,
    pub every: u64,
    pub substeps: u64,
    /// Gershgorin factor of the acoustic operator of the last gas step (see
    /// `solver::wave_factor`) and the sub-steps it used.
    pub wave_factor: f64,
    pub substeps_used: u64,
    /// Acoustic sub-steps done.
    pub steps: u64,
    /// Simulated time of the gas \[s\].
    pub time: f64,
    /// Largest acoustic Courant number dt_sub (c + |u|) sqrt(sum 1/h^2) of the last sub-step.
    pub courant: f64,
    /// False until the first gas step has set the initial state from the porosity.
    pub initialized: bool,
}

impl GasField {
    /// A column of gas at rest at p0 with eps = 1 (the state is initialised at the first step);
    /// gas steps of `dt` every `every` DEM steps, each of `substeps` acoustic sub-steps.
    pub fn new(grid: GasGrid, gas: GasProperties, dt: f64, every: u64, substeps: u64) -> GasField {
        let nc = grid.cells();
        let rho0 = gas.density(gas.outlet_pressure);
        let faces = |a: usize| vec![0.0; grid.faces(a)];
        let ones = |a: usize| vec![1.0; grid.faces(a)];
        GasField {
            grid,
            gas,
            porosity: vec![1.0; nc],
            raw_porosity: vec![1.0; nc],
            face_porosity: [ones(0), ones(1), ones(2)],
            mass: vec![rho0; nc],
            density: vec![rho0; nc],
            pressure: vec![gas.outlet_pressure; nc],
            velocity: [faces(0), faces(1), faces(2)],
            drag_coefficient: [faces(0), faces(1), faces(2)],
            drag_particle_momentum: [faces(0), faces(1), faces(2)],
            momentum_source: [faces(0), faces(1), faces(2)],
            pressure_gradient: [faces(0), faces(1), faces(2)],
            mean_velocity: [faces(0), faces(1), faces(2)],
            mean_pressure_gradient: [faces(0), faces(1), faces(2)],
            inlet_velocity: 0.0,
            mass_in: 0.0,
            mass_out: 0.0,
            dt,
            every,
            substeps: substeps.max(1),
            wave_factor: 1.0,
            substeps_used: substeps.max(1),
            steps: 0,
            time: 0.0,
            courant: 0.0,
            initialized: false,
        }
    }

    /// Total gas mass in the column sum m V \[kg\] (summed in cell order).
    pub fn total_mass(&self) -> f64 {
        self.mass.iter().sum::<f64>() * self.grid.volume()
    }

    /// Cell-centred gas velocity of cell c: the mean of its two faces per active axis [m/s].
    pub fn cell_velocity(&self, c: usize) -> DVec3 {
        let ijk = self.grid.coords(c);
        let mut u = DVec3::ZERO;
        for a in 0..3 {
            if !self.grid.active(a) {
                continue;
            }
            let mut hi = ijk;
            hi[a] += 1;
            u[a] = 0.5
                * (self.velocity[a][self.grid.face(a, ijk)]
                    + self.velocity[a][self.grid.face(a, hi)]);
        }
        u
    }

    /// Share of cell c in the drag momentum source: half of each interior face, all of a boundary
    /// face (so that the cell values sum to the face total) \[N\].
    pub fn cell_momentum_source(&self, c: usize) -> DVec3 {
        let ijk = self.grid.coords(c);
        let mut s = DVec3::ZERO;
        for a in 0..3 {
            if !self.grid.active(a) {
                continue;
            }
            let mut hi = ijk;
            hi[a] += 1;
            let lo_share = if ijk[a] == 0 { 1.0 } else { 0.5 };
            let hi_share = if ijk[a] + 1 == self.grid.n[a] {
                1.0
            } else {
                0.5
            };
            s[a] = lo_share * self.momentum_source[a][self.grid.face(a, ijk)]
                + hi_share * self.momentum_source[a][self.grid.face(a, hi)];
        }
        s
    }

    /// Sum of the drag momentum sources over all faces \[N\] (in face order).
    pub fn total_momentum_source(&self) -> DVec3 {
        DVec3::new(
            self.momentum_source[0].iter().sum(),
            self.momentum_source[1].iter().sum(),
            self.momentum_source[2].iter().sum(),
        )
    }

    /// Mean pressure of the cell row j \[Pa\].
    pub fn row_pressure(&self, j: usize) -> f64 {
        let g = &self.grid;
        let mut s = 0.0;
        for k in 0..g.n[2] {
            for i in 0..g.n[0] {
                s += self.pressure[g.cell(i, j, k)];
            }
        }
        s / (g.n[0] * g.n[2]) as f64
    }

    /// Pressure drop over the column \[Pa\]: inlet plane minus outlet plane (p0), from the pressure
    /// gradients that acted on the gas and the particles in the last gas step (their sub-step
    /// average), -sum_j h_j dp/dy_j along every column of faces (h_j = h, h/2 at the inlet and
    /// the outlet), averaged over the columns. This is the pressure drop the bed is held by: with
    /// it the momentum balance of gas and particles closes exactly (the instantaneous cell
    /// pressures also carry the jumps of the porosity updates).
    pub fn pressure_drop(&self) -> f64 {
        let g = &self.grid;
        let mut s = 0.0;
        for k in 0..g.n[2] {
            for i in 0..g.n[0] {
                for j in 0..=g.n[1] {
                    let h = if j == 0 || j == g.n[1] {
                        0.5 * g.h[1]
                    } else {
                        g.h[1]
                    };
                    s -= h * self.mean_pressure_gradient[1][g.face(1, [i, j, k])];
                }
            }
        }
        s / (g.n[0] * g.n[2]) as f64
    }

    /// Mean pressure on the inlet plane y = 0 \[Pa\] (p0 plus [`GasField::pressure_drop`]).
    pub fn inlet_pressure(&self) -> f64 {
        self.gas.outlet_pressure + self.pressure_drop()
    }

    /// Mean pressure of the first cell row minus that of the last (the literal cell-row reading
    /// of docs/physics.md section 5, from the instantaneous cell pressures) \[Pa\].
    pub fn row_pressure_drop(&self) -> f64 {
        self.row_pressure(0) - self.row_pressure(self.grid.n[1] - 1)
    }

    /// Mean porosity of the cells whose centre lies below `height` (the bed); 1 if there is none.
    pub fn mean_porosity_below(&self, height: f64) -> f64 {
        let g = &self.grid;
        let rows = ((height - g.origin.y) / g.h[1] - 0.5).floor() as i64 + 1;
        let rows = rows.clamp(0, g.n[1] as i64) as usize;
        if rows == 0 {
            return 1.0;
        }
        let mut s = 0.0;
        for k in 0..g.n[2] {
            for j in 0..rows {
                for i in 0..g.n[0] {
                    s += self.porosity[g.cell(i, j, k)];
                }
            }
        }
        s / (rows * g.n[0] * g.n[2]) as f64
    }

    /// Cell-centred cloud-in-cell interpolation of a cell array at x.
    pub fn interpolate_cells(&self, values: &[f64], x: DVec3) -> f64 {
        self.grid.cell_stencil(x).interpolate(values)
    }

    /// Gas velocity interpolated at x from the free faces [m/s].
    pub fn interpolate_velocity(&self, x: DVec3) -> DVec3 {
        let mut u = DVec3::ZERO;
        for a in 0..3 {
            if self.grid.active(a) {
                u[a] = self.grid.face_stencil(a, x).interpolate(&self.velocity[a]);
            }
        }
        u
    }

    /// Sub-step-averaged gas velocity (what the drag of the last gas step used) at x [m/s].
    pub fn interpolate_mean_velocity(&self, x: DVec3) -> DVec3 {
        let mut u = DVec3::ZERO;
        for a in 0..3 {
            if self.grid.active(a) {
                u[a] = self
                    .grid
                    .face_stencil(a, x)
                    .interpolate(&self.mean_velocity[a]);
            }
        }
        u
    }
}
