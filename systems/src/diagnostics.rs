//! Observables of the particle phase (SPEC section 7). Sums run in fixed chunk order, so every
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
