//! `tpgp-h5-probe FILE`-style child of `tpgp-fuzz` (`util::h5::isolate_foreign_reads`):
//! reads one foreign HDF5 file in full and exits 0, or 1 with the error; a crash inside
//! libhdf5 takes only this process down.

fn main() -> std::process::ExitCode {
    util::h5::serve_probe().unwrap_or(std::process::ExitCode::FAILURE)
}
