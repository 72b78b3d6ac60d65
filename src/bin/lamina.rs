//! The `lamina` command: the command line of [`lamina::app`] with lamina's own term kinds.

fn main() -> std::process::ExitCode {
    lamina::app::main_with(lamina::energy::Registry::builtin())
}
