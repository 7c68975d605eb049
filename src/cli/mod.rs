//! One module per subcommand: its arguments and how its results are printed.

pub mod bench;
pub mod convert;
pub mod eval;
pub mod infer;
pub mod inspect;
pub mod parity;
pub mod replay;
pub mod sparsify;

use dcomplete::EXIT_FATAL;

/// A rayon pool of `threads` threads (default: every core), so that thread counts are honest.
pub fn thread_pool(threads: Option<usize>) -> Result<rayon::ThreadPool, i32> {
    let n = threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    rayon::ThreadPoolBuilder::new()
        .num_threads(n.max(1))
        .build()
        .map_err(|e| {
            eprintln!("error: cannot start {n} threads: {e}");
            EXIT_FATAL
        })
}

/// Prints the error and returns the fatal exit status.
pub fn fatal(message: impl std::fmt::Display) -> i32 {
    eprintln!("error: {message}");
    EXIT_FATAL
}
