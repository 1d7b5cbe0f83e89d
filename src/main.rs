fn main() {
    // Like any Unix filter: a closed pipe (`skelcache info --json | head`) ends the process quietly
    // instead of making the next print fail.
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of SIGPIPE before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    std::process::exit(skelcache::cli::run(std::env::args_os()));
}
