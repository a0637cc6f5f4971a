//! `triboflow study DIR` across invocations: a finished case is skipped, and a case whose file
//! was edited after its run began is refused (resuming would go on with the old scenario), with
//! the first field that differs; the same particle file under another path is not an edit.

mod common;

use std::fs;
use std::path::Path;
use triboflow::Registry;
use triboflow::study::{StudyOptions, study};

/// One case of two spheres, one falling onto the other on the floor, `restitution` its contact
/// parameter, `particles` the path of its particle file (relative to the case file).
fn case_text(restitution: f64, particles: &str) -> String {
    let scratch = common::temp_dir();
    common::Case {
        walls: r#"[(side: Bottom, material: "wall")]"#,
        duration: 2e-4,
        systems: &format!(
            r#"[
            (name: "neighbour_grid"),
            (name: "hertz_mindlin", params: (restitution: Some({restitution}))),
            (name: "gravity"),
            (name: "integration"),
            (name: "diagnostics"),
        ]"#
        ),
        ..Default::default()
    }
    .text(scratch.path())
    .replace("particles.csv", particles)
}

fn options(root: &Path) -> StudyOptions {
    StudyOptions {
        jobs: 1,
        threads: 1,
        runs: root.join("runs"),
        until: None,
        report: root.join("report"),
        progress: false,
    }
}

#[test]
fn edited_case_is_refused_and_finished_case_skipped() {
    let root = common::temp_dir();
    let (cases, elsewhere) = (root.path().join("cases"), root.path().join("elsewhere"));
    fs::create_dir_all(&cases).unwrap();
    fs::create_dir_all(&elsewhere).unwrap();
    let rows = format!(
        "{}{}{}",
        common::HEADER,
        common::row(1, [2e-3, 1e-4, 0.0], [0.0, 0.0, 0.0]),
        common::row(2, [2e-3, 2.2e-4, 0.0], [0.0, -0.1, 0.0])
    );
    fs::write(cases.join("particles.csv"), &rows).unwrap();
    fs::write(elsewhere.join("bed.csv"), &rows).unwrap();
    let registry = Registry::builtin();
    let opts = options(root.path());

    fs::write(cases.join("test.ron"), case_text(0.9, "particles.csv")).unwrap();
    let first = study(&cases, &registry, &opts).unwrap();
    assert!(first[0].contains("test: "), "{first:?}");
    assert!(root.path().join("runs/test/checkpoint.bin").exists());

    // Unchanged: skipped. The same rows under another path: still the same case.
    let again = study(&cases, &registry, &opts).unwrap();
    assert!(again[0].contains("already finished"), "{again:?}");
    fs::write(
        cases.join("test.ron"),
        case_text(0.9, "../elsewhere/bed.csv"),
    )
    .unwrap();
    let moved = study(&cases, &registry, &opts).unwrap();
    assert!(moved[0].contains("already finished"), "{moved:?}");

    // Edited: refused, naming the field and what to do.
    fs::write(cases.join("test.ron"), case_text(0.5, "particles.csv")).unwrap();
    let err = format!("{:#}", study(&cases, &registry, &opts).unwrap_err());
    assert!(err.contains("differs"), "{err}");
    assert!(err.contains("restitution"), "{err}");
    assert!(err.contains("Delete"), "{err}");
}
