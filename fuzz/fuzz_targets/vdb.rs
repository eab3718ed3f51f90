//! Any bytes given to the OpenVDB decoder yield a frame or an error. vdb-rs panics on some
//! malformed input and l0flow turns those panics into errors (`catch_unwind`), so the
//! target lets panics unwind: what it reports are aborts, hangs and runaway allocations.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(
    init: {
        std::panic::set_hook(Box::new(|_| {}));
    },
    |data: &[u8]| {
        let _ = l0flow_core::io::vdb::decode_bytes(std::path::Path::new("fuzz.vdb"), data);
    }
);
