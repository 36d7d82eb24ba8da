//! The `rsnet` command-line tool; see `rsnet --help` and the README.

fn main() {
    // Mesa's Vulkan drivers print "XDG_RUNTIME_DIR is invalid" when it is unset (headless
    // machines, CI); the CLI never presents to a window, so give it a harmless value.
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
        std::env::set_var("XDG_RUNTIME_DIR", std::env::temp_dir());
    }
    std::process::exit(rsnet::cli::main());
}
