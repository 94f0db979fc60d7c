//! The `covtrack` binary: the command line of [`covtrack::cli`], its exit status the process's.

fn main() {
    std::process::exit(covtrack::cli::main())
}
