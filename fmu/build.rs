//! Compiles the FMI 2.0 logger shim (c/logger.c): a variadic C callback, which stable Rust
//! cannot define. Needs only a C compiler (gcc is on every machine this builds on; no libclang).
// (A build script talks to cargo on its stdout, which cargo keeps open.)
#[allow(clippy::disallowed_macros)]
fn main() {
    println!("cargo:rerun-if-changed=c/logger.c");
    cc::Build::new()
        .file("c/logger.c")
        .warnings(true)
        .compile("emslev_fmi2_logger");
}
