//! A corpus of bad scenario files (tests/bad_scenarios): each must give a clear error naming the
//! file, the line, and what was expected, and never panic. Each file states its expected message
//! and line in its first two comment lines (`// expect: ...`, `// line: N`).

use std::path::Path;
use triboflow::Registry;
use triboflow::scenario::Scenario;

#[test]
fn every_bad_scenario_is_reported_at_its_line() {
    let registry = Registry::builtin();
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/bad_scenarios");
    let mut checked = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        // Lossy: some files of the corpus are not UTF-8 on purpose.
        let text = String::from_utf8_lossy(&std::fs::read(&path).unwrap()).into_owned();
        let field = |key: &str| {
            text.lines()
                .find_map(|l| l.trim_start_matches('\u{feff}').strip_prefix(key))
                .unwrap_or_else(|| panic!("{}: no `{key}`", path.display()))
                .trim()
                .to_string()
        };
        let (expect, line): (String, usize) =
            (field("// expect:"), field("// line:").parse().unwrap());
        let result = std::panic::catch_unwind(|| Scenario::load(&path, &registry).map(|_| ()));
        let err = result
            .unwrap_or_else(|_| panic!("{} panicked", path.display()))
            .expect_err(&format!("{} was accepted", path.display()));
        let msg = err.to_string();
        assert!(
            msg.starts_with(&path.display().to_string()),
            "{msg}: does not name the file"
        );
        assert!(
            msg.contains(&expect),
            "{}: expected `{expect}` in `{msg}`",
            path.display()
        );
        assert_eq!(
            err.line,
            line,
            "{}: reported at line {} ({msg})",
            path.display(),
            err.line
        );
        checked += 1;
    }
    assert!(checked >= 90, "only {checked} bad scenarios found");
}

#[test]
fn shipped_scenarios_are_valid() {
    let registry = Registry::builtin();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios");
    // Every scenario file under scenarios/, in every folder (bases included: each is a whole
    // scenario its cases extend).
    let (mut files, mut dirs) = (vec![], vec![root]);
    while let Some(dir) = dirs.pop() {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                dirs.push(p);
            } else if p.extension().is_some_and(|x| x == "ron") {
                files.push(p);
            }
        }
    }
    assert!(
        files.len() > 30,
        "found only {} scenario files",
        files.len()
    );
    for f in files {
        Scenario::load(&f, &registry).unwrap_or_else(|e| panic!("{e}"));
    }
}

#[test]
fn set_overrides_reach_nested_parameters_and_reject_unknown_paths() {
    let registry = Registry::builtin();
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/pei2016/deposit.ron");
    let mut loaded = Scenario::load(&path, &registry).unwrap();
    loaded
        .scenario
        .set("systems.hertz_mindlin.params.restitution=0.8", &registry)
        .unwrap();
    loaded.scenario.set("duration=0.25", &registry).unwrap();
    loaded
        .scenario
        .set("species.0.radius=4e-5", &registry)
        .unwrap();
    let hm: &triboflow::systems::contact::HertzMindlinParams = loaded
        .scenario
        .system("hertz_mindlin")
        .unwrap()
        .params()
        .unwrap();
    assert_eq!(hm.restitution, Some(0.8));
    assert_eq!(loaded.scenario.duration, 0.25);
    assert_eq!(loaded.scenario.species[0].radius, 4e-5);
    let err = loaded
        .scenario
        .set("systems.hertz_mindlin.params.stiffness=1", &registry)
        .unwrap_err();
    assert!(err.contains("no field `stiffness`"), "{err}");
    let err = loaded
        .scenario
        .set("systems.hertz_mindlin.params.restitution=3", &registry)
        .unwrap_err();
    assert!(err.contains("restitution must be in [0.01, 1]"), "{err}");
    let err = loaded
        .scenario
        .set(r#"particles=Insert(count: 10)"#, &registry)
        .unwrap_err();
    assert!(err.contains("e.g. `particles.Csv.path=bed.csv`"), "{err}");
    loaded
        .scenario
        .set("particles.Insert.count=100", &registry)
        .unwrap();
    match &loaded.scenario.particles {
        triboflow::scenario::ParticleSource::Insert { count, .. } => assert_eq!(*count, 100),
        other => panic!("{other:?}"),
    }
}

/// A particle file that does not exist is reported before the run, and when it is the
/// `final_state.csv` of a run directory, with the scenario that writes it, found as `study`
/// finds it (next to the scenario or one folder up): as for the pei2016 cases before the
/// deposition ran.
#[test]
fn missing_run_output_names_the_scenario_that_writes_it() {
    let tmp = tempfile::tempdir().unwrap();
    let scenario = |name: &str, particles: &str| {
        format!(
            r#"Scenario(
    version: 1,
    name: "{name}",
    dimension: Quasi2d,
    column: (width: 4e-3, height: 32e-3, depth: 1e-4),
    materials: [(name: "p", youngs_modulus: 8.9e9, poisson_ratio: 0.3, density: 1500)],
    species: [(name: "a", material: "p", radius: 5e-5)],
    walls: [(side: Bottom, material: "p")],
    particles: {particles},
    time_step: RayleighFraction(0.3),
    duration: 1e-3,
    systems: [(name: "neighbour_grid"), (name: "hertz_mindlin"), (name: "integration")],
)"#
        )
    };
    let insert = "Insert(count: 10, region: (min: (0, 0, 0), max: (4e-3, 4e-3, 0)))";
    let deposit = tmp.path().join("dep.ron");
    std::fs::write(&deposit, scenario("my_deposit", insert)).unwrap();
    std::fs::create_dir(tmp.path().join("cases")).unwrap();
    let registry = Registry::builtin();
    let runs = tmp.path().join("runs");
    let check = |csv: &str| {
        let file = tmp.path().join("cases/case.ron");
        std::fs::write(&file, scenario("case", &format!("Csv(path: \"{csv}\")"))).unwrap();
        let loaded = Scenario::load(&file, &registry).unwrap();
        triboflow::study::require_particle_file(&loaded, &registry, &runs)
    };
    let msg = check("../runs/my_deposit/final_state.csv")
        .unwrap_err()
        .to_string();
    assert!(msg.contains("does not exist yet"), "{msg}");
    let writer = format!("`triboflow run {}`", deposit.display());
    assert!(msg.contains(&writer), "`{writer}` not in `{msg}`");
    let msg = check("../runs/other/final_state.csv")
        .unwrap_err()
        .to_string();
    assert!(
        msg.ends_with("other/final_state.csv does not exist"),
        "{msg}"
    );
    let bed = tmp.path().join("cases/bed.csv");
    std::fs::write(&bed, "id,x,y,z,radius\n1,1e-3,1e-3,0,5e-5\n").unwrap();
    check("bed.csv").unwrap();
}
