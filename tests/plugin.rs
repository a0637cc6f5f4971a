//! The step schedule: the step profile times every scenario entry in step order; the parameter
//! declarations of the built-in systems are complete, and their ranges are checked when a
//! scenario is read (the plug-ins of examples/plugins are tested in that crate).

mod common;

#[test]
fn step_profile_times_every_entry_in_step_order() {
    // Entries listed out of step order: the schedule (and the profile) runs them by phase.
    let dir = common::temp_dir();
    let text = common::Case {
        rows: "",
        systems: r#"[
            (name: "integration"),
            (name: "hertz_mindlin"),
            (name: "gravity"),
            (name: "neighbour_grid"),
        ]"#,
        ..Default::default()
    }
    .text(dir.path())
    .replace(
        "particles: Csv(path: \"particles.csv\")",
        "particles: Insert(count: 400, region: (min: (0, 0, 0), max: (4e-3, 4e-3, 0)))",
    );
    let mut sim = common::build(&text, dir.path().to_path_buf());
    sim.profile_steps();
    for _ in 0..200 {
        sim.step();
    }
    let p = sim.world.resource::<triboflow::simulation::StepProfile>();
    let order = ["neighbour_grid", "hertz_mindlin", "gravity", "integration"];
    assert_eq!(p.names, order);
    assert_eq!(p.seconds.len(), order.len() + 1);
    // The contact pass over 400 particles takes far longer than setting the gravity resource
    // (which has no per-particle loop): a profile that mixed up slots would not show it.
    assert!(p.seconds[1] > p.seconds[2], "{}", p.summary());
    for name in order {
        assert!(p.summary().contains(name), "{}", p.summary());
    }
}

/// Every parameter of every built-in system has a doc and a unit, and the declared names are the
/// fields of the default parameters serialised to RON (no renamed or skipped field).
#[test]
fn every_builtin_parameter_is_declared_with_doc_and_unit() {
    let registry = triboflow::Registry::builtin();
    assert_eq!(registry.undocumented(), Vec::<String>::new());
    // The check sees a declaration that drifted from the struct: a hand-written `Params` whose
    // list names a field the struct does not have, and leaves out the unit of another.
    let mut drifted = triboflow::Registry::with_builtin();
    drifted.register::<Drifted>();
    assert_eq!(
        drifted.undocumented(),
        vec![
            "drifted: `old_name` has no doc or no unit".to_string(),
            r#"drifted: parameters ["old_name"], but the default's fields are ["new_name"]"#
                .to_string(),
        ]
    );
}

/// A plug-in whose parameter list was written by hand and not kept up with a renamed field.
#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
struct Drifted {
    new_name: f64,
}

impl triboflow::Params for Drifted {
    const PARAMS: &'static [triboflow::ParamDoc] = &[triboflow::ParamDoc {
        name: "old_name",
        unit: "",
        doc: "a renamed field",
        default: "",
        range: "",
    }];
    fn check_ranges(&self) -> Result<(), String> {
        Ok(())
    }
}

impl triboflow::SystemPlugin for Drifted {
    const NAME: &'static str = "drifted";
    const STEP: triboflow::systems::StepSet = triboflow::systems::StepSet::BodyForces;
    const DOC: &'static str = "test plug-in";
    fn install(&self, _: &mut triboflow::registry::Install) -> anyhow::Result<()> {
        Ok(())
    }
}

/// A value outside its declared range is refused when the scenario is read, with the system,
/// the parameter, the range and the value in the message; the defaults pass their own ranges.
#[test]
fn declared_ranges_are_checked_with_the_system_and_parameter_named() {
    use triboflow::Params;
    use triboflow::systems::charging::CondenserCharging;
    use triboflow::systems::gas::PorosityParams;
    assert_eq!(PorosityParams::default().check_ranges(), Ok(()));
    assert_eq!(CondenserCharging::default().check_ranges(), Ok(()));
    let dir = common::temp_dir();
    for (entry, message) in [
        (
            r#"(name: "porosity", params: (min_porosity: 1.0))"#,
            "porosity: min_porosity must be in (0, 1), got 1.0",
        ),
        (
            r#"(name: "condenser_charging", params: (z_pp: 0))"#,
            "condenser_charging: z_pp must be > 0 [m], got 0.0",
        ),
        (
            r#"(name: "gas", params: (substeps: 0))"#,
            "gas: substeps must be >= 1, got 0",
        ),
        (
            r#"(name: "diagnostics", params: (interval: Some(-1e-3)))"#,
            "diagnostics: interval must be > 0 [s], got -0.001",
        ),
    ] {
        let text = common::Case {
            systems: &format!(
                r#"[(name: "neighbour_grid"), (name: "hertz_mindlin"), (name: "integration"), {entry}]"#
            ),
            ..Default::default()
        }
        .text(dir.path());
        let registry = triboflow::Registry::builtin();
        let err = triboflow::Scenario::parse(&text, "test.ron", dir.path().into(), &registry)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(err.contains(message), "{entry}: {err}");
    }
}
