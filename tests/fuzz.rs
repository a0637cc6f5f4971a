//! Bounded property-based fuzzing (proptest) of the scenario parser and the particle-file
//! reader: inputs made by mutating valid ones (spans replaced by hostile tokens, deleted,
//! duplicated, or the text cut short) must give a value or an error, never a panic; what is
//! accepted must be finite and, for a small bed, build a simulation. A failing input is kept by
//! proptest in tests/fuzz.proptest-regressions and replayed first on every later run; such
//! inputs also go into the corpus (tests/bad_scenarios, tests/corpus).

mod common;

use proptest::prelude::*;
use proptest::test_runner::FileFailurePersistence;
use std::panic::{AssertUnwindSafe, catch_unwind};
use triboflow::Registry;
use triboflow::scenario::{ParticleSource, Scenario};

/// Cases per property: bounded so that CI spends a few seconds here.
const CASES: u32 = 1000;

const VALID: &str = r#"Scenario(
    version: 1,
    name: "fuzz",
    seed: 3,
    dimension: Quasi2d,
    column: (width: 2e-3, height: 4e-3, depth: 1e-4),
    materials: [(name: "p", youngs_modulus: 8.9e9, poisson_ratio: 0.3, density: 1500, friction: 0.3)],
    species: [(name: "a", material: "p", radius: 5e-5, share: 1)],
    walls: [(side: Left, material: "p"), (side: Bottom, material: "p", conductive: true)],
    particles: Insert(count: 12, region: (min: (0, 0, 0), max: (2e-3, 2e-3, 0))),
    stiffness_factor: 0.01,
    time_step: RayleighFraction(0.3),
    duration: 1e-4,
    stop_when: [MaxSpeedBelow(speed: 1e-6, after: 0.5)],
    systems: [(name: "neighbour_grid", params: (sort_every: Some(10))), (name: "hertz_mindlin", params: (restitution: Some(0.9))), (name: "gravity"), (name: "integration"), (name: "diagnostics", every: 5)],
    output: (snapshot_interval: Some(1e-5), checkpoint_minutes: 10),
    checks: (max_overlap: 0.05),
)"#;

const CSV: &str = "id,x,y,z,radius,species,vx,vy,vz,wx,wy,wz,charge\n\
    1,5e-4,5e-4,0,5e-5,a,0,0,0,0,0,0,0\n\
    2,1e-3,5e-4,0,5e-5,a,0.1,0,0,0,0,0,1e-15\n\
    3,1.5e-3,5e-4,0,5e-5,a,0,-0.2,0,0,0,3,0\n";

/// Tokens that break a number, a structure or a name.
const HOSTILE: &[&str] = &[
    "inf",
    "-inf",
    "NaN",
    "nan",
    "1e999",
    "-1e999",
    "0",
    "-0",
    "-1",
    "1e-320",
    "18446744073709551616",
    "99999999999999999999",
    "(",
    ")",
    "[",
    "]",
    ",",
    ":",
    "\"",
    "Some(",
    "None",
    "()",
    "[]",
    "//",
    "/*",
    "\u{feff}",
    "\u{0}",
    "é",
    "",
    " ",
    "\n",
    "Insert",
    "Csv",
    "Fixed",
    "name",
    "a",
    "b",
];

/// One mutation: at a position (a fraction of the length), replace a span with a hostile token,
/// delete a span, duplicate a span, or cut the text there.
#[derive(Clone, Copy, Debug)]
struct Mutation {
    at: f64,
    span: usize,
    token: usize,
    kind: u8,
}

fn mutation() -> impl Strategy<Value = Mutation> {
    (0.0..1.0f64, 0usize..12, 0usize..HOSTILE.len(), 0u8..4).prop_map(|(at, span, token, kind)| {
        Mutation {
            at,
            span,
            token,
            kind,
        }
    })
}

/// `text` with the mutations applied in turn.
fn apply(text: &str, mutations: &[Mutation]) -> String {
    let mut text = text.to_string();
    for m in mutations {
        let chars: Vec<char> = text.chars().collect();
        let i = ((m.at * chars.len() as f64) as usize).min(chars.len());
        let j = (i + m.span).min(chars.len());
        let head: String = chars[..i].iter().collect();
        let middle: String = chars[i..j].iter().collect();
        let tail: String = chars[j..].iter().collect();
        text = match m.kind {
            0 => format!("{head}{}{tail}", HOSTILE[m.token]),
            1 => format!("{head}{tail}"),
            2 => format!("{head}{middle}{middle}{tail}"),
            _ => head,
        };
    }
    text
}

fn mutations() -> impl Strategy<Value = Vec<Mutation>> {
    prop::collection::vec(mutation(), 1..4)
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: CASES,
        failure_persistence: Some(Box::new(FileFailurePersistence::Direct(
            "tests/fuzz.proptest-regressions",
        ))),
        ..ProptestConfig::default()
    })]

    #[test]
    fn the_scenario_parser_never_panics(m in mutations()) {
        let text = apply(VALID, &m);
        let registry = Registry::builtin();
        let dir = common::temp_dir();
        std::fs::write(dir.path().join("bed.csv"), CSV).unwrap();
        let parsed = catch_unwind(AssertUnwindSafe(|| {
            Scenario::parse(&text, "fuzz.ron", dir.path().to_path_buf(), &registry)
        }));
        let parsed = parsed.map_err(|_| TestCaseError::fail(format!("parse panicked on:\n{text}")))?;
        if let Ok(loaded) = parsed {
            prop_assert!(triboflow::scenario::first_non_finite(&loaded.scenario).is_none());
            let small = match &loaded.scenario.particles {
                ParticleSource::Insert { count, .. } => *count <= 200,
                ParticleSource::Csv { .. } => true,
            };
            if small {
                let built = catch_unwind(AssertUnwindSafe(|| triboflow::Simulation::new(&loaded).map(|_| ())));
                prop_assert!(built.is_ok(), "building panicked on:\n{}", text);
            }
        }
    }

    #[test]
    fn the_particle_reader_never_panics(m in mutations()) {
        let text = apply(CSV, &m);
        let dir = common::temp_dir();
        let species = triboflow::scenario::dynamics_species(
            &Scenario::parse(VALID, "fuzz.ron", ".".into(), &Registry::builtin()).unwrap().scenario,
        );
        {
            let t = &text;
            let path = dir.path().join("bed.csv");
            std::fs::write(&path, t).unwrap();
            let read = catch_unwind(AssertUnwindSafe(|| {
                triboflow::output::read_particles_csv_lines(&path, &species, None)
            }));
            let read = read.map_err(|_| TestCaseError::fail(format!("reader panicked on:\n{t}")))?;
            if let Ok((p, lines)) = read {
                prop_assert_eq!(lines.len(), p.len());
                prop_assert!(p.position.iter().chain(&p.velocity).chain(&p.angular_velocity).all(|v| v.is_finite()));
                prop_assert!(p.charge.iter().chain(&p.radius).all(|x| x.is_finite()));
                let mut ids = p.id.clone();
                ids.sort_unstable();
                ids.dedup();
                prop_assert_eq!(ids.len(), p.len());
            }
        }
    }
}
