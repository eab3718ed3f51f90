/// The system allocator, with large blocks backed by huge pages where the system allows
/// ([`l0flow_cli::alloc`]).
#[global_allocator]
static GLOBAL: l0flow_cli::alloc::HugePageHint = l0flow_cli::alloc::HugePageHint;

fn main() {
    std::process::exit(l0flow_cli::main_with_args(std::env::args_os()));
}
