// Large tensors are allocated and freed every training step; mimalloc keeps those pages instead
// of returning them to the kernel and faulting them in again (for how long: `allocator`).
mod bench;
mod cli;
mod results;

#[global_allocator]
static ALLOC: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> std::process::ExitCode {
    ultrapose::allocator::keep_freed_pages();
    // `ultrapose info x.mcap | head` should end quietly when `head` closes the pipe, as other
    // Unix tools do, instead of failing on the next write
    // SAFETY: restoring the default disposition of SIGPIPE before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    // a recording that outgrows the process's file-size limit fails its write (and says so)
    // instead of the kernel killing the process
    // SAFETY: as above.
    unsafe {
        libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
    }
    cli::main()
}
