//! With the `torch` feature, records libtorch's folder as an rpath, so the binaries and tests
//! run without LD_LIBRARY_PATH (scripts/setup-libtorch.sh prints the LIBTORCH to build with).

fn main() {
    println!("cargo:rerun-if-env-changed=LIBTORCH");
    if std::env::var_os("CARGO_FEATURE_TORCH").is_some()
        && let Some(lt) = std::env::var_os("LIBTORCH")
    {
        println!(
            "cargo:rustc-link-arg=-Wl,-rpath,{}/lib",
            lt.to_string_lossy()
        );
    }
}
