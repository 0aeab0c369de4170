//! The vector kernels are written with intrinsics inside functions compiled for AVX2 (or
//! AVX-512); an intrinsic left out of line is a call per arithmetic operation, compiled
//! without those features. That happened once without any test failing: a generic helper
//! of `core` (`array::from_fn`) stopped being inlined into the grown kernels, and the fits
//! of the peers' workload took 4-8 times as long. Their results were right, so only the
//! symbols of the release binary tell.

mod common;

#[test]
fn no_intrinsic_is_left_out_of_line_in_the_release_binary() {
    if cfg!(debug_assertions) || !cfg!(target_arch = "x86_64") {
        common::skip("only an optimised x86-64 build inlines the intrinsics");
        return;
    }
    let out = match std::process::Command::new("nm")
        .args(["--demangle", env!("CARGO_BIN_EXE_gestured")])
        .output()
    {
        Ok(out) if out.status.success() => out,
        _ => {
            common::skip("no working `nm` (binutils) on this machine");
            return;
        }
    };
    let symbols = String::from_utf8_lossy(&out.stdout);
    // `_xgetbv` is called once, by the CPU feature check, outside any kernel.
    let out_of_line: Vec<&str> = symbols
        .lines()
        .filter(|l| l.contains("core::core_arch::") && !l.contains("_xgetbv"))
        .collect();
    assert!(
        out_of_line.is_empty(),
        "intrinsics compiled as functions, each call a kernel's arithmetic step:\n{}",
        out_of_line.join("\n")
    );
    assert!(
        symbols.lines().any(|l| l.contains("few_states::add_all_avx2")),
        "the kernels are in the binary's symbols (else this test looks at nothing)"
    );
}
