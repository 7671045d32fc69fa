//! What several studies read or compute alike: a dive folder's files, the truth's trajectory, the tie
//! points, the plane sweep as `inspecsub mosaic` runs it, the process's CPU time.

pub mod csv_columns;
pub mod dive_files;
pub mod swept;
pub mod ties;
pub mod truth_poses;

/// CPU time of the whole process (user + system, all threads), s: the figure a shared machine's load
/// does not inflate.
pub fn cpu_seconds() -> f64 {
    // SAFETY: an all-zero rusage is a valid value for the call to overwrite.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: `ru` is a valid rusage for the call to write.
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut ru) };
    let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
    t(ru.ru_utime) + t(ru.ru_stime)
}
