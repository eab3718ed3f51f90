//! Any bytes given to the `.uni` decoder yield a grid or an error, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = l0flow_core::io::uni::decode(std::path::Path::new("fuzz.uni"), data);
});
