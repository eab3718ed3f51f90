fn main() {
    std::process::exit(l0flow_cli::main_with_args(std::env::args_os()));
}
