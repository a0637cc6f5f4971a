//! Gas-phase plug-ins: `porosity`, `di_felice_drag`, `gas` (docs/physics.md section 5; the numerics are in
//! `triboflow_systems::gas`), the gas-field VTK writer and the minimum-fluidization analysis
//! behind `triboflow umf RUN_DIR`.

use crate::registry::{Install, Registry, SystemPlugin};
use anyhow::{Context, Result, bail};
use bevy_ecs::prelude::World;
use std::fmt::Write as _;
use std::path::Path;
use triboflow_systems::StepSet;
use triboflow_systems::diagnostics::bed_height;
use triboflow_systems::gas::solver::{inverse_length, period_from_cfl};
use triboflow_systems::gas::*;
use triboflow_systems::renumber::track;
use triboflow_systems::state::{Clock, Column, Dimension, Gravity, Particles};

pub fn register(r: &mut Registry) {
    r.register::<PorosityParams>()
        .register::<DiFeliceParams>()
        .register::<GasParams>();
}

impl SystemPlugin for PorosityParams {
    const NAME: &'static str = "porosity";
    const STEP: StepSet = StepSet::DragCoupling;
    const DOC: &'static str = "Porosity of every gas cell at each gas step: each sphere's volume spread onto the cell centres with\n\
        cloud-in-cell weights summing to 1 (conservative), eps = 1 - sum w V_sphere/(dx dy D) (quasi-2D: D = depth),\n\
        or the Hoomans mapping eps = 1 - 2/sqrt(pi sqrt3) (1 - eps_2D)^1.5 of the disc-area fraction; the gas sees\n\
        max(eps, min_porosity). Runs at the gas period (leave `every` at 1).";
    const REQUIRES: &'static [&'static str] = &["gas"];
    fn install(&self, ctx: &mut Install) -> Result<()> {
        if ctx.every() != 1 {
            bail!("porosity runs at the gas steps: set `every` on the `gas` entry, not here");
        }
        if self.mapping == PorosityMapping::Hoomans
            && ctx.world.resource::<Column>().dimension == Dimension::ThreeD
        {
            bail!("the Hoomans mapping is a quasi-2D mapping; use mapping: Volume in 3D");
        }
        ctx.world.insert_resource(*self);
        ctx.add_system_each_step(porosity_system);
        Ok(())
    }
}

impl SystemPlugin for DiFeliceParams {
    const NAME: &'static str = "di_felice_drag";
    const STEP: StepSet = StepSet::DragCoupling;
    const DOC: &'static str = "Di Felice drag f_d = 0.5 C_d rho_g (pi d^2/4) eps^(2-chi) |u-v| (u-v), C_d = (0.63 + 4.8/sqrt Re)^2,\n\
        chi = 3.7 - 0.65 exp(-(1.5 - log10 Re)^2/2), Re = rho_g d eps |u-v|/mu_g, plus f_p = -V_p grad p (model A);\n\
        eps, u, rho_g, grad p interpolated to the particle. Recomputed at each gas step with the drag implicit in\n\
        the gas momentum (equal and opposite source: momentum balances to round-off), added on every DEM step.";
    const REQUIRES: &'static [&'static str] = &["gas"];
    fn install(&self, ctx: &mut Install) -> Result<()> {
        if ctx.every() != 1 {
            bail!(
                "di_felice_drag is recomputed at the gas steps and applied every step: set `every` on the `gas` entry"
            );
        }
        let n = ctx.world.resource::<Particles>().len();
        ctx.world.insert_resource(*self);
        ctx.world.insert_resource(GasParticleForces {
            beta: vec![0.0; n],
            drag: vec![Default::default(); n],
            pressure: vec![Default::default(); n],
            total: vec![Default::default(); n],
        });
        ctx.persist::<GasParticleForces>("gas_particle_forces");
        track::<GasParticleForces>(ctx.world);
        ctx.add_system_each_step(hold_gas_forces);
        Ok(())
    }
}

impl SystemPlugin for GasParams {
    const NAME: &'static str = "gas";
    const STEP: StepSet = StepSet::GasUpdate;
    const DOC: &'static str = "Isothermal compressible volume-averaged gas (model A) on a staggered nx x ny (x nz) grid:\n\
        d(eps rho)/dt + div(eps rho u) = 0, eps rho Du/Dt = -eps grad p + eps mu lap u + eps rho g - F_pf/V, p = rho R T/M.\n\
        Gas (coupling) step dt_f = every x dt in `substeps` explicit forward-backward acoustic sub-steps with the\n\
        particles frozen (every = 1: chosen from (dt_f/substeps) (c + max_gas_speed) sqrt(sum 1/h^2) <= cfl; more\n\
        sub-steps when the porosity field raises the acoustic bound), drag implicit. Inlet at the base with\n\
        superficial velocity v_g (mass flux rho v_g, constant or a piecewise-linear schedule), outlet at the top at p0,\n\
        no-slip or free-slip side walls.";
    fn validate(&self) -> Result<(), String> {
        GasParams::validate(self)
    }
    fn install(&self, ctx: &mut Install) -> Result<()> {
        let column = *ctx.world.resource::<Column>();
        let dt = ctx.world.resource::<Clock>().dt;
        let quasi2d = column.dimension.is_quasi2d();
        let (nx, ny, nz) = self.cells;
        let grid = GasGrid::new(
            [nx, ny, nz],
            column.width,
            column.height,
            column.depth,
            quasi2d,
        );
        let every = if ctx.every() > 1 {
            ctx.every()
        } else {
            period_from_cfl(&grid, self, dt)
        };
        // With a given period, enough sub-steps for the acoustic limit (at least `substeps`).
        let c = self.properties().sound_speed_squared().sqrt();
        let needed =
            every as f64 * dt * (c + self.max_gas_speed) * inverse_length(&grid) / self.cfl;
        let substeps = self.substeps.max(needed.ceil() as u64).max(1);
        ctx.world.insert_resource(GasField::new(
            grid,
            self.properties(),
            every as f64 * dt,
            every,
            substeps,
        ));
        ctx.world.insert_resource(self.clone());
        ctx.persist::<GasField>("gas_field");
        ctx.add_system_each_step(gas_system);
        spawn_gas_cells(ctx.world);
        ctx.add_mirror_sync(sync_gas_components);
        ctx.add_snapshot_writer(write_gas_snapshot);
        ctx.add_observable("pressure_drop", |w| {
            w.resource::<GasField>().pressure_drop()
        });
        ctx.add_observable("pressure_drop_rows", |w| {
            w.resource::<GasField>().row_pressure_drop()
        });
        ctx.add_observable("inlet_velocity", |w| {
            w.resource::<GasField>().inlet_velocity
        });
        ctx.add_observable("mean_porosity", |w| {
            let p = w.resource::<Particles>();
            let height = if p.is_empty() { 0.0 } else { bed_height(p) };
            w.resource::<GasField>().mean_porosity_below(height)
        });
        ctx.add_observable("bed_weight_pressure", bed_weight_pressure);
        ctx.add_observable("gas_mass", |w| w.resource::<GasField>().total_mass());
        ctx.add_observable("gas_substeps", |w| {
            w.resource::<GasField>().substeps_used as f64
        });
        Ok(())
    }
}

/// Weight of the particles per column cross-section, sum m_p |g| / (width depth) \[Pa\]: the
/// pressure drop of a fully fluidized bed (48.1 Pa for the reference study).
pub fn bed_weight_pressure(w: &World) -> f64 {
    let p = w.resource::<Particles>();
    let column = w.resource::<Column>();
    let g = w.get_resource::<Gravity>().map_or(0.0, |g| g.0.length());
    p.mass.iter().sum::<f64>() * g / (column.width * column.depth)
}

/// Writes the gas field as a legacy ASCII VTK RECTILINEAR_GRID with CELL_DATA `pressure` \[Pa\],
/// `gas_velocity` [m/s] (cell-centred interstitial), `porosity`, `gas_density` [kg/m^3] and
/// `momentum_source` \[N\], atomically (to `path.tmp`, then renamed to `path`; see
/// [`crate::output::write_atomic`]). Quasi-2D grids span z in [-D/2, D/2] around the particle
/// plane.
pub fn write_gas_vtk(field: &GasField, column: &Column, path: &Path) -> Result<()> {
    crate::output::write_atomic(path, gas_vtk(field, column).as_bytes())
}

/// The text of [`write_gas_vtk`].
pub fn gas_vtk(field: &GasField, column: &Column) -> String {
    let g = &field.grid;
    let nc = g.cells();
    let mut s = String::with_capacity(nc * 160 + 1024);
    let _ = writeln!(s, "# vtk DataFile Version 3.0");
    let _ = writeln!(
        s,
        "triboflow gas field t = {:e} s, column {:e} x {:e} x {:e} m",
        field.time, column.width, column.height, column.depth
    );
    let _ = writeln!(s, "ASCII\nDATASET RECTILINEAR_GRID");
    let _ = writeln!(s, "DIMENSIONS {} {} {}", g.n[0] + 1, g.n[1] + 1, g.n[2] + 1);
    for (a, name) in ["X_COORDINATES", "Y_COORDINATES", "Z_COORDINATES"]
        .iter()
        .enumerate()
    {
        let _ = writeln!(s, "{name} {} double", g.n[a] + 1);
        let coords: Vec<String> = (0..=g.n[a])
            .map(|k| format!("{:e}", g.origin[a] + k as f64 * g.h[a]))
            .collect();
        let _ = writeln!(s, "{}", coords.join(" "));
    }
    let _ = writeln!(s, "CELL_DATA {nc}");
    let scalar = |s: &mut String, name: &str, v: &[f64]| {
        let _ = writeln!(s, "SCALARS {name} double 1\nLOOKUP_TABLE default");
        for x in v {
            let _ = writeln!(s, "{x:e}");
        }
    };
    scalar(&mut s, "pressure", &field.pressure);
    scalar(&mut s, "porosity", &field.porosity);
    scalar(&mut s, "gas_density", &field.density);
    for (name, f) in [("gas_velocity", 0), ("momentum_source", 1)] {
        let _ = writeln!(s, "VECTORS {name} double");
        for c in 0..nc {
            let v = if f == 0 {
                field.cell_velocity(c)
            } else {
                field.cell_momentum_source(c)
            };
            let _ = writeln!(s, "{:e} {:e} {:e}", v.x, v.y, v.z);
        }
    }
    s
}

/// Snapshot writer of the `gas` system (registered at install, called at every particle
/// snapshot): `RUN_DIR/snapshots/gas_<STEP>.vtk` ([`write_gas_vtk`]) beside
/// `particles_<STEP>.vtk`, and the ParaView file series `snapshots/gas.vtk.series`. The field is
/// the state after the last gas step (the VTK title gives its time); the snapshot of step 0,
/// written before the first gas step, shows the initial uniform p0 and porosity 1.
pub fn write_gas_snapshot(world: &World, run_dir: &Path, step: u64) -> Result<()> {
    let dir = run_dir.join("snapshots");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    write_gas_vtk(
        world.resource::<GasField>(),
        world.resource::<Column>(),
        &dir.join(format!("gas_{step:010}.vtk")),
    )?;
    crate::output::write_vtk_series(&dir, "gas", world.resource::<Clock>().dt)
}

/// One window of the minimum-fluidization curve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UmfPoint {
    /// Mean superficial velocity of the window [m/s].
    pub velocity: f64,
    /// Mean pressure drop \[Pa\].
    pub pressure_drop: f64,
    /// +1 on the increasing leg, -1 on the decreasing leg.
    pub direction: i8,
    /// Samples averaged.
    pub samples: usize,
}

/// The minimum-fluidization analysis of a run.
#[derive(Clone, Debug, PartialEq)]
pub struct UmfCurve {
    pub points: Vec<UmfPoint>,
    /// Bed weight per cross-section (time-series column `bed_weight_pressure`) \[Pa\].
    pub weight_pressure: f64,
    /// Pressure drop at v_g = 0 (the gas head), mean of the first samples \[Pa\].
    pub head: f64,
    /// Plateau: weight pressure plus head \[Pa\].
    pub plateau: f64,
    /// Packed-bed fit dp = head + slope v_g of each leg [Pa s/m] (`None` without enough points).
    pub slope_up: Option<f64>,
    pub slope_down: Option<f64>,
    /// Intersections of the packed-bed fits with the plateau [m/s].
    pub u_mf_up: Option<f64>,
    pub u_mf_down: Option<f64>,
}

/// Reads `RUN_DIR/timeseries.csv` (columns `inlet_velocity`, `pressure_drop`,
/// `bed_weight_pressure`), averages it over windows of `bins` equal v_g intervals on each leg of
/// the ramp (a leg is a maximal run of samples where v_g does not reverse), and estimates U_mf on
/// each leg as the intersection of the packed-bed line dp = head + k v_g (least squares with the
/// head fixed, over the windows with dp - head < 0.7 (plateau - head)) with the plateau
/// dp = bed weight/area + head. Writes `RUN_DIR/umf.csv` and `RUN_DIR/umf.png`.
pub fn umf_curve(run_dir: &Path) -> Result<UmfCurve> {
    let path = run_dir.join("timeseries.csv");
    if !run_dir.is_dir() {
        bail!("run directory {} does not exist", run_dir.display());
    }
    if !path.is_file() {
        bail!(
            "{} has no timeseries.csv: not a run directory, or the run has not written a sample yet",
            run_dir.display()
        );
    }
    let table = crate::table::Table::read(&path)?
        .with_context(|| format!("{} disappeared", path.display()))?;
    let column = |name: &str| {
        table.numeric(name)?.with_context(|| {
            format!(
                "{}: no column `{name}` (the U_mf analysis needs `inlet_velocity`, \
                     `pressure_drop` and `bed_weight_pressure`: a run with the `gas` system and \
                     `diagnostics`, e.g. scenarios/pei2016/umf_ramp.ron)",
                path.display()
            )
        })
    };
    let (v, dp, w) = (
        column("inlet_velocity")?,
        column("pressure_drop")?,
        column("bed_weight_pressure")?,
    );
    let rows: Vec<(f64, f64, f64)> = v
        .into_iter()
        .zip(dp)
        .zip(w)
        .map(|((v, dp), w)| (v, dp, w))
        .collect();
    if rows.len() < 10 {
        bail!(
            "{}: {} samples are too few for a fluidization curve",
            path.display(),
            rows.len()
        );
    }
    let curve = umf_from_samples(&rows, 25);
    write_umf_csv(&run_dir.join("umf.csv"), &curve)?;
    plot_umf(&run_dir.join("umf.png"), &curve)?;
    Ok(curve)
}

/// The analysis of [`umf_curve`] on samples (v_g, dp, weight pressure), `bins` windows per leg.
pub fn umf_from_samples(rows: &[(f64, f64, f64)], bins: usize) -> UmfCurve {
    let weight_pressure = rows.last().map_or(0.0, |r| r.2);
    let vmax = rows
        .iter()
        .map(|r| r.0.abs())
        .fold(0.0, f64::max)
        .max(1e-300);
    // The head: dp of the samples at (near) zero inlet velocity, else 0.
    let still: Vec<f64> = rows
        .iter()
        .filter(|r| r.0.abs() < 1e-3 * vmax)
        .map(|r| r.1)
        .collect();
    let head = if still.is_empty() {
        0.0
    } else {
        still[still.len() / 2..].iter().sum::<f64>() / (still.len() - still.len() / 2) as f64
    };
    // Legs: direction from the sign of dv; constant stretches keep the previous direction.
    let mut points = Vec::new();
    let width = vmax / bins as f64;
    let mut direction: i8 = 1;
    let mut acc: Option<(i64, i8, f64, f64, usize)> = None;
    let flush = |acc: &mut Option<(i64, i8, f64, f64, usize)>, points: &mut Vec<UmfPoint>| {
        if let Some((_, d, sv, sp, n)) = acc.take() {
            points.push(UmfPoint {
                velocity: sv / n as f64,
                pressure_drop: sp / n as f64,
                direction: d,
                samples: n,
            });
        }
    };
    for k in 0..rows.len() {
        let (v, dp, _) = rows[k];
        if k > 0 {
            let dv = v - rows[k - 1].0;
            if dv > 0.0 {
                direction = 1;
            } else if dv < 0.0 {
                direction = -1;
            }
        }
        let bin = (v / width).floor() as i64;
        match &mut acc {
            Some((b, d, sv, sp, n)) if *b == bin && *d == direction => {
                *sv += v;
                *sp += dp;
                *n += 1;
            }
            _ => {
                flush(&mut acc, &mut points);
                acc = Some((bin, direction, v, dp, 1));
            }
        }
    }
    flush(&mut acc, &mut points);
    let plateau = weight_pressure + head;
    let fit = |dir: i8| -> (Option<f64>, Option<f64>) {
        let packed: Vec<&UmfPoint> = points
            .iter()
            .filter(|p| {
                p.direction == dir
                    && p.velocity > 0.0
                    && p.pressure_drop - head < 0.7 * (plateau - head)
            })
            .collect();
        if packed.len() < 2 {
            return (None, None);
        }
        // dp - head = k v (least squares through the head).
        let (sxy, sxx) = packed.iter().fold((0.0, 0.0), |(a, b), p| {
            (
                a + p.velocity * (p.pressure_drop - head),
                b + p.velocity * p.velocity,
            )
        });
        let k = sxy / sxx;
        (
            Some(k),
            if k > 0.0 {
                Some((plateau - head) / k)
            } else {
                None
            },
        )
    };
    let (slope_up, u_mf_up) = fit(1);
    let (slope_down, u_mf_down) = fit(-1);
    UmfCurve {
        points,
        weight_pressure,
        head,
        plateau,
        slope_up,
        slope_down,
        u_mf_up,
        u_mf_down,
    }
}

fn write_umf_csv(path: &Path, c: &UmfCurve) -> Result<()> {
    let text = crate::table::csv_text(
        &["inlet_velocity", "pressure_drop", "direction", "samples"],
        c.points.iter().map(|p| {
            [
                format!("{:e}", p.velocity),
                format!("{:e}", p.pressure_drop),
                (if p.direction > 0 { "up" } else { "down" }).to_string(),
                p.samples.to_string(),
            ]
        }),
        crate::table::Quote::Needed,
    );
    crate::output::write_atomic(path, text.as_bytes())
}

fn plot_umf(path: &Path, c: &UmfCurve) -> Result<()> {
    use plotters::prelude::*;
    static FONT: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    const FONT_BYTES: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
    if !*FONT.get_or_init(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, FONT_BYTES).is_ok()
    }) {
        bail!("the embedded font assets/DejaVuSans.ttf is not a valid font");
    }
    let vmax = c.points.iter().map(|p| p.velocity).fold(0.0, f64::max) * 1e3 * 1.05 + 1e-9;
    let pmax = c
        .points
        .iter()
        .map(|p| p.pressure_drop)
        .fold(c.plateau, f64::max)
        * 1.15
        + 1e-9;
    let pmin = c.points.iter().map(|p| p.pressure_drop).fold(0.0, f64::min);
    let tmp = path.with_extension("tmp.png");
    {
        let root = BitMapBackend::new(&tmp, (1000, 700)).into_drawing_area();
        root.fill(&WHITE)?;
        let umf = |u: Option<f64>| u.map_or("-".to_string(), |u| format!("{:.2} mm/s", u * 1e3));
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!(
                    "Pressure drop vs gas velocity: U_mf up {}, down {}",
                    umf(c.u_mf_up),
                    umf(c.u_mf_down)
                ),
                ("sans-serif", 24),
            )
            .margin(15)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..vmax, pmin..pmax)?;
        chart
            .configure_mesh()
            .x_desc("superficial gas velocity v_g [mm/s]")
            .y_desc("pressure drop [Pa]")
            .label_style(("sans-serif", 16))
            .draw()?;
        let plateau = c.plateau;
        chart
            .draw_series(LineSeries::new(
                [(0.0, plateau), (vmax, plateau)],
                BLACK.stroke_width(1),
            ))?
            .label(format!("bed weight / area + gas head = {plateau:.2} Pa"))
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK));
        // Increasing leg: filled red dots; decreasing: blue rings around them (both stay visible
        // where the legs coincide).
        for (dir, colour, name, slope, size) in [
            (1i8, RED, "increasing v_g", c.slope_up, 4),
            (-1, BLUE, "decreasing v_g", c.slope_down, 7),
        ] {
            let style = move |c: RGBColor| {
                if dir > 0 {
                    c.filled()
                } else {
                    c.stroke_width(2)
                }
            };
            let pts: Vec<(f64, f64)> = c
                .points
                .iter()
                .filter(|p| p.direction == dir)
                .map(|p| (p.velocity * 1e3, p.pressure_drop))
                .collect();
            chart
                .draw_series(
                    pts.iter()
                        .map(|&(x, y)| Circle::new((x, y), size, style(colour))),
                )?
                .label(name)
                .legend(move |(x, y)| Circle::new((x + 10, y), size, style(colour)));
            if let Some(k) = slope {
                let x_end = ((plateau - c.head) / k * 1e3).min(vmax);
                chart.draw_series(LineSeries::new(
                    [(0.0, c.head), (x_end, c.head + k * x_end * 1e-3)],
                    colour.stroke_width(1),
                ))?;
            }
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 16))
            .draw()?;
        root.present()?;
    }
    std::fs::rename(&tmp, path).with_context(|| format!("renaming {}", tmp.display()))
}
