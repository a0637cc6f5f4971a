//! What the cut-off misses, and what `coulomb_column` costs: on a bed state of a chargeable
//! scenario (a snapshot or `final_state.csv` of the reference study, with its charges), the
//! electrostatic force of `coulomb_cutoff` + `image_force` (r_c = 10 R, the study's) and of
//! `coulomb_column` at several settings, each against a converged `coulomb_column` (h = R/4,
//! r_s = 10 R, TSC, open faces 3 column widths away). Prints per setting the median and 95th
//! percentile of |F - F_ref| / |F_ref| over the charged particles, the same for the wall-normal
//! force of the particles within 2 R of a side wall, and the time of one update (minimum of
//! `REPEATS`, on the rayon threads of the process: set RAYON_NUM_THREADS).
//!
//! `cargo run --release --example column_error_study -- SCENARIO STATE.csv [REPEATS] [HOLD_STEPS]`
//!
//! With HOLD_STEPS, also the error of holding the mesh field (`long_range_every: m`): the bed is
//! run HOLD_STEPS steps from STATE by SCENARIO; every 10 steps the force of `coulomb_column` at
//! its defaults is computed fresh and with the mesh field of the last solve of a period of m
//! updates (m = 2, 5, 10, 20, 50); printed per m: the hold time and the median and 95th
//! percentile over particles and updates of |q (E_held - E_now)| / |F_now|.

mod common;

use common::timed;
use triboflow::systems::DVec3;
use triboflow::systems::coulomb_column::{
    Assignment, ColumnLongRange, ColumnState, ColumnWalls, CoulombColumn,
};
use triboflow::systems::electrostatics::{CoulombState, Cutoff, ImageState, PairKernel};
use triboflow::systems::state::{Column, Particles, Walls};

/// The q-th quantile of `v` (sorted in place).
fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [scenario, state, rest @ ..] = args.as_slice() else {
        anyhow::bail!("usage: column_error_study SCENARIO STATE.csv [REPEATS]");
    };
    let repeats: usize = rest.first().map(|s| s.parse()).transpose()?.unwrap_or(20);
    let hold_steps: Option<u64> = rest.get(1).map(|s| s.parse()).transpose()?;
    let mut sim = common::simulation_from_state(scenario, state)?;
    let p: Particles = sim.particles().clone();
    let walls: Walls = sim.world.resource::<Walls>().clone();
    let column: Column = *sim.world.resource::<Column>();
    let radius = p.radius.iter().copied().fold(0.0, f64::max);
    let planar = column.dimension.is_quasi2d();
    let column_walls = ColumnWalls::new(&walls, planar).map_err(anyhow::Error::msg)?;
    let column_state = |params: &CoulombColumn| {
        ColumnState::new(params, column_walls.clone(), radius, column.width, 1)
    };
    let reference = {
        let mut s = column_state(&CoulombColumn {
            mesh_spacing: Cutoff::Radii(0.25),
            short_range: Cutoff::Radii(10.0),
            assignment: Assignment::Tsc,
            open_margin: 3.0,
            ..Default::default()
        });
        s.update(&p);
        s.force
    };
    let charged: Vec<usize> = (0..p.len()).filter(|&i| p.charge[i] != 0.0).collect();
    let near_wall: Vec<usize> = charged
        .iter()
        .copied()
        .filter(|&i| {
            let x = p.position[i].x;
            x < 3.0 * radius || x > column.width - 3.0 * radius
        })
        .collect();
    let net: f64 = p.charge.iter().sum();
    let top = p.position.iter().map(|x| x.y).fold(0.0, f64::max);
    println!(
        "{}: {} particles ({} charged, net charge {net:.3e} C, top {top:.4e} m), {} within 2 R of a side wall; {} threads",
        state,
        p.len(),
        charged.len(),
        near_wall.len(),
        rayon::current_num_threads()
    );
    let report = |name: &str, seconds: f64, f: &[DVec3]| {
        let mut rel: Vec<f64> = charged
            .iter()
            .map(|&i| (f[i] - reference[i]).length() / reference[i].length())
            .collect();
        let mut normal: Vec<f64> = near_wall
            .iter()
            .map(|&i| (f[i].x - reference[i].x).abs() / reference[i].x.abs())
            .collect();
        let (m, p95) = (quantile(&mut rel, 0.5), quantile(&mut rel, 0.95));
        let (nm, n95) = if normal.is_empty() {
            (f64::NAN, f64::NAN)
        } else {
            (quantile(&mut normal, 0.5), quantile(&mut normal, 0.95))
        };
        println!(
            "| {name} | {m:.2e} | {p95:.2e} | {nm:.2e} | {n95:.2e} | {:.0} |",
            seconds * 1e6
        );
    };
    println!(
        "| forces | median rel. error | 95th pct | wall-normal, within 2 R: median | 95th pct | update [us] |"
    );
    println!("| --- | ---: | ---: | ---: | ---: | ---: |");
    let rc = 10.0 * radius;
    let mut coulomb = CoulombState::new(rc, 0.05 * rc, 1);
    let mut image = ImageState::new(rc, 1);
    coulomb.update(&p, PairKernel::default());
    let (seconds, cut) = timed(repeats, || {
        coulomb.update(&p, PairKernel::default());
        image.update(&p, &walls);
        coulomb
            .force
            .iter()
            .zip(&image.force)
            .map(|(a, b)| *a + *b)
            .collect::<Vec<_>>()
    });
    report("coulomb_cutoff + image_force, r_c = 10 R", seconds, &cut);
    for (h, rs, scheme) in [
        (1.0, 6.0, Assignment::Cic),
        (1.0, 5.0, Assignment::Cic),
        (1.0, 8.0, Assignment::Cic),
        (0.5, 6.0, Assignment::Cic),
        (1.0, 6.0, Assignment::Tsc),
        (2.0, 8.0, Assignment::Tsc),
        (0.5, 10.0, Assignment::Tsc),
    ] {
        let mut s = column_state(&CoulombColumn {
            mesh_spacing: Cutoff::Radii(h),
            short_range: Cutoff::Radii(rs),
            assignment: scheme,
            ..Default::default()
        });
        s.update(&p);
        let (seconds, f) = timed(repeats, || {
            s.update(&p);
            s.force.clone()
        });
        let (mesh_seconds, _) = timed(repeats, || s.long_range_only(&p));
        report(
            &format!(
                "coulomb_column, h = {h} R, r_s = {rs} R, {scheme:?} (mesh {:?}: {:.0} us)",
                s.mesh,
                mesh_seconds * 1e6
            ),
            seconds,
            &f,
        );
    }
    // The defaults as a run uses them: the mesh solved on every `long_range_every`-th update.
    {
        let params = CoulombColumn::default();
        let m = params.long_range_every as usize;
        let mut s = column_state(&params);
        let mut long = ColumnLongRange::new(params.long_range_every);
        let (seconds, _) = timed(repeats, || {
            for _ in 0..m {
                s.update_holding(&p, &mut long);
            }
        });
        println!(
            "| coulomb_column defaults, per update over a period of long_range_every = {m} (one mesh solve) | | | | | {:.0} |",
            seconds / m as f64 * 1e6
        );
    }
    if let Some(steps) = hold_steps {
        hold_study(&mut sim, steps, |p: &Particles| {
            let mut s = column_state(&CoulombColumn::default());
            s.update(p);
            let long = s.long_range_only(p);
            (s.force, long)
        });
    }
    Ok(())
}

/// The error of holding the mesh field for m updates (see the module docs).
fn hold_study(
    sim: &mut triboflow::Simulation,
    steps: u64,
    forces: impl Fn(&Particles) -> (Vec<DVec3>, Vec<DVec3>),
) {
    const EVERY: u64 = 10;
    let periods = [2u64, 5, 10, 20, 50];
    let mut held: Vec<Vec<DVec3>> = vec![Vec::new(); periods.len()];
    let mut errors: Vec<Vec<f64>> = vec![Vec::new(); periods.len()];
    let dt = sim.clock().dt;
    for update in 0..steps / EVERY {
        for _ in 0..EVERY {
            sim.step();
        }
        let p = sim.particles();
        let (total, long) = forces(p);
        // E_L at each particle now (q = 0: no field needed, no force).
        let field: Vec<DVec3> = long
            .iter()
            .zip(&p.charge)
            .map(|(f, &q)| if q == 0.0 { DVec3::ZERO } else { *f / q })
            .collect();
        for (k, &m) in periods.iter().enumerate() {
            if update % m == 0 || held[k].len() != field.len() {
                held[k] = field.clone();
                continue;
            }
            for i in 0..p.len() {
                if p.charge[i] != 0.0 && total[i] != DVec3::ZERO {
                    let e = (p.charge[i] * (held[k][i] - field[i])).length() / total[i].length();
                    errors[k].push(e);
                }
            }
        }
    }
    println!("| long_range_every m | hold [us] | median of abs(q dE_L)/abs(F) | 95th pct |");
    println!("| ---: | ---: | ---: | ---: |");
    for (k, &m) in periods.iter().enumerate() {
        let (med, p95) = (
            quantile(&mut errors[k], 0.5),
            quantile(&mut errors[k], 0.95),
        );
        println!(
            "| {m} | {:.1} | {med:.2e} | {p95:.2e} |",
            (m * EVERY) as f64 * dt * 1e6
        );
    }
}
