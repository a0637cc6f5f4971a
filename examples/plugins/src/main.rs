//! `triboflow-with-plugins`: the `triboflow` command line with this crate's systems registered,
//! e.g. `cargo run --release -p triboflow-example-plugins -- run SCENARIO` for a scenario that
//! lists `(name: "explicit_euler")` instead of `(name: "integration")`.

fn main() -> std::process::ExitCode {
    triboflow::cli::main_with(std::sync::Arc::new(triboflow_example_plugins::registry()))
}
