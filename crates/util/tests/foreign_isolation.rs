//! Foreign HDF5 files read in a child process first: a crash there is an error, an error
//! or success lets the file through, and the project's own checked files never need one. The child here is a shell
//! script standing in for a program that answers `PROBE_ARG FILE`; the `tpgp` binary's
//! own child is tested end to end in its cli tests.

#![cfg(unix)]

use std::os::unix::fs::PermissionsExt;
use std::path::Path;

use util::h5::{PROBE_ARG, Reader, isolate_foreign_reads, probe};

fn plain(path: &Path) {
    let f = hdf5::File::create(path).unwrap();
    f.new_dataset::<f64>()
        .shape([3])
        .create("x")
        .unwrap()
        .write_raw(&[1.0, 2.0, 3.0])
        .unwrap();
}

#[test]
fn a_crash_in_the_child_is_an_error_and_checked_files_need_no_child() {
    let d = tempfile::tempdir().unwrap();
    // In-process, the probe reads a good file and names a bad one.
    let good = d.path().join("good.h5");
    plain(&good);
    probe(&good).unwrap();
    let junk = d.path().join("junk.h5");
    std::fs::write(&junk, b"not hdf5 at all").unwrap();
    let e = probe(&junk).unwrap_err().to_string();
    assert!(
        e.contains("junk.h5") && e.contains("not a readable HDF5 file"),
        "{e}"
    );
    // The stand-in child: crashes on files named crash*, fails (exit 1) on fail*, else
    // succeeds; it records each call.
    let log = d.path().join("calls");
    let script = d.path().join("child.sh");
    std::fs::write(
        &script,
        format!(
            "#!/bin/sh\n[ \"$1\" = {PROBE_ARG} ] || exit 3\necho \"$2\" >> {log}\ncase \"$(basename \"$2\")\" in\n  crash*) kill -SEGV $$ ;;\n  fail*) echo \"$2: dataset \\`x\\`: truncated\" >&2; exit 1 ;;\nesac\nexit 0\n",
            log = log.display()
        ),
    )
    .unwrap();
    std::fs::set_permissions(&script, std::fs::Permissions::from_mode(0o755)).unwrap();
    isolate_foreign_reads(script.clone());
    let copy = |name: &str| {
        let p = d.path().join(name);
        std::fs::copy(&good, &p).unwrap();
        p
    };
    let r = Reader::open_foreign(&copy("ok.h5")).unwrap();
    assert_eq!(r.f64s("x", &[Some(3)]).unwrap().0, vec![1.0, 2.0, 3.0]);
    let e = Reader::open_foreign(&copy("crash.h5"))
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("crash.h5") && e.contains("crashed") && e.contains("signal: 11"),
        "{e}"
    );
    // An error libhdf5 reported to the child is no verdict: the reads in-process meet
    // it themselves, or read only what the damage spares.
    let r = Reader::open_foreign(&copy("fail.h5")).unwrap();
    assert_eq!(r.f64s("x", &[Some(3)]).unwrap().0, vec![1.0, 2.0, 3.0]);
    // A checked file is verified by its checksum and opened without a child.
    let ours = d.path().join("crash-ours.h5");
    util::h5::write(&ours, |w| w.f64s("x", &[2], &[4.0, 5.0])).unwrap();
    let r = Reader::open_foreign(&ours).unwrap();
    assert_eq!(r.f64s("x", &[Some(2)]).unwrap().0, vec![4.0, 5.0]);
    let calls = std::fs::read_to_string(&log).unwrap();
    assert_eq!(calls.lines().count(), 3, "{calls}");
    assert!(!calls.contains("crash-ours"), "{calls}");
    a_declared_shape_larger_than_the_file_can_hold_is_refused_before_reading();
}

/// Run from the one test: the registered child is process-wide.
fn a_declared_shape_larger_than_the_file_can_hold_is_refused_before_reading() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("huge.h5");
    // 2⁴⁰ values declared, none written (chunked storage is allocated lazily).
    let f = hdf5::File::create(&p).unwrap();
    f.new_dataset::<f64>()
        .chunk([1024])
        .shape([1usize << 40])
        .create("v")
        .unwrap();
    f.close().unwrap();
    let r = Reader::open_foreign(&p).unwrap();
    let e = r.f64s("v", &[None]).unwrap_err().to_string();
    assert!(
        e.contains("huge.h5") && e.contains("more than a file of this size"),
        "{e}"
    );
    // The probe skips such a dataset's values instead of allocating them.
    probe(&p).unwrap();
}
