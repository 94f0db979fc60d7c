fn main() {
    std::process::exit(covtrack::cli::main())
}
