//! Link step of the `bedpose` binary: in release builds its line tables (kept so that a panic's
//! backtrace names bedpose's file and line) are zlib-compressed by the linker, which a backtrace
//! still reads. They were about 32 MB of an 89 MB binary uncompressed.

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    if std::env::var("PROFILE").as_deref() == Ok("release")
        && std::env::var("CARGO_CFG_TARGET_OS").as_deref() == Ok("linux")
    {
        println!("cargo:rustc-link-arg-bins=-Wl,--compress-debug-sections=zlib");
    }
}
