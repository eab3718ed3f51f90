//! Any bytes given to the animation `.npy`/`.npz` decoder yield a field or an error.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = l0flow_core::io::npy::decode_field(std::path::Path::new("fuzz.npz"), data);
});
