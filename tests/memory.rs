//! `pfg::memory::keep_freed_memory`: glibc takes both settings, and `PFG_MALLOC_DEFAULTS`
//! leaves its defaults. One test in its own binary: `mallopt` and `set_var` want no other thread
//! allocating or reading the environment, which the harness's other tests would be.

#[test]
fn keep_freed_memory_sets_glibc_and_the_variable_opts_out() {
    // SAFETY: the only test of this binary; the harness's main thread only waits for it.
    unsafe {
        std::env::remove_var(pfg::memory::MALLOC_DEFAULTS_VAR);
        let applied = pfg::memory::keep_freed_memory();
        assert_eq!(
            applied,
            cfg!(all(target_os = "linux", target_env = "gnu")),
            "glibc refused a setting (or a non-glibc target claimed one)"
        );
        std::env::set_var(pfg::memory::MALLOC_DEFAULTS_VAR, "1");
        assert!(!pfg::memory::keep_freed_memory());
        std::env::remove_var(pfg::memory::MALLOC_DEFAULTS_VAR);
    }
    // Large blocks still allocate, fill and free after the settings (below and above the
    // mmap threshold).
    for mib in [8usize, 64] {
        let v = vec![1u8; mib << 20];
        assert_eq!(v.iter().map(|&b| b as usize).sum::<usize>(), mib << 20);
    }
}
