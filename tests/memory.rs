//! `pfg::memory::keep_freed_memory`: glibc takes both settings, and `PFG_MALLOC_DEFAULTS`
//! leaves its defaults. One test in its own binary: `mallopt` and `set_var` want no other thread
//! allocating or reading the environment, which the harness's other tests would be.
//!
//! What the settings change is observed through glibc's `mallinfo2`. Under the defaults a
//! 16 MiB block is served by its own `mmap` (`hblkhd` grows by it) and unmapped on free, which
//! raises glibc's dynamic thresholds to 16 MiB (mmap) and 32 MiB (trim): three 15 MiB blocks
//! then come from the heap and, freed together, are trimmed back to the kernel. After
//! [`pfg::memory::keep_freed_memory`] a 24 MiB block (above the dynamic threshold, below the
//! fixed 32 MiB one) comes from the heap too, and freed heap memory stays mapped (`fordblks`
//! holds it); a 64 MiB block is still mapped on its own.

#[cfg(all(target_os = "linux", target_env = "gnu"))]
mod glibc {
    /// `struct mallinfo2` of `<malloc.h>` (glibc ≥ 2.33).
    #[repr(C)]
    #[derive(Clone, Copy, Debug)]
    pub struct MallInfo2 {
        pub arena: usize,
        pub ordblks: usize,
        pub smblks: usize,
        pub hblks: usize,
        /// Bytes in blocks mapped by their own `mmap`.
        pub hblkhd: usize,
        pub usmblks: usize,
        pub fsmblks: usize,
        pub uordblks: usize,
        /// Free bytes held in the heaps.
        pub fordblks: usize,
        pub keepcost: usize,
    }

    unsafe extern "C" {
        pub fn mallinfo2() -> MallInfo2;
    }

    pub fn info() -> MallInfo2 {
        // SAFETY: reads glibc's statistics; no other thread allocates in this binary.
        unsafe { mallinfo2() }
    }
}

/// Allocates `bytes` through the global allocator (glibc's `malloc`), touches every page, and
/// returns the block with `mallinfo2` taken while it is held.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn hold(bytes: usize) -> (*mut u8, std::alloc::Layout, glibc::MallInfo2) {
    let layout = std::alloc::Layout::from_size_align(bytes, 1).unwrap();
    // SAFETY: non-zero size; the block is freed by the caller with the same layout.
    let p = unsafe { std::alloc::alloc(layout) };
    assert!(!p.is_null());
    for k in (0..bytes).step_by(4096) {
        // SAFETY: k < bytes.
        unsafe { p.add(k).write_volatile(1) };
    }
    (p, layout, glibc::info())
}

#[cfg(all(target_os = "linux", target_env = "gnu"))]
#[test]
fn keep_freed_memory_sets_glibc_and_the_variable_opts_out() {
    const MIB: usize = 1 << 20;
    let free = |(p, layout, _): (*mut u8, std::alloc::Layout, glibc::MallInfo2)| {
        // SAFETY: allocated by `hold` with this layout.
        unsafe { std::alloc::dealloc(p, layout) }
    };
    // SAFETY: the only test of this binary; the harness's main thread only waits for it.
    unsafe {
        // The variable set: nothing applied, glibc's defaults stay.
        std::env::set_var(pfg::memory::MALLOC_DEFAULTS_VAR, "1");
        assert!(!pfg::memory::keep_freed_memory());
        std::env::remove_var(pfg::memory::MALLOC_DEFAULTS_VAR);
    }
    let before = glibc::info();
    let block = hold(16 * MIB);
    assert!(
        block.2.hblkhd >= before.hblkhd + 16 * MIB,
        "defaults: 16 MiB not mapped on its own: {before:?} -> {:?}",
        block.2
    );
    free(block);
    assert_eq!(
        glibc::info().hblkhd,
        before.hblkhd,
        "defaults: not unmapped"
    );
    let before = glibc::info();
    let blocks: Vec<_> = (0..3).map(|_| hold(15 * MIB)).collect();
    let held = blocks[2].2;
    assert_eq!(
        held.hblkhd, before.hblkhd,
        "defaults: 15 MiB blocks mapped on their own"
    );
    assert!(
        held.arena >= before.arena + 44 * MIB,
        "{before:?} -> {held:?}"
    );
    blocks.into_iter().rev().for_each(free);
    let after = glibc::info();
    assert!(
        after.arena < before.arena + MIB && after.fordblks < before.fordblks + MIB,
        "defaults: 45 MiB freed at the heap's top were not trimmed: {before:?} -> {after:?}"
    );

    // SAFETY: as above.
    assert!(unsafe { pfg::memory::keep_freed_memory() });
    let before = glibc::info();
    let block = hold(24 * MIB);
    assert_eq!(
        block.2.hblkhd, before.hblkhd,
        "kept: a 24 MiB block was mapped on its own"
    );
    free(block);
    let blocks: Vec<_> = (0..3).map(|_| hold(15 * MIB)).collect();
    blocks.into_iter().rev().for_each(free);
    let after = glibc::info();
    assert!(
        after.fordblks >= 45 * MIB && after.arena >= before.arena + 44 * MIB,
        "kept: freed heap memory went back to the kernel: {before:?} -> {after:?}"
    );
    // Above the threshold a block is still mapped on its own.
    let before = glibc::info();
    let block = hold(64 * MIB);
    assert!(block.2.hblkhd >= before.hblkhd + 64 * MIB, "{:?}", block.2);
    free(block);
}

/// Off glibc the call applies nothing, whatever the variable says.
#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
#[test]
fn keep_freed_memory_is_a_no_op_off_glibc() {
    // SAFETY: the only test of this binary.
    unsafe {
        std::env::remove_var(pfg::memory::MALLOC_DEFAULTS_VAR);
        assert!(!pfg::memory::keep_freed_memory());
    }
}
