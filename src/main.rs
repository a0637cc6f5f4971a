fn main() -> std::process::ExitCode {
    triboflow::cli::main_with(triboflow::Registry::builtin())
}
