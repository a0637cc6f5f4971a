//! The agglomerate columns of timeseries.csv (`clusters`, `largest_cluster`,
//! `mean_cluster_size`, `clustered_fraction`, `unlike_contact_fraction`, `wall_layer`) on
//! hand-built beds whose contact graph is known exactly: each bed is placed with the touching
//! pairs overlapping by 1e-8 m (0.02 % of R) and the others at least 10 um apart, one step is
//! run (the contact pass finds the contacts), and the sampled row must hold the exact counts.

mod common;
use common::*;

const R: f64 = 5e-5;
/// Centre distance of two touching particles: overlap 1e-8 m.
const TOUCH: f64 = 2.0 * R - 1e-8;

/// A particle row of species `species` at (x, y, z), at rest.
fn at(id: u64, species: &str, x: f64, y: f64, z: f64) -> String {
    format!("{id},{x:e},{y:e},{z:e},{R:e},{species},0,0,0,0,0,0,0\n")
}

/// Runs one step of a contact-only bed of the two chargeable species in a 4 mm x 4 mm column
/// (left, right, bottom walls; 3D: also front and back, depth 1 mm) and returns the
/// agglomerate columns of its one sample.
fn agglomerate_columns(rows: &str, three_d: bool) -> [f64; 6] {
    let dir = temp_dir();
    std::fs::write(dir.path().join("particles.csv"), format!("{HEADER}{rows}")).unwrap();
    let (dimension, depth, extra_walls) = if three_d {
        (
            "ThreeD",
            1e-3,
            r#"(side: Front, material: "steel"), (side: Back, material: "steel"),"#,
        )
    } else {
        ("Quasi2d", 1e-4, "")
    };
    let text = format!(
        r#"Scenario(
    version: 1, name: "agglomerates", dimension: {dimension},
    column: (width: 4e-3, height: 4e-3, depth: {depth:e}),
    {CHARGEABLE_SPECIES}
    walls: [(side: Left, material: "steel"), (side: Right, material: "steel"),
            (side: Bottom, material: "steel"), {extra_walls}],
    particles: Csv(path: "particles.csv"),
    time_step: RayleighFraction(0.3),
    duration: 1e-3,
    systems: [(name: "neighbour_grid"), (name: "hertz_mindlin"), (name: "integration"),
              (name: "diagnostics")],
)"#
    );
    let mut sim = build(&text, dir.path().to_path_buf());
    sim.step();
    let ts = sim.timeseries();
    let row = ts.rows.last().expect("one sample");
    let column = |name: &str| {
        let k = ts
            .header
            .iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("no column {name}"));
        row[k]
    };
    [
        column("clusters"),
        column("largest_cluster"),
        column("mean_cluster_size"),
        column("clustered_fraction"),
        column("unlike_contact_fraction"),
        column("wall_layer"),
    ]
}

#[test]
fn a_chain_of_alternating_species_is_one_cluster_of_unlike_contacts() {
    // Five particles in a horizontal chain (species alternating, every contact unlike) and three
    // loose particles above it.
    let mut rows = String::new();
    for k in 0..5 {
        let species = if k % 2 == 0 { "high_phi" } else { "low_phi" };
        rows += &at(k + 1, species, 1e-3 + k as f64 * TOUCH, 1e-3, 0.0);
    }
    for k in 0..3 {
        rows += &at(10 + k, "high_phi", 1e-3 + k as f64 * 3.0 * R, 2e-3, 0.0);
    }
    // 1 cluster of 5; weight-average size 25/5 = 5; 5 of 8 clustered; 4 of 4 contacts unlike.
    assert_eq!(
        agglomerate_columns(&rows, false),
        [1.0, 5.0, 5.0, 5.0 / 8.0, 1.0, 0.0]
    );
}

#[test]
fn two_separate_clusters_are_counted_apart() {
    // A triangle of three like particles, a pair of unlike particles, one loose particle.
    let h = TOUCH * 3f64.sqrt() / 2.0;
    let rows = [
        at(1, "high_phi", 1e-3, 1e-3, 0.0),
        at(2, "high_phi", 1e-3 + TOUCH, 1e-3, 0.0),
        at(3, "high_phi", 1e-3 + TOUCH / 2.0, 1e-3 + h, 0.0),
        at(4, "high_phi", 2.5e-3, 1e-3, 0.0),
        at(5, "low_phi", 2.5e-3 + TOUCH, 1e-3, 0.0),
        at(6, "low_phi", 2e-3, 3e-3, 0.0),
    ]
    .concat();
    // 2 clusters (3 and 2); weight-average size (9 + 4) / 5 = 2.6; 5 of 6 clustered;
    // 1 of the 4 contacts unlike.
    let got = agglomerate_columns(&rows, false);
    assert_eq!(got, [2.0, 3.0, 2.6, 5.0 / 6.0, 0.25, 0.0]);
}

#[test]
fn an_alternating_square_lattice_has_only_unlike_contacts() {
    // A 4 x 4 square lattice of touching neighbours, species in a checkerboard: 24 contacts,
    // all unlike (the diagonals, 2 sqrt(2) R apart, do not touch).
    let mut rows = String::new();
    for a in 0..4 {
        for b in 0..4 {
            let species = if (a + b) % 2 == 0 {
                "high_phi"
            } else {
                "low_phi"
            };
            let (x, y) = (1e-3 + a as f64 * TOUCH, 1e-3 + b as f64 * TOUCH);
            rows += &at(1 + 4 * a + b, species, x, y, 0.0);
        }
    }
    assert_eq!(
        agglomerate_columns(&rows, false),
        [1.0, 16.0, 16.0, 1.0, 1.0, 0.0]
    );
}

#[test]
fn the_wall_layer_counts_particles_on_side_walls_once() {
    // Quasi-2D: three on the left wall, two on the right, one in the bottom-left corner (left
    // wall and floor: counted once), one on the floor only (not a side wall), one loose.
    let on = R - 1e-8;
    let rows = [
        at(1, "high_phi", on, 1e-3, 0.0),
        at(2, "high_phi", on, 2e-3, 0.0),
        at(3, "low_phi", on, 3e-3, 0.0),
        at(4, "low_phi", 4e-3 - on, 1e-3, 0.0),
        at(5, "high_phi", 4e-3 - on, 2e-3, 0.0),
        at(6, "low_phi", on, on, 0.0),
        at(7, "high_phi", 2e-3, on, 0.0),
        at(8, "high_phi", 2e-3, 2e-3, 0.0),
    ]
    .concat();
    assert_eq!(
        agglomerate_columns(&rows, false),
        [0.0, 1.0, 0.0, 0.0, 0.0, 6.0]
    );
    // 3D: one on the front wall, one on the back, one in the front-left edge (counted once),
    // one on the floor only; the front and back walls are side walls.
    let (mid, depth) = (0.5e-3, 1e-3);
    let rows = [
        at(1, "high_phi", 2e-3, 1e-3, on),
        at(2, "low_phi", 2e-3, 2e-3, depth - on),
        at(3, "low_phi", on, 3e-3, on),
        at(4, "high_phi", 3e-3, on, mid),
    ]
    .concat();
    assert_eq!(
        agglomerate_columns(&rows, true),
        [0.0, 1.0, 0.0, 0.0, 0.0, 3.0]
    );
}
