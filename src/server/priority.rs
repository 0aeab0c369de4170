//! Background work (training from recognitions, writing snapshots) runs at the lowest CPU
//! priority, so that on a busy machine it takes only what readings and replies leave over.

/// Puts the calling thread in Linux's SCHED_IDLE class: it runs when nothing else wants the
/// core, and a woken thread of normal priority preempts it at once (a nice value alone
/// still lets it hold a core for a time slice). Elsewhere, or if refused, it keeps its
/// priority.
pub fn lower_this_thread() {
    #[cfg(target_os = "linux")]
    // SAFETY: `param` outlives the call; pid 0 is the calling thread.
    unsafe {
        let param = libc::sched_param { sched_priority: 0 };
        if libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) != 0 {
            tracing::debug!("could not lower a background thread's priority");
        }
    }
}
