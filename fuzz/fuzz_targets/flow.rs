//! Any bytes given to the flow-file decoder yield a deformation or an error.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = l0flow_core::io::npy::decode_flow(std::path::Path::new("fuzz.npz"), data);
});
