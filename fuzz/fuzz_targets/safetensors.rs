//! The networks' weights files (safetensors with binpick's metadata): the header and its
//! network configuration, or an error. Needs `--features torch`.
#![no_main]
use binpick::seg2d::net::weights::parse_header;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = parse_header(data, "fuzz.safetensors");
});
