//! The `rsnet` command-line tool; see `rsnet --help` and the README.

fn main() {
    std::process::exit(rsnet::cli::main());
}
