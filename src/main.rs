fn main() {
    std::process::exit(skelcache::cli::run(std::env::args_os()));
}
