//! Scenarios that compose: `extends` with field overrides, `enabled: false`, `--enable` and
//! `--disable`; the shipped pei2016 cases, rewritten as bases and short case files, resolve to
//! the scenarios of the files they replaced (tests/data/scenarios_before).

mod common;
use std::path::Path;
use triboflow::Registry;
use triboflow::cli::{Overrides, load_scenario};
use triboflow::scenario::Scenario;

#[test]
fn pei2016_cases_resolve_to_the_scenarios_of_the_files_they_replaced() {
    let registry = Registry::builtin();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut checked = 0;
    for folder in ["scenarios/pei2016", "scenarios/pei2016/softened"] {
        for case in [
            "chargeable_25",
            "chargeable_50",
            "chargeable_100",
            "neutral_25",
            "neutral_50",
            "neutral_100",
        ] {
            let new = Scenario::load(&root.join(folder).join(format!("{case}.ron")), &registry)
                .unwrap_or_else(|e| panic!("{e}"));
            let before = root
                .join("tests/data/scenarios_before")
                .join(folder.strip_prefix("scenarios/").unwrap())
                .join(format!("{case}.ron"));
            // Parsed as if it were still in the case's folder (its relative particle path).
            let old = Scenario::parse(
                &std::fs::read_to_string(&before).unwrap(),
                &before.display().to_string(),
                root.join(folder),
                &registry,
            )
            .unwrap();
            assert_eq!(
                new.scenario.to_ron(),
                old.scenario.to_ron(),
                "{folder}/{case}"
            );
            assert!(new.text.contains("extends"), "{folder}/{case}");
            checked += 1;
        }
    }
    assert_eq!(checked, 12);
}

const BASE: &str = r#"Scenario(
    version: 1, name: "base", seed: 3, dimension: Quasi2d,
    column: (width: 2e-3, height: 4e-3, depth: 1e-4),
    materials: [(name: "glass", youngs_modulus: 1e7, poisson_ratio: 0.3, density: 2500, work_function: 5.0)],
    species: [(name: "a", material: "glass", radius: 5e-5)],
    walls: [(side: Bottom, material: "glass")],
    particles: Csv(path: "bed.csv"),
    time_step: RayleighFraction(0.2),
    duration: 1e-3,
    systems: [
        (name: "neighbour_grid"),
        (name: "hertz_mindlin"),
        (name: "condenser_charging"),
        (name: "coulomb_cutoff", every: 10),
        (name: "image_force", every: 10),
        (name: "gravity"),
        (name: "integration"),
    ],
)"#;

#[test]
fn a_case_overrides_fields_and_entries_of_its_base_and_disabled_entries_come_back_in_place() {
    let tmp = common::temp_dir();
    let dir = tmp.path();
    std::fs::create_dir_all(dir.join("bases")).unwrap();
    std::fs::write(dir.join("bases/dry.base.ron"), BASE).unwrap();
    std::fs::write(
        dir.join("case.ron"),
        r#"// A case.
Scenario(
    extends: "bases/dry.base.ron",
    name: "case",
    duration: 2e-3,
    systems: [
        (name: "coulomb_cutoff", every: 5, enabled: false),
        (name: "hertz_mindlin", params: (restitution: Some(0.5))),
        (name: "diagnostics"),
    ],
)"#,
    )
    .unwrap();
    let registry = Registry::builtin();
    let mut loaded = Scenario::load(&dir.join("case.ron"), &registry).unwrap();
    let s = &loaded.scenario;
    assert_eq!((s.name.as_str(), s.duration, s.seed), ("case", 2e-3, 3));
    let names = |s: &Scenario| s.systems.iter().map(|e| e.name.clone()).collect::<Vec<_>>();
    assert_eq!(
        names(s),
        [
            "neighbour_grid",
            "hertz_mindlin",
            "condenser_charging",
            "image_force",
            "gravity",
            "integration",
            "diagnostics"
        ]
    );
    assert!(s.to_ron().contains("restitution: Some(0.5)"));
    // The base's particle file is relative to the base's folder.
    match &s.particles {
        triboflow::scenario::ParticleSource::Csv { path, .. } => {
            assert_eq!(path, Path::new("bases/bed.csv"))
        }
        _ => panic!("not a Csv source"),
    }
    // `--enable` puts the disabled entry back at its place, with its period.
    loaded.enable("coulomb_cutoff", &registry).unwrap();
    assert_eq!(names(&loaded.scenario)[3], "coulomb_cutoff");
    assert_eq!(loaded.scenario.systems[3].every, 5);
    loaded.disable("condenser_charging").unwrap();
    loaded.enable("condenser_charging", &registry).unwrap();
    assert_eq!(names(&loaded.scenario)[2], "condenser_charging");
    assert!(
        loaded
            .disable("gas")
            .unwrap_err()
            .contains("runs no system `gas`")
    );
    assert!(
        loaded
            .enable("no_such_system", &registry)
            .unwrap_err()
            .contains("unknown system")
    );
}

#[test]
fn errors_in_an_extended_file_name_that_file_and_line() {
    let tmp = common::temp_dir();
    let dir = tmp.path();
    let case = |extends: &str| {
        std::fs::write(
            dir.join("case.ron"),
            format!("Scenario(\n    extends: \"{extends}\",\n    name: \"case\",\n)"),
        )
        .unwrap();
        Scenario::load(&dir.join("case.ron"), &Registry::builtin()).unwrap_err()
    };
    // A syntax error in the base.
    std::fs::write(
        dir.join("broken.base.ron"),
        BASE.replace("duration: 1e-3,", "duration: 1e-3"),
    )
    .unwrap();
    let e = case("broken.base.ron");
    assert!(e.file.ends_with("broken.base.ron"), "{e}");
    assert_eq!(e.line, 10, "{e}");
    // A value the validation refuses, written in the base.
    std::fs::write(
        dir.join("bad.base.ron"),
        BASE.replace("radius: 5e-5", "radius: -5e-5"),
    )
    .unwrap();
    let e = case("bad.base.ron");
    assert!(e.file.ends_with("bad.base.ron") && e.line == 5, "{e}");
    assert!(e.message.contains("radius must be > 0"), "{e}");
    // A missing base and a cycle are errors at the `extends` line of the including file.
    let e = case("missing.ron");
    assert!(e.file.ends_with("case.ron") && e.line == 2, "{e}");
    assert!(e.message.contains("does not exist"), "{e}");
    let e = case("case.ron");
    assert!(e.message.contains("cannot extend itself"), "{e}");
}

#[test]
fn the_command_line_disables_and_enables_systems() {
    let registry = Registry::builtin();
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/quickstart.ron");
    let overrides = Overrides {
        disable: vec!["coulomb_cutoff".into(), "image_force".into()],
        enable: vec![],
        set: vec![],
    };
    let loaded = load_scenario(&file, &overrides, None, &registry).unwrap();
    assert!(loaded.scenario.system("coulomb_cutoff").is_none());
    assert!(loaded.scenario.system("image_force").is_none());
    assert!(!loaded.scenario.to_ron().contains("coulomb_cutoff"));
    // A system another needs cannot be turned off.
    let overrides = Overrides {
        disable: vec!["integration".into()],
        ..Overrides::default()
    };
    let e = load_scenario(&file, &overrides, None, &registry)
        .unwrap_err()
        .to_string();
    assert!(e.contains("needs system `integration`"), "{e}");
}

/// `LoadedScenario::with_particles_from` starts a scenario from a bed state (how the examples
/// start from a run's snapshot): the quick start with a two-particle CSV builds a simulation of
/// exactly those particles, charges and velocities as written (read back bit for bit).
#[test]
fn a_scenario_starts_from_a_bed_state_file() {
    let registry = Registry::builtin();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let tmp = tempfile::tempdir().unwrap();
    let state = tmp.path().join("state.csv");
    std::fs::write(
        &state,
        "id,x,y,z,radius,species,vx,vy,vz,wx,wy,wz,charge\n\
         7,5e-4,3e-4,0,5e-5,high_phi,0.01,0,0,0,0,0,1.5e-15\n\
         9,8e-4,3e-4,0,5e-5,low_phi,0,-0.02,0,0,0,0,-2.5e-15\n",
    )
    .unwrap();
    let loaded = Scenario::load(&root.join("scenarios/quickstart.ron"), &registry)
        .unwrap()
        .with_particles_from(&state)
        .unwrap();
    let sim = triboflow::Simulation::new(&loaded).unwrap_or_else(|e| panic!("{e}"));
    let p = sim.particles();
    assert_eq!(p.len(), 2);
    let mut charges = p.charge.clone();
    charges.sort_by(f64::total_cmp);
    assert_eq!(charges, vec![-2.5e-15, 1.5e-15]);
    let mut speeds: Vec<f64> = p.velocity.iter().map(|v| v.length()).collect();
    speeds.sort_by(f64::total_cmp);
    assert_eq!(speeds, vec![0.01, 0.02]);
}
