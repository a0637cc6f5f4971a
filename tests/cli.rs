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
