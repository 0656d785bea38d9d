//! `hil`: the closed loop as one command (the command line lives in `hil::cli`).

fn main() -> std::process::ExitCode {
    hil::cli::main()
}
