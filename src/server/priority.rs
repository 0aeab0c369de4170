//! Background work (training from recognitions, writing snapshots) runs at the lowest CPU
//! priority, so that on a busy machine it takes only what readings and replies leave over.

/// Gives the calling thread the lowest scheduling priority (nice 19; Linux keeps nice
/// values per thread). Elsewhere, or if refused, the thread keeps its priority.
pub fn lower_this_thread() {
    #[cfg(target_os = "linux")]
    // SAFETY: gettid and setpriority take no pointers and only change this thread's nice value.
    unsafe {
        let tid = libc::gettid();
        if libc::setpriority(libc::PRIO_PROCESS, tid as libc::id_t, 19) != 0 {
            tracing::debug!("could not lower a background thread's priority");
        }
    }
}
