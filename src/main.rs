fn main() {
    skelcache::cli::signals::quiet_on_closed_pipe();
    skelcache::cli::signals::stop_on_signals();
    std::process::exit(skelcache::cli::run(std::env::args_os()));
}
