//! The binary's allocator settings. The binary allocates with mimalloc (main.rs); this sets how
//! long it keeps freed pages.

/// mimalloc's `mi_option_purge_delay`: its index in `mi_option_e` (mimalloc.h, v3), which
/// libmimalloc-sys does not name.
pub const PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

/// Freed pages stay this long before they go back to the kernel, ms.
pub const KEEP_FREED_MS: i64 = 30_000;

/// A training step frees and allocates again tensors of tens of MB a second or two apart; at
/// mimalloc's default delay of 1 s their pages went back to the kernel and were faulted in and
/// zeroed again every step (`ultrapose bench`'s training row shows what that costs). 30 s keeps
/// them across steps and still returns what an idle app no longer uses.
pub fn keep_freed_pages() {
    // SAFETY: setting an option is allowed at any time; `PURGE_DELAY` is checked by a test.
    unsafe { libmimalloc_sys::mi_option_set(PURGE_DELAY, KEEP_FREED_MS as _) };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_option_index_names_the_purge_delay() {
        // mimalloc v3's documented default purge delay is 1000 ms; the options around it
        // default to other values (use_numa_nodes 0, max_errors 32)
        let get = |o| unsafe { libmimalloc_sys::mi_option_get(o) } as i64;
        assert_eq!(get(PURGE_DELAY), 1000);
        keep_freed_pages();
        assert_eq!(get(PURGE_DELAY), KEEP_FREED_MS);
    }
}
