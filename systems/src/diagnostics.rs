//! Observables of the particle phase (docs/physics.md section 7). Sums run in fixed chunk order, so every
//! value is bit-identical on any thread count.

use crate::parallel::{max_chunks, sum_chunks};
use crate::state::{ContactStats, Dimension, Particles};
use glam::DVec3;

/// Translational plus rotational kinetic energy sum(m v^2/2 + I omega^2/2) \[J\].
pub fn kinetic_energy(p: &Particles) -> f64 {
    sum_chunks(p.len(), |i| {
        0.5 * p.mass[i] * p.velocity[i].length_squared()
            + 0.5 * p.angular_velocity[i].length_squared() / p.inv_inertia[i]
    })
}

/// Largest particle speed |v| [m/s].
pub fn max_speed(p: &Particles) -> f64 {
    max_chunks(p.len(), |i| p.velocity[i].length_squared()).sqrt()
}

/// Mean coordination number: particle-particle contacts per particle, 2 N_c / N [-].
pub fn coordination_number(stats: &ContactStats, p: &Particles) -> f64 {
    if p.is_empty() {
        0.0
    } else {
        2.0 * stats.particle_contacts as f64 / p.len() as f64
    }
}

/// Granular temperature `T_g = <|v - <v>|^2> / D_n` [m^2/s^2], D_n = 2 (quasi-2D) or 3.
pub fn granular_temperature(p: &Particles, dimension: Dimension) -> f64 {
    let n = p.len();
    if n == 0 {
        return 0.0;
    }
    let mean = DVec3::new(
        sum_chunks(n, |i| p.velocity[i].x),
        sum_chunks(n, |i| p.velocity[i].y),
        sum_chunks(n, |i| p.velocity[i].z),
    ) / n as f64;
    sum_chunks(n, |i| (p.velocity[i] - mean).length_squared())
        / (n as f64 * dimension.degrees_of_freedom() as f64)
}

/// Bed height \[m\]: the height y + R below which 99 % of the particle tops lie (robust to a few
/// particles thrown above the bed).
pub fn bed_height(p: &Particles) -> f64 {
    if p.is_empty() {
        return 0.0;
    }
    let mut tops: Vec<f64> = (0..p.len())
        .map(|i| p.position[i].y + p.radius[i])
        .collect();
    let k = ((0.99 * tops.len() as f64).ceil() as usize).clamp(1, tops.len()) - 1;
    *tops.select_nth_unstable_by(k, f64::total_cmp).1
}

/// Agglomerates: the clusters of the contact graph, whose nodes are the particles and whose
/// edges are the touching particle-particle pairs (overlap > 0 at this step's contact pass, the
/// contacts that [`coordination_number`] counts), found by union-find; and the wall layer.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Agglomerates {
    /// Clusters of two or more particles [-].
    pub clusters: usize,
    /// Particles in the largest cluster (1 when no two particles touch, 0 without particles).
    pub largest_cluster: usize,
    /// Mean size of the cluster a clustered particle belongs to, sum(s^2) / sum(s) over the
    /// clusters of s >= 2 particles (the weight-average size; the number average is
    /// `clustered_fraction * N / clusters`) [particles]; 0 without clusters.
    pub mean_cluster_size: f64,
    /// Share of the particles that belong to a cluster of two or more [-].
    pub clustered_fraction: f64,
    /// Share of the touching pairs whose two particles are of different species [-]; 0 when no
    /// pair touches. In a random mixture of species shares x_s it would be about 1 - sum(x_s^2)
    /// (0.5 for two equal species).
    pub unlike_contact_fraction: f64,
    /// Particles touching a side wall (a wall whose normal is perpendicular to gravity: left,
    /// right, front, back), each counted once [-].
    pub wall_layer: usize,
}

impl Agglomerates {
    /// Measures the agglomerates of `p` from its touching pairs (i, j) (particle indices, each
    /// pair once) and the indices of the particles touching a side wall (repeats allowed).
    pub fn measure(
        p: &Particles,
        touching_pairs: impl IntoIterator<Item = (usize, usize)>,
        on_side_wall: impl IntoIterator<Item = usize>,
    ) -> Self {
        let n = p.len();
        let mut sets = DisjointSets::new(n);
        let (mut pairs, mut unlike) = (0usize, 0usize);
        for (i, j) in touching_pairs {
            pairs += 1;
            unlike += usize::from(p.species[i] != p.species[j]);
            sets.union(i, j);
        }
        let mut on_wall = vec![false; n];
        for i in on_side_wall {
            on_wall[i] = true;
        }
        let (mut clusters, mut clustered, mut weighted) = (0usize, 0usize, 0usize);
        let mut largest = usize::from(n > 0);
        for root in 0..n {
            let s = sets.size_of_root(root);
            if s >= 2 {
                clusters += 1;
                clustered += s;
                weighted += s * s;
                largest = largest.max(s);
            }
        }
        let ratio = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
        Agglomerates {
            clusters,
            largest_cluster: largest,
            mean_cluster_size: ratio(weighted, clustered),
            clustered_fraction: ratio(clustered, n),
            unlike_contact_fraction: ratio(unlike, pairs),
            wall_layer: on_wall.iter().filter(|&&w| w).count(),
        }
    }
}

/// Union-find over 0..n with union by size and path halving.
struct DisjointSets {
    parent: Vec<u32>,
    /// Size of the set of each root (meaningless for non-roots).
    size: Vec<u32>,
}

impl DisjointSets {
    fn new(n: usize) -> Self {
        DisjointSets {
            parent: (0..n as u32).collect(),
            size: vec![1; n],
        }
    }

    fn find(&mut self, mut i: usize) -> usize {
        while self.parent[i] as usize != i {
            let grandparent = self.parent[self.parent[i] as usize];
            self.parent[i] = grandparent;
            i = grandparent as usize;
        }
        i
    }

    fn union(&mut self, a: usize, b: usize) {
        let (mut a, mut b) = (self.find(a), self.find(b));
        if a == b {
            return;
        }
        if self.size[a] < self.size[b] {
            std::mem::swap(&mut a, &mut b);
        }
        self.parent[b] = a as u32;
        self.size[a] += self.size[b];
    }

    /// The size of the set whose root is `i`; 0 when `i` is not a root.
    fn size_of_root(&self, i: usize) -> usize {
        if self.parent[i] as usize == i {
            self.size[i] as usize
        } else {
            0
        }
    }
}
