//! The command line as a user's shell sees it.

use std::process::{Command, Stdio};

/// `triboflow ... | head -1` closes the pipe before the command is done writing: the command
/// must end quietly with success, not panic (which `println!` does on a closed stdout).
#[test]
fn output_into_a_closed_pipe_ends_quietly() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_triboflow"))
        .args(["check", "scenarios/quickstart.ron"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Close the reading end at once: the scenario takes milliseconds to load, so the command
    // writes its line into a closed pipe.
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(out.status.success(), "{:?}: {stderr}", out.status);
}

/// `--set` overrides are checked together after all are applied: two species shares changed at
/// once keep the sum at 1 (0.3 + 0.4 + 0.3), while either alone breaks it, and the error then
/// names the override and the rule.
#[test]
fn set_overrides_are_validated_together() {
    let check = |sets: &[&str]| {
        let mut args = vec!["check", "scenarios/tutorial/three_species.ron"];
        for s in sets {
            args.extend(["--set", s]);
        }
        Command::new(env!("CARGO_BIN_EXE_triboflow"))
            .args(&args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .unwrap()
    };
    let both = check(&["species.high_phi.share=0.3", "species.polymer.share=0.3"]);
    assert!(
        both.status.success(),
        "{}",
        String::from_utf8_lossy(&both.stderr)
    );
    let one = check(&["species.high_phi.share=0.3"]);
    let stderr = String::from_utf8_lossy(&one.stderr);
    assert!(!one.status.success());
    assert!(
        stderr.contains("species.high_phi.share=0.3") && stderr.contains("sum to 1"),
        "{stderr}"
    );
}

/// docs/systems.md is the output of `triboflow systems --markdown`: regenerate it with
/// `cargo run --release -- systems --markdown > docs/systems.md` when a system or a parameter
/// changes.
#[test]
fn docs_systems_md_is_the_markdown_of_the_registry() {
    let out = Command::new(env!("CARGO_BIN_EXE_triboflow"))
        .args(["systems", "--markdown"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let docs =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/systems.md")).unwrap();
    assert!(
        String::from_utf8(out.stdout).unwrap() == docs,
        "docs/systems.md differs from `triboflow systems --markdown`: regenerate it with \
         `cargo run --release -- systems --markdown > docs/systems.md`"
    );
}

/// `triboflow systems` prints, per parameter, its unit, default, range and doc.
#[test]
fn systems_lists_unit_default_range_and_doc() {
    let out = Command::new(env!("CARGO_BIN_EXE_triboflow"))
        .arg("systems")
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("    min_porosity [-], default 0.3, range (0, 1)\n        Lower bound"),
        "{text}"
    );
    assert!(text.contains("    kernel [-], default Auto\n"), "{text}");
}
