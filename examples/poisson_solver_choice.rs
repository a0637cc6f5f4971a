//! Sine transforms or multigrid for `coulomb_column`'s mesh: the measurement behind the choice
//! (docs/electrostatics.md, "Solver choice (why sine transforms)").
//!
//! On a 3D bed state (SCENARIO with STATE.csv; the charges are replaced by alternating +-1e-15 C
//! when the state has none, which changes no cost), it times:
//!
//! - `coulomb_column`'s long range at its defaults, `ColumnState::long_range_only`: charge
//!   assignment (TSC), the sine-transform solve, the three field components by ik
//!   differentiation and their interpolation to the particles (minimum of REPEATS calls);
//! - a geometric multigrid on the same mesh (the intervals `ColumnState::mesh`, spacing h on
//!   every axis, phi = 0 on every face): the 7-point discrete Poisson equation
//!   -lap phi = rho / eps0, V(2,2) cycles of red-black Gauss-Seidel, full-weighting restriction
//!   and trilinear prolongation, every axis halved while all intervals are even and at least 4,
//!   the coarsest level solved by conjugate gradients; the charge deposited on the nearest node.
//!   Printed: the V-cycles and the time to bring the residual to 1e-4 and to 1e-8 of the
//!   right-hand side's (minimum of 3 solves each). The multigrid solve alone, without the
//!   assignment, the field and the interpolation that the transform timing includes: any
//!   advantage is on the multigrid's side.
//!
//! A quasi-2D bed has no multigrid equivalent on its 2D mesh: the transforms' Green's function
//! erfc(k sigma / sqrt 2) / (2 eps0 k) is the potential in the plane of the charges with free
//! space in z, which a local stencil reaches only on a 3D mesh around the plane (a 2D
//! Laplacian would give the logarithmic potential of line charges). For a quasi-2D bed the
//! multigrid runs on such a mesh: the 2D mesh's intervals in x and y, and in z the span
//! [-W, W] of one column width W on either side of the plane (grounded faces there, as the open
//! top's face lies `open_margin` = 1 column width beyond the bed) at the same spacing.
//!
//! `RAYON_NUM_THREADS=1 cargo run --release --example poisson_solver_choice -- SCENARIO STATE.csv [REPEATS]`

mod common;

use common::timed;
use triboflow::systems::EPSILON_0;
use triboflow::systems::coulomb_column::{ColumnState, ColumnWalls, CoulombColumn};
use triboflow::systems::state::{Column, Particles, Walls};

/// One multigrid level: nodes 0..=n per axis (the faces at 0 and n hold phi = 0), x fastest.
struct Level {
    n: [usize; 3],
    /// 1 / h_a^2 per axis [1/m^2].
    inv_h2: [f64; 3],
    phi: Vec<f64>,
    rhs: Vec<f64>,
    residual: Vec<f64>,
}

impl Level {
    fn new(n: [usize; 3], h: [f64; 3]) -> Level {
        let len = (n[0] + 1) * (n[1] + 1) * (n[2] + 1);
        Level {
            n,
            inv_h2: h.map(|h| 1.0 / (h * h)),
            phi: vec![0.0; len],
            rhs: vec![0.0; len],
            residual: vec![0.0; len],
        }
    }

    fn strides(&self) -> [usize; 3] {
        [1, self.n[0] + 1, (self.n[0] + 1) * (self.n[1] + 1)]
    }

    fn index(&self, [i, j, k]: [usize; 3]) -> usize {
        i + (self.n[0] + 1) * (j + (self.n[1] + 1) * k)
    }

    /// Calls `f(index)` for every interior node.
    fn interior(&self, mut f: impl FnMut(usize, [usize; 3])) {
        for k in 1..self.n[2] {
            for j in 1..self.n[1] {
                for i in 1..self.n[0] {
                    f(self.index([i, j, k]), [i, j, k]);
                }
            }
        }
    }

    /// (A phi)_c = sum_a (2 phi_c - phi_c+a - phi_c-a) / h_a^2 (A = -lap, 7 points).
    fn apply(&self, v: &[f64], c: usize) -> f64 {
        let s = self.strides();
        (0..3)
            .map(|a| self.inv_h2[a] * (2.0 * v[c] - v[c + s[a]] - v[c - s[a]]))
            .sum()
    }

    /// Red-black Gauss-Seidel sweeps on A phi = rhs.
    fn smooth(&mut self, sweeps: usize) {
        let s = self.strides();
        let diag = 2.0 * self.inv_h2.iter().sum::<f64>();
        for _ in 0..sweeps {
            for colour in 0..2 {
                for k in 1..self.n[2] {
                    for j in 1..self.n[1] {
                        let first = 1 + (j + k + colour) % 2;
                        for i in (first..self.n[0]).step_by(2) {
                            let c = self.index([i, j, k]);
                            let mut sum = self.rhs[c];
                            for (inv_h2, &stride) in self.inv_h2.iter().zip(&s) {
                                sum += inv_h2 * (self.phi[c + stride] + self.phi[c - stride]);
                            }
                            self.phi[c] = sum / diag;
                        }
                    }
                }
            }
        }
    }

    /// residual = rhs - A phi; returns its Euclidean norm.
    fn update_residual(&mut self) -> f64 {
        let mut r = std::mem::take(&mut self.residual);
        let mut norm = 0.0;
        self.interior(|c, _| {
            r[c] = self.rhs[c] - self.apply(&self.phi, c);
            norm += r[c] * r[c];
        });
        self.residual = r;
        norm.sqrt()
    }

    /// Conjugate gradients on A phi = rhs to 1e-12 of |rhs| (the coarsest level).
    fn solve_cg(&mut self) {
        let len = self.phi.len();
        let mut phi = std::mem::take(&mut self.phi);
        let (mut r, mut d, mut ad) = (vec![0.0; len], vec![0.0; len], vec![0.0; len]);
        let (mut rr, mut target) = (0.0, 0.0);
        self.interior(|c, _| {
            r[c] = self.rhs[c] - self.apply(&phi, c);
            d[c] = r[c];
            rr += r[c] * r[c];
            target += self.rhs[c] * self.rhs[c];
        });
        target *= 1e-24;
        for _ in 0..len {
            if rr <= target {
                break;
            }
            let mut dad = 0.0;
            self.interior(|c, _| {
                ad[c] = self.apply(&d, c);
                dad += d[c] * ad[c];
            });
            let alpha = rr / dad;
            let mut next = 0.0;
            self.interior(|c, _| {
                phi[c] += alpha * d[c];
                r[c] -= alpha * ad[c];
                next += r[c] * r[c];
            });
            let beta = next / rr;
            rr = next;
            self.interior(|c, _| d[c] = r[c] + beta * d[c]);
        }
        self.phi = phi;
    }
}

/// The multigrid hierarchy over the mesh of `n` intervals of spacing h.
struct Multigrid {
    levels: Vec<Level>,
}

/// Full-weighting restriction weight of the fine node at offset d in {-1, 0, 1} along one axis
/// from the coarse node's position.
fn weight(d: i64) -> f64 {
    if d == 0 { 0.5 } else { 0.25 }
}

impl Multigrid {
    fn new(n: [usize; 3], h: f64) -> Multigrid {
        let mut levels = vec![Level::new(n, [h; 3])];
        loop {
            let last = levels.last().unwrap();
            if last.n.iter().any(|&m| m % 2 != 0 || m < 4) {
                break;
            }
            let h = last.inv_h2.map(|x| 2.0 / x.sqrt());
            levels.push(Level::new(last.n.map(|m| m / 2), h));
        }
        Multigrid { levels }
    }

    fn v_cycle(&mut self, l: usize) {
        if l + 1 == self.levels.len() {
            self.levels[l].solve_cg();
            return;
        }
        self.levels[l].smooth(2);
        self.levels[l].update_residual();
        let (fine, coarse) = self.levels.split_at_mut(l + 1);
        let (fine, coarse) = (&fine[l], &mut coarse[0]);
        let fs = fine.strides();
        coarse.phi.iter_mut().for_each(|v| *v = 0.0);
        let mut rhs = std::mem::take(&mut coarse.rhs);
        coarse.interior(|cc, [i, j, k]| {
            let centre = fine.index([2 * i, 2 * j, 2 * k]) as i64;
            let mut sum = 0.0;
            for dk in -1i64..=1 {
                for dj in -1i64..=1 {
                    for di in -1i64..=1 {
                        let f = centre + di * fs[0] as i64 + dj * fs[1] as i64 + dk * fs[2] as i64;
                        sum += weight(di) * weight(dj) * weight(dk) * fine.residual[f as usize];
                    }
                }
            }
            // Full weighting (weights summing to 1) with the coarse operator rediscretized at
            // 2h: the weighted residual is the coarse right-hand side as it is.
            rhs[cc] = sum;
        });
        coarse.rhs = rhs;
        self.v_cycle(l + 1);
        let (fine, coarse) = self.levels.split_at_mut(l + 1);
        let (fine, coarse) = (&mut fine[l], &coarse[0]);
        let mut phi = std::mem::take(&mut fine.phi);
        fine.interior(|c, ijk| {
            // Trilinear interpolation of the coarse correction: per axis the coarse node i/2
            // (even i) or the mean of (i-1)/2 and (i+1)/2 (odd i).
            let mut corr = 0.0;
            let axis = |m: usize| -> [(usize, f64); 2] {
                if m.is_multiple_of(2) {
                    [(m / 2, 1.0), (m / 2, 0.0)]
                } else {
                    [((m - 1) / 2, 0.5), (m.div_ceil(2), 0.5)]
                }
            };
            let [ax, ay, az] = [axis(ijk[0]), axis(ijk[1]), axis(ijk[2])];
            for &(k, wk) in &az {
                for &(j, wj) in &ay {
                    for &(i, wi) in &ax {
                        corr += wi * wj * wk * coarse.phi[coarse.index([i, j, k])];
                    }
                }
            }
            phi[c] += corr;
        });
        fine.phi = phi;
        self.levels[l].smooth(2);
    }

    /// V-cycles from phi = 0 until |rhs - A phi| <= tol |rhs|: the cycles done.
    fn solve(&mut self, tol: f64) -> usize {
        let top = &mut self.levels[0];
        top.phi.iter_mut().for_each(|v| *v = 0.0);
        let norm_rhs = top.rhs.iter().map(|v| v * v).sum::<f64>().sqrt();
        for cycle in 1..=100 {
            self.v_cycle(0);
            if self.levels[0].update_residual() <= tol * norm_rhs {
                return cycle;
            }
        }
        usize::MAX
    }
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [scenario, state, rest @ ..] = args.as_slice() else {
        anyhow::bail!("usage: poisson_solver_choice SCENARIO STATE.csv [REPEATS]");
    };
    let repeats: usize = rest.first().map(|s| s.parse()).transpose()?.unwrap_or(10);
    let sim = common::simulation_from_state(scenario, state)?;
    let mut p: Particles = sim.particles().clone();
    if p.charge.iter().all(|&q| q == 0.0) {
        for (i, q) in p.charge.iter_mut().enumerate() {
            *q = if i % 2 == 0 { 1e-15 } else { -1e-15 };
        }
    }
    let walls: Walls = sim.world.resource::<Walls>().clone();
    let column: Column = *sim.world.resource::<Column>();
    let planar = column.dimension.is_quasi2d();
    let radius = p.radius.iter().copied().fold(0.0, f64::max);
    let column_walls = ColumnWalls::new(&walls, planar).map_err(anyhow::Error::msg)?;
    let mut s = ColumnState::new(
        &CoulombColumn::default(),
        column_walls,
        radius,
        column.width,
        1,
    );
    let (transform_seconds, _) = timed(repeats, || s.long_range_only(&p));
    let h = s.spacing;
    // Quasi-2D: z in [-W, W], an even number of intervals (the plane z = 0 a node).
    let z_intervals = 2 * ((column.width / h).ceil() as usize);
    let n: [usize; 3] = [
        s.mesh[0],
        s.mesh[1],
        s.mesh.get(2).copied().unwrap_or(z_intervals),
    ];
    let lo = [0.0, 0.0, if planar { -column.width } else { 0.0 }];
    println!(
        "{}: {} particles, transform mesh {:?} intervals, multigrid mesh {} x {} x {} (h = {h:.3e} m), {} threads",
        state,
        p.len(),
        s.mesh,
        n[0],
        n[1],
        n[2],
        rayon::current_num_threads()
    );
    println!(
        "sine transforms (coulomb_column long range: assignment, solve, field, interpolation): {:.2} ms",
        transform_seconds * 1e3
    );
    let mut mg = Multigrid::new(n, h);
    // The charge on the nearest node, as a density [C/m^3] over eps0.
    {
        let top = &mut mg.levels[0];
        for (x, &q) in p.position.iter().zip(&p.charge) {
            let node = [0, 1, 2].map(|a| {
                (((x[a] - lo[a]) / h).round() as usize).clamp(1, n[a].saturating_sub(1).max(1))
            });
            let c = top.index(node);
            top.rhs[c] += q / (h * h * h * EPSILON_0);
        }
    }
    let sizes: Vec<String> = mg
        .levels
        .iter()
        .map(|l| format!("{}x{}x{}", l.n[0], l.n[1], l.n[2]))
        .collect();
    println!("multigrid levels (intervals): {}", sizes.join(", "));
    for tol in [1e-4, 1e-8] {
        let (seconds, cycles) = timed(3, || mg.solve(tol));
        println!(
            "multigrid to a residual of {tol:.0e}: {cycles} V(2,2) cycles, {:.2} ms ({:.1}x the transforms)",
            seconds * 1e3,
            seconds / transform_seconds
        );
    }
    Ok(())
}
