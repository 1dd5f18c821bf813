//! `.bpm` registration models (`binpick model`): any bytes give a model or an error.
#![no_main]
use binpick::pose::Model;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = Model::from_bytes(data, "fuzz.bpm");
});
