//! The cell TOML (grasp tables, bin, camera, robot, `[pipeline]`): a cell that reads writes
//! TOML that reads back to the same settings.
#![no_main]
use binpick::cell::Cell;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(c) = Cell::from_toml(text, "fuzz.toml")
        && let Ok(again) = c.to_toml()
    {
        let back = Cell::from_toml(&again, "fuzz.toml").expect("a cell's own TOML reads back");
        assert_eq!(back.pipeline, c.pipeline);
    }
});
